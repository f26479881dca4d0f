"""Import of foreign telemetry into a toolkit recording (``toolkit import``): dispatch and output.

Dispatch on content (:func:`detect_format`): an MCAP file with ROS 2 schemas goes
to :mod:`toolkit.telemetry.ros2`, a CSV or Parquet table to
:mod:`toolkit.telemetry.tabular` (a mapping file is required). The mapping file
and its keys: :mod:`.import_mapping`; the conversion to the recording contract:
:mod:`.import_channels`. This module writes the result and prints the summary.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from toolkit import DEG
from toolkit.errors import ConfigError, InputError
from toolkit.telemetry.import_channels import (
    ImportResult,
    build_channels,
    decimate,
    fd_body_rate,
    rates_to_increments,
)
from toolkit.telemetry.import_mapping import BUILTIN_MAPPINGS, load_mapping, parse_mapping
from toolkit.telemetry.ros2 import convert_ros2, mcap_schema_encodings
from toolkit.telemetry.tabular import convert_table
from toolkit.telemetry.writer import write_recording

MCAP_MAGIC = b"\x89MCAP0\r\n"
PARQUET_MAGIC = b"PAR1"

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
    return write_recording(
        output,
        res.channels,
        filter_config=res.filter_config,
        metadata=res.metadata,
        pose_t_ns=res.pose_t_ns,
        pose_q_BL=res.pose_q_BL,
        # the source's UTC epoch (ns since 1970) of t = 0; 0 when the source has none
        epoch_ns=res.epoch_ns if res.epoch_ns is not None else 0,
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
