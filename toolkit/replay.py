"""Replay: recording -> the filters on the same sensors -> errors, consistency -> .rrd, Parquet, summary.

The filters see only the sensor and navigation channels; truth, when the recording has
it, is used only to score them. Each stage is one call into the module that owns it:
read block by block (telemetry.reader), settings (inputs), filters, evaluation and the
tables (pipeline, estimators, analysis), summary (analysis.summarize), outputs (views,
viz). Memory is bounded by the block, whatever the recording's length.
"""

from __future__ import annotations

import contextlib
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import polars as pl

from toolkit import atomic
from toolkit.analysis.evaluation import FilterEvaluation
from toolkit.analysis.summarize import summarize
from toolkit.analysis.summary import ReplaySummary
from toolkit.config import FilterConfig
from toolkit.errors import EXIT_DAMAGED, EXIT_INCONSISTENT, EXIT_OK, ConfigError
from toolkit.estimators.filters import DEFAULT_FILTERS, FILTERS
from toolkit.estimators.types import FilterInputs, FilterOutput
from toolkit.inputs import (
    count_notes,
    filter_inputs_from_channels,
    filter_settings,
    replay_channels,
)
from toolkit.pipeline import BlockReplay, open_for_replay, progress_bar
from toolkit.report import print_summary


@dataclass(frozen=True, slots=True, kw_only=True)
class ReplayOptions:
    """What a replay runs and writes.

    keep_arrays: keep the filters' outputs, the evaluations, the inputs and the tables in
    the result (memory grows with the record; the CLI does not keep them); block_s: the
    recording is read and filtered this many seconds at a time (memory is bounded by it).
    """

    filters: tuple[str, ...] = DEFAULT_FILTERS
    t_update_s: float | None = None
    rrd_path: Path | None = None
    parquet_path: Path | None = None
    summary_json_path: Path | None = None
    progress: bool = False
    filter_overrides: Mapping[str, Any] = field(default_factory=dict)
    keep_arrays: bool = True
    block_s: float = 3600.0
    rrd_budget_mb: float | None = None
    rrd_window_s: tuple[float, float] | None = None
    estimates_mcap_path: Path | None = None


@dataclass(slots=True, kw_only=True)
class ReplayResult:
    """A replay: its summary and exit code; the arrays when ``keep_arrays`` asked for them."""

    path: Path
    summary: ReplaySummary
    filter_config: FilterConfig
    exit_code: int
    outputs: dict[str, FilterOutput] = field(default_factory=dict)
    evaluations: dict[str, FilterEvaluation] = field(default_factory=dict)
    inputs: FilterInputs | None = None
    tables: dict[str, pl.DataFrame] = field(default_factory=dict)
    rrd_path: Path | None = None


def replay_recording(path: Path, opts: ReplayOptions | None = None) -> ReplayResult:
    """Replay ``path`` through the requested filters, block by block (toolkit.pipeline);
    write the .rrd/Parquet/JSON asked for."""
    opts = opts or ReplayOptions()
    path = Path(path)
    check_request(path, opts)
    rec = open_for_replay(path)
    with contextlib.closing(rec):  # unmaps the file also when a check refuses it
        blocks = rec.blocks(opts.block_s)
        require_channels(rec)  # on the blocks read ahead
        notes: list[str] = []
        cfg = filter_settings(
            rec,
            path,
            filter_inputs_from_channels(rec.head_channels(), notes=[]),
            t_update_s=opts.t_update_s,
            overrides=opts.filter_overrides,
            notes=notes,
            span_s=rec.sensor_span_s(),
        )
        with tempfile.TemporaryDirectory(prefix="toolkit-replay-") as work:
            run = BlockReplay(
                opts.filters,
                cfg,
                has_truth=rec.has_truth(),
                reference_sigma_rad=reference_sigma(rec),
                epoch_ns=rec.epoch_ns,
                expected_eval=rec.expected_eval_rows(),
                keep=opts.keep_arrays,
                workdir=Path(work),
                truth_parts=opts.estimates_mcap_path is not None,
            )
            with progress_bar(opts.progress, rec, path) as advance:
                for block in blocks:
                    run.push(block)
                    advance(block)
            run.finish()
            notes += count_notes(run.counts)
            summary = summarize(path, rec, cfg, run, notes, run.ref_sigma)
            result = ReplayResult(
                path=path, summary=summary, filter_config=cfg, exit_code=exit_code(summary, rec)
            )
            if opts.keep_arrays:
                result.outputs = run.kept_outputs()
                result.inputs = run.kept_inputs()
                result.evaluations = {n: e for n, e in run.full_evaluations().items()}
                result.tables = run.kept_tables()
            write_outputs(result, rec, run, opts)
        return result


