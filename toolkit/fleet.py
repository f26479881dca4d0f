"""Replay many recordings (a fleet, an archive): one summary table, one .rrd per recording.

``toolkit replay DIR|GLOB|FILE ...`` expands its arguments (a directory gives its ``*.mcap``,
a pattern its matches, in sorted order), replays each recording independently in a local
process pool (or on an existing Dask cluster with ``--scheduler``), and assembles the
results in the order of the recordings, so the table is bit for bit the same whatever the
backend and the completion order. A recording that is damaged, refused or inconsistent is
listed with its exit code and reason; the others still complete.

The summary table (``--summary-parquet``): one row per recording x filter x axis.
"""

from __future__ import annotations

import glob
import math
import traceback
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import polars as pl

from toolkit import AXES
from toolkit.errors import (
    EXIT_BUG,
    EXIT_DAMAGED,
    EXIT_INCONSISTENT,
    EXIT_OK,
    EXIT_USAGE,
    InputError,
    ToolkitError,
)
from toolkit.parallel import run_tasks

#: most severe first: the fleet's exit code is the most severe of its recordings'
SEVERITY = (EXIT_BUG, EXIT_USAGE, EXIT_INCONSISTENT, EXIT_DAMAGED, EXIT_OK)


def expand(args: Sequence[str]) -> list[Path]:
    """The recordings the arguments name: files as given, directories' ``*.mcap``, glob
    matches; sorted within each argument, duplicates removed, order kept."""
    out: list[Path] = []
    for a in args:
        p = Path(a)
        if p.is_dir():
            found = sorted(p.glob("*.mcap"))
            if not found:
                raise InputError(f"{a}: directory holds no .mcap recording")
        elif any(ch in a for ch in "*?["):
            found = sorted(Path(x) for x in glob.glob(a))
            if not found:
                raise InputError(f"{a}: no file matches this pattern")
        else:
            found = [p]
        for f in found:
            if f not in out:
                out.append(f)
    return out


@dataclass(frozen=True, slots=True)
class Outcome:
    """One recording's replay in a fleet: its exit code, the reason when not 0, its rows."""

    recording: str
    exit_code: int
    reason: str
    rows: list[dict[str, Any]] = field(default_factory=list)
    rrd: str | None = None


def summary_rows(recording: str, summary: Any, exit_code: int) -> list[dict[str, Any]]:
    """One row per filter and axis of a replay summary (the fleet table's layout)."""
    rows = []
    w = summary.steady_state_window_s or (math.nan, math.nan)
    for f in summary.filters.values():
        s = f.stats
        for ax in AXES:
            rms, sig = s.rms_error_deg[ax], s.sigma_deg[ax]
            ratio = (rms / sig) if rms is not None and sig else None
            over = f.overconfident.get(ax)
            rows.append(
                {
                    "recording": recording,
                    "filter": f.name,
                    "axis": ax,
                    "rms_error_deg": rms,
                    "sigma_deg": sig,
                    "rms_over_sigma": ratio,
                    "within_1sigma": s.within_1sigma[ax],
                    "within_3sigma": s.within_3sigma[ax],
                    "nees_mean": s.nees_mean,
                    "nees_dof": s.nees_dof,
                    "nis_mean": s.nis_mean,
                    "nis_dof_mean": s.nis_dof_mean,
                    "overconfident": over is not None,
                    "overconfident_bound": None if over is None else over["bound"],
                    "window_start_s": float(w[0]),
                    "window_end_s": float(w[1]),
                    "duration_s": summary.duration_s,
                    "epoch_utc": summary.epoch_utc,
                    "start_utc": summary.start_utc,
                    "consistent": bool(summary.consistency.get("ok", True)),
                    "exit_code": exit_code,
                }
            )
    return rows


