"""Replay: recording -> the filters on the same sensors -> errors, consistency -> .rrd, Parquet, summary.

The filters see only the sensor and navigation channels; truth, when the recording has
it, is used only to score them. Each stage is one call into the module that owns it:
read (telemetry.reader), inputs and settings (inputs), filters (estimators.filters),
evaluation and statistics (analysis), summary (analysis.summary), outputs (views, viz).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import polars as pl

from toolkit import atomic
from toolkit.analysis.evaluation import FilterEvaluation, evaluate_filter
from toolkit.analysis.summarize import summarize
from toolkit.analysis.summary import ReplaySummary
from toolkit.analysis.tables import filter_table
from toolkit.config import FilterConfig
from toolkit.errors import EXIT_DAMAGED, EXIT_INCONSISTENT, EXIT_OK, ConfigError
from toolkit.estimators.filters import DEFAULT_FILTERS, FILTERS, run_filters
from toolkit.estimators.types import FilterInputs, FilterOutput
from toolkit.inputs import filter_inputs_from_channels, filter_settings, replay_channels
from toolkit.report import print_summary


@dataclass(frozen=True, slots=True, kw_only=True)
class ReplayOptions:
    filters: tuple[str, ...] = DEFAULT_FILTERS
    t_update_s: float | None = None
    rrd_path: Path | None = None
    parquet_path: Path | None = None
    summary_json_path: Path | None = None
    progress: bool = False
    filter_overrides: Mapping[str, Any] = field(default_factory=dict)


@dataclass(slots=True, kw_only=True)
class ReplayResult:
    path: Path
    summary: ReplaySummary
    outputs: dict[str, FilterOutput]
    evaluations: dict[str, FilterEvaluation]
    inputs: FilterInputs
    filter_config: FilterConfig
    tables: dict[str, pl.DataFrame]
    exit_code: int
    rrd_path: Path | None = None


def replay_recording(path: Path, opts: ReplayOptions | None = None) -> ReplayResult:
    """Replay ``path`` through the requested filters; write the .rrd/Parquet/JSON asked for."""
    from toolkit.telemetry.reader import read_recording, require_channels

    opts = opts or ReplayOptions()
    path = Path(path)
    check_request(path, opts)
    data = read_recording(path)
    require_channels(data, replay_channels(data.channels))
    notes: list[str] = []
    inputs = filter_inputs_from_channels(data.channels, notes=notes)
    cfg = filter_settings(
        data,
        path,
        inputs,
        t_update_s=opts.t_update_s,
        overrides=opts.filter_overrides,
        notes=notes,
    )
    outputs = run_filters(inputs, cfg, opts.filters)
    evals = {n: evaluate_filter(o, data.channels, inputs) for n, o in outputs.items()}
    summary = summarize(path, data, inputs, cfg, outputs, evals, notes)
    result = ReplayResult(
        path=path,
        summary=summary,
        outputs=outputs,
        evaluations=evals,
        inputs=inputs,
        filter_config=cfg,
        tables={n: filter_table(n, evals[n], outputs[n], inputs, data.epoch_ns) for n in outputs},
        exit_code=exit_code(summary, data),
    )
    write_outputs(result, data, opts)
    return result


def exit_code(summary: ReplaySummary, data: Any) -> int:
    """4 when the filters could not follow the data (the outputs are still written: they show
    why), else 3 when the input was damaged, else 0."""
    if not summary.consistency.get("ok", True):
        return EXIT_INCONSISTENT
    return EXIT_DAMAGED if data.report.damaged else EXIT_OK


def check_request(path: Path, opts: ReplayOptions) -> None:
    """Refuse unusable flags and output paths before any work: never the input, never a
    directory. Missing parent directories are created when the outputs are written."""
    if not opts.filters:
        raise ConfigError(
            f"--filters: no filter named; choose from {', '.join(FILTERS)} (e.g. --filters sskf,ekf)"
        )
    for n in opts.filters:
        if n not in FILTERS:
            raise ConfigError(f"--filters: unknown filter '{n}'; choose from {', '.join(FILTERS)}")
    src = path.resolve()
    for flag, out in (
        ("-o", opts.rrd_path),
        ("--parquet", opts.parquet_path),
        ("--summary-json", opts.summary_json_path),
    ):
        if out is None:
            continue
        out = Path(out)
        if out.resolve() == src:
            raise ConfigError(
                f"{flag} {out}: that is the input recording; choose another output name"
            )
        if out.is_dir():
            raise ConfigError(f"{flag} {out}: is a directory; give a file name")
        parent = next((p for p in out.resolve().parents if p.exists()), None)
        if parent is not None and not parent.is_dir():
            raise ConfigError(
                f"{flag} {out}: {parent} is a file, not a directory; choose another path"
            )


def write_outputs(result: ReplayResult, data: Any, opts: ReplayOptions) -> None:
    """The Parquet table, the summary JSON and the .rrd the options ask for."""
    if opts.parquet_path is not None:
        df = pl.concat(list(result.tables.values()), how="diagonal")
        with atomic.atomic_path(Path(opts.parquet_path)) as tmp:
            df.write_parquet(tmp)
    if opts.summary_json_path is not None:
        atomic.write_text(Path(opts.summary_json_path), result.summary.to_json())
    if opts.rrd_path is not None:
        from toolkit.views import build_products
        from toolkit.viz.rerun_log import write_replay_rrd

        write_replay_rrd(Path(opts.rrd_path), build_products(result, data))
        result.rrd_path = Path(opts.rrd_path)


__all__ = [
    "ReplayOptions",
    "ReplayResult",
    "check_request",
    "print_summary",
    "replay_recording",
]
