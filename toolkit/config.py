"""Scenario and filter configuration: frozen dataclasses, TOML load and validation.

A scenario is a set of TOML tables (``[orbit]``, ``[gyro]``, ...) whose keys
carry their units. Named scenarios ship in :mod:`toolkit.scenarios`; a user's
file may set ``base = "NAME"`` (default ``"paper"``) and override any subset.
Every problem is reported as one line naming the file and the key.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from toolkit import DEG, MILLIRAD, PPM
from toolkit.errors import ConfigError

# --- value checks ---------------------------------------------------------------------------

_POS = "positive"
_NONNEG = "nonneg"
_UNIT = "unit-interval"


def _f(check: str | None = None, *, choices: tuple[str, ...] | None = None) -> Any:
    return field(metadata={"check": check, "choices": choices})


# --- absolute time ----------------------------------------------------------------------------


def epoch_ns_of(text: str) -> int:
    """ns since the Unix epoch (1970-01-01T00:00:00Z) of an ISO 8601 time.

    ``Z`` or ``+00:00`` mark UTC, no offset means UTC, another offset is converted.
    ValueError when the text does not parse or lies before 1970 (MCAP log times
    are unsigned ns since the Unix epoch). Exact to the microsecond (``datetime``).
    """
    dt = datetime.fromisoformat(text.strip())
    if dt.tzinfo is None:
        dt = dt.replace(tzinfo=UTC)
    d = dt - datetime(1970, 1, 1, tzinfo=UTC)
    ns = (d.days * 86400 + d.seconds) * 1_000_000_000 + d.microseconds * 1000
    if ns < 0:
        raise ValueError(f"{text!r} is before 1970-01-01T00:00:00Z")
    return ns


def utc_of_ns(ns: int) -> str:
    """ISO 8601 UTC text of ns since the Unix epoch, e.g. ``2026-03-20T00:00:00Z``.

    Whole seconds print without a fraction; otherwise nine digits (ns) are kept, so
    ``epoch_ns_of(utc_of_ns(ns)) == ns`` whenever ``ns`` is a whole microsecond.
    """
    sec, frac = divmod(int(ns), 1_000_000_000)
    base = (datetime(1970, 1, 1, tzinfo=UTC) + timedelta(seconds=sec)).strftime("%Y-%m-%dT%H:%M:%S")
    return f"{base}Z" if frac == 0 else f"{base}.{frac:09d}Z"


@dataclass(frozen=True, slots=True, kw_only=True)
class ScenarioInfo:
    name: str = "custom"
    description: str = ""
    duration_s: float = _f(_POS)
    seed: int = _f(_NONNEG)
    #: ISO 8601 UTC time of t = 0: the recording's epoch (MCAP log_time = epoch + t) and the
    #: sun ephemeris epoch. Older files named it [sun].epoch_utc (see _legacy_epoch).
    epoch_utc: str

    @property
    def epoch_ns(self) -> int:
        """The epoch in ns since the Unix epoch."""
        return epoch_ns_of(self.epoch_utc)


@dataclass(frozen=True, slots=True, kw_only=True)
class Rates:
    dynamics_hz: float = _f(_POS)
    gyro_hz: float = _f(_POS)
    attitude_sensor_hz: float = _f(_POS)
    control_hz: float = _f(_POS)
    navigation_hz: float = _f(_POS)
    truth_hz: float = _f(_POS)

    @property
    def t_gyro_s(self) -> float:
        return 1.0 / self.gyro_hz


@dataclass(frozen=True, slots=True, kw_only=True)
class Orbit:
    altitude_m: float = _f(_POS)
    eccentricity: float = _f(_NONNEG)
    inclination_deg: float
    raan_deg: float
    arg_perigee_deg: float
    arg_latitude_initial_deg: float
    j2_nodal_drift: bool
    earth_radius_m: float = _f(_POS)
    mu_m3_s2: float = _f(_POS)
    j2: float = _f(_NONNEG)

    @property
    def semi_major_axis_m(self) -> float:
        return self.earth_radius_m + self.altitude_m

    @property
    def mean_motion_rad_s(self) -> float:
        """Orbital rate n = sqrt(mu / a^3) (rad/s)."""
        return math.sqrt(self.mu_m3_s2 / self.semi_major_axis_m**3)

    @property
    def period_s(self) -> float:
        return 2.0 * math.pi / self.mean_motion_rad_s


@dataclass(frozen=True, slots=True, kw_only=True)
class Sun:
    model: str = _f(choices=("fixed", "ephemeris"))
    direction_I: tuple[float, float, float]
    shadow: bool
    sun_sensor_outages_s: tuple[tuple[float, float], ...]
    #: the ephemeris epoch: a copy of [scenario].epoch_utc, set on load (not a key of [sun])
    epoch_utc: str = field(default="", metadata={"derived": "scenario.epoch_utc"})


@dataclass(frozen=True, slots=True, kw_only=True)
class Spacecraft:
    inertia_kg_m2: tuple[tuple[float, float, float], ...]
    wheel_momentum_initial_Nms: tuple[float, float, float]
    gravity_gradient: bool


@dataclass(frozen=True, slots=True, kw_only=True)
class Gyro:
    arw_rad_per_sqrt_s: float = _f(_NONNEG)
    rrw_rad_per_s_sqrt_s: float = _f(_NONNEG)
    readout_rad: float = _f(_NONNEG)
    bias_initial_deg_s: tuple[float, float, float]
    scale_factor_ppm: tuple[float, float, float]
    misalignment_rad: tuple[tuple[float, float, float], ...]


@dataclass(frozen=True, slots=True, kw_only=True)
class AttitudeSensors:
    sigma_roll_deg: float = _f(_NONNEG)
    sigma_pitch_deg: float = _f(_NONNEG)
    sigma_yaw_deg: float = _f(_NONNEG)

    @property
    def sigma_rad(self) -> tuple[float, float, float]:
        return (self.sigma_roll_deg * DEG, self.sigma_pitch_deg * DEG, self.sigma_yaw_deg * DEG)


@dataclass(frozen=True, slots=True, kw_only=True)
class Control:
    damping_ratio: float = _f(_POS)
    natural_period_s: float = _f(_POS)
    integral_ratio: float = _f(_NONNEG)
    command_euler_deg: tuple[float, float, float]
    #: slew schedule: rows [t_s, roll_deg, pitch_deg, yaw_deg], each command held from its
    #: time on (the constant command before the first row); repeated every slew_repeat_s > 0
    slews_deg: tuple[tuple[float, float, float, float], ...] = ()
    slew_repeat_s: float = field(default=0.0, metadata={"check": _NONNEG})
    lpf_enabled: bool
    lpf_cutoff_hz: float = _f(_POS)
    max_torque_Nm: float = _f(_NONNEG)

    @property
    def gains(self) -> tuple[float, float, float]:
        """Normalized PID gains (a_p, a_i, a_d) of docs/model.md eq. 111 (used by eqs. 38-40)."""
        wn = 2.0 * math.pi / self.natural_period_s
        z, d = self.damping_ratio, self.integral_ratio
        a_d = (2.0 + d) * z * wn
        a_p = wn**2 * (1.0 + 2.0 * d * z**2)
        a_i = d * z * wn**3
        return a_p, a_i, a_d


@dataclass(frozen=True, slots=True, kw_only=True)
class Initial:
    euler_deg: tuple[float, float, float]
    omega_BI_B_orbit_rates: tuple[float, float, float]


@dataclass(frozen=True, slots=True, kw_only=True)
class EstimatorSettings:
    onboard: str = _f(choices=("ideal", "sskf"))
    t_update_s: float = _f(_POS)
    arw_rad_per_sqrt_s: float = _f(_NONNEG)
    rrw_rad_per_s_sqrt_s: float = _f(_NONNEG)
    readout_rad: float = _f(_NONNEG)
    sigma_roll_deg: float = _f(_POS)
    sigma_pitch_deg: float = _f(_POS)
    sigma_yaw_deg: float = _f(_POS)
    initial_sigma_attitude_deg: float = _f(_POS)
    initial_sigma_bias_deg_s: float = _f(_POS)
    nis_gate: float = _f(_POS)
    # the calibrating EKF (ekf-cal): prior 1 sigma of the gyro scale factors and
    # misalignments, and their random walks (0 = constants)
    initial_sigma_scale_factor_ppm: float = field(default=1000.0, metadata={"check": _POS})
    initial_sigma_misalignment_mrad: float = field(default=2.0, metadata={"check": _POS})
    scale_factor_rw_ppm_per_sqrt_s: float = field(default=0.0, metadata={"check": _NONNEG})
    misalignment_rw_mrad_per_sqrt_s: float = field(default=0.0, metadata={"check": _NONNEG})


@dataclass(frozen=True, slots=True, kw_only=True)
class Dispersions:
    euler_deg: float = _f(_NONNEG)
    omega_orbit_rates: float = _f(_NONNEG)
    bias_initial_deg_s: float = _f(_NONNEG)
    sensor_sigma_fraction: float = _f(_NONNEG)


@dataclass(frozen=True, slots=True, kw_only=True)
class Scenario:
    """A whole scenario; each field is one TOML table of the same name."""

    scenario: ScenarioInfo
    rates: Rates
    orbit: Orbit
    sun: Sun
    spacecraft: Spacecraft
    gyro: Gyro
    attitude_sensors: AttitudeSensors
    control: Control
    initial: Initial
    estimator: EstimatorSettings
    dispersions: Dispersions
    #: the merged TOML tables as loaded (for the recording's metadata/attachment)
    source_toml: str = field(default="", compare=False, repr=False)

    def replace(self, **sections: dict[str, Any]) -> Scenario:
        """A copy with some keys of some tables replaced, validated like a file.

        ``scenario.replace(estimator={"t_update_s": 10.0})``.
        """
        raw = to_dict(self)
        sections = _legacy_epoch(dict(sections), "<override>")
        for sec, kv in sections.items():
            if sec not in raw:
                raise ConfigError(f"<override>: unknown table [{sec}]")
            raw[sec] = {**raw[sec], **kv}
        return _build(raw, "<override>")


# --- filter settings the estimators consume (SI units) -------------------------------------


@dataclass(frozen=True, slots=True, kw_only=True)
class FilterConfig:
    """The estimators' noise model and timing, SI units, per-axis tuples for the sensors.

    The one place where filter settings are checked: every timing and noise value on
    construction, and the T_up grid rule (:meth:`on_sensor_grid`: T_up a whole multiple
    of the attitude-sensor period, because the constant gains assume a correction every
    T_up). A violation raises :class:`~toolkit.errors.ConfigError` naming the key.
    """

    t_gyro_s: float
    t_update_s: float
    sigma_v: float  # angle random walk (rad/s^0.5)
    sigma_u: float  # rate random walk (rad/s^1.5)
    sigma_e: float  # readout noise on the accumulated angle (rad)
    sigma_n: tuple[float, float, float]  # attitude sensor noise per body axis (rad)
    initial_sigma_attitude_rad: float
    initial_sigma_bias_rad_s: float
    nis_gate: float
    lpf_cutoff_hz: float = 1.0
    # the calibrating EKF (ekf-cal): prior 1 sigma of the gyro scale factors (1) and
    # misalignments (rad), and their random walks (per sqrt(s)); zero walk = constants
    initial_sigma_scale_factor: float = 1.0e-3
    initial_sigma_misalignment_rad: float = 2.0e-3
    scale_factor_rw_per_sqrt_s: float = 0.0
    misalignment_rw_rad_per_sqrt_s: float = 0.0

    def __post_init__(self) -> None:
        def bad(name: str, what: str) -> ConfigError:
            return ConfigError(f"filter settings: {name} {what}, got {getattr(self, name)!r}")

        positive = (
            "t_gyro_s",
            "t_update_s",
            "initial_sigma_attitude_rad",
            "initial_sigma_bias_rad_s",
            "nis_gate",
            "lpf_cutoff_hz",
            "initial_sigma_scale_factor",
            "initial_sigma_misalignment_rad",
        )
        for name in positive:
            v = getattr(self, name)
            if (
                isinstance(v, bool)
                or not isinstance(v, (int, float))
                or not (math.isfinite(v) and v > 0)
            ):
                raise bad(name, "must be a finite number > 0")
        for name in (
            "sigma_v",
            "sigma_u",
            "sigma_e",
            "scale_factor_rw_per_sqrt_s",
            "misalignment_rw_rad_per_sqrt_s",
        ):
            v = getattr(self, name)
            if (
                isinstance(v, bool)
                or not isinstance(v, (int, float))
                or not (math.isfinite(v) and v >= 0)
            ):
                raise bad(name, "must be a finite number >= 0")
        sn = self.sigma_n
        if len(sn) != 3 or not all(
            isinstance(x, (int, float)) and math.isfinite(x) and x > 0 for x in sn
        ):
            raise bad("sigma_n", "must be three finite values > 0 (rad, roll/pitch/yaw)")
        if self.t_update_s < self.t_gyro_s * (1 - 1e-9):
            raise ConfigError(
                f"filter settings: t_update_s ({self.t_update_s:g} s) is shorter than the gyro "
                f"period ({self.t_gyro_s:g} s); use t_update_s >= t_gyro_s"
            )

    def on_sensor_grid(self, t_sensor_s: float) -> FilterConfig:
        """``self``, checked against the attitude-sensor period: T_up must be a whole multiple
        of it, because the constant gains assume a correction every T_up."""
        ts = t_sensor_s
        if not (math.isfinite(ts) and ts > 0):
            raise ConfigError(
                f"filter settings: the attitude-sensor period must be > 0, got {ts!r}"
            )
        k = self.t_update_s / ts
        if abs(k - round(k)) > 1e-6 or round(k) < 1:
            lo, hi = max(1, math.floor(k)) * ts, max(1, math.ceil(k)) * ts
            raise ConfigError(
                f"filter settings: t_update_s must be a whole multiple of the attitude-sensor "
                f"period {ts:g} s, got {self.t_update_s:g} s (e.g. {lo:g} or {hi:g})"
            )
        return self

    @classmethod
    def from_units(
        cls,
        *,
        t_gyro_s: float,
        t_update_s: float,
        arw_rad_per_sqrt_s: float,
        rrw_rad_per_s_sqrt_s: float,
        readout_rad: float,
        sigma_roll_deg: float,
        sigma_pitch_deg: float,
        sigma_yaw_deg: float,
        initial_sigma_attitude_deg: float,
        initial_sigma_bias_deg_s: float,
        nis_gate: float,
        lpf_cutoff_hz: float = 1.0,
        initial_sigma_scale_factor_ppm: float = 1000.0,
        initial_sigma_misalignment_mrad: float = 2.0,
        scale_factor_rw_ppm_per_sqrt_s: float = 0.0,
        misalignment_rw_mrad_per_sqrt_s: float = 0.0,
    ) -> FilterConfig:
        """From the unit-suffixed keys of a scenario's ``[estimator]`` or a mapping's
        ``[filter]`` table (the one conversion from file units to SI)."""
        return cls(
            t_gyro_s=t_gyro_s,
            t_update_s=t_update_s,
            sigma_v=arw_rad_per_sqrt_s,
            sigma_u=rrw_rad_per_s_sqrt_s,
            sigma_e=readout_rad,
            sigma_n=(sigma_roll_deg * DEG, sigma_pitch_deg * DEG, sigma_yaw_deg * DEG),
            initial_sigma_attitude_rad=initial_sigma_attitude_deg * DEG,
            initial_sigma_bias_rad_s=initial_sigma_bias_deg_s * DEG,
            nis_gate=nis_gate,
            lpf_cutoff_hz=lpf_cutoff_hz,
            initial_sigma_scale_factor=initial_sigma_scale_factor_ppm * PPM,
            initial_sigma_misalignment_rad=initial_sigma_misalignment_mrad * MILLIRAD,
            scale_factor_rw_per_sqrt_s=scale_factor_rw_ppm_per_sqrt_s * PPM,
            misalignment_rw_rad_per_sqrt_s=misalignment_rw_mrad_per_sqrt_s * MILLIRAD,
        )


def filter_config(s: Scenario, **overrides: Any) -> FilterConfig:
    """Filter settings from a scenario's ``[estimator]`` table (SI), with keyword overrides
    of :class:`FilterConfig` fields."""
    e = s.estimator
    table = {f.name: getattr(e, f.name) for f in dataclasses.fields(e) if f.name != "onboard"}
    cfg = FilterConfig.from_units(
        t_gyro_s=1.0 / s.rates.gyro_hz, lpf_cutoff_hz=s.control.lpf_cutoff_hz, **table
    ).on_sensor_grid(1.0 / s.rates.attitude_sensor_hz)
    return dataclasses.replace(cfg, **overrides) if overrides else cfg


# --- loading ---------------------------------------------------------------------------------

SCENARIO_NAMES: tuple[str, ...] = tuple(
    sorted(
        p.name.removesuffix(".toml")
        for p in resources.files("toolkit.scenarios").iterdir()
        if p.name.endswith(".toml")
    )
)


def _read_toml(text: str, where: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: not valid TOML ({exc}); fix the syntax") from None


def _builtin_text(name: str) -> str:
    if name not in SCENARIO_NAMES:
        raise ConfigError(
            f"unknown scenario '{name}'; choose one of {', '.join(SCENARIO_NAMES)} or give a .toml file"
        )
    return (resources.files("toolkit.scenarios") / f"{name}.toml").read_text()


def _merge(base: dict[str, Any], over: dict[str, Any], where: str) -> dict[str, Any]:
    out = {k: dict(v) if isinstance(v, dict) else v for k, v in base.items()}
    for sec, kv in over.items():
        if sec == "base":
            continue
        if not isinstance(kv, dict):
            raise ConfigError(f"{where}: top-level key '{sec}' must be a table like [{sec}]")
        if sec not in out:
            known = ", ".join(f"[{k}]" for k in out)
            raise ConfigError(f"{where}: unknown table [{sec}]; known tables: {known}")
        out[sec] = {**out[sec], **kv}
    return out


def _raw_scenario(name_or_path: str | Path, seen: tuple[str, ...] = ()) -> tuple[dict, str]:
    s = str(name_or_path)
    if Path(s).is_dir():
        raise ConfigError(f"{s}: is a directory; give a scenario .toml file or a scenario name")
    if s.endswith(".toml") or Path(s).is_file():
        p = Path(s)
        if not p.is_file():
            raise ConfigError(f"{p}: scenario file not found")
        try:
            text = p.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"{p}: cannot read scenario ({exc})") from None
        raw = _legacy_epoch(_read_toml(text, str(p)), str(p))
        base = raw.get("base", "paper")
        if not isinstance(base, str):
            raise ConfigError(f"{p}: key 'base' must be a scenario name string")
        if base in seen:
            raise ConfigError(f"{p}: 'base' chain loops through {base}")
        base_raw, _ = _raw_scenario(base, seen + (s,))
        return _merge(base_raw, raw, str(p)), str(p)
    text = _builtin_text(s)
    raw = _legacy_epoch(_read_toml(text, f"scenario '{s}'"), f"scenario '{s}'")
    base = raw.get("base")
    if base is not None and base != s:
        base_raw, _ = _raw_scenario(base, seen + (s,))
        return _merge(base_raw, raw, f"scenario '{s}'"), f"scenario '{s}'"
    raw.pop("base", None)
    return raw, f"scenario '{s}'"


def _coerce(value: Any, tp: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where} must be a number, got {value!r}")
        v = float(value)
        if not math.isfinite(v):
            raise ConfigError(f"{where} must be finite, got {value!r}")
        return v
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} must be an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where} must be true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where} must be a string, got {value!r}")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where} must be a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            items = [_coerce(v, args[0], f"{where}[{i}]") for i, v in enumerate(value)]
            return tuple(items)
        if len(value) != len(args):
            raise ConfigError(f"{where} must have {len(args)} elements, got {len(value)}")
        return tuple(
            _coerce(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=True))
        )
    if isinstance(tp, types.UnionType):  # pragma: no cover - not used by the tables yet
        return value
    raise ConfigError(f"{where}: unsupported type {tp}")  # pragma: no cover


def build_table(
    cls: type, raw: Any, sec: str, where: str, *, example: str = "the paper scenario"
) -> Any:
    """One TOML table as the frozen dataclass ``cls``, validated key by key.

    Unknown keys, missing keys, wrong types and values outside a field's
    ``check``/``choices`` metadata fail with one line naming ``where`` and
    ``[sec].key``; ``example`` names the file a user should compare with.
    Shared by scenarios and the importer's mapping files.
    """
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: [{sec}] must be a table")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(raw) - set(fields))
    if unknown:
        raise ConfigError(
            f"{where}: unknown key [{sec}].{unknown[0]}; known keys: {', '.join(fields)}"
        )
    kw: dict[str, Any] = {}
    for name, f in fields.items():
        key = f"{where}: [{sec}].{name}"
        if name not in raw:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f"{key} is missing; add it (see {example})")
            continue
        v = _coerce(raw[name], hints[name], key)
        check = f.metadata.get("check")
        if check == _POS and not v > 0:
            raise ConfigError(f"{key} must be > 0, got {raw[name]!r}")
        if check == _NONNEG and not v >= 0:
            raise ConfigError(f"{key} must be >= 0, got {raw[name]!r}")
        choices = f.metadata.get("choices")
        if choices and v not in choices:
            raise ConfigError(f"{key} must be one of {', '.join(choices)}, got {raw[name]!r}")
        kw[name] = v
    return cls(**kw)


def _check_scenario(s: Scenario, where: str) -> None:
    inertia = np.asarray(s.spacecraft.inertia_kg_m2, dtype=float)
    if inertia.shape != (3, 3):
        raise ConfigError(f"{where}: [spacecraft].inertia_kg_m2 must be a 3x3 matrix")
    if not np.allclose(inertia, inertia.T) or np.any(np.linalg.eigvalsh(inertia) <= 0):
        raise ConfigError(
            f"{where}: [spacecraft].inertia_kg_m2 must be symmetric positive definite"
        )
    if np.asarray(s.gyro.misalignment_rad).shape != (3, 3):
        raise ConfigError(f"{where}: [gyro].misalignment_rad must be a 3x3 matrix")
    if s.orbit.eccentricity != 0.0:
        raise ConfigError(
            f"{where}: [orbit].eccentricity must be 0: only circular orbits are propagated"
        )
    if np.linalg.norm(s.sun.direction_I) == 0:
        raise ConfigError(f"{where}: [sun].direction_I must be a non-zero vector")
    slew_t = [row[0] for row in s.control.slews_deg]
    if any(t < 0 for t in slew_t) or any(b <= a for a, b in zip(slew_t, slew_t[1:], strict=False)):
        raise ConfigError(
            f"{where}: [control].slews_deg times must be >= 0 and strictly increasing, got {slew_t}"
        )
    if s.control.slew_repeat_s > 0 and slew_t and slew_t[-1] >= s.control.slew_repeat_s:
        raise ConfigError(
            f"{where}: [control].slews_deg times must be shorter than slew_repeat_s "
            f"({s.control.slew_repeat_s:g} s), got {slew_t[-1]:g} s"
        )
    for i, (t0, t1) in enumerate(s.sun.sun_sensor_outages_s):
        if not t1 > t0:
            raise ConfigError(f"{where}: [sun].sun_sensor_outages_s[{i}] must have t1 > t0")
    r = s.rates
    ratios = {
        "dynamics_hz/gyro_hz": r.dynamics_hz / r.gyro_hz,
        "gyro_hz/attitude_sensor_hz": r.gyro_hz / r.attitude_sensor_hz,
        "dynamics_hz/control_hz": r.dynamics_hz / r.control_hz,
        "gyro_hz/navigation_hz": r.gyro_hz / r.navigation_hz,
        "gyro_hz/truth_hz": r.gyro_hz / r.truth_hz,
    }
    for name, ratio in ratios.items():
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ConfigError(f"{where}: [rates] {name} must be a whole number >= 1, got {ratio:g}")
    try:
        filter_config(s)  # every filter setting, the T_up grid rule included, checked once
    except ConfigError as exc:
        raise ConfigError(
            f"{where}: [estimator].{str(exc).removeprefix('filter settings: ')}"
        ) from None
    try:
        epoch = epoch_ns_of(s.scenario.epoch_utc)
    except ValueError as exc:
        raise ConfigError(
            f"{where}: [scenario].epoch_utc must be an ISO 8601 UTC time after 1970 like "
            f"2026-03-20T00:00:00Z ({exc})"
        ) from None
    # recordings carry int64 ns since 1970: the whole run must end before 2262-04-11
    if epoch + s.scenario.duration_s * 1e9 >= 2.0**63:
        raise ConfigError(
            f"{where}: [scenario].duration_s = {s.scenario.duration_s:g} s runs past 2262-04-11 "
            f"from the epoch {s.scenario.epoch_utc} (recording times are int64 ns since 1970); "
            "simulate a shorter span"
        )


_SECTIONS: dict[str, type] = {
    "scenario": ScenarioInfo,
    "rates": Rates,
    "orbit": Orbit,
    "sun": Sun,
    "spacecraft": Spacecraft,
    "gyro": Gyro,
    "attitude_sensors": AttitudeSensors,
    "control": Control,
    "initial": Initial,
    "estimator": EstimatorSettings,
    "dispersions": Dispersions,
}


def _legacy_epoch(tables: dict[str, Any], where: str) -> dict[str, Any]:
    """Move the old ``[sun].epoch_utc`` to ``[scenario].epoch_utc``, its name since format 2.

    The rule, applied to each layer on its own (a file, its base, keyword overrides,
    a recording's attached TOML) before layers are merged: a layer that gives only
    ``[sun].epoch_utc`` sets ``[scenario].epoch_utc`` to it; one that gives both must
    give the same instant (else ConfigError naming both keys). So an old file based
    on ``paper`` keeps its own epoch, and old recordings' scenarios still load.
    """
    sun = tables.get("sun")
    if not isinstance(sun, dict) or "epoch_utc" not in sun:
        return tables
    out = dict(tables)
    sun = dict(sun)
    old = sun.pop("epoch_utc")
    out["sun"] = sun
    info = out.get("scenario", {})
    if not isinstance(info, dict):
        return out  # _build names the bad table
    info = dict(info)
    new = info.get("epoch_utc")
    if new is None:
        info["epoch_utc"] = old
    elif new != old:
        try:
            same = epoch_ns_of(str(new)) == epoch_ns_of(str(old))
        except ValueError:
            same = False
        if not same:
            raise ConfigError(
                f"{where}: [sun].epoch_utc = {old!r} and [scenario].epoch_utc = {new!r} differ; "
                "[sun].epoch_utc is the old name of [scenario].epoch_utc: keep only that one"
            )
    out["scenario"] = info
    return out


def _build(raw: dict[str, Any], where: str) -> Scenario:
    raw = _legacy_epoch(raw, where)
    unknown = sorted(set(raw) - set(_SECTIONS) - {"base"})
    if unknown:
        raise ConfigError(
            f"{where}: unknown table [{unknown[0]}]; known tables: {', '.join(_SECTIONS)}"
        )
    kw = {}
    for sec, cls in _SECTIONS.items():
        if sec not in raw:
            raise ConfigError(f"{where}: table [{sec}] is missing")
        if not isinstance(raw[sec], dict):
            raise ConfigError(f"{where}: [{sec}] must be a table")
        kw[sec] = build_table(cls, raw[sec], sec, where)
    kw["sun"] = dataclasses.replace(kw["sun"], epoch_utc=kw["scenario"].epoch_utc)
    s = Scenario(**kw, source_toml="")
    _check_scenario(s, where)
    return dataclasses.replace(s, source_toml=dumps_toml(to_dict(s)))


def load_scenario(name_or_path: str | Path = "paper", **overrides: dict[str, Any]) -> Scenario:
    """Load a named scenario (``paper``, ``eclipse``, ...) or a TOML file, validated.

    ``overrides`` replace keys per table: ``load_scenario("paper", scenario={"duration_s": 600})``.
    """
    raw, where = _raw_scenario(name_or_path)
    overrides = _legacy_epoch(dict(overrides), where)
    for sec, kv in overrides.items():
        raw = _merge(raw, {sec: kv}, where)
    return _build(raw, where)


def scenario_from_toml(text: str, where: str = "<recording metadata>") -> Scenario:
    """Rebuild a scenario from its TOML text (e.g. the one attached to a recording)."""
    return _build(_read_toml(text, where), where)


def to_dict(s: Scenario) -> dict[str, dict[str, Any]]:
    """The scenario as plain TOML tables (tuples as lists)."""

    def plain(v: Any) -> Any:
        if isinstance(v, tuple):
            return [plain(x) for x in v]
        return v

    return {
        sec: {
            f.name: plain(getattr(getattr(s, sec), f.name))
            for f in dataclasses.fields(cls)
            if "derived" not in f.metadata  # copies of another key (Sun.epoch_utc)
        }
        for sec, cls in _SECTIONS.items()
    }


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v)} to TOML")


def dumps_toml(tables: dict[str, dict[str, Any]]) -> str:
    """Deterministic TOML text of a tables dict (used for metadata and attachments)."""
    lines: list[str] = []
    for sec, kv in tables.items():
        lines.append(f"[{sec}]")
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in kv.items())
        lines.append("")
    return "\n".join(lines)