def replay_one(path: str, opts: Any, rrd_dir: str | None, write_rrd: bool = True) -> Outcome:
    """Replay one recording of a fleet (a module-level function: it runs in worker processes);
    its .rrd goes to ``rrd_dir`` (default: beside the recording) as NAME.rrd."""
    from toolkit.replay import replay_recording

    p = Path(path)
    rrd = (Path(rrd_dir) if rrd_dir else p.parent) / (p.stem + ".rrd") if write_rrd else None
    try:
        res = replay_recording(
            p, replace(opts, rrd_path=rrd, summary_json_path=None, parquet_path=None)
        )
    except ToolkitError as exc:
        return Outcome(str(p), exc.exit_code, str(exc))
    except MemoryError:
        return Outcome(str(p), EXIT_USAGE, f"{p}: out of memory")
    except Exception as exc:  # a bug: say so, keep the fleet going
        tb = traceback.format_exc(limit=3).strip().splitlines()[-1]
        return Outcome(str(p), EXIT_BUG, f"{p}: internal error ({type(exc).__name__}: {exc}); {tb}")
    reason = ""
    if res.exit_code == EXIT_INCONSISTENT:
        reason = res.summary.consistency.get("why", "")
    elif res.exit_code == EXIT_DAMAGED:
        inp = res.summary.input
        reason = "damaged: " + "; ".join(inp.damage[:2]) if inp.damage else "damaged"
    return Outcome(
        str(p), res.exit_code, reason, summary_rows(str(p), res.summary, res.exit_code), str(rrd)
    )


def run_fleet(
    paths: Sequence[Path],
    opts: Any,
    *,
    rrd_dir: Path | None = None,
    write_rrd: bool = True,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
) -> list[Outcome]:
    """Replay every recording; outcomes in the order of ``paths`` whatever the backend."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    d = None if rrd_dir is None else str(rrd_dir)
    args = [(str(p), opts, d, write_rrd) for p in paths]
    prog = Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        disable=not progress,
        transient=True,
    )
    with prog:
        task = prog.add_task("replaying recordings", total=len(args))
        return run_tasks(
            replay_one,
            args,
            workers=workers,
            scheduler=scheduler,
            done=lambda: prog.advance(task),
        )


def fleet_table(outcomes: Sequence[Outcome]) -> pl.DataFrame:
    """Every outcome's rows (one per recording x filter x axis), in recording order."""
    rows = [r for o in outcomes for r in o.rows]
    if not rows:
        return pl.DataFrame({"recording": [], "filter": [], "axis": []})
    return pl.DataFrame(rows, infer_schema_length=None)


def fleet_exit_code(outcomes: Sequence[Outcome]) -> int:
    codes = {o.exit_code for o in outcomes}
    return next((c for c in SEVERITY if c in codes), EXIT_OK)


def print_fleet(outcomes: Sequence[Outcome]) -> None:
    """The fleet on stdout: per recording and filter the worst axis RMS/sigma, and every
    recording that did not finish cleanly with its exit code and reason."""
    from rich.console import Console
    from rich.table import Table

    from toolkit.estimators.filters import label

    c = Console()
    t = Table(title=f"{len(outcomes)} recordings", show_edge=False)
    for h in ("recording", "filter", "worst RMS/σ", "axis", "mean NIS / dof", "exit"):
        t.add_column(h)
    for o in outcomes:
        by_filter: dict[str, list[dict[str, Any]]] = {}
        for r in o.rows:
            by_filter.setdefault(r["filter"], []).append(r)
        if not by_filter:
            t.add_row(Path(o.recording).name, "-", "-", "-", "-", str(o.exit_code))
        for f, rows in by_filter.items():
            ok = [r for r in rows if r["rms_over_sigma"] is not None]
            worst = max(ok, key=lambda r: r["rms_over_sigma"]) if ok else None
            nis = rows[0]
            t.add_row(
                Path(o.recording).name,
                label(f),
                "-" if worst is None else f"{worst['rms_over_sigma']:.2f}",
                "-" if worst is None else worst["axis"],
                "-"
                if nis["nis_mean"] is None or nis["nis_mean"] != nis["nis_mean"]
                else f"{nis['nis_mean']:.2f} / {nis['nis_dof_mean']:.2f}",
                str(o.exit_code),
            )
    c.print(t)
    bad = [o for o in outcomes if o.exit_code != EXIT_OK]
    for o in bad:
        c.print(f"exit {o.exit_code}: {o.recording}: {o.reason}", markup=False, style="yellow")


__all__ = [
    "Outcome",
    "expand",
    "fleet_exit_code",
    "fleet_table",
    "print_fleet",
    "replay_one",
    "run_fleet",
    "summary_rows",
]
