"""``toolkit info``: channels, rates, time span, gaps and damage of a recording."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from toolkit import NS_PER_S
from toolkit.errors import EXIT_DAMAGED, EXIT_OK
from toolkit.telemetry import foxglove as F
from toolkit.telemetry import schema as S
from toolkit.telemetry.reader import read_recording

_FOREIGN = {S.POSE_TOPIC: F.POSE_SCHEMA, S.EVENTS_TOPIC: F.LOG_SCHEMA}


def info_dict(path: Path) -> dict[str, Any]:
    """Everything ``toolkit info`` shows, as plain JSON-able values.

    ``channels``: per topic the schema, message count, rate (Hz, from first/last time),
    first/last time (ns) and gaps (t_before_ns, t_after_ns); ``damage``; metadata
    record names with their keys; the scenario name (from the scenario TOML).
    Raises ToolkitError (InputError) when the file is unusable.
    """
    data = read_recording(Path(path))
    rep = data.report
    channels: dict[str, dict[str, Any]] = {}
    for topic, cd in data.channels.items():
        n = len(cd)
        t0 = int(cd.t_ns[0]) if n else None
        t1 = int(cd.t_ns[-1]) if n else None
        rate = (n - 1) / ((t1 - t0) / NS_PER_S) if n > 1 and t1 != t0 else None
        channels[topic] = {
            "schema": cd.spec.full_name,
            "messages": n,
            "rate_hz": rate,
            "first_ns": t0,
            "last_ns": t1,
            "gaps": [list(g) for g in rep.gaps.get(topic, [])],
            "dropped": rep.dropped_per_topic.get(topic, {}),
        }
    other = dict(data.other_t_ns)
    if S.EVENTS_TOPIC in rep.messages_per_topic:
        other[S.EVENTS_TOPIC] = np.array([e.t_ns for e in data.events], dtype=np.int64)
    for topic, t in other.items():  # the viewer-facing channels: counted and timed too
        n = len(t)
        t0 = int(t.min()) if n else None
        t1 = int(t.max()) if n else None
        channels[topic] = {
            "schema": _FOREIGN.get(topic, F.FRAME_SCHEMA),
            "messages": n,
            "rate_hz": (n - 1) / ((t1 - t0) / NS_PER_S) if n > 1 and t1 != t0 else None,
            "first_ns": t0,
            "last_ns": t1,
            "gaps": [],
            "dropped": rep.dropped_per_topic.get(topic, {}),
        }
    for topic, n in rep.unknown_topics.items():
        channels[topic] = {"schema": "unknown (skipped)", "messages": n}
    scenario_name = None
    if data.scenario_toml:
        try:
            scenario_name = tomllib.loads(data.scenario_toml).get("scenario", {}).get("name")
        except tomllib.TOMLDecodeError:
            scenario_name = None
    return {
        "path": str(data.path),
        "scenario": scenario_name,
        "total_messages": data.total_messages,
        "channels": channels,
        "metadata": {name: sorted(rec) for name, rec in data.metadata.items()},
        "events": len(data.events),
        "damaged": rep.damaged,
        "damage": list(rep.damage),
        "lost_bytes": rep.lost_bytes,
        "lost_time_span_ns": list(rep.lost_time_span_ns) if rep.lost_time_span_ns else None,
        "lost_time_span_open": rep.lost_time_span_open,
        "lost_messages_min": rep.lost_messages_min,
        "counts_exact": rep.counts_exact,
        "unverified_messages": rep.unverified_messages,
        "epoch_ns": data.epoch_ns,
        "epoch_utc": data.epoch_utc,
        "issues": list(rep.issues),
    }


def _t(ns: int | None) -> str:
    return "-" if ns is None else f"{ns / NS_PER_S:.3f}"


def run_info(path: Path, as_json: bool) -> int:
    """Print the info of ``path`` (rich table, or JSON); 0, or 3 when the file is damaged."""
    d = info_dict(path)
    if as_json:
        print(json.dumps(d, indent=2))
    else:
        from rich.console import Console
        from rich.table import Table

        con = Console()
        con.print(
            f"[bold]{d['path']}[/bold]  scenario: {d['scenario'] or '-'}  messages: {d['total_messages']}"
        )
        tab = Table(show_lines=False)
        tab.add_column(
            "channel", no_wrap=True, min_width=18
        )  # topics stay whole; schema may shrink
        tab.add_column("schema")
        for col in ("messages", "rate Hz", "first s", "last s", "gaps", "lost"):
            tab.add_column(col, justify="right", no_wrap=True)
        for topic, c in d["channels"].items():
            rate = c.get("rate_hz")
            tab.add_row(
                topic,
                c["schema"].removeprefix(f"{S.PACKAGE}."),
                str(c["messages"]),
                "-" if rate is None else f"{rate:.3f}",
                _t(c.get("first_ns")),
                _t(c.get("last_ns")),
                str(len(c.get("gaps", []))),
                str(c.get("dropped", {}).get("damaged", 0)),
            )
        con.print(tab)
        for name, keys in d["metadata"].items():
            con.print(f"metadata {name}: {len(keys)} keys")
        for line in d["issues"]:
            con.print(f"[yellow]issue[/yellow] {line}")
        for line in d["damage"]:
            con.print(f"[red]damage[/red] {line}")
        if d["damaged"]:
            how = "" if d["counts_exact"] else " at least"
            con.print(
                f"[red]damaged: {d['lost_bytes']} bytes,{how} {d['lost_messages_min']} messages "
                "lost[/red]"
            )
    return EXIT_DAMAGED if d["damaged"] else EXIT_OK
