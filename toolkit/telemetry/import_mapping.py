"""The import mapping file: TOML tables -> a validated :class:`ImportMapping`.

Parsing and validation only (no data is read here); :mod:`.import_channels` turns the
reduced streams into recording channels with it, :mod:`.importer` dispatches.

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

from toolkit.config import build_table
from toolkit.errors import ConfigError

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
