"""The replay summary as a person reads it: a table on stdout, and markdown for the .rrd."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

AXES = ("roll", "pitch", "yaw")


def summary_rows(summary: Mapping[str, Any]) -> list[list[str]]:
    rows = []
    for n, f in summary["filters"].items():
        for ax in AXES:
            rms = f.get("rms_error_deg", {}) or {}
            rows.append(
                [
                    n.upper(),
                    ax,
                    _fmt(rms.get(ax)),
                    _fmt(f["sigma_deg"][ax]),
                    _fmt_ratio(rms.get(ax), f["sigma_deg"][ax]),
                    _pct(f.get("within_1sigma", {}) and f["within_1sigma"].get(ax)),
                    _pct(f.get("within_3sigma", {}) and f["within_3sigma"].get(ax)),
                ]
            )
    return rows


def _dof(d: float | None) -> str:
    """' (3 dof)': the expectation a mean NEES/NIS is read against."""
    if d is None or (isinstance(d, float) and d != d):
        return ""
    return f" ({d:.3g} dof)"


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.5f}"


def _fmt_ratio(a: float | None, b: float | None) -> str:
    return "-" if a is None or not b else f"{a / b:.2f}"


def _pct(x: float | None) -> str:
    return "-" if x is None or x == {} else f"{100 * x:.0f} %"


HEADER = [
    "filter",
    "axis",
    "RMS error (deg)",
    "reported 1σ (deg)",
    "RMS/σ",
    "within 1σ",
    "within 3σ",
]


def summary_markdown(summary: Mapping[str, Any]) -> str:
    w = summary["steady_state_window_s"]
    lines = [
        f"# Replay of {Path(summary['recording']).name}",
        "",
        f"Steady-state window {w[0]:.0f}–{w[1]:.0f} s (found from the data); T_up = {summary['t_update_s']:g} s; "
        f"truth: {'yes' if summary['truth'] else 'no'}.",
        "",
        "| " + " | ".join(HEADER) + " |",
        "|" + "---|" * len(HEADER),
    ]
    lines += ["| " + " | ".join(r) + " |" for r in summary_rows(summary)]
    lines.append("")
    for n, f in summary["filters"].items():
        lines.append(
            f"- {f.get('label', n)}: mean NEES {_fmt(f.get('nees_mean'))}{_dof(f.get('nees_dof'))}, mean NIS {_fmt(f.get('nis_mean'))}{_dof(f.get('nis_dof_mean'))}, "
            f"rejected measurements {f.get('rejected_measurements', 0)}"
        )
    inp = summary["input"]
    lines.append(
        f"- input: {inp['messages']:,} messages, {inp['lost_messages']:,} lost, damaged: {inp['damaged']}"
    )
    return "\n".join(lines)


def print_summary(result: Any) -> None:
    """The readable table on stdout."""
    from rich.console import Console
    from rich.table import Table

    s = result.summary
    c = Console()
    w = s["steady_state_window_s"]
    t = Table(
        title=f"{result.path.name}: steady state {w[0]:.0f}–{w[1]:.0f} s, T_up {s['t_update_s']:g} s",
        show_edge=False,
    )
    for h in HEADER:
        t.add_column(h, justify="right" if "(" in h or "σ" in h else "left")
    for r in summary_rows(s):
        t.add_row(*r)
    c.print(t)
    for n, f in s["filters"].items():
        c.print(
            f"{f.get('label', n)}: mean NEES {_fmt(f.get('nees_mean'))}{_dof(f.get('nees_dof'))}  mean NIS {_fmt(f.get('nis_mean'))}{_dof(f.get('nis_dof_mean'))}  "
            f"rejected {f.get('rejected_measurements', 0)}"
        )
    inp = s["input"]
    if inp["damaged"] or inp["lost_messages"] or inp["issues"]:
        n = inp["lost_messages"]
        lost = (
            f"{n:,}"
            if inp["lost_messages_exact"]
            else f"at least {n:,} (the damage hides the rest)"
        )
        extra = f", {inp['lost_bytes']:,} bytes unreadable" if inp["lost_bytes"] else ""
        c.print(f"[yellow]input: {lost} messages lost{extra}; damaged: {inp['damaged']}[/]")
        for line in inp["damage"] + inp["issues"]:
            c.print(f"  [yellow]- {line}[/]")
    if result.rrd_path is not None:
        c.print(f"wrote {result.rrd_path}  (view: toolkit view {result.rrd_path})")
