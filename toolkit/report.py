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


def reference_line(summary: ReplaySummary) -> list[str]:
    r = summary.reference_sigma_deg
    if r is None:
        return []
    return [
        f"errors are measured against a reference with its own 1σ {r.roll:.3g}/{r.pitch:.3g}/"
        f"{r.yaw:.3g}° (roll/pitch/yaw): the 1σ column and every score combine it with each "
        "filter's (reported_sigma_deg in the JSON is the filter's alone)"
    ]


def warning_lines(summary: ReplaySummary) -> list[str]:
    """What no clean-looking table may hide: the filters lost the data, a filter is
    overconfident (which axis, by how much, against which bound), attitude resets."""
    out = []
    c = summary.consistency
    if not c.get("ok", True):
        out.append(f"the filters could not follow the data: {c.get('why', '')}")
    for f in summary.filters.values():
        for key, v in f.overconfident.items():
            if key == "nis":
                out.append(
                    f"{f.label} is overconfident: mean NIS {v['mean']:.3g} against "
                    f"{v['dof']:.3g} dof, above its bound {v['bound']:.3g} ({v['rule']})"
                )
            else:
                out.append(
                    f"{f.label} is overconfident in {key}: RMS/σ {v['rms_over_sigma']:.2f}, "
                    f"above its bound {v['bound']:.2f} ({v['rule']})"
                )
        if f.resets:
            out.append(
                f"{f.label}: attitude reset {f.resets} time(s) after the gate rejected every "
                "axis for several epochs"
            )
    return out


def calibration_lines(summary: ReplaySummary) -> list[str]:
    out = []
    for f in summary.filters.values():
        if not f.calibration:
            continue
        parts = [
            f"{k.removesuffix('_ppm').removesuffix('_mrad')} {v['estimate']:+.0f}±{v['sigma']:.0f}"
            + (" ppm" if k.endswith("_ppm") else "")
            if k.endswith("_ppm")
            else f"{k.removesuffix('_mrad')} {v['estimate']:+.3f}±{v['sigma']:.3f} mrad"
            for k, v in f.calibration.items()
        ]
        out.append(f"{f.label} calibration (estimate ± 1σ): " + ", ".join(parts))
    return out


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
    lines += [f"- {line}" for line in calibration_lines(summary)]
    lines += [f"- {line}" for line in reference_line(summary)]
    warnings = warning_lines(summary)
    if warnings:
        lines += ["", "## Warnings", ""] + [f"- **{w}**" for w in warnings]
    inp = summary.input
    lines.append(
        f"- input: {inp.messages:,} messages, {inp.lost_messages:,} lost, damaged: {inp.damaged}"
    )
    return "\n".join(lines)


def print_summary(result: Any, *, stderr: bool = False) -> None:
    """The readable table on stdout (``result``: a ReplayResult); on stderr when stdout
    carries a machine-readable output (``--summary-json -``)."""
    from rich.console import Console
    from rich.table import Table

    s: ReplaySummary = result.summary
    c = Console(stderr=stderr)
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
    for line in calibration_lines(s) + reference_line(s):
        c.print(line, markup=False)
    for line in warning_lines(s):
        c.print(f"WARNING: {line}", style="bold red", markup=False)
    if not s.consistency.get("ok", True):
        # the one-line verdict on stderr as well: scripts that keep only stderr see it
        Console(stderr=True).print(
            f"toolkit: the filters could not follow the data: {s.consistency.get('why', '')}",
            soft_wrap=True,
            markup=False,
        )
    inp = s.input
    if inp.damaged or inp.lost_messages or inp.issues:
        n = inp.lost_messages
        lost = (
            f"{n:,}" if inp.lost_messages_exact else f"at least {n:,} (the damage hides the rest)"
        )
        extra = f", {inp.lost_bytes:,} bytes unreadable" if inp.lost_bytes else ""
        c.print(f"input: {lost} messages lost{extra}; damaged: {inp.damaged}", style="yellow")
        for line in inp.damage + inp.issues:
            # file names and mapping keys carry brackets: never read them as markup
            c.print(f"  - {line}", style="yellow", markup=False)
    if result.rrd_path is not None:
        c.print(f"wrote {result.rrd_path}  (view: toolkit view {result.rrd_path})")
