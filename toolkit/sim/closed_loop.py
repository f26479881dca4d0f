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
never changes the others. Each block draws its own samples' noise, vectorized;
the pieces are the numbers an up-front draw gives (:class:`~toolkit.sim.sensors.GyroErrorStream`).

Blocks: :func:`simulate_blocks` runs the loop over blocks of control ticks
(:data:`BLOCK_S` of simulated time) on block-sized arrays, so memory does not grow
with the duration; :func:`simulate` concatenates them. The result does not depend
on the block size (the kernel works on global step indices; a test compares).

Speed: the inner loops are the compiled :func:`toolkit.sim.kernels.run_ticks`
(per tick: PID, the RK4 steps, the gyro integration and all samples).
:class:`~toolkit.sim.onboard.IdealEstimator` runs the whole loop inside the
kernel in chunks; any other estimator costs one Python call per tick.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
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
from toolkit.sim.sensors import GyroErrorStream, GyroParams, attitude_sensor_noise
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


def _start_event(s: Scenario, t_end_ns: int, onboard_name: str) -> SimEvent:
    return SimEvent(
        0,
        "INFO",
        f"simulation start: scenario '{s.scenario.name}', {t_end_ns / NS_PER_S:g} s, "
        f"seed {s.scenario.seed}, on-board estimator {onboard_name}",
    )


def _end_event(t_end_ns: int, eclipse_time_s: float) -> SimEvent:
    return SimEvent(
        t_end_ns,
        "INFO",
        f"simulation end: {t_end_ns / NS_PER_S:g} s simulated, {eclipse_time_s:g} s without sun",
    )


_NO_SUN = (
    ("eclipse entry: Earth shadow, sun sensor silent", "eclipse exit: sun sensor sees the sun"),
    ("sun-sensor outage start (forced)", "sun-sensor outage end"),
)


def _changes(
    att_t_ns: I64,
    flags: tuple[NDArray[np.bool_], NDArray[np.bool_]],
    before: tuple[bool, bool] | None,
) -> list[SimEvent]:
    """Eclipse and outage entries and exits among attitude-sensor samples ``att_t_ns``.

    ``flags``: (shadow, outage) per sample; ``before``: their values at the previous
    sample (None: these are the run's first samples, and a run that starts without sun
    says so at t = 0). Shadow changes before outage ones at the same time (stable sort).
    """
    changes: list[SimEvent] = []
    for k, (flag, (enter, leave)) in enumerate(zip(flags, _NO_SUN, strict=True)):
        f = flag.astype(np.int8)
        if before is None:
            if f.size and f[0]:
                changes.append(SimEvent(0, "WARNING", enter))
            steps = np.flatnonzero(np.diff(f)) + 1
        else:
            steps = np.flatnonzero(np.diff(np.concatenate([[np.int8(before[k])], f])))
        for i in steps.tolist():
            if f[i]:
                changes.append(SimEvent(int(att_t_ns[i]), "WARNING", enter))
            else:
                changes.append(SimEvent(int(att_t_ns[i]), "INFO", leave))
    return sorted(changes, key=lambda e: e.t_ns)


#: simulated time per block of :func:`simulate_blocks` (s): small arrays, few Python calls
BLOCK_S = 3600.0


