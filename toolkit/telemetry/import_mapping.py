"""The import mapping file: TOML tables -> a validated :class:`ImportMapping`.

Parsing and validation only (no data is read here); :mod:`.import_channels` turns the
reduced streams into recording channels with it, :mod:`.importer` dispatches. The
README's section "Your own telemetry" documents the same keys with a worked example.

Every key, its unit and its default (keys without a default are required when their
table is used; unknown tables and keys are refused):

``[source]``  ``description`` (str), ``credit`` (str, copied into the metadata).

``[time]`` (tables)  ``column`` (str), ``unit`` = ``s`` | ``ms`` | ``us`` | ``ns``,
    ``scale`` = ``relative`` (default: time since some zero) | ``unix`` (UTC seconds since
    1970-01-01, POSIX) | ``gps`` (GPS time since 1980-01-06T00:00:00 UTC, no leap seconds;
    converted to UTC with the leap-second table), ``epoch_utc`` (ISO 8601 UTC string such as
    ``"2027-03-01T12:00:00Z"``: the UTC time of the column's zero; only with ``relative``).
    Sample times become int64 ns after the first row; the first row's UTC time is the
    recording's epoch.

``[gyro]`` (tables)  ``columns`` (3 str, body x, y, z), ``unit`` = ``rad/s`` |
    ``deg/s`` (rates, integrated) | ``rad`` | ``deg`` (increments per row),
    ``integration`` = ``trapezoid`` (default: (w_{k-1} + w_k)/2 dt) | ``rectangle``
    (w_k dt: the sample is taken as the mean rate of the period it ends),
    ``range_rad_s`` (rad/s per axis, default 0 = not given: only non-finite samples are
    refused); samples at or beyond the range are saturated: dropped, counted, and the
    increments they touch leave a gap that the filters bridge. The range is written to
    the recording (``import.gyro_range_rad_s``) so replay applies it too.
    ``time_offset_s`` (s, default 0): the gyro's delay behind the time column (a row's rate
    was measured that long before its stamp; rates only): the rates are interpolated back
    to the table's clock before they are integrated. With a reference attitude the import
    measures the delay and reports it (:mod:`toolkit.telemetry.alignment`).

``[navigation]``  the orbit, which defines LVLH (needed whenever attitude data are
    relative to LVLH): ``position_columns`` and ``velocity_columns`` (3 str each, ECI
    J2000) with ``position_unit`` = ``m`` | ``km`` and ``velocity_unit`` = ``m/s`` |
    ``km/s``; rows where any of the six is empty are no sample (a 1 Hz GPS in a faster
    table). Or ``tle`` = ["line 1", "line 2"] propagated with SGP4 every ``tle_step_s``
    (s, default 1) over the data (needs absolute time: ``[time].epoch_utc`` or a
    ``unix``/``gps`` time column). ROS 2 input: ``tle`` or ``[ros2].navigation_topic``.

``[reference]`` (tables; the truth attitude)  ``frame`` = ``fixed`` (default: a
    non-rotating frame of a bench, e.g. ENU, taken as both I and L; no [navigation]) |
    ``eci`` | ``lvlh`` (the body relative to ECI or to LVLH), and one of:
    ``quaternion_columns`` (4 str, in ``quaternion_order`` = ``wxyz`` (default) |
    ``xyzw``); ``mrp_columns`` (3 str: modified Rodrigues parameters, e.g. Basilisk's
    ``sigma_BN``); ``euler_columns`` (3 str: roll, pitch, yaw, 3-2-1) with ``euler_unit`` =
    ``rad`` | ``deg`` (default). ``quaternion_frame`` = ``body_rel_reference`` (default:
    the orientation of the body relative to the frame, v_ref = q v_body q*, the toolkit's
    ``q_BI``; BROAD's ``opt_quat``, ROS orientations, Basilisk's ``sigma_BN``) |
    ``reference_rel_body`` (its inverse) applies to quaternions and MRPs.

``[attitude_sensor]``  ``source`` = ``synthesized`` (default: from the reference,
    decimated to ``attitude_sensor_hz`` (Hz) plus white body-axis noise ``sigma_roll_deg``,
    ``sigma_pitch_deg``, ``sigma_yaw_deg`` (deg) drawn from ``--seed``, C_att =
    exp(-[nu x]) C_true, docs/model.md eqs. 20, 45) | ``columns`` (measured, from the table).
    ``kind`` = ``euler`` (default: horizon and sun sensors, roll/pitch/yaw 3-2-1 of the body
    relative to LVLH; ``columns`` = [roll, pitch, yaw] in ``unit`` = ``rad`` | ``deg``
    (default), an empty yaw name = no sun sensor) | ``quaternion`` (a star tracker: the body
    relative to ECI; ``quaternion_columns`` (4 str) in ``quaternion_order`` = ``wxyz``
    (default) | ``xyzw``), written to ``/sensors/star_tracker``. ``frame`` = ``lvlh``
    (euler default) | ``fixed`` (euler angles relative to the bench's fixed frame, no
    [navigation]) | ``eci`` (quaternion, the only choice). The filters' sigma_n for both kinds
    are ``[filter].sigma_roll_deg`` etc. (per body axis).

``[truth]``  ``enabled`` (bool, default true: the reference is written as truth),
    ``gyro_bias_deg_s`` (3 floats, deg/s, default 0: a constant truth bias, e.g. a rest
    bias measured separately) or ``gyro_bias_columns`` (3 str: a time-varying bias, body
    axes) in ``gyro_bias_unit`` = ``rad/s`` | ``deg/s`` (default) | ``deg/h``;
    ``rate_columns`` (3 str: omega_BI_B, the body rate relative to ECI in body axes) in
    ``rate_unit`` = ``rad/s`` (default) | ``deg/s``; without them ``omega`` =
    ``finite_difference`` (default: central differences of the reference) | ``zero``.

``[filter]``  the estimators' settings: ``t_update_s`` (s), ``arw_rad_per_sqrt_s``
    (sigma_v), ``rrw_rad_per_s_sqrt_s`` (sigma_u), ``readout_rad`` (sigma_e),
    ``sigma_roll_deg``/``sigma_pitch_deg``/``sigma_yaw_deg`` (sigma_n per body axis, deg),
    ``initial_sigma_attitude_deg`` (deg), ``initial_sigma_bias_deg_s`` (deg/s),
    ``nis_gate`` (chi-square, 1 dof), ``lpf_cutoff_hz`` (Hz, default 1); for the
    calibrating EKF (``--filters ...,ekf-cal``): ``initial_sigma_scale_factor_ppm`` (ppm,
    default 1000), ``initial_sigma_misalignment_mrad`` (mrad, default 2),
    ``scale_factor_rw_ppm_per_sqrt_s`` (ppm/sqrt(s), default 0: constant),
    ``misalignment_rw_mrad_per_sqrt_s`` (mrad/sqrt(s), default 0).
    ``t_gyro_s`` is the median gyro period of the data.

``[ros2]`` (MCAP)  ``imu_topic``, ``reference_topic`` (str; default: the only
    ``sensor_msgs/msg/Imu`` channel, the only ``QuaternionStamped``/``PoseStamped``
    channel), ``time_source`` = ``header`` (default: header stamps, Unix time) |
    ``log_time``, ``reference_frame`` = ``fixed`` (default) | ``eci`` | ``lvlh`` (what the
    reference orientation is relative to), ``navigation_topic`` (str, default "" = the
    only ``nav_msgs/msg/Odometry`` channel if there is one: its position, m, in ECI; a
    ``PoseStamped`` topic must be named; velocity from the twist when it is given in the
    same frame, else from central differences of the positions).
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from toolkit.config import build_table
from toolkit.errors import ConfigError
from toolkit.telemetry.timescales import parse_utc
from toolkit.telemetry.tle import parse_tle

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
    scale: str = _k("relative", choices=("relative", "unix", "gps"))
    epoch_utc: str = ""


@dataclass(frozen=True, slots=True, kw_only=True)
class GyroMap:
    columns: tuple[str, str, str]
    unit: str = _k(choices=("rad/s", "deg/s", "rad", "deg"))
    integration: str = _k("trapezoid", choices=("trapezoid", "rectangle"))
    range_rad_s: float = _k(0.0, check="nonneg")
    time_offset_s: float = 0.0


@dataclass(frozen=True, slots=True, kw_only=True)
class NavigationMap:
    position_columns: tuple[str, ...] = ()
    velocity_columns: tuple[str, ...] = ()
    position_unit: str = _k("m", choices=("m", "km"))
    velocity_unit: str = _k("m/s", choices=("m/s", "km/s"))
    tle: tuple[str, ...] = ()
    tle_step_s: float = _k(1.0, check="positive")


@dataclass(frozen=True, slots=True, kw_only=True)
class ReferenceMap:
    frame: str = _k("fixed", choices=("fixed", "eci", "lvlh"))
    quaternion_columns: tuple[str, ...] = ()
    quaternion_order: str = _k("wxyz", choices=("wxyz", "xyzw"))
    quaternion_frame: str = _k(
        "body_rel_reference", choices=("body_rel_reference", "reference_rel_body")
    )
    mrp_columns: tuple[str, ...] = ()
    euler_columns: tuple[str, ...] = ()
    euler_unit: str = _k("deg", choices=("rad", "deg"))


@dataclass(frozen=True, slots=True, kw_only=True)
class AttitudeSensorMap:
    source: str = _k("synthesized", choices=("synthesized", "columns"))
    kind: str = _k("euler", choices=("euler", "quaternion"))
    frame: str = _k("", choices=("", "lvlh", "fixed", "eci"))
    attitude_sensor_hz: float = _k(1.0, check="positive")
    sigma_roll_deg: float = _k(0.1, check="nonneg")
    sigma_pitch_deg: float = _k(0.1, check="nonneg")
    sigma_yaw_deg: float = _k(0.1, check="nonneg")
    columns: tuple[str, ...] = ()
    unit: str = _k("deg", choices=("rad", "deg"))
    quaternion_columns: tuple[str, ...] = ()
    quaternion_order: str = _k("wxyz", choices=("wxyz", "xyzw"))

    @property
    def sensor_frame(self) -> str:
        """The frame the measurement is relative to (``frame``, or the kind's default)."""
        return self.frame or ("lvlh" if self.kind == "euler" else "eci")


@dataclass(frozen=True, slots=True, kw_only=True)
class TruthMap:
    enabled: bool = True
    gyro_bias_deg_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gyro_bias_columns: tuple[str, ...] = ()
    gyro_bias_unit: str = _k("deg/s", choices=("rad/s", "deg/s", "deg/h"))
    rate_columns: tuple[str, ...] = ()
    rate_unit: str = _k("rad/s", choices=("rad/s", "deg/s"))
    omega: str = _k("finite_difference", choices=("finite_difference", "zero"))
    #: the reference's own 1 sigma per body axis (deg): every error measured against it holds
    #: it, so the scores use sqrt(sigma^2 + sigma_ref^2) (default 0: a perfect reference)
    sigma_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)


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
    # the calibrating EKF (ekf-cal): priors and random walks of the gyro calibration
    initial_sigma_scale_factor_ppm: float = _k(1000.0, check="positive")
    initial_sigma_misalignment_mrad: float = _k(2.0, check="positive")
    scale_factor_rw_ppm_per_sqrt_s: float = _k(0.0, check="nonneg")
    misalignment_rw_mrad_per_sqrt_s: float = _k(0.0, check="nonneg")


