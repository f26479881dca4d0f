"""Replay of a one-day recording end to end: time, messages per second, peak memory.

Target (DESIGN.md): <= 15 s and <= 1.5 GB peak for a one-day recording (864,000
gyro samples). The replay runs in a child process so its peak RSS is its own.
Baseline in the same run: reading the same file with the mcap library's
``iter_messages`` alone (no decoding, no filters), to put the figure in scale.

    python benchmarks/bench_replay.py [--hours 24] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CHILD = r"""
import json, resource, sys, time
from pathlib import Path
from toolkit.replay import ReplayOptions, replay_recording
p, rrd = Path(sys.argv[1]), Path(sys.argv[2])
t0 = time.perf_counter()
res = replay_recording(p, ReplayOptions(rrd_path=rrd, summary_json_path=rrd.with_suffix(".json")))
dt = time.perf_counter() - t0
print(json.dumps({"seconds": dt, "messages": res.summary.input.messages,
                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=24.0)
    ap.add_argument("--keep", default=None, help="directory to keep the recording in")
    args = ap.parse_args()
    from mcap.reader import make_reader

    from toolkit.config import load_scenario
    from toolkit.flight import simulate_recording

    work = Path(args.keep or tempfile.mkdtemp(prefix="bench_replay_"))
    work.mkdir(parents=True, exist_ok=True)
    mcap = work / f"day_{args.hours:g}h.mcap"
    if not mcap.exists():
        s = load_scenario("paper", scenario={"duration_s": args.hours * 3600.0, "seed": 11})
        t0 = time.perf_counter()
        simulate_recording(s, mcap)
        print(f"simulated + wrote {args.hours:g} h in {time.perf_counter() - t0:.1f} s -> {mcap}")

    # warm the numba cache in a throw-away child so the timed run measures the replay, not compilation
    warm = work / "warm.mcap"
    if not warm.exists():
        simulate_recording(load_scenario("paper", scenario={"duration_s": 60.0}), warm)
    subprocess.run(
        [sys.executable, "-c", CHILD, str(warm), str(work / "warm.rrd")],
        check=True,
        capture_output=True,
    )

    r = subprocess.run(
        [sys.executable, "-c", CHILD, str(mcap), str(work / "day.rrd")],
        check=True,
        capture_output=True,
        text=True,
    )
    child = json.loads(r.stdout.strip().splitlines()[-1])

    t0 = time.perf_counter()
    n = 0
    with open(mcap, "rb") as f:
        for _ in make_reader(f).iter_messages():
            n += 1
    base = time.perf_counter() - t0

    msg_s = child["messages"] / child["seconds"]
    print(
        f"recording            {mcap.stat().st_size / 1e6:.0f} MB, {child['messages']:,} messages"
    )
    print(
        f"replay end to end    {child['seconds']:.2f} s  ({msg_s:,.0f} messages/s)  target 15 s: "
        f"{child['seconds'] / 15.0:.2f} x target"
    )
    print(
        f"peak memory          {child['peak_rss_mb']:.0f} MB  target 1536 MB: {child['peak_rss_mb'] / 1536:.2f} x target"
    )
    print(
        f"baseline: mcap iter_messages only (no decode, no filters) {base:.2f} s for {n:,} messages;"
        f" replay / baseline = {child['seconds'] / base:.2f}"
    )
    print(f"rrd                  {(work / 'day.rrd').stat().st_size / 1e6:.0f} MB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
