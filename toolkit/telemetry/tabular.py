"""CSV and Parquet tables -> toolkit recording channels, driven by a mapping file.

The mapping's keys are documented in :mod:`toolkit.telemetry.import_mapping`. The table
is read with polars; only the mapped columns are used. Problems are reported:

- a missing or non-numeric column, a NaN or decreasing time: :class:`InputError`
  naming the file and the column (and listing the table's columns);
- repeated time stamps: the later rows are dropped (reported; exit code 3);
- NaN gyro rows: dropped; rate samples on both sides of the gap are integrated
  over the whole gap, increments are lost (reported; exit code 3);
- NaN reference rows (e.g. cameras lost the markers): no attitude-sensor sample
  and no truth there (reported; not damage).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl

from toolkit import DEG
from toolkit.errors import InputError
from toolkit.rotations import dcm_to_quat, euler321_to_dcm, quat_conjugate
from toolkit.telemetry.import_channels import (
    ImportResult,
    base_metadata,
    build_channels,
    rates_to_increments,
)
from toolkit.telemetry.import_mapping import ImportMapping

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

    # --- time: int64 ns relative to the first row
    tcol = _columns(df, (tm.column,), path, "[time].column")[:, 0]
    bad = np.flatnonzero(~np.isfinite(tcol))
    if bad.size:
        raise InputError(
            f"{path}: time column '{tm.column}' is empty or NaN at row {bad[0]} "
            f"({bad.size} rows); fix or remove those rows"
        )
    if tm.unit == "ns" and df.get_column(tm.column).dtype.is_integer():
        raw = df.get_column(tm.column).cast(pl.Int64).to_numpy()
        t_ns = raw - raw[0]  # exact integer arithmetic for integer nanoseconds
    else:
        t_ns = np.round((tcol - tcol[0]) * _TIME_SCALE_NS[tm.unit]).astype(np.int64)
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

    # --- gyro
    g = _columns(df, gm.columns, path, "[gyro].columns")[idx]
    scale = DEG if gm.unit in ("deg/s", "deg") else 1.0
    g = g * scale
    gok = np.all(np.isfinite(g), axis=1)
    if not gok.all():
        n = int((~gok).sum())
        first = int(idx[np.flatnonzero(~gok)[0]])
        what = (
            "rates integrated across the gaps"
            if gm.unit.endswith("/s")
            else "their increments are lost"
        )
        report.append(f"gyro: {n} rows with NaN (first at row {first}) dropped; {what}")
        damaged = True
    if gm.unit.endswith("/s"):
        if gok.sum() < 2:
            raise InputError(f"{path}: fewer than two valid gyro rows in {', '.join(gm.columns)}")
        gyro_t, inc = rates_to_increments(t_ns[gok], g[gok], gm.integration)
        rule = (
            "trapezoid rule (w_{k-1} + w_k)/2 dt"
            if gm.integration == "trapezoid"
            else "rectangle rule w_k dt"
        )
        gyro_desc = f"rates ({gm.unit}) integrated to angle increments with the {rule}"
    else:
        gyro_t, inc = t_ns[gok], g[gok]
        gyro_desc = f"angle increments ({gm.unit}) as given"
    report.append(f"gyro: {gyro_desc}")

    # --- reference attitude (q_BI, scalar-last; I = the table's fixed reference frame)
    ref_q = None
    ref = mapping.reference
    if ref is not None:
        if ref.quaternion_columns:
            q = _columns(df, ref.quaternion_columns, path, "[reference].quaternion_columns")[idx]
            if ref.quaternion_order == "wxyz":
                q = np.roll(q, -1, axis=1)  # wxyz -> xyzw
            if ref.quaternion_frame == "reference_rel_body":
                q = quat_conjugate(q)
            ref_q = q
        else:
            e = _columns(df, ref.euler_columns, path, "[reference].euler_columns")[idx]
            e = e * (DEG if ref.euler_unit == "deg" else 1.0)
            ok = np.all(np.isfinite(e), axis=1)
            ref_q = np.full((len(e), 4), np.nan)
            # C_BI = C_BL (L = I) from the 3-2-1 angles; its quaternion is q_BI
            ref_q[ok] = dcm_to_quat(euler321_to_dcm(e[ok]))

    s_t = s_e = None
    if att.source == "columns":
        names = tuple(c for c in att.columns if c)
        e = _columns(df, names, path, "[attitude_sensor].columns")[idx]
        if len(names) == 2:
            e = np.column_stack([e, np.full(len(e), np.nan)])
        e = e * (DEG if att.unit == "deg" else 1.0)
        ok = np.any(np.isfinite(e), axis=1)
        s_t, s_e = t_ns[ok], e[ok]

    md = base_metadata(path, fmt, mapping, seed)
    md["import.gyro"] = gyro_desc
    channels, fc = build_channels(
        gyro_t_ns=gyro_t,
        gyro_dtheta_B=inc,
        ref_t_ns=t_ns,
        ref_q_BI=ref_q,
        sensor_t_ns=s_t,
        sensor_euler=s_e,
        mapping=mapping,
        rng=rng,
        metadata=md,
        report=report,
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
    )
