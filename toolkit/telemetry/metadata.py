"""The recording's metadata records: names, keys, and their encoding and decoding, in one place.

Records (MCAP Metadata, string -> string maps):

- ``toolkit.scenario``: ``toolkit_version``, ``schema_version``, every scenario key
  flattened as ``table.key`` (TOML/JSON literal text), and ``scenario_toml``;
- ``toolkit.filter``: the filter settings (:class:`toolkit.config.FilterConfig`),
  one key per value with its unit in the name (:data:`FILTER_KEYS`), floats by
  ``repr`` so that they read back exactly. Recordings written before this form
  hold the legacy form (FilterConfig field names, ``sigma_n`` as three
  comma-separated numbers); :func:`decode_filter` reads both;
- ``toolkit.time``: ``epoch_ns`` (integer ns since the Unix epoch of the recording's
  t = 0) and ``epoch_utc`` (the same instant, ISO 8601 UTC). Every MCAP log time is
  ``epoch_ns + t``; the reader returns t. Each channel record repeats ``epoch_ns`` in its
  metadata (:data:`CHANNEL_EPOCH_KEY`), so a damaged metadata record does not lose the
  epoch. Recordings written before format 2 have neither: their epoch is 0;
- ``toolkit.user``: free-form keys given by the producer (the importer's
  ``import.*`` keys, the simulator's ``producer``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from collections.abc import Mapping
from typing import Any

from toolkit import __version__
from toolkit.config import FilterConfig, epoch_ns_of, utc_of_ns
from toolkit.errors import ConfigError, InputError
from toolkit.telemetry import schema as S

SCENARIO_NAME = S.METADATA_NAME
FILTER_NAME = "toolkit.filter"
USER_NAME = "toolkit.user"
TIME_NAME = "toolkit.time"
CHANNEL_EPOCH_KEY = "toolkit.epoch_ns"
#: log times are u64 ns; the reader works in int64, so epoch + t stays below 2**63
MAX_LOG_TIME_NS = 2**63 - 1

#: FilterConfig field -> its metadata key(s), each named with its unit. A field that is a
#: per-axis tuple has one key per axis. Every FilterConfig field must be listed (a test
#: checks), so that a new setting gets a key and a unit, not a guess.
FILTER_KEYS: dict[str, tuple[str, ...]] = {
    "t_gyro_s": ("t_gyro_s",),
    "t_update_s": ("t_update_s",),
    "sigma_v": ("sigma_v_rad_sqrt_s",),
    "sigma_u": ("sigma_u_rad_s_sqrt_s",),
    "sigma_e": ("sigma_e_rad",),
    "sigma_n": ("sigma_n_roll_rad", "sigma_n_pitch_rad", "sigma_n_yaw_rad"),
    "initial_sigma_attitude_rad": ("initial_sigma_attitude_rad",),
    "initial_sigma_bias_rad_s": ("initial_sigma_bias_rad_s",),
    "nis_gate": ("nis_gate",),
    "lpf_cutoff_hz": ("lpf_cutoff_hz",),
    "initial_sigma_scale_factor": ("initial_sigma_scale_factor",),
    "initial_sigma_misalignment_rad": ("initial_sigma_misalignment_rad",),
    "scale_factor_rw_per_sqrt_s": ("scale_factor_rw_per_sqrt_s",),
    "misalignment_rw_rad_per_sqrt_s": ("misalignment_rw_rad_per_sqrt_s",),
}
#: the key that marks the keyed form (its version; absent in the legacy form)
FILTER_FORMAT_KEY = "format"
FILTER_FORMAT = "2"


# --- toolkit.scenario --------------------------------------------------------------------


def _flatten_toml(text: str) -> dict[str, str]:
    """``table.key`` -> value text (TOML/JSON literal) for the scenario metadata record."""
    try:
        tables = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(
            f"scenario_toml: not valid TOML ({exc}); pass Scenario.source_toml"
        ) from None
    out: dict[str, str] = {}

    def walk(prefix: str, v: Any) -> None:
        if isinstance(v, dict):
            for k, x in v.items():
                walk(f"{prefix}.{k}" if prefix else k, x)
        elif isinstance(v, str):
            out[prefix] = v
        else:
            out[prefix] = json.dumps(v)

    walk("", tables)
    return out


def encode_scenario(scenario_toml: str | None) -> dict[str, str]:
    """The ``toolkit.scenario`` record: versions, the flattened scenario and its TOML."""
    md = {"toolkit_version": __version__, "schema_version": S.SCHEMA_VERSION}
    if scenario_toml is not None:
        md.update(_flatten_toml(scenario_toml))
        md["scenario_toml"] = scenario_toml
    return md


def scenario_toml_of(metadata: Mapping[str, Mapping[str, str]]) -> str | None:
    """The scenario TOML kept in the metadata records (the attachment is the first choice)."""
    rec = metadata.get(SCENARIO_NAME, {})
    return rec.get("scenario_toml")


# --- toolkit.filter ----------------------------------------------------------------------


def _float_text(x: float) -> str:
    return repr(float(x))  # repr of a float round-trips exactly


def encode_filter_legacy(fc: FilterConfig) -> dict[str, str]:
    """The legacy ``toolkit.filter`` form: field names, ``sigma_n`` comma-separated."""
    out: dict[str, str] = {}
    for f in dataclasses.fields(fc):
        v = getattr(fc, f.name)
        out[f.name] = (
            ",".join(_float_text(x) for x in v) if isinstance(v, tuple) else _float_text(v)
        )
    return out


def encode_filter(fc: FilterConfig) -> dict[str, str]:
    """The keyed ``toolkit.filter`` form: one key per value, its unit in the name."""
    out: dict[str, str] = {FILTER_FORMAT_KEY: FILTER_FORMAT}
    for f in dataclasses.fields(fc):
        keys = FILTER_KEYS.get(f.name)
        if keys is None:
            raise ValueError(f"FilterConfig.{f.name} has no metadata key; add it to FILTER_KEYS")
        v = getattr(fc, f.name)
        vals = v if isinstance(v, tuple) else (v,)
        if len(vals) != len(keys):
            raise ValueError(f"FilterConfig.{f.name}: {len(vals)} values for keys {keys}")
        for k, x in zip(keys, vals, strict=True):
            out[k] = _float_text(x)
    return out


def _number(rec: Mapping[str, str], key: str) -> float:
    text = str(rec[key])
    try:
        x = float(text)
    except ValueError:
        raise InputError(
            f"metadata {FILTER_NAME}: key '{key}' = {text[:40]!r} is not a number"
        ) from None
    if not math.isfinite(x):
        raise InputError(f"metadata {FILTER_NAME}: key '{key}' = {text[:40]!r} is not finite")
    return x


def _decode_keyed(rec: Mapping[str, str]) -> dict[str, Any]:
    kw: dict[str, Any] = {}
    for f in dataclasses.fields(FilterConfig):
        keys = FILTER_KEYS.get(f.name, (f.name,))
        missing = [k for k in keys if k not in rec]
        if missing:
            if f.default is not dataclasses.MISSING and len(missing) == len(keys):
                continue
            raise InputError(f"metadata {FILTER_NAME}: key '{missing[0]}' is missing")
        vals = tuple(_number(rec, k) for k in keys)
        kw[f.name] = vals if len(keys) > 1 else vals[0]
    return kw


def _decode_legacy(rec: Mapping[str, str]) -> dict[str, Any]:
    kw: dict[str, Any] = {}
    for f in dataclasses.fields(FilterConfig):
        if f.name not in rec:
            if f.default is not dataclasses.MISSING:  # has a default (lpf_cutoff_hz)
                continue
            raise InputError(f"metadata {FILTER_NAME}: key '{f.name}' is missing")
        text = str(rec[f.name])
        try:
            if f.name == "sigma_n":
                vals = tuple(float(x) for x in text.split(","))
                if len(vals) != 3:
                    raise ValueError
                kw[f.name] = vals
            else:
                kw[f.name] = float(text)
        except ValueError:
            raise InputError(
                f"metadata {FILTER_NAME}: key '{f.name}' = {text[:40]!r} is not "
                + ("three comma-separated numbers" if f.name == "sigma_n" else "a number")
            ) from None
    return kw


def decode_filter(metadata: Mapping[str, Any]) -> FilterConfig | None:
    """FilterConfig from the ``toolkit.filter`` record (keyed or legacy form).

    ``metadata`` is either all records (name -> dict) or that record itself. None
    when absent; InputError naming the key when a value does not parse or the
    settings are invalid.
    """
    if FILTER_NAME in metadata:
        rec = metadata[FILTER_NAME]
    elif FILTER_FORMAT_KEY in metadata or "t_gyro_s" in metadata:
        rec = metadata
    else:
        return None
    if not isinstance(rec, Mapping):
        return None
    kw = _decode_keyed(rec) if FILTER_FORMAT_KEY in rec else _decode_legacy(rec)
    try:
        return FilterConfig(**kw)
    except ConfigError as exc:
        raise InputError(f"metadata {FILTER_NAME}: {exc}") from None


# --- toolkit.time ------------------------------------------------------------------------


def encode_time(epoch_ns: int) -> dict[str, str]:
    """The ``toolkit.time`` record of an epoch (ns since the Unix epoch)."""
    return {"epoch_ns": str(int(epoch_ns)), "epoch_utc": utc_of_ns(epoch_ns)}


def channel_metadata(epoch_ns: int) -> dict[str, str]:
    """The metadata map of every channel record (the epoch, repeated)."""
    return {CHANNEL_EPOCH_KEY: str(int(epoch_ns))}


def _epoch_int(text: str, where: str) -> int:
    try:
        v = int(text)
    except (TypeError, ValueError):
        raise InputError(f"{where} = {str(text)[:40]!r} is not an integer (ns)") from None
    if not 0 <= v <= MAX_LOG_TIME_NS:
        raise InputError(f"{where} = {v} is outside 0 .. 2**63 - 1 ns")
    return v


def decode_time(metadata: Mapping[str, Mapping[str, str]]) -> int | None:
    """The epoch (ns) of the ``toolkit.time`` record; None when the record is absent.

    InputError when ``epoch_ns`` does not parse, or disagrees with ``epoch_utc``
    (a microsecond-exact check: ``datetime`` carries no more).
    """
    rec = metadata.get(TIME_NAME)
    if rec is None:
        return None
    if "epoch_ns" not in rec:
        raise InputError(f"metadata {TIME_NAME}: key 'epoch_ns' is missing")
    ns = _epoch_int(rec["epoch_ns"], f"metadata {TIME_NAME}: key 'epoch_ns'")
    utc = rec.get("epoch_utc")
    if utc is not None:
        try:
            u = epoch_ns_of(utc)
        except ValueError:
            raise InputError(
                f"metadata {TIME_NAME}: key 'epoch_utc' = {utc[:40]!r} is not ISO 8601"
            ) from None
        if u // 1000 != ns // 1000:
            raise InputError(
                f"metadata {TIME_NAME}: epoch_utc {utc} and epoch_ns {ns} are not the same time"
            )
    return ns


def decode_channel_epoch(md: Mapping[str, str], topic: str) -> int | None:
    """The epoch a channel record repeats (None when it has none, as before format 2)."""
    if CHANNEL_EPOCH_KEY not in md:
        return None
    return _epoch_int(md[CHANNEL_EPOCH_KEY], f"channel {topic}: metadata '{CHANNEL_EPOCH_KEY}'")
