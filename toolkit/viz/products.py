"""What a replay hands to the Rerun writer: arrays only, no rerun types.

:mod:`toolkit.views` builds a :class:`ReplayProducts` from a replay's typed results
(filters, errors against truth, consistency statistics, analytic bounds, the sun seen
from the spacecraft); :func:`toolkit.viz.rerun_log.write_replay_rrd` only draws it.
Units follow the conventions contract: SI (rad, rad/s, N m, N m s) and int64 ns since
the scenario epoch; the writer converts to display units. Per-axis columns are (roll,
pitch, yaw) of B relative to L (3-2-1) for attitude quantities and body x, y, z for
bias, torque and momentum.

This module imports nothing from rerun, so products can be built (and cropped, and
made synthetically by the tests) without the viewer stack.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from toolkit import NS_PER_S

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

    Per evaluation step (N: the truth times, or the sensor epochs without truth):
      t_ns                  (N,)   int64 ns
      sigma_att_rad         (N, 3) reported 1 sigma of the attitude error per axis (rad)
      sigma_bias_rad_s      (N, 3) reported 1 sigma of the gyro-bias error (rad/s)
      est_euler_BL_rad      (N, 3) | None  estimated roll, pitch, yaw of B rel. L (rad)
      bias_B_rad_s          (N, 3) estimated gyro bias (rad/s, body axes)
      err_att_rad           (N, 3) | None  estimate - truth, body-frame small angles (rad):
                            ``C_est = exp(-[e x]) C_true``; None without truth
      err_angle_rad         (N,)   | None  total body-frame error angle (rad)
      err_bias_rad_s        (N, 3) | None  bias estimate - true bias (rad/s)
    Steady state (closed forms, docs/model.md eqs. 16-17; the SSKF carries them):
      analytic_sigma_post_rad  (3,) | None  1 sigma of P(+) per axis (rad)
      analytic_sigma_prior_rad (3,) | None  1 sigma of P(-) per axis (rad)
    Consistency (chi-square bounds at 95 %, two-sided, per sample):
      nees_t_ns (K,), nees (K,) with ``nees_dof`` degrees of freedom (6: attitude and bias;
      3: attitude only, when the recording's bias truth is filled) and ``nees_bounds``;
      nis_t_ns (M,), nis (M,) (NaN where no axis was used), nis_dof (M,),
      nis_bounds {dof: (lo, hi)}
      innovation_rad (M, 3), innovation_sigma_rad (M, 3) (NaN where the axis was not used),
      rejected (M, 3) bool (the innovation gate rejected that axis)
    Gyro calibration (a calibrating filter only):
      calibration_t_ns (C,), calibration (C, 9), calibration_sigma (C, 9): scale factors
      x, y, z (1), then misalignments xy, xz, yx, yz, zx, zy (rad), in the order of
      ``calibration_names``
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
    calibration_t_ns: I64 | None = None
    calibration: F64 | None = None
    calibration_sigma: F64 | None = None
    calibration_names: tuple[str, ...] = ()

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
        if (self.calibration is None) != (self.calibration_t_ns is None):
            raise ValueError(f"{owner}: calibration needs calibration_t_ns (and the other way)")
        if self.calibration is not None:
            c = len(self.calibration_t_ns)
            k = len(self.calibration_names)
            _check_rows(owner, "calibration", self.calibration, c, k)
            _check_rows(owner, "calibration_sigma", self.calibration_sigma, c, k)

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
    steady_state_window_s   (start, end) of the window the summary statistics use (s)
    window_found            True when that window's start was found from the data (a steady
                            state); False: a fallback (the second half of the run), which
                            no view may call a steady state
    window_rule             the sentence the summary states about the window
    meas_t_ns (M,), meas_error_rad (M, 3)   sensor - truth (rad; NaN where no sample)
    truth_t_ns (T,), eclipse (T,) bool      True where the sun sensor has no sun
    pointing_error_rad (T, 3)  true roll, pitch, yaw of B rel. L (the control error; command 0)
    true_bias_B_rad_s (T, 3)   true gyro bias (rad/s, body)
    h_total_I (T, 3)           total angular momentum in ECI (N m s)
    h_total_rel_change (T,)    |h(t) - h(0)| / |h(0)|
    truth_q_BL (T, 4)          true attitude of B rel. L, scalar-last
    sun_L (T, 3) | None        unit sun direction in L components at the truth times
    sun_note                   why there is no sun direction (shown on the 3D view)
    control_t_ns (C,), torque_B_Nm (C, 3), wheel_momentum_B_Nms (C, 3)
    true_calibration (9,) | None  the simulated gyro calibration, in the filters'
                            ``calibration_names`` order (scale factors 1, misalignments rad)
    summary_table           markdown, shown as a TextDocument
    notes                   lines for the Summary panel: what the import synthesized or
                            filled, what the replay noticed (shown verbatim)
    import_info             the recording's ``import.*`` metadata (source, mapping, notes)
    mapping_toml            the import mapping, shown in the Scenario panel of imported data
    reference_frame         name of the frame L the Euler angles and the 3D view refer to:
                            "LVLH" for simulated orbits; an imported bench recording
                            names its own (e.g. "ENU"), so no view claims an orbit frame
    """

    recording: str
    properties: dict[str, str] = field(default_factory=dict)
    scenario_toml: str | None = None
    filters: list[FilterProducts] = field(default_factory=list)
    steady_state_window_s: tuple[float, float] | None = None
    window_found: bool = False
    window_rule: str = ""
    meas_t_ns: I64 | None = None
    meas_error_rad: F64 | None = None
    truth_t_ns: I64 | None = None
    eclipse: Bool | None = None
    pointing_error_rad: F64 | None = None
    true_bias_B_rad_s: F64 | None = None
    h_total_I: F64 | None = None
    h_total_rel_change: F64 | None = None
    truth_q_BL: F64 | None = None
    sun_L: F64 | None = None
    sun_note: str = ""
    control_t_ns: I64 | None = None
    torque_B_Nm: F64 | None = None
    wheel_momentum_B_Nms: F64 | None = None
    true_calibration: F64 | None = None
    summary_table: str | None = None
    notes: tuple[str, ...] = ()
    import_info: dict[str, str] = field(default_factory=dict)
    mapping_toml: str | None = None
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
            ("true_bias_B_rad_s", 3),
            ("h_total_I", 3),
            ("h_total_rel_change", None),
            ("truth_q_BL", 4),
            ("sun_L", 3),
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
        if self.true_calibration is not None:
            k = {len(f.calibration_names) for f in self.filters if f.calibration is not None}
            if k and np.shape(self.true_calibration) != (k.pop(),):
                raise ValueError(f"{owner}.true_calibration does not match the filters' states")

    @property
    def has_truth(self) -> bool:
        """True when any filter carries errors against truth."""
        return any(f.has_truth for f in self.filters)

    @property
    def is_lvlh(self) -> bool:
        """True when L is the orbit frame (x velocity, y -orbit normal, z nadir)."""
        return self.reference_frame.strip().upper() == "LVLH"

    def closed_form(self) -> tuple[F64, F64] | None:
        """The closed-form steady-state (sigma P(+), sigma P(-)) per axis (rad), from the
        first filter that carries it; None when none does."""
        for f in self.filters:
            if f.analytic_sigma_post_rad is not None and f.analytic_sigma_prior_rad is not None:
                return f.analytic_sigma_post_rad, f.analytic_sigma_prior_rad
        return None

    def time_span_ns(self) -> tuple[int, int] | None:
        """(first, last) sample time over every series, None when there is no sample."""
        lo, hi = None, None
        for t in _time_bases(self):
            if t is not None and len(t):
                a, b = int(t[0]), int(t[-1])
                lo = a if lo is None else min(lo, a)
                hi = b if hi is None else max(hi, b)
        return None if lo is None else (lo, hi)

    def statistics_window_s(self) -> tuple[float, float] | None:
        """The window the views open on: the summary's, else the second half of the run."""
        if self.steady_state_window_s is not None:
            return self.steady_state_window_s
        span = self.time_span_ns()
        if span is None:
            return None
        a, b = span[0] / NS_PER_S, span[1] / NS_PER_S
        return (a + 0.5 * (b - a), b)


