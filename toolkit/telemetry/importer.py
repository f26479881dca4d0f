"""Import of foreign telemetry into a toolkit recording (``toolkit import``).

Dispatch on content (:func:`detect_format`): an MCAP file with ROS 2 schemas goes
to :mod:`toolkit.telemetry.ros2`, a CSV or Parquet table to
:mod:`toolkit.telemetry.tabular` (a mapping file is required). Both front ends
reduce their input to the same three streams, handed to :func:`build_channels`:

- gyro: angle increments (rad, body frame) over the period ending at each time;
- reference attitude ``q_BI`` (scalar-last; ``I = L`` = the fixed reference
  frame of the bench, e.g. ENU), NaN rows where the reference was lost;
- optionally measured attitude-sensor angles.

:func:`build_channels` turns them into the recording contract: ``/sensors/gyro``,
``/sensors/horizon``, ``/sensors/sun``, ``/navigation`` (constant r, v that make
``C_LI`` the identity) and ``/truth/state``, plus a :class:`~toolkit.config.FilterConfig`
and metadata saying what was measured, what synthesized and what dropped.

The mapping file (TOML) shared by both front ends; every key, its unit and its
default (keys without a default are required when their table is used):

``[source]``  ``description`` (str), ``credit`` (str, copied into the metadata).

``[time]`` (tables)  ``column`` (str), ``unit`` = ``s`` | ``ms`` | ``us`` | ``ns``.
    Times become int64 ns relative to the first row.

``[gyro]`` (tables)  ``columns`` (3 str, body x, y, z), ``unit`` = ``rad/s`` |
    ``deg/s`` (rates, integrated) | ``rad`` | ``deg`` (increments per row),
    ``integration`` = ``trapezoid`` (default: (w_{k-1} + w_k)/2 dt) | ``rectangle``
    (w_k dt: the sample is taken as the mean rate of the period it ends).

``[reference]`` (tables)  ``quaternion_columns`` (4 str, in ``quaternion_order``
    = ``wxyz`` | ``xyzw``) with ``quaternion_frame`` = ``body_rel_reference``
    (default: the orientation of the body relative to the reference, v_ref = q v_body q*,
    which is the toolkit's ``q_BI``; BROAD's ``opt_quat``, ROS orientations) |
    ``reference_rel_body`` (its conjugate); or ``euler_columns`` (3 str: roll,
    pitch, yaw of the body relative to the reference, 3-2-1) with ``euler_unit``
    = ``rad`` | ``deg``.

``[attitude_sensor]``  ``source`` = ``synthesized`` (default: from the reference,
    decimated to ``attitude_sensor_hz`` plus white body-axis noise ``sigma_roll_deg``,
    ``sigma_pitch_deg``, ``sigma_yaw_deg`` (deg) drawn from ``--seed``, C_att =
    exp(-[nu x]) C_true as in MODEL.md) | ``columns`` (the table's ``columns`` =
    [roll, pitch, yaw] in ``unit`` = ``rad`` | ``deg``; an empty yaw name = no sun sensor).

``[truth]``  ``enabled`` (bool, default true: the reference is written as truth),
    ``gyro_bias_deg_s`` (3 floats, deg/s, default 0: written as the truth bias, e.g. a
    rest bias measured separately), ``omega`` = ``finite_difference`` (default) | ``zero``.

``[filter]``  the estimators' settings: ``t_update_s`` (s), ``arw_rad_per_sqrt_s``
    (sigma_v), ``rrw_rad_per_s_sqrt_s`` (sigma_u), ``readout_rad`` (sigma_e),
    ``sigma_roll_deg``/``sigma_pitch_deg``/``sigma_yaw_deg`` (sigma_n, deg),
    ``initial_sigma_attitude_deg`` (deg), ``initial_sigma_bias_deg_s`` (deg/s),
    ``nis_gate`` (chi-square, 1 dof), ``lpf_cutoff_hz`` (Hz, default 1).
    ``t_gyro_s`` is the median gyro period of the data.

``[ros2]`` (MCAP)  ``imu_topic``, ``reference_topic`` (str; default: the only
    ``sensor_msgs/msg/Imu`` channel, the only ``QuaternionStamped``/``PoseStamped``
    channel), ``time_source`` = ``header`` (default: header stamps) | ``log_time``.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from toolkit import DEG, NS_PER_S, __version__
from toolkit.config import FilterConfig, build_table
from toolkit.errors import EXIT_DAMAGED, EXIT_OK, ConfigError, InputError
from toolkit.rotations import (
    dcm_to_euler321,
    dcm_to_rotation_vector,
    quat_to_dcm,
    rotation_vector_to_dcm,
)
from toolkit.telemetry.schema import GYRO, HORIZON, NAVIGATION, SUN, TRUTH, ChannelData

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

MCAP_MAGIC = b"\x89MCAP0\r\n"
PARQUET_MAGIC = b"PAR1"

# --- the mapping file ---------------------------------------------------------------------------


def _k(default: Any = dataclasses.MISSING, *, check: str | None = None, choices: tuple = ()) -> Any:
    return field(default=default, metadata={"check": check, "choices": choices})


@dataclass(frozen=True, slots=True, kw_only=True)
class SourceInfo:
    description: str = ""
    credit: str = ""


@dataclass(frozen=True, slots=True, kw_only=True)
class TimeMap:
    column: str
    unit: str = _k("s", choices=("s", "ms", "us", "ns"))


@dataclass(frozen=True, slots=True, kw_only=True)
class GyroMap:
    columns: tuple[str, str, str]
    unit: str = _k(choices=("rad/s", "deg/s", "rad", "deg"))
    integration: str = _k("trapezoid", choices=("trapezoid", "rectangle"))


@dataclass(frozen=True, slots=True, kw_only=True)
class ReferenceMap:
    quaternion_columns: tuple[str, ...] = ()
    quaternion_order: str = _k("wxyz", choices=("wxyz", "xyzw"))
    quaternion_frame: str = _k(
        "body_rel_reference", choices=("body_rel_reference", "reference_rel_body")
    )
    euler_columns: tuple[str, ...] = ()
    euler_unit: str = _k("deg", choices=("rad", "deg"))


@dataclass(frozen=True, slots=True, kw_only=True)
class AttitudeSensorMap:
    source: str = _k("synthesized", choices=("synthesized", "columns"))
    attitude_sensor_hz: float = _k(1.0, check="positive")
    sigma_roll_deg: float = _k(0.1, check="nonneg")
    sigma_pitch_deg: float = _k(0.1, check="nonneg")
    sigma_yaw_deg: float = _k(0.1, check="nonneg")
    columns: tuple[str, ...] = ()
    unit: str = _k("deg", choices=("rad", "deg"))


@dataclass(frozen=True, slots=True, kw_only=True)
class TruthMap:
    enabled: bool = True
    gyro_bias_deg_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    omega: str = _k("finite_difference", choices=("finite_difference", "zero"))


@dataclass(frozen=True, slots=True, kw_only=True)
class FilterMap:
    t_update_s: float = _k(check="positive")
    arw_rad_per_sqrt_s: float = _k(check="nonneg")
    rrw_rad_per_s_sqrt_s: float = _k(check="nonneg")
    readout_rad: float = _k(check="nonneg")
    sigma_roll_deg: float = _k(check="positive")
    sigma_pitch_deg: float = _k(check="positive")
    sigma_yaw_deg: float = _k(check="positive")
    initial_sigma_attitude_deg: float = _k(check="positive")
    initial_sigma_bias_deg_s: float = _k(check="positive")
    nis_gate: float = _k(check="positive")
    lpf_cutoff_hz: float = _k(1.0, check="positive")


@dataclass(frozen=True, slots=True, kw_only=True)
class Ros2Map:
    imu_topic: str = ""
    reference_topic: str = ""
    time_source: str = _k("header", choices=("header", "log_time"))


_TABLES: dict[str, type] = {
    "source": SourceInfo,
    "time": TimeMap,
    "gyro": GyroMap,
    "reference": ReferenceMap,
    "attitude_sensor": AttitudeSensorMap,
    "truth": TruthMap,
    "filter": FilterMap,
    "ros2": Ros2Map,
}


@dataclass(frozen=True, slots=True, kw_only=True)
class ImportMapping:
    """A validated mapping file; tables that the file omits are None (or defaults)."""

    where: str
    text: str
    source: SourceInfo
    time: TimeMap | None
    gyro: GyroMap | None
    reference: ReferenceMap | None
    attitude_sensor: AttitudeSensorMap
    truth: TruthMap
    filter: FilterMap
    ros2: Ros2Map

    def require(self, table: str) -> Any:
        """The table, or a ConfigError naming the file when it is missing."""
        v = getattr(self, table)
        if v is None:
            raise ConfigError(
                f"{self.where}: table [{table}] is missing; add it (see mappings/broad.toml)"
            )
        return v


def _section(cls: type, raw: Any, sec: str, where: str) -> Any:
    return build_table(cls, raw, sec, where, example="mappings/broad.toml")


BUILTIN_MAPPINGS: tuple[str, ...] = tuple(
    sorted(
        p.name.removesuffix(".toml")
        for p in (resources.files("toolkit.telemetry") / "mappings").iterdir()
        if p.name.endswith(".toml")
    )
)


def resolve_mapping(mapping: str | Path) -> tuple[str, str]:
    """(where, TOML text) of a mapping file path or a built-in mapping name (``broad``)."""
    s = str(mapping)
    p = Path(s)
    if p.is_dir():
        raise ConfigError(f"{p}: is a directory; give the mapping TOML file")
    if p.is_file():
        try:
            return str(p), p.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"{p}: cannot read the mapping file ({exc})") from None
    if s in BUILTIN_MAPPINGS:
        return f"mapping '{s}'", (
            resources.files("toolkit.telemetry") / "mappings" / f"{s}.toml"
        ).read_text()
    raise ConfigError(
        f"{s}: mapping file not found; give a TOML file or a built-in mapping name "
        f"({', '.join(BUILTIN_MAPPINGS)})"
    )


def load_mapping(mapping: str | Path) -> ImportMapping:
    """Load and validate a mapping (file path or built-in name); errors name file and key."""
    where, text = resolve_mapping(mapping)
    return parse_mapping(text, where)


def parse_mapping(text: str, where: str = "<mapping>") -> ImportMapping:
    """Validate mapping TOML text (see the module docstring for the keys)."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: not valid TOML ({exc}); fix the syntax") from None
    unknown = sorted(set(raw) - set(_TABLES))
    if unknown:
        raise ConfigError(
            f"{where}: unknown table [{unknown[0]}]; known tables: {', '.join(_TABLES)}"
        )
    if "filter" not in raw:
        raise ConfigError(
            f"{where}: table [filter] is missing; the estimators need its noise settings"
        )
    t = {sec: _section(cls, raw[sec], sec, where) for sec, cls in _TABLES.items() if sec in raw}
    ref: ReferenceMap | None = t.get("reference")
    if ref is not None:
        nq, ne = len(ref.quaternion_columns), len(ref.euler_columns)
        if (nq, ne) not in ((4, 0), (0, 3)):
            raise ConfigError(
                f"{where}: [reference] needs either quaternion_columns (4 names) or "
                f"euler_columns (3 names), got {nq} and {ne}"
            )
    att: AttitudeSensorMap = t.get("attitude_sensor", AttitudeSensorMap())
    if att.source == "columns" and len(att.columns) != 3:
        raise ConfigError(
            f'{where}: [attitude_sensor].columns must list roll, pitch, yaw (yaw may be "") '
            f'when source = "columns"'
        )
    return ImportMapping(
        where=where,
        text=text,
        source=t.get("source", SourceInfo()),
        time=t.get("time"),
        gyro=t.get("gyro"),
        reference=ref,
        attitude_sensor=att,
        truth=t.get("truth", TruthMap()),
        filter=t["filter"],
        ros2=t.get("ros2", Ros2Map()),
    )


