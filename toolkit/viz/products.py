"""What `replay` hands to the Rerun writer: arrays only, no rerun types.

``toolkit.replay`` computes everything (filters, errors against truth,
consistency statistics, analytic bounds) and packs it into a
:class:`ReplayProducts`; :func:`toolkit.viz.rerun_log.write_replay_rrd` only
draws it. Units follow the conventions contract: SI (rad, rad/s, N m, N m s)
and int64 ns since the scenario epoch; the writer converts to degrees for
display. Per-axis columns are (roll, pitch, yaw) of B relative to L (3-2-1)
for attitude quantities and body x, y, z for bias, torque and momentum.

This module imports nothing from rerun so that ``replay`` can build products
(and tests can build synthetic ones) without the viewer stack.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
Bool = NDArray[np.bool_]


def _check_rows(owner: str, name: str, arr: np.ndarray | None, rows: int, cols: int | None) -> None:
    """Raise ValueError unless ``arr`` is None or has shape (rows,) / (rows, cols)."""
    if arr is None:
        return
    want = (rows,) if cols is None else (rows, cols)
    if np.shape(arr) != want:
        raise ValueError(f"{owner}.{name} must have shape {want}, got {np.shape(arr)}")


@dataclass(frozen=True, kw_only=True)
class FilterProducts:
    """One filter's replay, ready to draw.

    Per output step (N, gyro rate, possibly decimated by replay):
      t_ns                  (N,)   int64 ns
      sigma_att_rad         (N, 3) reported 1 sigma of the attitude error per axis (rad)
      sigma_bias_rad_s      (N, 3) reported 1 sigma of the gyro-bias error (rad/s)
      est_euler_BL_rad      (N, 3) | None  estimated roll, pitch, yaw of B rel. L (rad)
      bias_B_rad_s          (N, 3) estimated gyro bias (rad/s, body axes)
      err_att_rad           (N, 3) | None  estimate - truth per axis (rad); None without truth
      err_angle_rad         (N,)   | None  total body-frame error angle (rad)
      err_bias_rad_s        (N, 3) | None  bias estimate - true bias (rad/s)
    Steady state (SSKF closed forms, MODEL.md eqs. 13-16):
      analytic_sigma_post_rad  (3,) | None  1 sigma of P(+) per axis (rad)
      analytic_sigma_prior_rad (3,) | None  1 sigma of P(-) per axis (rad)
    Consistency (chi-square bounds at 95 %, two-sided, per sample):
      nees_t_ns (K,), nees (K,), nees_dof, nees_bounds (lo, hi)
      nis_t_ns (M,), nis (M,) (NaN where no axis was used), nis_dof (M,),
      nis_bounds {dof: (lo, hi)}
      innovation_rad (M, 3), innovation_sigma_rad (M, 3) (NaN where the axis was not used),
      rejected (M, 3) bool (the innovation gate rejected that axis)
    """

    name: str
    label: str
    t_ns: I64
    sigma_att_rad: F64
    sigma_bias_rad_s: F64
    bias_B_rad_s: F64
    est_euler_BL_rad: F64 | None = None
    err_att_rad: F64 | None = None
    err_angle_rad: F64 | None = None
    err_bias_rad_s: F64 | None = None
    analytic_sigma_post_rad: F64 | None = None
    analytic_sigma_prior_rad: F64 | None = None
    nees_t_ns: I64 | None = None
    nees: F64 | None = None
    nees_dof: int = 6
    nees_bounds: tuple[float, float] | None = None
    nis_t_ns: I64 = field(default_factory=lambda: np.zeros(0, np.int64))
    nis: F64 = field(default_factory=lambda: np.zeros(0))
    nis_dof: I64 = field(default_factory=lambda: np.zeros(0, np.int64))
    nis_bounds: dict[int, tuple[float, float]] = field(default_factory=dict)
    innovation_rad: F64 = field(default_factory=lambda: np.zeros((0, 3)))
    innovation_sigma_rad: F64 = field(default_factory=lambda: np.zeros((0, 3)))
    rejected: Bool = field(default_factory=lambda: np.zeros((0, 3), bool))

    def __post_init__(self) -> None:
        owner = f"FilterProducts({self.name})"
        n = len(self.t_ns)
        for nm in ("sigma_att_rad", "sigma_bias_rad_s", "bias_B_rad_s", "est_euler_BL_rad"):
            _check_rows(owner, nm, getattr(self, nm), n, 3)
        for nm in ("err_att_rad", "err_bias_rad_s"):
            _check_rows(owner, nm, getattr(self, nm), n, 3)
        _check_rows(owner, "err_angle_rad", self.err_angle_rad, n, None)
        for nm in ("analytic_sigma_post_rad", "analytic_sigma_prior_rad"):
            v = getattr(self, nm)
            if v is not None and np.shape(v) != (3,):
                raise ValueError(f"{owner}.{nm} must have shape (3,), got {np.shape(v)}")
        if (self.nees is None) != (self.nees_t_ns is None):
            raise ValueError(f"{owner}: nees and nees_t_ns must both be given or both be None")
        if self.nees is not None:
            _check_rows(owner, "nees", self.nees, len(self.nees_t_ns), None)
        m = len(self.nis_t_ns)
        _check_rows(owner, "nis", self.nis, m, None)
        _check_rows(owner, "nis_dof", self.nis_dof, m, None)
        for nm in ("innovation_rad", "innovation_sigma_rad", "rejected"):
            _check_rows(owner, nm, getattr(self, nm), m, 3)

    @property
    def has_truth(self) -> bool:
        """True when errors against truth were computed."""
        return self.err_att_rad is not None


@dataclass(frozen=True, kw_only=True)
class ReplayProducts:
    """Everything one replay produced, for the ``.rrd``.

    recording               input file name (shown as the recording name)
    properties              scenario name, filter settings, T_up, version, truth present, ...
    scenario_toml           the scenario file, shown as text (None if unknown)
    filters                 one FilterProducts per filter, in drawing order
    steady_state_window_s   (start, end) of the window the summary statistics use
    meas_t_ns (M,), meas_error_rad (M, 3)   sensor - truth (rad; NaN where no sample)
    truth_t_ns (T,), eclipse (T,) bool
    pointing_error_rad (T, 3)  true roll, pitch, yaw of B rel. L (the control error; command 0)
    h_total_I (T, 3)           total angular momentum in ECI (N m s)
    h_total_rel_change (T,)    |h(t) - h(0)| / |h(0)|
    truth_q_BL (T, 4)          true attitude of B rel. L, scalar-last
    control_t_ns (C,), torque_B_Nm (C, 3), wheel_momentum_B_Nms (C, 3)
    summary_table           markdown, shown as a TextDocument
    reference_frame         name of the frame L the Euler angles and the 3D view refer to:
                            "LVLH" for simulated orbits; an imported bench recording
                            names its own (e.g. "ENU"), so no view claims an orbit frame
    """

    recording: str
    properties: dict[str, str] = field(default_factory=dict)
    scenario_toml: str | None = None
    filters: list[FilterProducts] = field(default_factory=list)
    steady_state_window_s: tuple[float, float] | None = None
    meas_t_ns: I64 | None = None
    meas_error_rad: F64 | None = None
    truth_t_ns: I64 | None = None
    eclipse: Bool | None = None
    pointing_error_rad: F64 | None = None
    h_total_I: F64 | None = None
    h_total_rel_change: F64 | None = None
    truth_q_BL: F64 | None = None
    control_t_ns: I64 | None = None
    torque_B_Nm: F64 | None = None
    wheel_momentum_B_Nms: F64 | None = None
    summary_table: str | None = None
    reference_frame: str = "LVLH"

    def __post_init__(self) -> None:
        owner = "ReplayProducts"
        names = [f.name for f in self.filters]
        if len(set(names)) != len(names):
            raise ValueError(f"{owner}: filter names must be unique, got {names}")
        if self.meas_error_rad is not None:
            if self.meas_t_ns is None:
                raise ValueError(f"{owner}: meas_error_rad needs meas_t_ns")
            _check_rows(owner, "meas_error_rad", self.meas_error_rad, len(self.meas_t_ns), 3)
        t = None if self.truth_t_ns is None else len(self.truth_t_ns)
        for nm, cols in (
            ("eclipse", None),
            ("pointing_error_rad", 3),
            ("h_total_I", 3),
            ("h_total_rel_change", None),
            ("truth_q_BL", 4),
        ):
            v = getattr(self, nm)
            if v is not None:
                if t is None:
                    raise ValueError(f"{owner}: {nm} needs truth_t_ns")
                _check_rows(owner, nm, v, t, cols)
        c = None if self.control_t_ns is None else len(self.control_t_ns)
        for nm in ("torque_B_Nm", "wheel_momentum_B_Nms"):
            v = getattr(self, nm)
            if v is not None:
                if c is None:
                    raise ValueError(f"{owner}: {nm} needs control_t_ns")
                _check_rows(owner, nm, v, c, 3)

    @property
    def has_truth(self) -> bool:
        """True when any filter carries errors against truth."""
        return any(f.has_truth for f in self.filters)

    @property
    def is_lvlh(self) -> bool:
        """True when L is the orbit frame (x velocity, y -orbit normal, z nadir)."""
        return self.reference_frame.strip().upper() == "LVLH"


def _ar1(rng: np.random.Generator, shape: tuple[int, int], tau_samples: float) -> np.ndarray:
    """Unit-variance stationary AR(1) noise along axis 0 (correlation time tau_samples)."""
    from scipy.signal import lfilter

    a = float(np.exp(-1.0 / tau_samples))
    w = rng.standard_normal(shape)
    w[0] /= np.sqrt(1.0 - a * a)  # start in the stationary distribution
    return lfilter([np.sqrt(1.0 - a * a)], [1.0, -a], w, axis=0)


def example_products(
    rng: np.random.Generator,
    *,
    duration_s: float = 600.0,
    gyro_hz: float = 10.0,
    meas_hz: float = 1.0,
    t_update_s: float = 3.0,
    truth: bool = True,
    filters: tuple[str, ...] = ("sskf", "ekf"),
) -> ReplayProducts:
    """Synthetic, seeded products with the shapes and magnitudes of a paper replay.

    For tests of the writer and the viewer, and for trying the viewer without a
    recording. Not a simulation: the 1 sigma decays from 0.5 deg to a
    steady-state sawtooth (growing between corrections every ``t_update_s``),
    the errors are Gaussian with that sigma and a 20 s correlation time (like
    a filter's error, not white noise), NEES/NIS are chi-square samples.
    Yaw has no measurement during a synthetic eclipse (middle fifth of the run).
    """
    from toolkit import DEG, NS_PER_S

    n = int(round(duration_s * gyro_hz)) + 1
    t_s = np.arange(n) / gyro_hz
    t_ns = np.round(t_s * NS_PER_S).astype(np.int64)
    m = int(round(duration_s * meas_hz)) + 1
    tm_s = np.arange(m) / meas_hz
    tm_ns = np.round(tm_s * NS_PER_S).astype(np.int64)
    eclipse_m = (tm_s > 0.4 * duration_s) & (tm_s < 0.6 * duration_s)
    since_update = np.mod(t_s, t_update_s)
    labels = {"sskf": "Steady-state KF", "ekf": "EKF"}
    out: list[FilterProducts] = []
    for i, name in enumerate(filters):
        post = np.array([0.006, 0.005, 0.008]) * DEG * (1.0 + 0.1 * i)
        growth = 0.0004 * DEG * since_update[:, None] / t_update_s
        decay = np.exp(-t_s / 60.0)[:, None]
        sigma = post + growth + 0.5 * DEG * decay
        sigma_b = (1e-3 * DEG / 3600.0) * (1.0 + 20.0 * decay) * np.ones((1, 3))
        err = _ar1(rng, (n, 3), 20.0 * gyro_hz) * sigma if truth else None
        err_b = _ar1(rng, (n, 3), 200.0 * gyro_hz) * sigma_b if truth else None
        est = 0.01 * DEG * np.sin(t_s / 100.0)[:, None] * np.ones((1, 3))
        innov_sigma = np.full((m, 3), 0.02 * DEG)
        innov = rng.standard_normal((m, 3)) * innov_sigma
        innov[eclipse_m, 2] = np.nan
        innov_sigma[eclipse_m, 2] = np.nan
        dof = np.where(eclipse_m, 2, 3).astype(np.int64)
        nis = np.nansum((innov / innov_sigma) ** 2, axis=1)
        rejected = np.zeros((m, 3), bool)
        rejected[m // 3, 0] = True
        out.append(
            FilterProducts(
                name=name,
                label=labels.get(name, name),
                t_ns=t_ns,
                sigma_att_rad=sigma,
                sigma_bias_rad_s=sigma_b,
                est_euler_BL_rad=est,
                bias_B_rad_s=np.full((n, 3), 2e-6),
                err_att_rad=err,
                err_angle_rad=None if err is None else np.linalg.norm(err, axis=1),
                err_bias_rad_s=err_b,
                analytic_sigma_post_rad=post if name == "sskf" else None,
                analytic_sigma_prior_rad=post + 0.0004 * DEG if name == "sskf" else None,
                nees_t_ns=tm_ns if truth else None,
                nees=rng.chisquare(6, m) if truth else None,
                nees_dof=6,
                nees_bounds=(1.24, 14.45),
                nis_t_ns=tm_ns,
                nis=nis,
                nis_dof=dof,
                nis_bounds={2: (0.05, 7.38), 3: (0.22, 9.35)},
                innovation_rad=innov,
                innovation_sigma_rad=innov_sigma,
                rejected=rejected,
            )
        )
    tt_ns = t_ns
    angle = 0.02 * DEG * np.sin(2 * np.pi * t_s / 300.0)
    q = np.stack([np.sin(angle / 2), np.zeros(n), np.zeros(n), np.cos(angle / 2)], axis=1)
    meas_err = rng.standard_normal((m, 3)) * 0.02 * DEG
    meas_err[eclipse_m, 2] = np.nan
    h = np.array([0.0, -0.5, 0.0]) + 1e-9 * rng.standard_normal((n, 3)).cumsum(axis=0)
    return ReplayProducts(
        recording="synthetic.mcap",
        properties={"scenario": "synthetic", "t_update_s": f"{t_update_s:g}", "seeded": "yes"},
        scenario_toml='[scenario]\nname = "synthetic"\n' if truth else None,
        filters=out,
        steady_state_window_s=(0.5 * duration_s, duration_s),
        meas_t_ns=tm_ns if truth else None,
        meas_error_rad=meas_err if truth else None,
        truth_t_ns=tt_ns if truth else None,
        eclipse=np.interp(t_s, tm_s, eclipse_m.astype(float)) > 0.5 if truth else None,
        pointing_error_rad=np.stack([angle, 0.5 * angle, -angle], axis=1) if truth else None,
        h_total_I=h if truth else None,
        h_total_rel_change=np.linalg.norm(h - h[0], axis=1) / np.linalg.norm(h[0])
        if truth
        else None,
        truth_q_BL=q if truth else None,
        control_t_ns=t_ns,
        torque_B_Nm=1e-5 * np.stack([np.sin(t_s / 50), np.cos(t_s / 70), np.sin(t_s / 30)], axis=1),
        wheel_momentum_B_Nms=1e-3
        * np.stack([np.cos(t_s / 50), np.sin(t_s / 70), np.cos(t_s / 30)], axis=1),
        summary_table="| filter | roll 1σ (deg) |\n|---|---|\n| SSKF | 0.006 |\n| EKF | 0.0066 |\n",
    )
