"""Replay of long recordings end to end, side by side with ``rerun mcap convert``.

Targets (issue 12): peak memory <= 400 MB for 1, 3 and 30 days whatever the length
(streaming replay), and one day's replay in no more CPU time than ``rerun mcap convert``
spends decoding and writing the same file without any filter.

    python benchmarks/bench_replay.py [--days 1,3,30] [--keep DIR] [--filters sskf,ekf]
                                      [--peer DIR] [--no-convert]

The recordings are made once with ``toolkit simulate --duration`` (the paper scenario,
seed 11) and kept in DIR (default: a temp directory, removed at the end). Every command
runs as its own child process (``benchmarks/children.py``: wall and CPU time, peak RSS from
wait4), one after the other in the same run: ``toolkit replay REC -o REC.rrd --parquet
--summary-json`` (the CLI's outputs), ``rerun mcap convert REC -o REC.rrd``, and with
``--peer DIR`` the same replay from another checkout. A child that only imports the replay
gives the floor every run pays (numba, polars, rerun).
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from children import (  # noqa: E402
    Child,
    import_floor,
    parse_days,
    peer_env,
    rerun_convert,
    run_child,
    simulated_recording,
    toolkit_cmd,
)


def replay(path: Path, out: Path, filters: str, peer: Path | None) -> Child:
    out.mkdir(parents=True, exist_ok=True)
    stem = out / path.stem
    c = run_child(
        toolkit_cmd(
            "replay",
            str(path),
            "-q",
            "--filters",
            filters,
            "-o",
            f"{stem}.rrd",
            "--parquet",
            f"{stem}.parquet",
            "--summary-json",
            f"{stem}.json",
        ),
        env=peer_env(peer),
    )
    if c.returncode not in (0, 3, 4):
        raise SystemExit(f"toolkit replay failed ({c.returncode}): {c.stderr.strip()[-400:]}")
    return c


def row(days: float, what: str, size_mb: float, c: Child, rrd: Path | None) -> None:
    rrd_mb = f"{rrd.stat().st_size / 1e6:7.0f}" if rrd is not None and rrd.exists() else "      -"
    print(
        f"{days:5g} {size_mb:8.0f} {what:>16s} {c.wall_s:8.1f} {c.cpu_s:8.1f} "
        f"{c.peak_mb:8.0f} {rrd_mb}"
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--days", default="1,3,30", help="durations in days, comma-separated")
    ap.add_argument("--keep", default=None, help="directory to keep the recordings in")
    ap.add_argument("--filters", default="sskf,ekf", help="the replay's --filters")
    ap.add_argument("--peer", default=None, help="another checkout replayed side by side")
    ap.add_argument("--no-convert", action="store_true", help="skip rerun mcap convert")
    args = ap.parse_args()
    tmp = None if args.keep else tempfile.mkdtemp(prefix="bench-replay-")
    keep = Path(args.keep or tmp)
    peer = Path(args.peer) if args.peer else None
    try:
        floor = import_floor("toolkit.replay,toolkit.views,toolkit.viz.rerun_log")
        print(f"import floor {floor.peak_mb:.0f} MB, {floor.cpu_s:.2f} s CPU")
        warm = simulated_recording(keep, 60 / 86400)[0]
        replay(warm, keep / "out", args.filters, None)  # numba's cache written before timing
        print(
            f"{'days':>5s} {'MCAP MB':>8s} {'command':>16s} {'wall s':>8s} {'CPU s':>8s} "
            f"{'peak MB':>8s} {'rrd MB':>7s}"
        )
        for d in parse_days(args.days):
            path, made = simulated_recording(keep, d)
            size = path.stat().st_size / 1e6
            if made is not None:
                row(d, "simulate", size, made, None)
            out = keep / "out"
            c = replay(path, out, args.filters, None)
            row(d, "toolkit replay", size, c, out / f"{path.stem}.rrd")
            if peer is not None:
                pc = replay(path, keep / "peer", args.filters, peer)
                row(d, "peer replay", size, pc, keep / "peer" / f"{path.stem}.rrd")
            if not args.no_convert:
                conv = keep / "convert" / f"{path.stem}.rrd"
                conv.parent.mkdir(parents=True, exist_ok=True)
                rc = rerun_convert(path, conv)
                row(d, "rerun mcap conv.", size, rc, conv)
                print(f"{'':5s} {'':8s} {'CPU ratio':>16s} {c.cpu_s / rc.cpu_s:8.2f}x")
                conv.unlink(missing_ok=True)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