# --- conversion to the recording contract -------------------------------------------------------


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


# --- dispatch -----------------------------------------------------------------------------------


def detect_format(path: Path) -> str:
    """``ros2`` (MCAP with ros2msg schemas), ``mcap`` (other MCAP), ``parquet`` or ``csv``."""
    if path.is_dir():
        raise InputError(
            f"{path}: is a directory; give one file (a ROS 2 MCAP, a Parquet file or a .csv table)"
        )
    try:
        with open(path, "rb") as fh:
            head = fh.read(8)
    except FileNotFoundError:
        raise InputError(f"{path}: input file not found; check the path") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read the input ({exc})") from None
    if head.startswith(MCAP_MAGIC):
        from toolkit.telemetry.ros2 import mcap_schema_encodings

        encs = mcap_schema_encodings(path)
        return "ros2" if "ros2msg" in encs else "mcap"
    if head.startswith(PARQUET_MAGIC):
        return "parquet"
    if path.suffix.lower() in (".csv", ".txt", ".tsv"):
        return "csv"
    raise InputError(
        f"{path}: not a recognised input (expected a ROS 2 MCAP, a Parquet file or a .csv table)"
    )


def import_file(
    input_path: Path, *, mapping: str | Path | None, seed: int
) -> tuple[ImportResult, str]:
    """Convert ``input_path`` (never modified) to an :class:`ImportResult`; returns it and the format."""
    fmt = detect_format(input_path)
    rng = np.random.default_rng(seed)
    if fmt == "ros2":
        from toolkit.telemetry.ros2 import convert_ros2

        m = load_mapping(mapping if mapping is not None else "ros2")
        return convert_ros2(input_path, m, rng=rng, seed=seed), fmt
    if fmt == "mcap":
        raise InputError(
            f"{input_path}: an MCAP file without ROS 2 (ros2msg) schemas; a toolkit recording "
            "needs no import (replay it directly), other layouts are not supported"
        )
    if mapping is None:
        raise ConfigError(
            f"{input_path}: a table needs a column mapping: pass --mapping FILE.toml or a "
            f"built-in name ({', '.join(BUILTIN_MAPPINGS)})"
        )
    from toolkit.telemetry.tabular import convert_table

    return convert_table(input_path, load_mapping(mapping), fmt=fmt, rng=rng, seed=seed), fmt