@dataclass
class SimBlock:
    """One block of a run: the samples of ``(t_first, t_last]`` of its control ticks.

    channels        topic -> ChannelData (the channels of :class:`SimOutput`; a block's
                    sensor samples follow its ticks' ONBOARD/ACTUATORS rows in time: the
                    sample at the next block's first tick time is in this block)
    pose_t_ns       (K,) int64 truth times; pose_q_BL (K, 4) true attitude of B rel. LVLH
    events          the events in this block (the start event in the first, the end event
                    in the last)
    eclipse_time_s  time without sun so far (the last block's is the run's)
    """

    channels: dict[str, ChannelData]
    pose_t_ns: I64
    pose_q_BL: F64
    events: list[SimEvent]
    eclipse_time_s: float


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
    rich progress bar (does not change the result). The blocks of
    :func:`simulate_blocks`, concatenated.
    """
    blocks = list(simulate_blocks(scenario, onboard=onboard, rng=rng, progress=progress))
    channels = {
        topic: ChannelData(
            first.spec,
            np.concatenate([b.channels[topic].t_ns for b in blocks]),
            np.concatenate([b.channels[topic].values for b in blocks]),
        )
        for topic, first in blocks[0].channels.items()
    }
    return SimOutput(
        scenario=scenario,
        channels=channels,
        pose_t_ns=np.concatenate([b.pose_t_ns for b in blocks]),
        pose_q_BL=np.concatenate([b.pose_q_BL for b in blocks]),
        events=[e for b in blocks for e in b.events],
        eclipse_time_s=blocks[-1].eclipse_time_s,
    )


def _after(step: int, m_lo: int, m_hi: int, first: bool) -> NDArray[np.int64]:
    """Sample indices k of a grid with ``step`` dynamics steps whose step index ``k step``
    lies in ``(m_lo, m_hi]`` (``[m_lo, m_hi]`` for the run's first block: t = 0 too)."""
    lo = 0 if first else m_lo // step + 1
    return np.arange(lo, m_hi // step + 1, dtype=np.int64)


def simulate_blocks(
    scenario: Scenario,
    *,
    onboard: OnboardEstimator | None = None,
    rng: np.random.Generator | None = None,
    progress: bool = False,
    block_s: float = BLOCK_S,
) -> Iterator[SimBlock]:
    """The closed-loop run of :func:`simulate` as consecutive blocks of ``block_s`` seconds
    of control ticks, in memory bounded by the block (what ``toolkit simulate`` writes).

    Every array is a block's; the state carried from block to block is the dynamics state
    and controller integral, the truth at the next tick, the noise streams
    (:class:`~toolkit.sim.sensors.GyroErrorStream`: the same draws as up front), the
    samples of the last tick interval (the on-board estimator's input at the next tick)
    and the sun flags. The kernel runs on the same global step indices, so the blocks
    concatenated are bitwise the run in one piece, whatever ``block_s``.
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
    dyn = r.dynamics_hz
    n_tick = g.n_ctrl + 1
    per_block = max(1, int(round(block_s * r.control_hz)))
    ideal = type(onboard) is IdealEstimator
    t_end_ns = int(grid_times_ns(dyn, np.array([g.m_end]))[0])

    # --- noise: one stream per source, drawn block by block (the same numbers as up front)
    streams = dict(zip(NOISE_STREAMS, rng.spawn(len(NOISE_STREAMS)), strict=True))
    gp = GyroParams.from_scenario(s)
    gyro_noise = GyroErrorStream(gp, streams["gyro_random_walk"], streams["gyro_readout"])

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
    C_BI0 = (
        euler321_to_dcm(np.asarray(s.initial.euler_deg) * DEG)
        @ orbit_state(s.orbit, np.zeros(1)).C_LI[0]
    )
    x[0:4] = dcm_to_quat(C_BI0)
    x[4:7] = np.asarray(s.initial.omega_BI_B_orbit_rates) * s.orbit.mean_motion_rad_s
    x[7:10] = s.spacecraft.wheel_momentum_initial_Nms
    integ = np.zeros(3)
    cmd_t, cmd_e = command_schedule(s)

    def no_sun(orb, m: I64) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        t_s = m * g.h
        if s.sun.shadow:
            shade = in_cylindrical_shadow(
                orb.r_I, sun_direction(s.sun, t_s), s.orbit.earth_radius_m
            )
        else:
            shade = np.zeros(len(m), dtype=bool)
        return shade, in_outage(s.sun, t_s)

    # carried from block to block
    ctrl_next = np.empty((1, K.OB_SIZE))  # the truth at the next block's first tick
    tail_g = (np.zeros(0, np.int64), np.zeros((0, 3)))  # gyro samples of the last tick interval
    tail_a = (np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3, 3)))  # ... attitude
    flags_before: tuple[bool, bool] | None = None
    no_sun_count = 0
    name = type(onboard).__name__

    bar = _progress_bar(progress, n_tick, s.scenario.name)
    try:
        for j0 in range(0, n_tick, per_block):
            j1 = min(j0 + per_block, n_tick)
            first, last = j0 == 0, j1 == n_tick
            m_lo = j0 * g.rc
            m_hi = min(j1, g.n_ctrl) * g.rc  # the block's samples lie in (m_lo, m_hi]

            # --- time grids (int64 ns from integer step indices; seconds as m * h like the kernel)
            k_gyro = np.arange(m_lo // g.rg, m_hi // g.rg, dtype=np.int64)  # 0-based index
            m_gyro = g.rg * (k_gyro + 1)
            m_att = g.ra * _after(g.ra, m_lo, m_hi, first)
            m_truth = g.rt * _after(g.rt, m_lo, m_hi, first)
            m_nav = g.rn * _after(g.rn, m_lo, m_hi, first)
            jj = np.arange(j0, j1, dtype=np.int64)
            jc = np.arange(j0, min(j1, g.n_ctrl) + 1, dtype=np.int64)  # + the next tick's truth
            m_tick, m_ctrl = g.rc * jj, g.rc * jc
            gyro_t_new, att_t_new, truth_t, nav_t, tick_t = (
                grid_times_ns(dyn, m) for m in (m_gyro, m_att, m_truth, m_nav, m_tick)
            )

            # --- orbit, sun, sun-sensor availability (independent of the attitude)
            orb_att = orbit_state(s.orbit, m_att * g.h)
            orb_truth = orbit_state(s.orbit, m_truth * g.h)
            orb_ctrl = orbit_state(s.orbit, m_ctrl * g.h)
            orb_nav = orbit_state(s.orbit, m_nav * g.h)
            shadow_att, outage_att = no_sun(orb_att, m_att)
            sun_new = ~(shadow_att | outage_att)
            shadow_tr, outage_tr = no_sun(orb_truth, m_truth)

            # --- noise of the block's samples
            gerr = gyro_noise.next(len(k_gyro))
            att_nu_new = attitude_sensor_noise(
                len(m_att), s.attitude_sensors.sigma_rad, streams["attitude_sensors"]
            )
            # the bias at a tick: that of the last gyro sample time at or before it
            k0 = m_lo // g.rg  # gerr.bias_B_rad_s[i] is the bias at gyro time k0 + i
            bias_ctrl = np.ascontiguousarray(gerr.bias_B_rad_s[m_ctrl // g.rg - k0])

            # --- block arrays: the last tick interval's samples, then the block's own
            ng, na = len(tail_g[0]), len(tail_a[0])
            gyro_t = np.concatenate([tail_g[0], gyro_t_new])
            gyro_meas = np.concatenate([tail_g[1], np.empty((len(k_gyro), 3))])
            gyro_true = np.empty((ng + len(k_gyro), 3))
            gyro_err = np.concatenate([np.zeros((ng, 3)), gerr.error_B_rad])
            att_t = np.concatenate([tail_a[0], att_t_new])
            att_meas = np.concatenate([tail_a[1], np.empty((len(m_att), 3))])
            att_nu = np.concatenate([np.zeros((na, 3)), att_nu_new])
            att_sun = np.concatenate([np.ones(na, dtype=bool), sun_new])
            C_LI_att = np.ascontiguousarray(np.concatenate([tail_a[2], orb_att.C_LI]))
            truth = np.zeros((len(m_truth), K.TR_SIZE))
            C_LI_truth = np.ascontiguousarray(orb_truth.C_LI)
            C_LI_ctrl = np.ascontiguousarray(orb_ctrl.C_LI)
            ctrl_truth = np.empty((len(jc), K.OB_SIZE))
            onboard_out = np.empty((len(jj), K.OB_SIZE))
            act = np.empty((len(jj), 6))
            pi[K.PI_GOFF] = k0 - ng
            pi[K.PI_AOFF] = (int(m_att[0]) // g.ra if len(m_att) else 0) - na
            pi[K.PI_TOFF] = int(m_truth[0]) // g.rt if len(m_truth) else 0
            pi[K.PI_COFF] = j0
            if first:
                K.initial_samples(
                    x,
                    pf,
                    C_LI_att,
                    att_nu,
                    att_sun,
                    att_meas,
                    C_LI_truth,
                    truth,
                    C_LI_ctrl,
                    bias_ctrl,
                    ctrl_truth,
                )
            else:
                ctrl_truth[0] = ctrl_next[0]

            bufs = (
                gyro_err,
                gyro_meas,
                gyro_true,
                att_nu,
                att_sun,
                C_LI_att,
                att_meas,
                C_LI_truth,
                truth,
                C_LI_ctrl,
                bias_ctrl,
                ctrl_truth,
                onboard_out,
                act,
            )

            def advance(a: int, b: int, ideal_: bool, bufs: tuple = bufs) -> None:
                K.run_ticks(a, b, ideal_, x, integ, pf, pi, *bufs, cmd_t, cmd_e)

            if ideal:
                # same kernel, the truth as the estimate inside it: no Python per tick
                for a in range(j0, j1, _IDEAL_CHUNK):
                    b = min(a + _IDEAL_CHUNK, j1)
                    advance(a, b, True)
                    if bar is not None:
                        bar[0].update(bar[1], completed=b)
            else:
                _python_loop(
                    onboard,
                    advance,
                    j0,
                    tick_t,
                    gyro_t,
                    att_t,
                    gyro_meas,
                    att_meas,
                    C_LI_att,
                    C_LI_ctrl,
                    ctrl_truth,
                    onboard_out,
                    bar,
                    name,
                )
            if not last:
                ctrl_next[0] = ctrl_truth[j1 - j0]
                # the samples after the block's last tick: the estimator's input at the next
                g_tail = gyro_t > tick_t[-1]
                a_tail = att_t > tick_t[-1]
                tail_g = (gyro_t[g_tail], gyro_meas[g_tail])
                tail_a = (att_t[a_tail], att_meas[a_tail], C_LI_att[a_tail])

            # --- the block's channels (schema field order)
            truth[:, K.TR_BIAS : K.TR_BIAS + 3] = gerr.bias_B_rad_s[m_truth // g.rg - k0]
            truth[:, K.TR_ECL] = (shadow_tr | outage_tr).astype(float)
            meas = att_meas[na:]
            channels = {
                GYRO.topic: ChannelData(GYRO, gyro_t_new, gyro_meas[ng:]),
                HORIZON.topic: ChannelData(HORIZON, att_t_new, meas[:, :2].copy()),
                SUN.topic: ChannelData(SUN, att_t_new[sun_new], meas[sun_new, 2:3].copy()),
                NAVIGATION.topic: ChannelData(
                    NAVIGATION, nav_t, np.concatenate([orb_nav.r_I, orb_nav.v_I], axis=1)
                ),
                TRUTH.topic: ChannelData(TRUTH, truth_t, truth),
                ONBOARD.topic: ChannelData(ONBOARD, tick_t, onboard_out),
                ACTUATORS.topic: ChannelData(ACTUATORS, tick_t, act),
            }
            C_BL = quat_to_dcm(truth[:, K.TR_Q : K.TR_Q + 4]) @ np.swapaxes(orb_truth.C_LI, -1, -2)
            events = [_start_event(s, t_end_ns, name)] if first else []
            events += _changes(att_t_new, (shadow_att, outage_att), flags_before)
            if len(m_att):
                flags_before = (bool(shadow_att[-1]), bool(outage_att[-1]))
            no_sun_count += int(np.count_nonzero(~sun_new))
            eclipse_time_s = float(no_sun_count) / r.attitude_sensor_hz
            if last:
                events.append(_end_event(t_end_ns, eclipse_time_s))
            yield SimBlock(
                channels=channels,
                pose_t_ns=truth_t,
                pose_q_BL=dcm_to_quat(C_BL),
                events=events,
                eclipse_time_s=eclipse_time_s,
            )
    finally:
        if bar is not None:
            bar[0].stop()


def _python_loop(
    onboard: OnboardEstimator,
    advance,
    j0: int,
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
    name: str,
) -> None:
    """One estimator call and one kernel call per control tick (the protocol of onboard.py),
    over the block's ticks ``j0 + i``; the arrays are the block's (rows from ``j0``)."""
    g_hi = np.searchsorted(gyro_t, tick_t, side="right").tolist()
    a_hi = np.searchsorted(att_t, tick_t, side="right").tolist()
    set_truth = getattr(onboard, "set_truth", None)
    step = onboard.step
    g0 = a0 = 0
    for i in range(len(tick_t)):
        j = j0 + i
        g1, a1 = g_hi[i], a_hi[i]
        if set_truth is not None:
            row = ctrl_truth[i]
            set_truth(
                OnboardEstimate(
                    q_BI=row[K.OB_Q : K.OB_Q + 4].copy(),
                    euler_BL_rad=row[K.OB_EULER : K.OB_EULER + 3].copy(),
                    bias_B_rad_s=row[K.OB_BIAS : K.OB_BIAS + 3].copy(),
                    omega_BI_B_rad_s=row[K.OB_OMEGA : K.OB_OMEGA + 3].copy(),
                )
            )
        est = step(
            t_now_ns=int(tick_t[i]),
            C_LI_now=C_LI_tick[i],
            gyro_t_ns=gyro_t[g0:g1],
            gyro_dtheta_B_rad=gyro_meas[g0:g1],
            meas_t_ns=att_t[a0:a1],
            meas_euler_BL_rad=att_meas[a0:a1],
            meas_C_LI=C_LI_att[a0:a1],
        )
        out = onboard_out[i]
        try:
            out[K.OB_Q : K.OB_Q + 4] = est.q_BI
            out[K.OB_EULER : K.OB_EULER + 3] = est.euler_BL_rad
            out[K.OB_BIAS : K.OB_BIAS + 3] = est.bias_B_rad_s
            out[K.OB_OMEGA : K.OB_OMEGA + 3] = est.omega_BI_B_rad_s
        except (AttributeError, ValueError, TypeError) as exc:
            raise ToolkitError(
                f"on-board estimator {name} returned an unusable estimate at t = "
                f"{tick_t[i] / NS_PER_S:g} s ({exc}); it must return an OnboardEstimate",
                exit_code=EXIT_BUG,
            ) from None
        if not np.isfinite(out).all():
            raise ToolkitError(
                f"on-board estimator {name} returned a non-finite estimate at t = "
                f"{tick_t[i] / NS_PER_S:g} s",
                exit_code=EXIT_BUG,
            )
        advance(j, j + 1, False)
        g0, a0 = g1, a1
        if bar is not None and (j % 500 == 0 or i == len(tick_t) - 1):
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
