"""``toolkit demo``: the paper's scenario simulated, replayed through both filters, ready to view."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from toolkit.config import Scenario
from toolkit.replay import ReplayOptions, replay_recording
from toolkit.report import print_summary

DEMO_ORBITS = 4
DEMO_OUTAGE_ORBIT = 2.0  # the 1,800 s sun-sensor outage starts after two orbits


def demo_scenario(duration_s: float | None = None, seed: int | None = None) -> Scenario:
    """The paper's scenario for the demo: four orbits, the 1,800 s eclipse case in the third."""
    from toolkit.config import load_scenario

    base = load_scenario("paper")
    period = base.orbit.period_s
    dur = float(duration_s) if duration_s is not None else math.ceil(DEMO_ORBITS * period)
    t0 = DEMO_OUTAGE_ORBIT * period
    outages = [[t0, t0 + 1800.0]] if t0 + 1800.0 < dur else []
    over: dict[str, Any] = {"duration_s": dur, "name": "demo"}
    if seed is not None:
        over["seed"] = int(seed)
    return load_scenario("paper", scenario=over, sun={"sun_sensor_outages_s": outages})


def run_demo(
    *,
    out_dir: Path,
    duration_s: float | None = None,
    seed: int | None = None,
    progress: bool = True,
) -> int:
    """Simulate the paper's scenario, replay it through both filters, write demo.mcap and demo.rrd."""
    from rich.console import Console

    from toolkit.flight import print_sim_summary, simulate_recording

    out_dir = Path(out_dir)
    scen = demo_scenario(duration_s, seed)
    mcap_path = out_dir / "demo.mcap"
    rrd_path = out_dir / "demo.rrd"
    ss = simulate_recording(scen, mcap_path, progress=progress)
    print_sim_summary(ss)
    result = replay_recording(
        mcap_path,
        ReplayOptions(
            rrd_path=rrd_path,
            parquet_path=out_dir / "demo.parquet",
            summary_json_path=out_dir / "demo.summary.json",
            progress=progress,
        ),
    )
    print_summary(result)
    Console().print(
        f"\nView it: [bold]toolkit view {rrd_path}[/] (add --web on a machine without a display, "
        "then open the printed http://127.0.0.1 URL)"
    )
    return result.exit_code
