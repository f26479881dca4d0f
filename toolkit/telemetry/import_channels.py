"""The reduced import streams -> the recording contract (channels, filter settings, metadata).

Both front ends (:mod:`.tabular`, :mod:`.ros2`) reduce their input to one
:class:`Streams`, handed to :func:`build_channels`:

- gyro: angle increments (rad, body frame) over the period ending at each time;
- reference (truth) attitude, scalar-last, of the body relative to its frame
  (``fixed``: a bench's non-rotating frame taken as I = L; ``eci``; ``lvlh``), NaN rows
  where the reference was lost; optional truth rate and bias columns;
- optionally measured attitude data: roll/pitch/yaw relative to LVLH (horizon and sun
  sensors) or a star-tracker ``q_BI``;
- optionally navigation (ECI r, v) and the UTC epoch of ``t = 0``.

:func:`build_channels` turns them into the recording contract: ``/sensors/gyro``,
``/sensors/horizon`` and ``/sensors/sun`` or ``/sensors/star_tracker``, ``/navigation``
(the source's orbit, a TLE propagated with SGP4, or, for a fixed bench frame, constant
r, v that make ``C_LI`` the identity) and ``/truth/state``, plus a
:class:`~toolkit.config.FilterConfig` and metadata saying what was measured, what
synthesized and what dropped. Attitude data relative to LVLH without an orbit are
refused: an inertial-rate gyro and LVLH angles cannot be combined without one.
The mapping keys are documented in :mod:`.import_mapping`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from toolkit import DEG, NS_PER_S, __version__
from toolkit.config import FilterConfig
from toolkit.errors import EXIT_DAMAGED, EXIT_OK, ConfigError, InputError
from toolkit.rotations import (
    dcm_to_euler321,
    dcm_to_quat,
    dcm_to_rotation_vector,
    lvlh_dcm,
    quat_to_dcm,
    rotation_vector_to_dcm,
)
from toolkit.telemetry.import_mapping import ImportMapping
from toolkit.telemetry.schema import (
    GYRO,
    HORIZON,
    NAVIGATION,
    STAR_TRACKER,
    SUN,
    TRUTH,
    ChannelData,
)
from toolkit.telemetry.timescales import format_utc

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

#: metadata keys other modules read back (validate.py reads the range on replay)
MD_GYRO_RANGE = "import.gyro_range_rad_s"
#: the reference's own 1 sigma per body axis (deg, "r,p,y"), for scoring against it
MD_TRUTH_SIGMA = "import.truth_sigma_deg"
MD_EPOCH_UTC = "import.epoch_utc"
MD_EPOCH_NS = "import.epoch_unix_ns"

_NO_NAV = (
    "add a [navigation] table to the mapping: position_columns and velocity_columns (ECI, "
    'with position_unit/velocity_unit) or tle = ["line 1", "line 2"]; for a ROS 2 bag, '
    "[ros2].navigation_topic (nav_msgs/Odometry or PoseStamped) or [navigation].tle"
)


@dataclass(slots=True)
class ImportResult:
    """Everything the writer needs, plus the report lines the summary prints."""

    channels: dict[str, ChannelData]
    filter_config: FilterConfig
    metadata: dict[str, str]
    rows_in: int
    report: list[str] = field(default_factory=list)
    damaged: bool = False  # data was lost (not merely absent): exit code 3
    epoch_ns: int | None = None  # UTC of t = 0, ns since the Unix epoch (None: not known)
    pose_t_ns: I64 | None = None  # truth attitude relative to LVLH for 3D viewers
    pose_q_BL: F64 | None = None

    @property
    def exit_code(self) -> int:
        return EXIT_DAMAGED if self.damaged else EXIT_OK


@dataclass(slots=True, kw_only=True)
class Streams:
    """What a front end read, in SI and toolkit conventions (shapes in the module docstring).

    Times are int64 ns after the recording's ``t = 0``; ``epoch_ns`` is its UTC time.
    ``ref_q`` (R, 4) is scalar-last, the body relative to ``ref_frame``; ``truth_rate_B``
    and ``truth_bias_B`` (R, 3) rad/s on the reference rows; ``sensor_values`` (M, 3)
    roll/pitch/yaw (rad, NaN where an axis has none) for ``sensor_kind`` ``euler`` or
    (M, 4) q_BI for ``quaternion``; ``nav_*`` (K,) / (K, 3) ECI m and m/s.
    """

    gyro_t_ns: I64
    gyro_dtheta_B: F64
    ref_t_ns: I64
    ref_q: F64 | None
    ref_frame: str = "fixed"
    ref_frame_key: str = "[reference].frame"  # the mapping key that set ref_frame (for errors)
    truth_rate_B: F64 | None = None
    truth_bias_B: F64 | None = None
    sensor_t_ns: I64 | None = None
    sensor_values: F64 | None = None
    sensor_kind: str = "euler"
    sensor_frame: str = "lvlh"
    nav_t_ns: I64 | None = None
    nav_r_m: F64 | None = None
    nav_v_m_s: F64 | None = None
    nav_source: str = ""
    epoch_ns: int | None = None


def gyro_increments(
    t_ns: I64, rate_B: F64, rule: str, range_rad_s: float
) -> tuple[I64, F64, int, int]:
    """Angle increments from rate samples that may hold NaN or saturated rows.

    Rows with a non-finite value, or with any axis at or beyond ``range_rad_s`` (0: no
    range), are not used; an increment is formed only where its own rule has every
    sample it needs (``rectangle``: w_k; ``trapezoid``: w_{k-1} and w_k) and spans at most
    1.5 median periods, so a bad or missing row leaves a hole in the increments (a gap the filters bridge, their sigma growing)
    instead of one long increment across it. Returns (t, increments, n_nonfinite, n_saturated).
    """
    finite = np.all(np.isfinite(rate_B), axis=1)
    sat = np.zeros(len(t_ns), dtype=bool)
    if range_rad_s > 0:
        sat = finite & (
            np.max(np.abs(np.where(finite[:, None], rate_B, 0.0)), axis=1) >= range_rad_s
        )
    ok = finite & ~sat
    t_inc, inc = rates_to_increments(t_ns, np.where(ok[:, None], rate_B, 0.0), rule)
    use = ok[1:] & (ok[:-1] if rule == "trapezoid" else True)
    # a spacing longer than 1.5 periods (rows missing from the table) is a hole too
    d = np.diff(t_ns)
    use &= d <= 1.5 * float(np.median(d)) if d.size else True
    return t_inc[use], inc[use], int((~finite).sum()), int(sat.sum())


def saturated_increments(t_ns: I64, dtheta_B: F64, range_rad_s: float) -> NDArray[np.bool_]:
    """(N,) True where an increment implies a rate at or beyond the range on some axis.

    The rate is the increment over its own period (time since the previous sample; the
    median period for the first sample and after a gap longer than 1.5 periods).
    """
    if range_rad_s <= 0 or len(t_ns) == 0:
        return np.zeros(len(t_ns), dtype=bool)
    d = np.diff(t_ns).astype(float)
    med = float(np.median(d)) if d.size else 0.0
    dt = np.concatenate([[med], d])
    dt = np.where(dt > 1.5 * med, med, dt) * 1e-9
    with np.errstate(divide="ignore", invalid="ignore"):
        rate = np.max(np.abs(dtheta_B), axis=1) / dt
    return rate >= range_rad_s * (1.0 - 1e-12)


def navigation_at(t_nav: I64, r: F64, v: F64, t_ns: I64) -> tuple[F64, F64, NDArray[np.bool_]]:
    """ECI r, v at ``t_ns`` from navigation samples, as replay forms LVLH (``inputs.lvlh_at``).

    Exact at a sample's own time; between samples cubic Hermite in r with v as its
    derivative and linear in v. Times outside the samples' span are flagged False.
    """
    ok = (t_ns >= t_nav[0]) & (t_ns <= t_nav[-1])
    idx = np.searchsorted(t_nav, t_ns)
    j = np.minimum(idx, len(t_nav) - 1)
    exact = (idx < len(t_nav)) & (t_nav[j] == t_ns)
    r_out = np.full((len(t_ns), 3), np.nan)
    v_out = np.full((len(t_ns), 3), np.nan)
    r_out[exact], v_out[exact] = r[j[exact]], v[j[exact]]
    need = ok & ~exact
    if need.any():
        i1 = np.clip(idx[need], 1, len(t_nav) - 1)
        i0 = i1 - 1
        h = ((t_nav[i1] - t_nav[i0]) * 1e-9)[:, None]
        s = ((t_ns[need] - t_nav[i0]) * 1e-9)[:, None] / h
        h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
        h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
        r_out[need] = h00 * r[i0] + h10 * h * v[i0] + h01 * r[i1] + h11 * h * v[i1]
        v_out[need] = (1 - s) * v[i0] + s * v[i1]
    return r_out, v_out, ok


def rates_to_increments(t_ns: I64, rate_B: F64, rule: str) -> tuple[I64, F64]:
    """Angle increments (rad) over (t_{k-1}, t_k] from rate samples (rad/s), shape (N, 3).

    ``trapezoid``: (w_{k-1} + w_k) / 2 * dt; ``rectangle``: w_k * dt (a sample
    taken as the mean rate of the period it closes). Returns N-1 increments at
    t_1..t_{N-1}; a gap between samples is spanned by one longer increment.
    """
    dt_s = (np.diff(t_ns) * 1e-9)[:, None]
    if rule == "trapezoid":
        inc = 0.5 * (rate_B[1:] + rate_B[:-1]) * dt_s
    elif rule == "rectangle":
        inc = rate_B[1:] * dt_s
    else:  # pragma: no cover - validated by the mapping
        raise ValueError(rule)
    return t_ns[1:].copy(), inc


def fd_body_rate(t_ns: I64, q_BI: F64) -> F64:
    """Body rate omega_BI_B (rad/s) from a quaternion series by central differences.

    With R = Rotation(q_BI) (body to reference), R(t + dt) = R(t) exp(omega_B dt),
    so omega_B = rotvec(R(t-)^-1 R(t+)) / (t+ - t-); one-sided at the ends. (N, 4) -> (N, 3).
    """
    n = len(t_ns)
    if n < 2:
        return np.zeros((n, 3))
    lo = np.maximum(np.arange(n) - 1, 0)
    hi = np.minimum(np.arange(n) + 1, n - 1)
    c = quat_to_dcm(q_BI)  # passive C_BI
    # C_B+B- = C_B+I C_B-I^T = exp(-[phi x]) with phi the body rotation from t- to t+
    rel = c[hi] @ np.swapaxes(c[lo], -1, -2)
    phi = dcm_to_rotation_vector(rel)
    dt = (t_ns[hi] - t_ns[lo]) * 1e-9
    return phi / np.where(dt > 0, dt, np.inf)[:, None]


def decimate(t_ns: I64, valid: NDArray[np.bool_], rate_hz: float) -> tuple[NDArray[np.int64], int]:
    """Row indices of the first row at or after each k / rate_hz (k = 0, 1, ...).

    Sensor samples then fall on table rows (gyro times), period 1/rate_hz on
    average, jitter below one row. Targets whose row has no valid reference are
    dropped; returns (rows, number dropped).
    """
    period_ns = NS_PER_S / rate_hz
    k = np.arange(int(t_ns[-1] // period_ns) + 1)
    targets = np.round(k * period_ns).astype(np.int64)
    rows = np.searchsorted(t_ns, targets, side="left")
    rows = np.unique(rows[rows < len(t_ns)])
    good = valid[rows]
    return rows[good], int((~good).sum())


def _resolve_navigation(
    s: Streams, mapping: ImportMapping, report: list[str], metadata: dict[str, str]
) -> tuple[I64, F64, F64] | None:
    """The orbit (t, r, v in ECI) from the front end's samples or the mapping's TLE; None without."""
    if s.nav_t_ns is not None and s.nav_r_m is not None and s.nav_v_m_s is not None:
        if len(s.nav_t_ns) < 2:
            raise InputError(
                f"{mapping.where}: navigation ({s.nav_source}) has {len(s.nav_t_ns)} usable "
                "sample(s); LVLH needs at least two (check the position/velocity columns)"
            )
        metadata["import.navigation"] = s.nav_source
        report.append(f"navigation: {len(s.nav_t_ns)} samples from {s.nav_source}")
        return s.nav_t_ns, s.nav_r_m, s.nav_v_m_s
    nm = mapping.navigation
    if nm is None or not nm.tle:
        return None
    from toolkit.telemetry.tle import propagate_tle

    if s.epoch_ns is None:
        raise ConfigError(
            f"{mapping.where}: [navigation].tle needs absolute time to propagate the orbit: set "
            '[time].epoch_utc (e.g. "2027-03-01T12:00:00Z") or a unix/gps [time].scale'
        )
    ends = [s.gyro_t_ns[[0, -1]]]
    if len(s.ref_t_ns):
        ends.append(s.ref_t_ns[[0, -1]])
    if s.sensor_t_ns is not None and len(s.sensor_t_ns):
        ends.append(s.sensor_t_ns[[0, -1]])
    t0, t1 = int(min(e[0] for e in ends)), int(max(e[1] for e in ends))
    step = int(round(nm.tle_step_s * NS_PER_S))
    t = np.arange(t0, t1 + step, step, dtype=np.int64)
    r, v, err = propagate_tle(nm.tle[0], nm.tle[1], s.epoch_ns + t)
    good = err == 0
    if not good.any():
        raise ConfigError(
            f"{mapping.where}: [navigation].tle cannot be propagated to the data's time "
            f"(sgp4 error {int(err[0])}: decayed or far from its epoch?)"
        )
    if not good.all():
        report.append(f"navigation: sgp4 failed at {int((~good).sum())} of {len(t)} TLE epochs")
    desc = (
        f"TLE propagated with SGP4 every {nm.tle_step_s:g} s, TEME -> J2000 (IAU-76/80, "
        f"Vallado et al. 2006): {nm.tle[0].strip()} / {nm.tle[1].strip()}"
    )
    metadata["import.navigation"] = desc
    report.append(f"navigation: {int(good.sum())} samples, {desc}")
    return t[good], r[good], v[good]


def _c_li(nav: tuple[I64, F64, F64], t_ns: I64) -> tuple[F64, NDArray[np.bool_]]:
    """C_LI (N, 3, 3) at ``t_ns`` (identity-free: NaN where outside the orbit's span) and ok."""
    r, v, ok = navigation_at(*nav, t_ns)
    c = np.full((len(t_ns), 3, 3), np.nan)
    if ok.any():
        c[ok] = lvlh_dcm(r[ok], v[ok])
    return c, ok


def build_channels(
    s: Streams,
    *,
    mapping: ImportMapping,
    rng: np.random.Generator,
    metadata: dict[str, str],
    report: list[str],
) -> tuple[dict[str, ChannelData], FilterConfig, I64 | None, F64 | None]:
    """Recording channels, filter settings and the truth pose (q_BL) from a front end's streams.

    The frames: with navigation, L is LVLH from the orbit and I is ECI (J2000); a
    ``fixed`` reference (a bench) is both, with constant navigation that makes C_LI the
    identity. Data relative to LVLH without an orbit are refused (ConfigError, exit 2).
    """
    att = mapping.attitude_sensor
    kind = att.kind
    where = mapping.where
    nav = _resolve_navigation(s, mapping, report, metadata)
    ref_given = s.ref_q is not None
    ref_key = s.ref_frame_key
    # which data are relative to LVLH (and so need the orbit)
    lvlh_users = []
    if ref_given and s.ref_frame == "lvlh":
        lvlh_users.append(f'the reference attitude ({ref_key} = "lvlh")')
    if att.source == "columns" and kind == "euler" and s.sensor_frame == "lvlh":
        lvlh_users.append(
            'the attitude sensor\'s roll/pitch/yaw ([attitude_sensor] kind = "euler")'
        )
    if att.source == "synthesized" and kind == "euler" and s.ref_frame == "eci":
        lvlh_users.append("the synthesized roll/pitch/yaw (relative to LVLH) from an ECI reference")
    if nav is None and lvlh_users:
        raise ConfigError(
            f"{where}: {' and '.join(lvlh_users)} are relative to LVLH and the gyro measures the "
            f"inertial rate, but there is no [navigation] table: without the orbit LVLH is unknown "
            f"and the replay would be wrong; {_NO_NAV}"
        )
    if nav is not None and ref_given and s.ref_frame == "fixed":
        raise ConfigError(
            f'{where}: {ref_key} = "fixed" (a bench frame taken as both ECI and LVLH) contradicts '
            'the navigation; say what the reference is relative to: "eci" or "lvlh"'
        )
    if (
        nav is not None
        and att.source == "columns"
        and kind == "euler"
        and s.sensor_frame == "fixed"
    ):
        raise ConfigError(
            f'{where}: [attitude_sensor].frame = "fixed" contradicts [navigation]; roll/pitch/yaw '
            'relative to LVLH are frame = "lvlh"'
        )
    channels: dict[str, ChannelData] = {}
    channels[GYRO.topic] = ChannelData(GYRO, s.gyro_t_ns, s.gyro_dtheta_B)

    # --- the reference as q_BI (ECI, or the fixed frame)
    ref_t = s.ref_t_ns
    if ref_given:
        rq = s.ref_q
        ref_valid = np.all(np.isfinite(rq), axis=1)
        norm = np.linalg.norm(np.where(ref_valid[:, None], rq, 1.0), axis=1)
        ref_valid &= norm > 0.5  # a zero (or absurd) quaternion is a lost reference
        q = np.where(ref_valid[:, None], rq, [0.0, 0.0, 0.0, 1.0])
        q = q / np.linalg.norm(q, axis=1, keepdims=True)
        n_lost = int((~ref_valid).sum())
        if n_lost:
            report.append(
                f"reference: {n_lost} of {len(ref_valid)} rows have no reference attitude "
                "(no sensor sample, no truth there)"
            )
        if s.ref_frame == "lvlh":
            c_li_ref, ok = _c_li(nav, ref_t)
            n_out = int((ref_valid & ~ok).sum())
            if n_out:
                report.append(
                    f"reference: {n_out} rows outside the navigation span cannot be put in ECI; "
                    "not used"
                )
            ref_valid &= ok
            c_bi = np.full((len(ref_t), 3, 3), np.nan)
            c_bi[ref_valid] = quat_to_dcm(q[ref_valid]) @ c_li_ref[ref_valid]
            q[ref_valid] = dcm_to_quat(c_bi[ref_valid])
    else:
        ref_valid = np.zeros(0, dtype=bool)
        q = np.zeros((0, 4))

    # --- the attitude sensor
    if att.source == "synthesized":
        if not ref_given:
            raise ConfigError(
                f'{where}: [attitude_sensor].source = "synthesized" needs a reference '
                'attitude; add [reference] or set source = "columns"'
            )
        rows, n_drop = decimate(ref_t, ref_valid, att.attitude_sensor_hz)
        sig = np.array([att.sigma_roll_deg, att.sigma_pitch_deg, att.sigma_yaw_deg]) * DEG
        nu = rng.standard_normal((len(rows), 3)) * sig
        # C_att = exp(-[nu x]) C_true (docs/model.md eqs. 20, 45: body-axis white noise)
        c_att = rotation_vector_to_dcm(nu) @ quat_to_dcm(q[rows])
        s_t = ref_t[rows]
        if kind == "quaternion":
            s_val = dcm_to_quat(c_att)
        elif nav is None:
            s_val = dcm_to_euler321(c_att)  # the fixed frame is L
        else:
            c_li_s, ok = _c_li(nav, s_t)
            n_drop += int((~ok).sum())
            s_t, c_att, c_li_s = s_t[ok], c_att[ok], c_li_s[ok]
            s_val = dcm_to_euler321(c_att @ np.swapaxes(c_li_s, -1, -2))
        what = "star tracker (q_BI)" if kind == "quaternion" else "roll/pitch/yaw"
        desc = (
            f"synthesized {what} from the reference: decimated to {att.attitude_sensor_hz:g} Hz "
            f"(first row at or after each period), white body-axis noise sigma roll/pitch/yaw = "
            f"{att.sigma_roll_deg:g}/{att.sigma_pitch_deg:g}/{att.sigma_yaw_deg:g} deg, "
            f"C_att = exp(-[nu x]) C_true, seed {metadata.get('import.seed', '?')}"
        )
        if kind == "euler" and nav is None:
            desc = desc.replace("synthesized roll/pitch/yaw", "synthesized")
        metadata["import.attitude_sensor"] = desc
        report.append(f"attitude sensor: {desc}")
        if n_drop:
            report.append(
                f"attitude sensor: {n_drop} samples dropped (reference lost at that time)"
            )
    else:
        if s.sensor_t_ns is None or s.sensor_values is None:
            raise ConfigError(
                f'{where}: [attitude_sensor].source = "columns" is for tables; '
                'for this input use source = "synthesized"'
            )
        s_t, s_val = s.sensor_t_ns, s.sensor_values
        metadata["import.attitude_sensor"] = "measured: from the input's own attitude columns" + (
            " (star tracker q_BI, ECI)" if kind == "quaternion" else ""
        )
    if kind == "quaternion":
        good = np.all(np.isfinite(s_val), axis=1)
        good &= np.linalg.norm(np.where(good[:, None], s_val, 1.0), axis=1) > 0.5
        qs = s_val[good] / np.linalg.norm(s_val[good], axis=1, keepdims=True)
        channels[STAR_TRACKER.topic] = ChannelData(STAR_TRACKER, s_t[good], qs)
        epochs = s_t[good]
    else:
        hz = np.all(np.isfinite(s_val[:, :2]), axis=1)
        sy = np.isfinite(s_val[:, 2])
        channels[HORIZON.topic] = ChannelData(HORIZON, s_t[hz], s_val[hz, :2])
        channels[SUN.topic] = ChannelData(SUN, s_t[sy], s_val[sy, 2:3])
        epochs = s_t[hz | sy]
    if len(epochs) == 0:
        raise InputError("no attitude-sensor sample could be formed (reference lost everywhere?)")

    # --- navigation
    if nav is None:
        # a fixed reference frame: r = (0, 0, -1) m, v = (1, 0, 0) m/s give C_LI = identity
        vals = np.tile([0.0, 0.0, -1.0, 1.0, 0.0, 0.0], (len(epochs), 1))
        channels[NAVIGATION.topic] = ChannelData(NAVIGATION, epochs, vals)
        if kind == "quaternion":
            metadata["import.reference_frame"] = (
                "fixed: no navigation, L = I = ECI (navigation r = (0,0,-1) m, v = (1,0,0) m/s); "
                "roll/pitch/yaw are relative to ECI"
            )
        else:
            metadata["import.reference_frame"] = (
                "fixed: L = I = the input's reference frame (navigation r = (0,0,-1) m, v = (1,0,0) m/s)"
            )
    else:
        channels[NAVIGATION.topic] = ChannelData(NAVIGATION, nav[0], np.column_stack(nav[1:]))
        metadata["import.reference_frame"] = "ECI (J2000); L = LVLH from /navigation"
        if kind == "euler" and len(epochs):
            inside = (epochs >= nav[0][0]) & (epochs <= nav[0][-1])
            if not inside.all():
                report.append(
                    f"navigation: {int((~inside).sum())} attitude-sensor epochs lie outside the "
                    "navigation span (replay cannot use them)"
                )

    # --- truth from the reference
    tr = mapping.truth
    pose_t = pose_q = None
    if tr.enabled and ref_given and ref_valid.any():
        keep = ref_valid.copy()
        extra = []
        if s.truth_rate_B is not None:
            keep &= np.all(np.isfinite(s.truth_rate_B), axis=1)
        if s.truth_bias_B is not None:
            keep &= np.all(np.isfinite(s.truth_bias_B), axis=1)
        c_li_t = None
        if nav is not None:
            c_li_t, ok = _c_li(nav, ref_t)
            keep &= ok
        n_less = int((ref_valid & ~keep).sum())
        if n_less:
            extra.append(
                f"{n_less} rows without truth rate/bias or outside the navigation span not written"
            )
        tq, tt = q[keep], ref_t[keep]
        c_bi = quat_to_dcm(tq)
        if s.truth_rate_B is not None:
            omega, omega_desc = s.truth_rate_B[keep], "from the input's rate columns (real)"
        elif tr.omega == "finite_difference":
            omega, omega_desc = fd_body_rate(tt, tq), "central differences of the reference"
        else:
            omega, omega_desc = np.zeros((len(tt), 3)), "zero"
        if s.truth_bias_B is not None:
            bias = s.truth_bias_B[keep]
            bias_desc = "from the input's bias columns (real, time-varying)"
        else:
            bias = np.tile(np.asarray(tr.gyro_bias_deg_s) * DEG, (len(tt), 1))
            bias_desc = f"constant [truth].gyro_bias_deg_s = {list(tr.gyro_bias_deg_s)} deg/s"
        if c_li_t is None:
            c_bl = c_bi
        else:
            c_bl = c_bi @ np.swapaxes(c_li_t[keep], -1, -2)
        eul = dcm_to_euler321(c_bl)
        vals = np.column_stack([tq, omega, bias, eul, np.zeros((len(tt), 3)), np.zeros(len(tt))])
        channels[TRUTH.topic] = ChannelData(TRUTH, tt, vals)
        real = ["q_BI_x", "q_BI_y", "q_BI_z", "q_BI_w", "roll_rad", "pitch_rad", "yaw_rad"]
        if s.truth_rate_B is not None:
            real += ["omega_BI_B_x_rad_s", "omega_BI_B_y_rad_s", "omega_BI_B_z_rad_s"]
        if s.truth_bias_B is not None:
            real += ["gyro_bias_x_rad_s", "gyro_bias_y_rad_s", "gyro_bias_z_rad_s"]
        metadata["import.truth_real_fields"] = ",".join(real)
        if any(x > 0 for x in tr.sigma_deg):
            if any(x < 0 for x in tr.sigma_deg):
                raise ConfigError(f"{mapping.where}: [truth].sigma_deg must be >= 0")
            metadata[MD_TRUTH_SIGMA] = ",".join(repr(float(x)) for x in tr.sigma_deg)
            report.append(
                f"truth: the reference's own 1 sigma {list(tr.sigma_deg)} deg ([truth].sigma_deg) "
                "is combined with each filter's when errors are scored against it"
            )
        filled = []
        if s.truth_rate_B is None:
            filled.append(f"omega_BI_B_*: {omega_desc}")
        if s.truth_bias_B is None:
            filled.append(f"gyro_bias_*: {bias_desc}")
        filled.append("h_total_I_*: 0 (unknown); in_eclipse: false")
        metadata["import.truth_filled_fields"] = "; ".join(filled)
        if nav is None and s.truth_rate_B is None and s.truth_bias_B is None:
            report.append(
                f"truth: reference attitude at {len(tt)} rows (real); omega "
                f"{'from finite differences' if tr.omega == 'finite_difference' else '= 0'}, bias = "
                f"{list(tr.gyro_bias_deg_s)} deg/s, momentum = 0 (filled)"
            )
        else:
            report.append(
                f"truth: reference attitude ({s.ref_frame}) at {len(tt)} rows (real); omega "
                f"{omega_desc}; bias {bias_desc}; momentum = 0 (filled)"
                + (f"; {'; '.join(extra)}" if extra else "")
            )
        pose_t = tt
        pose_q = tq if c_li_t is None else dcm_to_quat(c_bl)

    if s.epoch_ns is not None:
        metadata[MD_EPOCH_UTC] = format_utc(s.epoch_ns)
        metadata[MD_EPOCH_NS] = str(int(s.epoch_ns))

    f = mapping.filter
    gt = s.gyro_t_ns
    t_gyro_s = float(np.median(np.diff(gt))) * 1e-9 if len(gt) > 1 else 0.0
    if not t_gyro_s > 0:
        raise InputError("fewer than two gyro samples: nothing to replay")
    # the one conversion from the mapping's file units, and the one check of every setting
    table = {name: getattr(f, name) for name in f.__dataclass_fields__}
    try:
        fc = FilterConfig.from_units(t_gyro_s=t_gyro_s, **table)
        if att.source == "synthesized":
            fc.on_sensor_grid(1.0 / att.attitude_sensor_hz)
    except ConfigError as exc:
        raise ConfigError(
            f"{where}: [filter].{str(exc).removeprefix('filter settings: ')}"
        ) from None
    return channels, fc, pose_t, pose_q


def base_metadata(input_path: Path, fmt: str, mapping: ImportMapping, seed: int) -> dict[str, str]:
    md = {
        "import.toolkit_version": __version__,
        "import.source_file": input_path.name,
        "import.format": fmt,
        "import.mapping": mapping.where,
        "import.mapping_toml": mapping.text,
        "import.seed": str(seed),
    }
    if mapping.source.description:
        md["import.description"] = mapping.source.description
    if mapping.source.credit:
        md["import.credit"] = mapping.source.credit
    return md
