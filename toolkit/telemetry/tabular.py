"""CSV and Parquet tables -> toolkit recording channels, driven by a mapping file.

The mapping's keys are documented in :mod:`toolkit.telemetry.import_mapping`. The table
is read with polars; only the mapped columns are used. Problems are reported:

- a missing or non-numeric column, a NaN or decreasing time: :class:`InputError`
  naming the file and the column (and listing the table's columns);
- repeated time stamps: the later rows are dropped (reported; exit code 3);
- NaN gyro rows: dropped, and the increments they touch are left out, so the
  gyro channel has a gap that the filters bridge (reported; exit code 3);
- gyro samples at or beyond ``[gyro].range_rad_s``: saturated, dropped the same
  way and counted (reported; not damage: the sensor, not the file, lost them);
- NaN reference rows (e.g. cameras lost the markers): no attitude-sensor sample
  and no truth there (reported; not damage).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl

from toolkit import DEG
from toolkit.errors import ConfigError, InputError
from toolkit.rotations import dcm_to_quat, euler321_to_dcm, mrp_to_quat, quat_conjugate
from toolkit.telemetry.alignment import delay_rates, gyro_reference_lag, reference_noise
from toolkit.telemetry.import_channels import (
    I64,
    MD_GYRO_RANGE,
    ImportResult,
    Streams,
    base_metadata,
    build_channels,
    gyro_increments,
    saturated_increments,
)
from toolkit.telemetry.import_mapping import ImportMapping, TimeMap
from toolkit.telemetry.timescales import gps_minus_utc_s, gps_to_unix_ns, parse_utc

_TIME_SCALE_NS = {"s": 1e9, "ms": 1e6, "us": 1e3, "ns": 1.0}


def read_table(path: Path, fmt: str) -> pl.DataFrame:
    """The whole table (Parquet or CSV) as a polars DataFrame; unreadable -> InputError."""
    try:
        if fmt == "parquet":
            return pl.read_parquet(path)
        return pl.read_csv(path, infer_schema_length=10_000, null_values=["", "NaN", "nan", "NA"])
    except Exception as exc:  # polars raises several error types for damaged files
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"{path}: cannot read the {fmt} table ({msg})") from None


def _columns(df: pl.DataFrame, names: tuple[str, ...], path: Path, key: str) -> np.ndarray:
    """Float64 (N, len(names)) of the named columns; nulls become NaN."""
    missing = [n for n in names if n not in df.columns]
    if missing:
        raise InputError(
            f"{path}: column '{missing[0]}' (mapping {key}) is not in the table; "
            f"columns are: {', '.join(df.columns)}"
        )
    out = np.empty((df.height, len(names)))
    for j, n in enumerate(names):
        s = df.get_column(n)
        if not (s.dtype.is_numeric() or s.dtype == pl.Boolean):
            raise InputError(
                f"{path}: column '{n}' (mapping {key}) holds {s.dtype}, not numbers; "
                "fix the column or the mapping"
            )
        out[:, j] = s.cast(pl.Float64).fill_null(float("nan")).to_numpy()
    return out


def _time(df: pl.DataFrame, tm: TimeMap, path: Path) -> tuple[np.ndarray, I64, int | None, str]:
    """(time column as float, int64 ns after the first row, UTC epoch of the first row or None, note)."""
    tcol = _columns(df, (tm.column,), path, "[time].column")[:, 0]
    bad = np.flatnonzero(~np.isfinite(tcol))
    if bad.size:
        raise InputError(
            f"{path}: time column '{tm.column}' is empty or NaN at row {bad[0]} "
            f"({bad.size} rows); fix or remove those rows"
        )
    scale = _TIME_SCALE_NS[tm.unit]
    if tm.unit == "ns" and df.get_column(tm.column).dtype.is_integer():
        raw = df.get_column(tm.column).cast(pl.Int64).to_numpy()
        first_ns = int(raw[0])
        t_ns = raw - raw[0]  # exact integer arithmetic for integer nanoseconds
    else:
        first_ns = int(round(float(tcol[0]) * scale))
        t_ns = np.round((tcol - tcol[0]) * scale).astype(np.int64)
    note = ""
    if tm.scale == "unix":
        epoch = first_ns
    elif tm.scale == "gps":
        epoch = int(gps_to_unix_ns(first_ns))
        leaps = gps_minus_utc_s(np.array([first_ns, first_ns + int(t_ns.max())]))
        note = f"GPS time, GPS - UTC = {int(leaps[0])} s at the start"
        if leaps[1] != leaps[0]:
            note += (
                f"; a leap second falls inside the data (GPS - UTC {int(leaps[0])} -> "
                f"{int(leaps[1])} s): sample times stay continuous (elapsed GPS time), so UTC "
                "after the leap is log time minus 1 s"
            )
    elif tm.epoch_utc:
        epoch = parse_utc(tm.epoch_utc) + first_ns
    else:
        epoch = None
    return tcol, t_ns, epoch, note


def _scaled(
    df: pl.DataFrame, names: tuple[str, ...], idx: np.ndarray, path: Path, key: str, scale: float
) -> np.ndarray:
    return _columns(df, names, path, key)[idx] * scale


def convert_table(
    path: Path, mapping: ImportMapping, *, fmt: str, rng: np.random.Generator, seed: int
) -> ImportResult:
    """Convert one table with its mapping (pure: nothing is written)."""
    tm = mapping.require("time")
    gm = mapping.require("gyro")
    att = mapping.attitude_sensor
    df = read_table(path, fmt)
    rows_in = df.height
    report: list[str] = []
    damaged = False
    if rows_in < 2:
        raise InputError(f"{path}: the table has {rows_in} rows; at least two are needed")

    # --- time: int64 ns relative to the first row, and the first row's UTC time
    tcol, t_ns, epoch_ns, time_note = _time(df, tm, path)
    d = np.diff(t_ns)
    dec = np.flatnonzero(d < 0)
    if dec.size:
        i = int(dec[0]) + 1
        raise InputError(
            f"{path}: time column '{tm.column}' decreases at row {i} ({float(tcol[i]):.9g} after "
            f"{float(tcol[i - 1]):.9g}; {dec.size} places); sort the table by time"
        )
    keep = np.concatenate([[True], d > 0])
    if not keep.all():
        n = int((~keep).sum())
        report.append(f"time: {n} rows repeat the previous time stamp; dropped (later row)")
        damaged = True
    idx = np.flatnonzero(keep)
    t_ns = t_ns[idx]
    if time_note:
        report.append(f"time: {time_note}")

    # --- gyro
    g = _columns(df, gm.columns, path, "[gyro].columns")[idx]
    g = g * (DEG if gm.unit in ("deg/s", "deg") else 1.0)
    rng_desc = (
        f"range +-{gm.range_rad_s:g} rad/s per axis" if gm.range_rad_s > 0 else "no range given"
    )
    if gm.time_offset_s and not gm.unit.endswith("/s"):
        raise ConfigError(
            f"{mapping.where}: [gyro].time_offset_s needs rates ([gyro].unit rad/s or deg/s): "
            "increments cannot be moved in time"
        )
    if gm.unit.endswith("/s"):
        if gm.time_offset_s:
            g = delay_rates(t_ns, g, gm.time_offset_s)
        gyro_t, inc, n_nan, n_sat = gyro_increments(t_ns, g, gm.integration, gm.range_rad_s)
        if len(gyro_t) < 2:
            raise InputError(f"{path}: fewer than two valid gyro rows in {', '.join(gm.columns)}")
        rule = (
            "trapezoid rule (w_{k-1} + w_k)/2 dt"
            if gm.integration == "trapezoid"
            else "rectangle rule w_k dt"
        )
        gyro_desc = f"rates ({gm.unit}) integrated to angle increments with the {rule}"
        if gm.time_offset_s:
            gyro_desc += f", delayed {1e3 * gm.time_offset_s:g} ms back to the time column"
    else:
        finite = np.all(np.isfinite(g), axis=1)
        sat = np.zeros(len(g), dtype=bool)
        sat[finite] = saturated_increments(t_ns[finite], g[finite], gm.range_rad_s)
        ok = finite & ~sat
        n_nan, n_sat = int((~finite).sum()), int(sat.sum())
        gyro_t, inc = t_ns[ok], g[ok]
        gyro_desc = f"angle increments ({gm.unit}) as given"
    if n_nan:
        first = int(idx[np.flatnonzero(~np.all(np.isfinite(g), axis=1))[0]])
        report.append(
            f"gyro: {n_nan} rows with NaN (first at row {first}) dropped; the increments they "
            "touch are left out (a gap the filters bridge, their sigma growing)"
        )
        damaged = True
    if n_sat:
        report.append(
            f"gyro: {n_sat} samples at or beyond the range ({rng_desc}) are saturated: dropped, "
            "the increments they touch are left out (a gap the filters bridge)"
        )
    report.append(f"gyro: {gyro_desc}; {rng_desc}")

    # --- navigation (ECI)
    nav_t = nav_r = nav_v = None
    nav_src = ""
    nm = mapping.navigation
    if nm is not None and nm.position_columns:
        r = _scaled(
            df,
            nm.position_columns,
            idx,
            path,
            "[navigation].position_columns",
            1e3 if nm.position_unit == "km" else 1.0,
        )
        v = _scaled(
            df,
            nm.velocity_columns,
            idx,
            path,
            "[navigation].velocity_columns",
            1e3 if nm.velocity_unit == "km/s" else 1.0,
        )
        ok = np.all(np.isfinite(r), axis=1) & np.all(np.isfinite(v), axis=1)
        nav_t, nav_r, nav_v = t_ns[ok], r[ok], v[ok]
        nav_src = (
            f"columns {', '.join(nm.position_columns)} ({nm.position_unit}) and "
            f"{', '.join(nm.velocity_columns)} ({nm.velocity_unit}), ECI"
        )

    # --- reference attitude, the body relative to [reference].frame (scalar-last)
    ref_q = None
    ref = mapping.reference
    rate = bias = None
    if ref is not None:
        if ref.quaternion_columns:
            q = _columns(df, ref.quaternion_columns, path, "[reference].quaternion_columns")[idx]
            if ref.quaternion_order == "wxyz":
                q = np.roll(q, -1, axis=1)  # wxyz -> xyzw
        elif ref.mrp_columns:
            p = _columns(df, ref.mrp_columns, path, "[reference].mrp_columns")[idx]
            q = mrp_to_quat(p)  # NaN rows stay NaN
        else:
            e = _columns(df, ref.euler_columns, path, "[reference].euler_columns")[idx]
            e = e * (DEG if ref.euler_unit == "deg" else 1.0)
            ok = np.all(np.isfinite(e), axis=1)
            q = np.full((len(e), 4), np.nan)
            # C_BR from the 3-2-1 angles; its quaternion is the body relative to the frame
            q[ok] = dcm_to_quat(euler321_to_dcm(e[ok]))
        if ref.quaternion_frame == "reference_rel_body" and not ref.euler_columns:
            q = quat_conjugate(q)
        ref_q = q
        if gm.unit.endswith("/s") and ref.frame != "lvlh":
            # the clocks of the gyro and the reference, measured (reported, not applied)
            lag = gyro_reference_lag(t_ns, g, ref_q)
            noise = reference_noise(t_ns, g, ref_q)
            if noise is not None:
                report.append(
                    "reference: its own noise at rest (consecutive samples, less the gyro): "
                    + "/".join(f"{x / DEG:.3g}" for x in noise)
                    + " deg roll/pitch/yaw ([truth].sigma_deg states what the scores use)"
                )
            if lag is not None and abs(lag) >= 0.0005:
                report.append(
                    f"gyro vs reference: the gyro rates lag the reference's rotation by "
                    f"{1e3 * lag:.1f} ms (after [gyro].time_offset_s = {gm.time_offset_s:g}); "
                    f"at 1 rad/s that is {lag * 1e3:.1f} mrad of attitude error: set "
                    f"[gyro].time_offset_s = {gm.time_offset_s + lag:.4f} to align them"
                )
        tr = mapping.truth
        if tr.rate_columns:
            rate = _scaled(
                df,
                tr.rate_columns,
                idx,
                path,
                "[truth].rate_columns",
                DEG if tr.rate_unit == "deg/s" else 1.0,
            )
        if tr.gyro_bias_columns:
            bscale = {"rad/s": 1.0, "deg/s": DEG, "deg/h": DEG / 3600.0}[tr.gyro_bias_unit]
            bias = _scaled(df, tr.gyro_bias_columns, idx, path, "[truth].gyro_bias_columns", bscale)

    # --- measured attitude data
    s_t = s_v = None
    if att.source == "columns":
        if att.kind == "quaternion":
            qs = _columns(df, att.quaternion_columns, path, "[attitude_sensor].quaternion_columns")[
                idx
            ]
            if att.quaternion_order == "wxyz":
                qs = np.roll(qs, -1, axis=1)  # wxyz -> xyzw
            ok = np.all(np.isfinite(qs), axis=1)
            s_t, s_v = t_ns[ok], qs[ok]
        else:
            names = tuple(c for c in att.columns if c)
            e = _columns(df, names, path, "[attitude_sensor].columns")[idx]
            if len(names) == 2:
                e = np.column_stack([e, np.full(len(e), np.nan)])
            e = e * (DEG if att.unit == "deg" else 1.0)
            ok = np.any(np.isfinite(e), axis=1)
            s_t, s_v = t_ns[ok], e[ok]

    md = base_metadata(path, fmt, mapping, seed)
    md["import.gyro"] = gyro_desc
    if gm.range_rad_s > 0:
        md[MD_GYRO_RANGE] = repr(gm.range_rad_s)
    if n_sat:
        md["import.gyro_saturated_samples"] = str(n_sat)
    streams = Streams(
        gyro_t_ns=gyro_t,
        gyro_dtheta_B=inc,
        ref_t_ns=t_ns,
        ref_q=ref_q,
        ref_frame=ref.frame if ref is not None else "fixed",
        truth_rate_B=rate,
        truth_bias_B=bias,
        sensor_t_ns=s_t,
        sensor_values=s_v,
        sensor_kind=att.kind,
        sensor_frame=att.sensor_frame,
        nav_t_ns=nav_t,
        nav_r_m=nav_r,
        nav_v_m_s=nav_v,
        nav_source=nav_src,
        epoch_ns=epoch_ns,
    )
    channels, fc, pose_t, pose_q = build_channels(
        streams, mapping=mapping, rng=rng, metadata=md, report=report
    )
    if report:
        md["import.report"] = "; ".join(report)
    return ImportResult(
        channels=channels,
        filter_config=fc,
        metadata=md,
        rows_in=rows_in,
        report=report,
        damaged=damaged,
        epoch_ns=epoch_ns,
        pose_t_ns=pose_t,
        pose_q_BL=pose_q,
    )