def reference_sigma(data: Any) -> Any:
    """The truth's own 1 sigma per body axis (rad) a recording states, else None (perfect)."""
    import numpy as np

    from toolkit import DEG

    user = data.metadata.get("toolkit.user", {}) if isinstance(data.metadata, dict) else {}
    text = user.get("import.truth_sigma_deg")
    if not text:
        return None
    try:
        v = np.array([float(x) for x in str(text).split(",")])
    except ValueError:
        return None
    return v * DEG if v.shape == (3,) and np.all(v >= 0) and np.any(v > 0) else None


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
    for flag, out, stdout_ok in (
        ("-o", opts.rrd_path, False),
        ("--parquet", opts.parquet_path, False),
        ("--summary-json", opts.summary_json_path, True),
        ("--estimates-mcap", opts.estimates_mcap_path, False),
    ):
        if out is None:
            continue
        # refuses a directory, a device, a FIFO, a parent that is a file: before any work
        target = atomic.check_output(out, flag=flag, allow_stdout=stdout_ok)
        if not atomic.is_stdout(out) and target.resolve() == src:
            raise ConfigError(
                f"{flag} {out}: that is the input recording; choose another output name"
            )


def write_outputs(result: ReplayResult, rec: Any, run: BlockReplay, opts: ReplayOptions) -> None:
    """The Parquet table, the summary JSON, the .rrd and the estimates MCAP the options ask
    for: one output set, renamed together when all are complete (a kill leaves none of
    them, or all)."""
    with atomic.output_set():
        if opts.parquet_path is not None:
            with atomic.atomic_path(Path(opts.parquet_path), flag="--parquet") as tmp:
                run.table().sink_parquet(tmp)
        if opts.summary_json_path is not None:
            atomic.write_text(
                opts.summary_json_path,
                result.summary.to_json(),
                flag="--summary-json",
                allow_stdout=True,
            )
        if opts.rrd_path is not None:
            from toolkit.views import build_products
            from toolkit.viz.decimation import DEFAULT_BUDGET_BYTES
            from toolkit.viz.rerun_log import write_replay_rrd

            view_result, view_data = run.for_views(result, rec, opts.rrd_window_s)
            budget = (
                DEFAULT_BUDGET_BYTES
                if opts.rrd_budget_mb is None
                else round(float(opts.rrd_budget_mb) * 1e6)
            )
            write_replay_rrd(
                Path(opts.rrd_path),
                build_products(view_result, view_data),
                budget_bytes=budget,
                window_s=opts.rrd_window_s,
            )
            result.rrd_path = Path(opts.rrd_path)
        if opts.estimates_mcap_path is not None:
            from toolkit.telemetry.estimates import write_estimates_mcap

            write_estimates_mcap(
                Path(opts.estimates_mcap_path),
                result.path,
                {n: r.eval_parts for n, r in run.runs.items()},
                run.truth_parts,
                epoch_ns=rec.epoch_ns,
                has_truth=run.has_truth,
                filter_config=result.filter_config,
            )


def require_channels(rec: Any) -> None:
    """The channels a replay needs, from what the recording lists (one clear line otherwise)."""
    from toolkit.telemetry.reader import require_channels as need

    later = rec.later_topics()
    topics = [t for t in replay_channels(rec.listed_channels()) if t not in later]
    need(rec.head_data(), topics)


__all__ = [
    "ReplayOptions",
    "ReplayResult",
    "check_request",
    "print_summary",
    "replay_recording",
]