def _time_bases(p: ReplayProducts) -> list[np.ndarray | None]:
    out: list[np.ndarray | None] = [p.meas_t_ns, p.truth_t_ns, p.control_t_ns]
    for f in p.filters:
        out += [f.t_ns, f.nees_t_ns, f.nis_t_ns, f.calibration_t_ns]
    return out


def _take(arr: np.ndarray | None, keep: np.ndarray) -> np.ndarray | None:
    return None if arr is None else np.asarray(arr)[keep]


def crop(products: ReplayProducts, t0_s: float, t1_s: float) -> ReplayProducts:
    """The products restricted to samples with ``t0_s <= t <= t1_s`` (s on ``sim_time``).

    Every time series is cut on its own time base; constants (closed forms, bounds, the
    scenario, the summary) are kept. The statistics window becomes its intersection
    with [t0_s, t1_s], or [t0_s, t1_s] itself when they do not overlap (then it is not
    called a steady state). Raises ValueError for an empty or reversed interval.
    """
    if not (np.isfinite(t0_s) and np.isfinite(t1_s) and t1_s > t0_s):
        raise ValueError(f"window {t0_s:g}:{t1_s:g}: the end must be after the start")
    lo, hi = int(round(t0_s * NS_PER_S)), int(round(t1_s * NS_PER_S))

    def inside(t: np.ndarray | None) -> np.ndarray | None:
        return None if t is None else (np.asarray(t) >= lo) & (np.asarray(t) <= hi)

    filters = []
    for f in products.filters:
        k, kn, km = inside(f.t_ns), inside(f.nees_t_ns), inside(f.nis_t_ns)
        kc = inside(f.calibration_t_ns)
        filters.append(
            dataclasses.replace(
                f,
                t_ns=f.t_ns[k],
                sigma_att_rad=f.sigma_att_rad[k],
                sigma_bias_rad_s=f.sigma_bias_rad_s[k],
                bias_B_rad_s=f.bias_B_rad_s[k],
                est_euler_BL_rad=_take(f.est_euler_BL_rad, k),
                err_att_rad=_take(f.err_att_rad, k),
                err_angle_rad=_take(f.err_angle_rad, k),
                err_bias_rad_s=_take(f.err_bias_rad_s, k),
                nees_t_ns=_take(f.nees_t_ns, kn) if kn is not None else None,
                nees=_take(f.nees, kn) if kn is not None else None,
                nis_t_ns=f.nis_t_ns[km],
                nis=f.nis[km],
                nis_dof=f.nis_dof[km],
                innovation_rad=f.innovation_rad[km],
                innovation_sigma_rad=f.innovation_sigma_rad[km],
                rejected=f.rejected[km],
                calibration_t_ns=_take(f.calibration_t_ns, kc) if kc is not None else None,
                calibration=_take(f.calibration, kc) if kc is not None else None,
                calibration_sigma=_take(f.calibration_sigma, kc) if kc is not None else None,
            )
        )
    km, kt, kc = (
        inside(products.meas_t_ns),
        inside(products.truth_t_ns),
        inside(products.control_t_ns),
    )
    window, found = (t0_s, t1_s), False
    if products.steady_state_window_s is not None:
        a, b = products.steady_state_window_s
        if min(b, t1_s) > max(a, t0_s):
            window, found = (max(a, t0_s), min(b, t1_s)), products.window_found
    return dataclasses.replace(
        products,
        filters=filters,
        steady_state_window_s=window,
        window_found=found,
        meas_t_ns=_take(products.meas_t_ns, km) if km is not None else None,
        meas_error_rad=_take(products.meas_error_rad, km) if km is not None else None,
        truth_t_ns=_take(products.truth_t_ns, kt) if kt is not None else None,
        eclipse=_take(products.eclipse, kt) if kt is not None else None,
        pointing_error_rad=_take(products.pointing_error_rad, kt) if kt is not None else None,
        true_bias_B_rad_s=_take(products.true_bias_B_rad_s, kt) if kt is not None else None,
        h_total_I=_take(products.h_total_I, kt) if kt is not None else None,
        h_total_rel_change=_take(products.h_total_rel_change, kt) if kt is not None else None,
        truth_q_BL=_take(products.truth_q_BL, kt) if kt is not None else None,
        sun_L=_take(products.sun_L, kt) if kt is not None else None,
        control_t_ns=_take(products.control_t_ns, kc) if kc is not None else None,
        torque_B_Nm=_take(products.torque_B_Nm, kc) if kc is not None else None,
        wheel_momentum_B_Nms=_take(products.wheel_momentum_B_Nms, kc) if kc is not None else None,
    )


__all__ = ["FilterProducts", "ReplayProducts", "crop"]