@dataclass(frozen=True, slots=True, kw_only=True)
class Ros2Map:
    imu_topic: str = ""
    reference_topic: str = ""
    time_source: str = _k("header", choices=("header", "log_time"))
    reference_frame: str = _k("fixed", choices=("fixed", "eci", "lvlh"))
    navigation_topic: str = ""


_TABLES: dict[str, type] = {
    "source": SourceInfo,
    "time": TimeMap,
    "gyro": GyroMap,
    "navigation": NavigationMap,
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
    navigation: NavigationMap | None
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
    _check_tables(t, where)
    ref: ReferenceMap | None = t.get("reference")
    nav: NavigationMap | None = t.get("navigation")
    att: AttitudeSensorMap = t.get("attitude_sensor", AttitudeSensorMap())
    return ImportMapping(
        where=where,
        text=text,
        source=t.get("source", SourceInfo()),
        time=t.get("time"),
        gyro=t.get("gyro"),
        navigation=nav,
        reference=ref,
        attitude_sensor=att,
        truth=t.get("truth", TruthMap()),
        filter=t["filter"],
        ros2=t.get("ros2", Ros2Map()),
    )


def _check_tables(t: dict[str, Any], where: str) -> None:
    """Checks across keys of one table (counts of column names, frames that fit the kind)."""
    tm: TimeMap | None = t.get("time")
    if tm is not None and tm.epoch_utc:
        if tm.scale != "relative":
            raise ConfigError(
                f"{where}: [time].epoch_utc is for a relative time column; a {tm.scale} "
                "column carries its own epoch: remove epoch_utc"
            )
        try:
            parse_utc(tm.epoch_utc)
        except ValueError as exc:
            raise ConfigError(
                f"{where}: [time].epoch_utc = {tm.epoch_utc!r} is not an ISO 8601 UTC time "
                f'({exc}); write it like "2027-03-01T12:00:00Z"'
            ) from None
    nav: NavigationMap | None = t.get("navigation")
    if nav is not None:
        np_, nv, nt = len(nav.position_columns), len(nav.velocity_columns), len(nav.tle)
        if (np_, nv, nt) not in ((3, 3, 0), (0, 0, 2), (0, 0, 0)):
            raise ConfigError(
                f"{where}: [navigation] needs either position_columns and velocity_columns "
                f"(3 names each, ECI) or tle (2 lines), got {np_}, {nv} and {nt}"
            )
        if nt:
            try:
                parse_tle(*nav.tle)
            except ValueError as exc:
                raise ConfigError(
                    f"{where}: [navigation].tle is not a usable TLE ({exc})"
                ) from None
    ref: ReferenceMap | None = t.get("reference")
    if ref is not None:
        n = (len(ref.quaternion_columns), len(ref.mrp_columns), len(ref.euler_columns))
        if n not in ((4, 0, 0), (0, 3, 0), (0, 0, 3)):
            raise ConfigError(
                f"{where}: [reference] needs one of quaternion_columns (4 names), mrp_columns "
                f"(3 names) or euler_columns (3 names), got {n[0]}, {n[1]} and {n[2]}"
            )
    att: AttitudeSensorMap = t.get("attitude_sensor", AttitudeSensorMap())
    allowed = {"euler": ("lvlh", "fixed"), "quaternion": ("eci",)}[att.kind]
    if att.sensor_frame not in allowed:
        raise ConfigError(
            f'{where}: [attitude_sensor].frame = "{att.frame}" does not fit kind = "{att.kind}"; '
            f"use {' or '.join(allowed)}"
        )
    if att.source == "columns":
        if att.kind == "euler" and len(att.columns) != 3:
            raise ConfigError(
                f'{where}: [attitude_sensor].columns must list roll, pitch, yaw (yaw may be "") '
                f'when source = "columns"'
            )
        if att.kind == "quaternion" and len(att.quaternion_columns) != 4:
            raise ConfigError(
                f"{where}: [attitude_sensor].quaternion_columns must list 4 names (in "
                f'quaternion_order) when kind = "quaternion" and source = "columns"'
            )
    tr: TruthMap | None = t.get("truth")
    if tr is not None:
        for key in ("gyro_bias_columns", "rate_columns"):
            if len(getattr(tr, key)) not in (0, 3):
                raise ConfigError(f"{where}: [truth].{key} must list 3 names (body x, y, z)")
