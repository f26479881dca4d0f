"""The reduced import streams -> the recording contract (channels, filter settings, metadata).

Both front ends (:mod:`.tabular`, :mod:`.ros2`) reduce their input to the same
three streams, handed to :func:`build_channels`:

- gyro: angle increments (rad, body frame) over the period ending at each time;
- reference attitude ``q_BI`` (scalar-last; ``I = L`` = the fixed reference
  frame of the bench, e.g. ENU), NaN rows where the reference was lost;
- optionally measured attitude-sensor angles.

:func:`build_channels` turns them into the recording contract: ``/sensors/gyro``,
``/sensors/horizon``, ``/sensors/sun``, ``/navigation`` (constant r, v that make
``C_LI`` the identity) and ``/truth/state``, plus a :class:`~toolkit.config.FilterConfig`
and metadata saying what was measured, what synthesized and what dropped.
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
    dcm_to_rotation_vector,
    quat_to_dcm,
    rotation_vector_to_dcm,
)
from toolkit.telemetry.import_mapping import ImportMapping
from toolkit.telemetry.schema import GYRO, HORIZON, NAVIGATION, SUN, TRUTH, ChannelData

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


@dataclass(slots=True)
class ImportResult:
    """Everything the writer needs, plus the report lines the summary prints."""

    channels: dict[str, ChannelData]
    filter_config: FilterConfig
    metadata: dict[str, str]
    rows_in: int
    report: list[str] = field(default_factory=list)
    damaged: bool = False  # data was lost (not merely absent): exit code 3

    @property
    def exit_code(self) -> int:
        return EXIT_DAMAGED if self.damaged else EXIT_OK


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


def build_channels(
    *,
    gyro_t_ns: I64,
    gyro_dtheta_B: F64,
    ref_t_ns: I64,
    ref_q_BI: F64 | None,
    sensor_t_ns: I64 | None,
    sensor_euler: F64 | None,
    mapping: ImportMapping,
    rng: np.random.Generator,
    metadata: dict[str, str],
    report: list[str],
) -> tuple[dict[str, ChannelData], FilterConfig]:
    """Recording channels and filter settings from the reduced streams.

    gyro_t_ns (N,) strictly ascending, gyro_dtheta_B (N, 3) rad; ref_t_ns (R,) and
    ref_q_BI (R, 4) scalar-last with NaN rows where the reference is lost (None: no
    reference); sensor_t_ns (M,) and sensor_euler (M, 3) rad, measured roll, pitch,
    yaw (NaN where an axis has none) when the attitude sensor comes from the input.
    The reference frame is fixed, so ``L = I`` and ``C_BL = C_BI``.
    """
    att = mapping.attitude_sensor
    channels: dict[str, ChannelData] = {}
    channels[GYRO.topic] = ChannelData(GYRO, gyro_t_ns, gyro_dtheta_B)

    if ref_q_BI is not None:
        ref_valid = np.all(np.isfinite(ref_q_BI), axis=1)
        norm = np.linalg.norm(np.where(ref_valid[:, None], ref_q_BI, 1.0), axis=1)
        ref_valid &= norm > 0.5  # a zero (or absurd) quaternion is a lost reference
        q = np.where(ref_valid[:, None], ref_q_BI, [0.0, 0.0, 0.0, 1.0])
        q = q / np.linalg.norm(q, axis=1, keepdims=True)
        n_lost = int((~ref_valid).sum())
        if n_lost:
            report.append(
                f"reference: {n_lost} of {len(ref_valid)} rows have no reference attitude "
                "(no sensor sample, no truth there)"
            )
    else:
        ref_valid = np.zeros(0, dtype=bool)
        q = np.zeros((0, 4))

    # attitude sensor
    if att.source == "synthesized":
        if ref_q_BI is None:
            raise ConfigError(
                f'{mapping.where}: [attitude_sensor].source = "synthesized" needs a reference '
                'attitude; add [reference] or set source = "columns"'
            )
        rows, n_drop = decimate(ref_t_ns, ref_valid, att.attitude_sensor_hz)
        sig = np.array([att.sigma_roll_deg, att.sigma_pitch_deg, att.sigma_yaw_deg]) * DEG
        nu = rng.standard_normal((len(rows), 3)) * sig
        # C_att = exp(-[nu x]) C_true (MODEL.md: body-axis white noise)
        c_att = rotation_vector_to_dcm(nu) @ quat_to_dcm(q[rows])
        s_t = ref_t_ns[rows]
        s_eul = dcm_to_euler321(c_att)
        desc = (
            f"synthesized from the reference: decimated to {att.attitude_sensor_hz:g} Hz "
            f"(first row at or after each period), white body-axis noise sigma roll/pitch/yaw = "
            f"{att.sigma_roll_deg:g}/{att.sigma_pitch_deg:g}/{att.sigma_yaw_deg:g} deg, "
            f"C_att = exp(-[nu x]) C_true, seed {metadata.get('import.seed', '?')}"
        )
        metadata["import.attitude_sensor"] = desc
        report.append(f"attitude sensor: {desc}")
        if n_drop:
            report.append(
                f"attitude sensor: {n_drop} samples dropped (reference lost at that time)"
            )
    else:
        if sensor_t_ns is None or sensor_euler is None:
            raise ConfigError(
                f'{mapping.where}: [attitude_sensor].source = "columns" is for tables; '
                'for this input use source = "synthesized"'
            )
        s_t, s_eul = sensor_t_ns, sensor_euler
        metadata["import.attitude_sensor"] = "measured: from the input's own attitude columns"
    hz = np.all(np.isfinite(s_eul[:, :2]), axis=1)
    sy = np.isfinite(s_eul[:, 2])
    channels[HORIZON.topic] = ChannelData(HORIZON, s_t[hz], s_eul[hz, :2])
    channels[SUN.topic] = ChannelData(SUN, s_t[sy], s_eul[sy, 2:3])
    if len(s_t) == 0:
        raise InputError("no attitude-sensor sample could be formed (reference lost everywhere?)")

    # a fixed reference frame: r = (0, 0, -1) m, v = (1, 0, 0) m/s give C_LI = identity
    nav_t = s_t[hz | sy]
    nav = np.tile([0.0, 0.0, -1.0, 1.0, 0.0, 0.0], (len(nav_t), 1))
    channels[NAVIGATION.topic] = ChannelData(NAVIGATION, nav_t, nav)
    metadata["import.reference_frame"] = (
        "fixed: L = I = the input's reference frame (navigation r = (0,0,-1) m, v = (1,0,0) m/s)"
    )

    # truth from the reference
    tr = mapping.truth
    if tr.enabled and ref_q_BI is not None and ref_valid.any():
        tq = q[ref_valid]
        tt = ref_t_ns[ref_valid]
        omega = fd_body_rate(tt, tq) if tr.omega == "finite_difference" else np.zeros((len(tt), 3))
        bias = np.tile(np.asarray(tr.gyro_bias_deg_s) * DEG, (len(tt), 1))
        eul = dcm_to_euler321(quat_to_dcm(tq))
        vals = np.column_stack([tq, omega, bias, eul, np.zeros((len(tt), 3)), np.zeros(len(tt))])
        channels[TRUTH.topic] = ChannelData(TRUTH, tt, vals)
        metadata["import.truth_real_fields"] = (
            "q_BI_x,q_BI_y,q_BI_z,q_BI_w,roll_rad,pitch_rad,yaw_rad"
        )
        metadata["import.truth_filled_fields"] = (
            f"omega_BI_B_*: {'central differences of the reference' if tr.omega == 'finite_difference' else 'zero'}; "
            f"gyro_bias_*: constant [truth].gyro_bias_deg_s = {list(tr.gyro_bias_deg_s)} deg/s; "
            "h_total_I_*: 0 (unknown); in_eclipse: false"
        )
        report.append(
            f"truth: reference attitude at {len(tt)} rows (real); omega "
            f"{'from finite differences' if tr.omega == 'finite_difference' else '= 0'}, bias = "
            f"{list(tr.gyro_bias_deg_s)} deg/s, momentum = 0 (filled)"
        )

    f = mapping.filter
    t_gyro_s = float(np.median(np.diff(gyro_t_ns))) * 1e-9 if len(gyro_t_ns) > 1 else 0.0
    if not t_gyro_s > 0:
        raise InputError("fewer than two gyro samples: nothing to replay")
    if f.t_update_s < t_gyro_s:
        raise ConfigError(
            f"{mapping.where}: [filter].t_update_s ({f.t_update_s}) is shorter than the gyro "
            f"period of the data ({t_gyro_s:g} s)"
        )
    k = f.t_update_s * att.attitude_sensor_hz
    if att.source == "synthesized" and (abs(k - round(k)) > 1e-9 or round(k) < 1):
        raise ConfigError(
            f"{mapping.where}: [filter].t_update_s must be a whole multiple of "
            f"1/[attitude_sensor].attitude_sensor_hz, got {f.t_update_s}"
        )
    fc = FilterConfig(
        t_gyro_s=t_gyro_s,
        t_update_s=f.t_update_s,
        sigma_v=f.arw_rad_per_sqrt_s,
        sigma_u=f.rrw_rad_per_s_sqrt_s,
        sigma_e=f.readout_rad,
        sigma_n=(f.sigma_roll_deg * DEG, f.sigma_pitch_deg * DEG, f.sigma_yaw_deg * DEG),
        initial_sigma_attitude_rad=f.initial_sigma_attitude_deg * DEG,
        initial_sigma_bias_rad_s=f.initial_sigma_bias_deg_s * DEG,
        nis_gate=f.nis_gate,
        lpf_cutoff_hz=f.lpf_cutoff_hz,
    )
    return channels, fc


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