def _print_summary(res: ImportResult, input_path: Path, output: Path, fmt: str) -> None:
    print(f"import {input_path.name} ({fmt}, {res.rows_in} rows/messages in) -> {output}")
    for topic, ch in res.channels.items():
        span = (ch.t_ns[-1] - ch.t_ns[0]) * 1e-9 if len(ch) else 0.0
        print(f"  {topic:<18} {len(ch):>8} messages  {span:9.2f} s")
    fc = res.filter_config
    print(
        f"  filter: t_gyro {fc.t_gyro_s:g} s, t_update {fc.t_update_s:g} s, sigma_v {fc.sigma_v:.3g}, "
        f"sigma_u {fc.sigma_u:.3g}, sigma_n {', '.join(f'{s / DEG:.3g}' for s in fc.sigma_n)} deg"
    )
    for line in res.report:
        print(f"  {line}")
    if res.damaged:
        print("  the input was damaged: the recoverable part was written (exit code 3)")


def run_import(input: Path, output: Path, *, mapping: Path | None, seed: int) -> int:
    """``toolkit import``: convert foreign telemetry to a recording; returns the exit code.

    ``mapping`` is a TOML file or a built-in name (``broad``); the output is written
    atomically by the writer, the input is never modified.
    """
    input = Path(input)
    output = Path(output)
    if output.resolve() == input.resolve():
        raise InputError(f"{output}: the output would overwrite the input; choose another name")
    res, fmt = import_file(input, mapping=mapping, seed=seed)
    write_result(res, output)
    _print_summary(res, input, output, fmt)
    return res.exit_code


def write_result(res: ImportResult, output: Path) -> Any:
    """Write an :class:`ImportResult` with the toolkit writer (atomic)."""
    from toolkit.telemetry.writer import write_recording

    truth = res.channels.get(TRUTH.topic)
    pose_t = pose_q = None
    if truth is not None and len(truth):
        # the fixed reference frame is L, so the truth q_BI is also q_BL for the pose channel
        pose_t, pose_q = truth.t_ns, truth.cols("q_BI_x", "q_BI_y", "q_BI_z", "q_BI_w")
    return write_recording(
        output,
        res.channels,
        filter_config=res.filter_config,
        metadata=res.metadata,
        pose_t_ns=pose_t,
        pose_q_BL=pose_q,
    )


__all__ = [
    "BUILTIN_MAPPINGS",
    "ImportResult",
    "build_channels",
    "decimate",
    "detect_format",
    "fd_body_rate",
    "import_file",
    "load_mapping",
    "parse_mapping",
    "rates_to_increments",
    "run_import",
    "write_result",
]
