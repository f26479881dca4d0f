"""Write and read a synthetic one-day recording; compare with the mcap library baseline.

Baseline (same process): the mcap library's ``iter_messages`` over the same file plus
protobuf ``ParseFromString`` of every toolkit message. Prints seconds, messages/s and
ratios. Run: ``python benchmarks/bench_io.py [duration_s]``.

``python benchmarks/bench_io.py chunks [duration_s]`` measures the writer's chunk size
instead: for each uncompressed chunk size, the file size, the read time (without the
content checks, best of 5 interleaved, as a ratio to the default in the same run) and
what one damaged chunk costs (its mean span in seconds of telemetry: the most a bit flip
that breaks zstd loses).
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_telemetry_fixtures import synthetic_channels, synthetic_events, synthetic_pose  # noqa: E402

from toolkit.config import filter_config, load_scenario  # noqa: E402
from toolkit.telemetry import schema as S  # noqa: E402
from toolkit.telemetry.reader import read_recording  # noqa: E402
from toolkit.telemetry.writer import write_recording  # noqa: E402


def baseline_read(path: Path) -> int:
    from mcap.reader import make_reader

    classes = {c.topic: S.message_class(c) for c in S.CHANNELS}
    n = 0
    with open(path, "rb") as fh:
        for _schema, channel, msg in make_reader(fh).iter_messages(log_time_order=False):
            cls = classes.get(channel.topic)
            if cls is not None:
                m = cls()
                m.ParseFromString(msg.data)
            n += 1
    return n


def main() -> None:
    duration = float(sys.argv[1]) if len(sys.argv) > 1 else 86400.0
    rng = np.random.default_rng(0)
    sc = load_scenario("paper")
    chans = synthetic_channels(duration, rng)
    pt, pq = synthetic_pose(duration, rng)
    ev = synthetic_events(duration)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "day.mcap"
        # warm-up (numba cache load) on a short recording
        small = synthetic_channels(60.0, np.random.default_rng(1))
        write_recording(Path(d) / "w.mcap", small)
        read_recording(Path(d) / "w.mcap")

        t = time.perf_counter()
        summ = write_recording(
            path,
            chans,
            scenario_toml=sc.source_toml,
            filter_config=filter_config(sc),
            events=ev,
            pose_t_ns=pt,
            pose_q_BL=pq,
        )
        t_write = time.perf_counter() - t
        n = sum(summ.messages_per_topic.values())

        t = time.perf_counter()
        data = read_recording(path)
        t_read = time.perf_counter() - t
        assert data.total_messages == n and not data.report.damaged

        t = time.perf_counter()
        nb = baseline_read(path)
        t_base = time.perf_counter() - t
        assert nb == n

    print(f"messages: {n}  file: {summ.bytes / 1e6:.1f} MB  duration: {duration:.0f} s")
    print(f"write_recording : {t_write:6.2f} s  {n / t_write / 1e6:6.2f} M msg/s  (target <= 8 s)")
    print(f"read_recording  : {t_read:6.2f} s  {n / t_read / 1e6:6.2f} M msg/s  (target <= 4 s)")
    print(f"mcap iter+parse : {t_base:6.2f} s  {n / t_base / 1e6:6.2f} M msg/s  (baseline)")
    print(f"read speed-up vs baseline: {t_base / t_read:.1f}x")


def chunks(duration: float) -> None:
    from toolkit.telemetry.writer import CHUNK_SIZE

    rng = np.random.default_rng(0)
    sc = load_scenario("paper")
    chans = synthetic_channels(duration, rng)
    pt, pq = synthetic_pose(duration, rng)
    ev = synthetic_events(duration)
    sizes_kib = (16, 32, 64, 128, 256, 512, 1024)
    rows = []
    with tempfile.TemporaryDirectory() as d:
        small = synthetic_channels(60.0, np.random.default_rng(1))
        write_recording(Path(d) / "w.mcap", small)
        read_recording(Path(d) / "w.mcap")  # warm-up (numba cache load)
        paths = {}
        for kib in sizes_kib:
            path = Path(d) / f"c{kib}.mcap"
            summ = write_recording(
                path,
                chans,
                scenario_toml=sc.source_toml,
                filter_config=filter_config(sc),
                events=ev,
                pose_t_ns=pt,
                pose_q_BL=pq,
                chunk_size=kib * 1024,
            )
            paths[kib] = (path, summ.bytes)
        best = dict.fromkeys(sizes_kib, float("inf"))
        for _ in range(5):  # interleaved, best of 5: the machine is shared
            for kib in sizes_kib:
                t = time.perf_counter()
                read_recording(paths[kib][0], validate=False)
                best[kib] = min(best[kib], time.perf_counter() - t)
        from mcap.reader import make_reader

        for kib in sizes_kib:
            with open(paths[kib][0], "rb") as fh:
                cis = make_reader(fh).get_summary().chunk_indexes
            span = np.mean([(c.message_end_time - c.message_start_time) / 1e9 for c in cis])
            rows.append((kib, paths[kib][1], best[kib], len(cis), span))
    ref = {r[0]: r for r in rows}[CHUNK_SIZE // 1024]
    print(f"duration {duration:.0f} s, {sum(len(c) for c in chans.values())} toolkit messages")
    print("chunk KiB   file MB  size/default  read s  read/default  chunks  s per chunk")
    for kib, nbytes, tr, nch, span in rows:
        print(
            f"{kib:9d} {nbytes / 1e6:9.2f} {nbytes / ref[1]:13.3f} {tr:7.3f} {tr / ref[2]:13.3f}"
            f" {nch:7d} {span:12.1f}"
        )


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "chunks":
        chunks(float(sys.argv[2]) if len(sys.argv) > 2 else 21600.0)
    else:
        main()
