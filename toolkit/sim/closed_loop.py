"""Closed-loop simulation: orbit, sun, rigid body with wheels, gyro, attitude sensors, PID.

:func:`simulate` runs a scenario and returns every channel of the recording
contract (:mod:`toolkit.telemetry.schema`) as arrays. Time grid (the contract;
int64 ns computed from integers, never by accumulating floats):

* dynamics (RK4) at ``m / dynamics_hz``;
* gyro increments at ``k T_gyro`` for k >= 1, each covering ``((k-1) T, k T]``;
* attitude sensors, navigation and truth at ``k T`` for k >= 0 (t = 0 included);
* control ticks at ``j T_ctrl``, j = 0 .. n_ctrl with
  ``n_ctrl = floor(duration_s control_hz)``; the run ends at ``t_end = n_ctrl T_ctrl``.

At tick j the on-board estimator (:mod:`toolkit.sim.onboard`) receives the
samples of ``(t_{j-1}, t_j]``; the PID torque from its estimate is held over
``[t_j, t_{j+1})`` (the torque of the last tick, at ``t_end``, is logged only).
ONBOARD and ACTUATORS are logged at every tick.

Randomness: ``rng`` (default ``default_rng([scenario].seed)``) is split with
``rng.spawn`` into one independent stream per noise source, in the fixed order
of :data:`NOISE_STREAMS`; a new source is appended at the end, so adding one
never changes the others. All noise is drawn up front in vectorized blocks.

Speed: the inner loops are the compiled :func:`toolkit.sim.kernels.run_ticks`
(per tick: PID, the RK4 steps, the gyro integration and all samples).
:class:`~toolkit.sim.onboard.IdealEstimator` runs the whole loop inside the
kernel in chunks; any other estimator costs one Python call per tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np
from numpy.typing import NDArray

from toolkit import DEG, NS_PER_S
from toolkit.config import Scenario
from toolkit.errors import EXIT_BUG, ConfigError, ToolkitError
from toolkit.rotations import dcm_to_quat, euler321_to_dcm, quat_to_dcm
from toolkit.sim import kernels as K
from toolkit.sim.control import command_schedule, control_params
from toolkit.sim.onboard import IdealEstimator, OnboardEstimate, OnboardEstimator
from toolkit.sim.orbit import orbit_params, orbit_state
from toolkit.sim.sensors import GyroParams, attitude_sensor_noise, gyro_errors
from toolkit.sim.sun import in_cylindrical_shadow, in_outage, sun_direction
from toolkit.telemetry.schema import (
    ACTUATORS,
    GYRO,
    HORIZON,
    NAVIGATION,
    ONBOARD,
    SUN,
    TRUTH,
    ChannelData,
)

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

#: independent random streams, in spawn order (append new sources at the end)
NOISE_STREAMS: tuple[str, ...] = ("gyro_random_walk", "gyro_readout", "attitude_sensors")

#: control ticks per kernel call when the ideal estimator runs inside the kernel
_IDEAL_CHUNK = 2000


@dataclass(frozen=True, slots=True)
class SimEvent:
    """Something a reader of the recording should know about, at ``t_ns``."""

    t_ns: int
    level: str  # "INFO" | "WARNING"
    text: str


@dataclass
class SimOutput:
    """One simulated run.

    channels        topic -> ChannelData for GYRO, HORIZON, SUN, NAVIGATION, TRUTH,
                    ONBOARD (control ticks), ACTUATORS (control ticks)
    pose_t_ns       (K,) int64 truth times; pose_q_BL (K, 4) true attitude of B rel. LVLH
    events          start, eclipse / outage entry and exit, end
    eclipse_time_s  time without sun for the sun sensor (shadow or outage), counted on the
                    attitude-sensor grid (samples without sun x T_att)
    """

    scenario: Scenario
    channels: dict[str, ChannelData]
    pose_t_ns: I64
    pose_q_BL: F64
    events: list[SimEvent] = field(default_factory=list)
    eclipse_time_s: float = 0.0


def grid_times_ns(hz: float, k: NDArray[np.integer]) -> I64:
    """``round(k / hz)`` in int64 ns, in exact integer arithmetic (hz as a rational)."""
    f = Fraction(hz).limit_denominator(1_000_000)
    num, den = f.numerator, f.denominator
    k = np.asarray(k, dtype=np.int64)
    scale = 2 * NS_PER_S * den
    if k.size and int(k.max()) * scale >= 2**62:
        # odd rates (large denominators): Python integers cannot overflow
        return np.array(
            [(int(v) * scale + num) // (2 * num) for v in k.ravel()], dtype=np.int64
        ).reshape(k.shape)
    # round half up of k * 1e9 * den / num, without floats
    return (k * scale + num) // (2 * num)


def _ratio(a: float, b: float) -> int:
    return int(round(a / b))


@dataclass(frozen=True, slots=True)
class _Grid:
    rg: int  # dynamics steps per gyro period
    ra: int  # ... per attitude-sensor period
    rt: int  # ... per truth period
    rn: int  # ... per navigation period
    rc: int  # ... per control period
    n_ctrl: int
    h: float  # dynamics step (s)

    @property
    def m_end(self) -> int:
        return self.n_ctrl * self.rc


def _grid(s: Scenario) -> _Grid:
    r = s.rates
    rg = _ratio(r.dynamics_hz, r.gyro_hz)
    n_ctrl = math.floor(s.scenario.duration_s * r.control_hz + 1e-9)
    if n_ctrl < 1:
        raise ConfigError(
            f"scenario '{s.scenario.name}': [scenario].duration_s = {s.scenario.duration_s} is "
            f"shorter than one control period (1/control_hz = {1 / r.control_hz} s); make it longer"
        )
    return _Grid(
        rg=rg,
        ra=rg * _ratio(r.gyro_hz, r.attitude_sensor_hz),
        rt=rg * _ratio(r.gyro_hz, r.truth_hz),
        rn=rg * _ratio(r.gyro_hz, r.navigation_hz),
        rc=_ratio(r.dynamics_hz, r.control_hz),
        n_ctrl=n_ctrl,
        h=1.0 / r.dynamics_hz,
    )


def _events(
    s: Scenario,
    att_t_ns: I64,
    shadow: NDArray[np.bool_],
    outage: NDArray[np.bool_],
    t_end_ns: int,
    onboard_name: str,
    eclipse_time_s: float,
) -> list[SimEvent]:
    ev = [
        SimEvent(
            0,
            "INFO",
            f"simulation start: scenario '{s.scenario.name}', {t_end_ns / NS_PER_S:g} s, "
            f"seed {s.scenario.seed}, on-board estimator {onboard_name}",
        )
    ]
    changes: list[SimEvent] = []
    for flags, enter, leave in (
        (
            shadow,
            "eclipse entry: Earth shadow, sun sensor silent",
            "eclipse exit: sun sensor sees the sun",
        ),
        (outage, "sun-sensor outage start (forced)", "sun-sensor outage end"),
    ):
        f = flags.astype(np.int8)
        if f.size and f[0]:
            changes.append(SimEvent(0, "WARNING", enter))
        for i in np.flatnonzero(np.diff(f)) + 1:
            if f[i]:
                changes.append(SimEvent(int(att_t_ns[i]), "WARNING", enter))
            else:
                changes.append(SimEvent(int(att_t_ns[i]), "INFO", leave))
    ev += sorted(changes, key=lambda e: e.t_ns)
    ev.append(
        SimEvent(
            t_end_ns,
            "INFO",
            f"simulation end: {t_end_ns / NS_PER_S:g} s simulated, {eclipse_time_s:g} s without sun",
        )
    )
    return ev


def simulate(
    scenario: Scenario,
    *,
    onboard: OnboardEstimator | None = None,
    rng: np.random.Generator | None = None,
    progress: bool = False,
) -> SimOutput:
    """Simulate ``scenario`` in closed loop and return all channels as arrays.

    ``onboard``: the estimator closing the loop; ``None`` means
    :class:`~toolkit.sim.onboard.IdealEstimator` when ``[estimator].onboard`` is
    ``"ideal"`` (for ``"sskf"`` the caller must pass its adapter). ``rng``
    defaults to ``np.random.default_rng([scenario].seed)``. ``progress`` shows a
    rich progress bar (does not change the result).
    """
    s = scenario
    if onboard is None:
        if s.estimator.onboard != "ideal":
            raise ConfigError(
                f"scenario '{s.scenario.name}': [estimator].onboard = '{s.estimator.onboard}' needs "
                "the on-board filter adapter; pass onboard=... (toolkit.flight) or use 'ideal'"
            )
        onboard = IdealEstimator()
    if rng is None:
        rng = np.random.default_rng(s.scenario.seed)
    g = _grid(s)
    r = s.rates
    m_end = g.m_end
    n_gyro = m_end // g.rg
    n_att = m_end // g.ra + 1
    n_truth = m_end // g.rt + 1
    n_nav = m_end // g.rn + 1
    n_tick = g.n_ctrl + 1

    # --- time grids (int64 ns from integer step indices; seconds as m * h like the kernel)
    m_gyro = g.rg * np.arange(1, n_gyro + 1, dtype=np.int64)
    m_att = g.ra * np.arange(n_att, dtype=np.int64)
    m_truth = g.rt * np.arange(n_truth, dtype=np.int64)
    m_nav = g.rn * np.arange(n_nav, dtype=np.int64)
    m_tick = g.rc * np.arange(n_tick, dtype=np.int64)
    dyn = r.dynamics_hz
    gyro_t, att_t, truth_t, nav_t, tick_t = (
        grid_times_ns(dyn, m) for m in (m_gyro, m_att, m_truth, m_nav, m_tick)
    )

    # --- orbit, sun, sun-sensor availability (independent of the attitude: precomputed)
    orb_att = orbit_state(s.orbit, m_att * g.h)
    orb_truth = orbit_state(s.orbit, m_truth * g.h)
    orb_tick = orbit_state(s.orbit, m_tick * g.h)
    orb_nav = orbit_state(s.orbit, m_nav * g.h)

    def no_sun(orb, m: I64) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        t_s = m * g.h
        if s.sun.shadow:
            shade = in_cylindrical_shadow(
                orb.r_I, sun_direction(s.sun, t_s), s.orbit.earth_radius_m
            )
        else:
            shade = np.zeros(len(m), dtype=bool)
        return shade, in_outage(s.sun, t_s)

    shadow_att, outage_att = no_sun(orb_att, m_att)
    att_sun = ~(shadow_att | outage_att)
    shadow_tr, outage_tr = no_sun(orb_truth, m_truth)

    # --- noise, drawn up front, one stream per source
    streams = dict(zip(NOISE_STREAMS, rng.spawn(len(NOISE_STREAMS)), strict=True))
    gp = GyroParams.from_scenario(s)
    gerr = gyro_errors(n_gyro, gp, streams["gyro_random_walk"], streams["gyro_readout"])
    att_nu = attitude_sensor_noise(n_att, s.attitude_sensors.sigma_rad, streams["attitude_sensors"])
    # the bias at a tick: that of the last gyro sample time at or before it
    bias_tick = np.ascontiguousarray(gerr.bias_B_rad_s[m_tick // g.rg])

    # --- parameters and initial state
    pf = control_params(s)
    J = np.asarray(s.spacecraft.inertia_kg_m2, dtype=float)
    pf[K.PF_JINV : K.PF_JINV + 9] = np.linalg.inv(J).ravel()
    pf[K.PF_A : K.PF_A + 9] = np.asarray(gp.A, dtype=float).ravel()
    pf[K.PF_H] = g.h
    pf[K.PF_ORBIT : K.PF_ORBIT + K.ORB_SIZE] = orbit_params(s.orbit)
    pi = np.zeros(K.PI_SIZE, dtype=np.int64)
    pi[K.PI_RG], pi[K.PI_RA], pi[K.PI_RT], pi[K.PI_RC] = g.rg, g.ra, g.rt, g.rc
    pi[K.PI_NCTRL] = g.n_ctrl
    pi[K.PI_GG] = int(s.spacecraft.gravity_gradient)

    x = np.zeros(K.NX)
    C_BI0 = euler321_to_dcm(np.asarray(s.initial.euler_deg) * DEG) @ orb_tick.C_LI[0]
    x[0:4] = dcm_to_quat(C_BI0)
    x[4:7] = np.asarray(s.initial.omega_BI_B_orbit_rates) * s.orbit.mean_motion_rad_s
    x[7:10] = s.spacecraft.wheel_momentum_initial_Nms
    integ = np.zeros(3)

    gyro_meas = np.empty((n_gyro, 3))
    gyro_true = np.empty((n_gyro, 3))
    att_meas = np.empty((n_att, 3))
    truth = np.zeros((n_truth, K.TR_SIZE))
    ctrl_truth = np.empty((n_tick, K.OB_SIZE))
    onboard_out = np.empty((n_tick, K.OB_SIZE))
    act = np.empty((n_tick, 6))
    C_LI_att = np.ascontiguousarray(orb_att.C_LI)
    C_LI_truth = np.ascontiguousarray(orb_truth.C_LI)
    C_LI_tick = np.ascontiguousarray(orb_tick.C_LI)
    gyro_err = np.ascontiguousarray(gerr.error_B_rad)

    K.initial_samples(
        x,
        pf,
        C_LI_att,
        att_nu,
        att_sun,
        att_meas,
        C_LI_truth,
        truth,
        C_LI_tick,
        bias_tick,
        ctrl_truth,
    )

    def advance(j0: int, j1: int, ideal: bool) -> None:
        K.run_ticks(
            j0,
            j1,
            ideal,
            x,
            integ,
            pf,
            pi,
            gyro_err,
            gyro_meas,
            gyro_true,
            att_nu,
            att_sun,
            C_LI_att,
            att_meas,
            C_LI_truth,
            truth,
            C_LI_tick,
            bias_tick,
            ctrl_truth,
            onboard_out,
            act,
            cmd_t,
            cmd_e,
        )

    cmd_t, cmd_e = command_schedule(s)
    bar = _progress_bar(progress, n_tick, s.scenario.name)
    try:
        if type(onboard) is IdealEstimator:
            # same kernel, the truth as the estimate inside it: no Python per tick
            for j0 in range(0, n_tick, _IDEAL_CHUNK):
                j1 = min(j0 + _IDEAL_CHUNK, n_tick)
                advance(j0, j1, True)
                if bar is not None:
                    bar[0].update(bar[1], completed=j1)
        else:
            _python_loop(
                onboard,
                advance,
                tick_t,
                gyro_t,
                att_t,
                gyro_meas,
                att_meas,
                C_LI_att,
                C_LI_tick,
                ctrl_truth,
                onboard_out,
                bar,
            )
    finally:
        if bar is not None:
            bar[0].stop()

    # --- assemble the channels (schema field order)
    truth[:, K.TR_BIAS : K.TR_BIAS + 3] = gerr.bias_B_rad_s[m_truth // g.rg]
    truth[:, K.TR_ECL] = (shadow_tr | outage_tr).astype(float)
    nav = np.concatenate([orb_nav.r_I, orb_nav.v_I], axis=1)
    channels = {
        GYRO.topic: ChannelData(GYRO, gyro_t, gyro_meas),
        HORIZON.topic: ChannelData(HORIZON, att_t, att_meas[:, :2].copy()),
        SUN.topic: ChannelData(SUN, att_t[att_sun], att_meas[att_sun, 2:3].copy()),
        NAVIGATION.topic: ChannelData(NAVIGATION, nav_t, nav),
        TRUTH.topic: ChannelData(TRUTH, truth_t, truth),
        ONBOARD.topic: ChannelData(ONBOARD, tick_t, onboard_out),
        ACTUATORS.topic: ChannelData(ACTUATORS, tick_t, act),
    }
    C_BL = quat_to_dcm(truth[:, K.TR_Q : K.TR_Q + 4]) @ np.swapaxes(orb_truth.C_LI, -1, -2)
    eclipse_time_s = float(np.count_nonzero(~att_sun)) / r.attitude_sensor_hz
    t_end_ns = int(tick_t[-1])
    events = _events(
        s, att_t, shadow_att, outage_att, t_end_ns, type(onboard).__name__, eclipse_time_s
    )
    return SimOutput(
        scenario=s,
        channels=channels,
        pose_t_ns=truth_t,
        pose_q_BL=dcm_to_quat(C_BL),
        events=events,
        eclipse_time_s=eclipse_time_s,
    )


def _python_loop(
    onboard: OnboardEstimator,
    advance,
    tick_t: I64,
    gyro_t: I64,
    att_t: I64,
    gyro_meas: F64,
    att_meas: F64,
    C_LI_att: F64,
    C_LI_tick: F64,
    ctrl_truth: F64,
    onboard_out: F64,
    bar,
) -> None:
    """One estimator call and one kernel call per control tick (the protocol of onboard.py)."""
    g_hi = np.searchsorted(gyro_t, tick_t, side="right").tolist()
    a_hi = np.searchsorted(att_t, tick_t, side="right").tolist()
    set_truth = getattr(onboard, "set_truth", None)
    step = onboard.step
    name = type(onboard).__name__
    g0 = a0 = 0
    n_tick = len(tick_t)
    for j in range(n_tick):
        g1, a1 = g_hi[j], a_hi[j]
        if set_truth is not None:
            row = ctrl_truth[j]
            set_truth(
                OnboardEstimate(
                    q_BI=row[K.OB_Q : K.OB_Q + 4].copy(),
                    euler_BL_rad=row[K.OB_EULER : K.OB_EULER + 3].copy(),
                    bias_B_rad_s=row[K.OB_BIAS : K.OB_BIAS + 3].copy(),
                    omega_BI_B_rad_s=row[K.OB_OMEGA : K.OB_OMEGA + 3].copy(),
                )
            )
        est = step(
            t_now_ns=int(tick_t[j]),
            C_LI_now=C_LI_tick[j],
            gyro_t_ns=gyro_t[g0:g1],
            gyro_dtheta_B_rad=gyro_meas[g0:g1],
            meas_t_ns=att_t[a0:a1],
            meas_euler_BL_rad=att_meas[a0:a1],
            meas_C_LI=C_LI_att[a0:a1],
        )
        out = onboard_out[j]
        try:
            out[K.OB_Q : K.OB_Q + 4] = est.q_BI
            out[K.OB_EULER : K.OB_EULER + 3] = est.euler_BL_rad
            out[K.OB_BIAS : K.OB_BIAS + 3] = est.bias_B_rad_s
            out[K.OB_OMEGA : K.OB_OMEGA + 3] = est.omega_BI_B_rad_s
        except (AttributeError, ValueError, TypeError) as exc:
            raise ToolkitError(
                f"on-board estimator {name} returned an unusable estimate at t = "
                f"{tick_t[j] / NS_PER_S:g} s ({exc}); it must return an OnboardEstimate",
                exit_code=EXIT_BUG,
            ) from None
        if not np.isfinite(out).all():
            raise ToolkitError(
                f"on-board estimator {name} returned a non-finite estimate at t = "
                f"{tick_t[j] / NS_PER_S:g} s",
                exit_code=EXIT_BUG,
            )
        advance(j, j + 1, False)
        g0, a0 = g1, a1
        if bar is not None and (j % 500 == 0 or j == n_tick - 1):
            bar[0].update(bar[1], completed=j + 1)


def _progress_bar(progress: bool, total: int, name: str):
    if not progress:
        return None
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    p = Progress(
        TextColumn(f"simulating {name}"),
        BarColumn(),
        TextColumn("{task.percentage:>3.0f}%"),
        TimeRemainingColumn(),
        transient=True,
    )
    task = p.add_task("sim", total=total)
    p.start()
    return p, task
