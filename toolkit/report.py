"""The replay summary as a person reads it: a table on stdout, and markdown for the .rrd."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from toolkit import AXES
from toolkit.analysis.summary import ReplaySummary


def summary_rows(summary: ReplaySummary) -> list[list[str]]:
    rows = []
    for f in summary.filters.values():
        s = f.stats
        for ax in AXES:
            rms, sig = s.rms_error_deg[ax], s.sigma_deg[ax]
            rows.append(
                [
                    f.label,
                    ax,
                    _fmt(rms),
                    _fmt(sig),
                    _fmt_ratio(rms, sig),
                    _pct(s.within_1sigma[ax]),
                    _pct(s.within_3sigma[ax]),
                ]
            )
    return rows


def _finite(x: float | None) -> bool:
    return x is not None and x == x and abs(x) != float("inf")


def _dof(d: float | None) -> str:
    """' (3 dof)': the expectation a mean NEES/NIS is read against."""
    return f" ({d:.3g} dof)" if _finite(d) else ""


def _fmt(x: float | None) -> str:
    return f"{x:.5f}" if _finite(x) else "-"


def _fmt_ratio(a: float | None, b: float | None) -> str:
    return f"{a / b:.2f}" if _finite(a) and _finite(b) and b else "-"


def _pct(x: float | None) -> str:
    return f"{100 * x:.0f} %" if _finite(x) else "-"


HEADER = [
    "filter",
    "axis",
    "RMS error (deg)",
    "reported 1σ (deg)",
    "RMS/σ",
    "within 1σ",
    "within 3σ",
]


def _consistency_line(summary: ReplaySummary, sep: str) -> list[str]:
    return [
        f"{f.label}: mean NEES {_fmt(f.stats.nees_mean)}{_dof(f.stats.nees_dof)},{sep}"
        f"mean NIS {_fmt(f.stats.nis_mean)}{_dof(f.stats.nis_dof_mean)},{sep}"
        f"rejected measurements {f.stats.rejected_measurements}"
        for f in summary.filters.values()
    ]


def summary_markdown(summary: ReplaySummary) -> str:
    w = summary.steady_state_window_s or (0.0, 0.0)
    lines = [
        f"# Replay of {Path(summary.recording).name}",
        "",
        f"Statistics window {w[0]:.0f}–{w[1]:.0f} s ({summary.steady_state_window_rule}); "
        f"T_up = {summary.t_update_s:g} s; truth: {'yes' if summary.truth else 'no'}.",
        "",
        "| " + " | ".join(HEADER) + " |",
        "|" + "---|" * len(HEADER),
    ]
    lines += ["| " + " | ".join(r) + " |" for r in summary_rows(summary)]
    lines.append("")
    lines += [f"- {line}" for line in _consistency_line(summary, " ")]
    inp = summary.input
    lines.append(
        f"- input: {inp.messages:,} messages, {inp.lost_messages:,} lost, damaged: {inp.damaged}"
    )
    return "\n".join(lines)


def print_summary(result: Any) -> None:
    """The readable table on stdout (``result``: a ReplayResult)."""
    from rich.console import Console
    from rich.table import Table

    s: ReplaySummary = result.summary
    c = Console()
    w = s.steady_state_window_s or (0.0, 0.0)
    t = Table(
        title=f"{result.path.name}: steady state {w[0]:.0f}–{w[1]:.0f} s, T_up {s.t_update_s:g} s",
        show_edge=False,
    )
    for h in HEADER:
        t.add_column(h, justify="right" if "(" in h or "σ" in h else "left")
    for r in summary_rows(s):
        t.add_row(*r)
    c.print(t)
    for line in _consistency_line(s, " "):
        c.print(line)
    inp = s.input
    if inp.damaged or inp.lost_messages or inp.issues:
        n = inp.lost_messages
        lost = (
            f"{n:,}" if inp.lost_messages_exact else f"at least {n:,} (the damage hides the rest)"
        )
        extra = f", {inp.lost_bytes:,} bytes unreadable" if inp.lost_bytes else ""
        c.print(f"[yellow]input: {lost} messages lost{extra}; damaged: {inp.damaged}[/]")
        for line in inp.damage + inp.issues:
            c.print(f"  [yellow]- {line}[/]")
    if result.rrd_path is not None:
        c.print(f"wrote {result.rrd_path}  (view: toolkit view {result.rrd_path})")
