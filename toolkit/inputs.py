"""Recording channels -> the estimators' inputs (what a flight computer sees).

The estimators see gyro increments, the attitude-sensor angles per axis as
they arrive, and the LVLH frame from navigation at the sensor epochs. Nothing
here looks at truth.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from toolkit import rotations as rot
from toolkit.config import FilterConfig, filter_config, scenario_from_toml
from toolkit.errors import ConfigError, InputError
from toolkit.estimators.types import FilterInputs
from toolkit.telemetry import schema
from toolkit.telemetry.schema import ChannelData


def lvlh_at(
    nav: ChannelData, t_ns: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """LVLH ``C_LI`` at ``t_ns`` from navigation samples.

    Exact where a navigation sample has the same time; otherwise cubic Hermite
    interpolation of r with v as its derivative (and linear v), which keeps a
    1 Hz circular-orbit solution to well under a micro-radian. Times outside
    the navigation span are flagged ``False`` (not extrapolated).
    """
    tn = nav.t_ns
    r = nav.cols("r_x_m", "r_y_m", "r_z_m")
    v = nav.cols("v_x_m_s", "v_y_m_s", "v_z_m_s")
    ok = (t_ns >= tn[0]) & (t_ns <= tn[-1])
    idx = np.searchsorted(tn, t_ns)
    exact = (idx < len(tn)) & (tn[np.minimum(idx, len(tn) - 1)] == t_ns)
    r_out = np.empty((len(t_ns), 3))
    v_out = np.empty((len(t_ns), 3))
    j = np.minimum(idx, len(tn) - 1)
    r_out[exact], v_out[exact] = r[j[exact]], v[j[exact]]
    need = ok & ~exact
    if need.any():
        i1 = np.clip(idx[need], 1, len(tn) - 1)
        i0 = i1 - 1
        h = (tn[i1] - tn[i0]) * 1e-9
        s = ((t_ns[need] - tn[i0]) * 1e-9 / h)[:, None]
        h = h[:, None]
        h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
        h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
        r_out[need] = h00 * r[i0] + h10 * h * v[i0] + h01 * r[i1] + h11 * h * v[i1]
        v_out[need] = (1 - s) * v[i0] + s * v[i1]
    c = np.full((len(t_ns), 3, 3), np.nan)
    if ok.any():
        c[ok] = rot.lvlh_dcm(r_out[ok], v_out[ok])
    return c, ok


def replay_channels(channels: Mapping[str, ChannelData]) -> tuple[str, ...]:
    """The channels a replay of these channels needs: the gyro, an attitude sensor (horizon
    and sun sensors, or a star tracker), and navigation wherever angles are relative to LVLH."""
    need = [schema.GYRO.topic]
    has_st = len(channels.get(schema.STAR_TRACKER.topic, ())) > 0
    has_hor = len(channels.get(schema.HORIZON.topic, ())) > 0
    if has_hor or not has_st:
        need.append(schema.HORIZON.topic)
    if has_hor or len(channels.get(schema.NAVIGATION.topic, ())) > 0:
        need.append(schema.NAVIGATION.topic)
    if has_st:
        need.append(schema.STAR_TRACKER.topic)
    return tuple(need)


OUTSIDE_NAV = "{n} attitude-sensor epochs outside the navigation span were not used"
NO_NAV = "no navigation: the star tracker's ECI frame stands in for LVLH in the views"
STAR_AND_ANGLES = (
    "{n} epochs have a star-tracker sample and sensor angles: the star tracker is used there"
)


def count_notes(counts: Mapping[str, int]) -> list[str]:
    """The notes :func:`filter_inputs_from_channels` gives, from counts accumulated over blocks."""
    out = []
    if counts.get("no_nav"):
        out.append(NO_NAV)
    if counts.get("star_and_angles"):
        out.append(STAR_AND_ANGLES.format(n=counts["star_and_angles"]))
    if counts.get("outside_nav"):
        out.append(OUTSIDE_NAV.format(n=counts["outside_nav"]))
    return out


def filter_inputs_from_channels(
    channels: Mapping[str, ChannelData],
    *,
    notes: list[str] | None = None,
    counts: dict[str, int] | None = None,
    init_C_LI: NDArray[np.float64] | None = None,
) -> FilterInputs:
    """Build the filters' inputs from the sensor and navigation channels only.

    Measurement epochs are the union of horizon-, sun-sensor and star-tracker times. An
    Euler axis without a sample at an epoch is NaN (yaw in eclipse). A star-tracker sample
    makes its epoch a quaternion measurement (relative to ECI: no navigation needed); where
    horizon angles share that epoch they are not used (counted in ``notes``). Euler epochs
    outside the navigation span are dropped and counted in ``notes``.

    Block by block (:mod:`toolkit.pipeline`): ``counts`` accumulates those counts instead
    of notes (:func:`count_notes` words them at the end), and ``init_C_LI`` is the LVLH of
    the recording's first navigation sample rather than the block's.
    """
    notes = notes if notes is not None else []
    gyro = channels[schema.GYRO.topic]
    hor = channels.get(schema.HORIZON.topic)
    nav = channels.get(schema.NAVIGATION.topic)
    sun = channels.get(schema.SUN.topic)
    star = channels.get(schema.STAR_TRACKER.topic)
    empty = np.zeros(0, dtype=np.int64)
    t_hor = hor.t_ns if hor is not None else empty
    t_sun = sun.t_ns if sun is not None else empty
    t_star = star.t_ns if star is not None else empty
    t_meas = np.union1d(np.union1d(t_hor, t_sun), t_star)
    euler = np.full((len(t_meas), 3), np.nan)
    if hor is not None and len(hor):
        ih = np.searchsorted(t_meas, hor.t_ns)
        euler[ih, 0] = hor.col("roll_rad")
        euler[ih, 1] = hor.col("pitch_rad")
    if sun is not None and len(sun):
        euler[np.searchsorted(t_meas, sun.t_ns), 2] = sun.col("yaw_rad")
    quat = None
    is_q = np.zeros(len(t_meas), bool)
    if star is not None and len(star):
        quat = np.full((len(t_meas), 4), np.nan)
        iq = np.searchsorted(t_meas, star.t_ns)
        quat[iq] = star.cols("q_BI_x", "q_BI_y", "q_BI_z", "q_BI_w")
        is_q[iq] = True
        both = is_q & np.isfinite(euler).any(axis=1)
        if both.any():
            if counts is not None:
                counts["star_and_angles"] = counts.get("star_and_angles", 0) + int(both.sum())
            else:
                notes.append(STAR_AND_ANGLES.format(n=int(both.sum())))
        euler[is_q] = np.nan
    if nav is not None and len(nav):
        c_li, ok = lvlh_at(nav, t_meas)
        init = rot.lvlh_dcm(
            nav.cols("r_x_m", "r_y_m", "r_z_m")[0], nav.cols("v_x_m_s", "v_y_m_s", "v_z_m_s")[0]
        )
    elif quat is not None:
        # star tracker only, no orbit: nothing is relative to LVLH; L is taken as ECI
        c_li, ok = (
            np.broadcast_to(np.eye(3), (len(t_meas), 3, 3)).copy(),
            np.ones(len(t_meas), bool),
        )
        init = np.eye(3)
        notes.append("no navigation: the star tracker's ECI frame stands in for LVLH in the views")
    else:
        raise InputError(
            f"channel {schema.NAVIGATION.topic} has no samples; replay needs navigation"
        )
    if init_C_LI is not None:
        init = np.asarray(init_C_LI, dtype=np.float64)
    # quaternion samples need no navigation; Euler samples outside its span cannot be used
    keep = ok | is_q
    if not keep.all():
        if counts is not None:
            counts["outside_nav"] = counts.get("outside_nav", 0) + int((~keep).sum())
        else:
            notes.append(OUTSIDE_NAV.format(n=int((~keep).sum())))
    return FilterInputs(
        gyro_t_ns=gyro.t_ns,
        gyro_dtheta_B_rad=gyro.cols("dtheta_x_rad", "dtheta_y_rad", "dtheta_z_rad"),
        meas_t_ns=t_meas[keep],
        meas_euler_BL_rad=euler[keep],
        meas_C_LI=c_li[keep],
        init_C_LI=init,
        meas_q_BI=None if quat is None else quat[keep],
    )


def filter_settings(
    data: Any,
    path: Path,
    inputs: FilterInputs,
    *,
    t_update_s: float | None = None,
    overrides: Mapping[str, Any] | None = None,
    notes: list[str] | None = None,
    span_s: float | None = None,
) -> FilterConfig:
    """The filter settings of a replay: the recording's, with the user's overrides, checked
    against the data (the T_up grid rule on the data's sensor period, a T_up no longer than
    the record, the gyro period of the data).

    ``data`` is the reader's RecordingData or RecordingStream (``filter_config``,
    ``scenario_toml``); ``inputs`` the filters' inputs of the whole record or of its first
    block (the periods); ``span_s`` the attitude-sensor record's length when it is known
    beyond ``inputs``.
    """
    notes = notes if notes is not None else []
    cfg = getattr(data, "filter_config", None)
    if cfg is None and data.scenario_toml:
        cfg = filter_config(scenario_from_toml(data.scenario_toml, f"{path} (scenario metadata)"))
    if cfg is None:
        raise InputError(
            f"{path}: no filter settings (metadata record 'toolkit.filter' or a scenario); "
            "import the data with `toolkit import --mapping ...` so the recording carries them"
        )
    over = dict(overrides or {})
    if t_update_s is not None:
        t_up = float(t_update_s)
        if not (math.isfinite(t_up) and t_up > 0):
            raise ConfigError(f"--t-update must be a positive number of seconds, got {t_update_s}")
        if span_s is None:
            span_s = (
                float(inputs.meas_t_ns[-1] - inputs.meas_t_ns[0]) * 1e-9
                if len(inputs.meas_t_ns)
                else 0.0
            )
        if t_up > span_s:
            raise ConfigError(
                f"--t-update {t_up:g}: longer than the attitude-sensor record in {path} "
                f"({span_s:g} s), so no correction would ever be made"
            )
        over["t_update_s"] = t_up
    if len(inputs.gyro_t_ns) > 1:
        dt = float(np.median(np.diff(inputs.gyro_t_ns))) * 1e-9
        if abs(dt - cfg.t_gyro_s) > 1e-6 * cfg.t_gyro_s + 1e-9:
            notes.append(
                f"gyro period in the data is {dt:g} s, the recorded filter settings say "
                f"{cfg.t_gyro_s:g} s: the data's period is used"
            )
            over.setdefault("t_gyro_s", dt)
    try:
        if over:
            cfg = dataclasses.replace(cfg, **over)
        if len(inputs.meas_t_ns) > 1 and t_update_s is not None:
            cfg.on_sensor_grid(float(np.median(np.diff(inputs.meas_t_ns))) * 1e-9)
    except TypeError as exc:
        raise ConfigError(f"filter settings: {exc}") from None
    except ConfigError as exc:
        flag = f"--t-update {t_update_s:g}: " if t_update_s is not None else ""
        raise ConfigError(f"{flag}{path}: {str(exc).removeprefix('filter settings: ')}") from None
    return cfg
