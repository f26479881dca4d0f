"""The streaming reader: its blocks, concatenated, are read_recording's channels row for row.

The reference is :func:`read_recording` (whole file in memory, cleaned by
``validate.clean_channel``; its own tests check it against the mcap library). The stream
is checked on clean recordings (simulated, longer than the reader's calibration window
and look-ahead), on the fuzz harness's damaged files, on a file whose chunks are out of
time order (written with the mcap library's own Writer, so its chunk index is right),
and at block sizes from one gyro period to one block, including edges exactly at the
1 s epochs where horizon, sun and navigation samples share a time.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from fuzz_damage import CATEGORIES, damage, make_intact
from mcap.reader import make_reader
from mcap.writer import Writer

from toolkit import NS_PER_S
from toolkit.config import load_scenario
from toolkit.flight import simulate_recording
from toolkit.telemetry import schema as S
from toolkit.telemetry.blockclean import WINDOW_S
from toolkit.telemetry.reader import (
    LOOKAHEAD_S,
    open_recording,
    read_recording,
)


def _stream(path: Path, block_s: float):
    rs = open_recording(path)
    head = (rs.scenario_toml, rs.filter_config, rs.metadata, rs.epoch_ns, rs.epoch_utc)
    blocks = list(rs.blocks(block_s))
    return rs, head, blocks


def _check_blocks(blocks, block_s: float) -> None:
    """The block contract: split at times, every channel in every block."""
    names = set(blocks[0]) if blocks else set()
    prev_hi = None
    for blk in blocks:
        assert set(blk) == names  # channels present but empty still appear
        ts = [cd.t_ns for cd in blk.values() if len(cd)]
        assert ts, "a block without any row is skipped"
        lo, hi = min(int(t[0]) for t in ts), max(int(t[-1]) for t in ts)
        for cd in blk.values():
            assert np.all(np.diff(cd.t_ns) > 0), cd.topic  # sorted, no repeats
        if not math.isinf(block_s):
            step = round(block_s * NS_PER_S)
            assert lo // step == hi // step  # inside one [k step, (k + 1) step)
        if prev_hi is not None:
            assert lo > prev_hi  # every row at or before a block's last time is in it or before
        prev_hi = hi


def assert_stream_equals_read(path: Path, block_s: float) -> None:
    ref = read_recording(path)
    rs, head, blocks = _stream(path, block_s)
    assert head == (ref.scenario_toml, ref.filter_config, ref.metadata, ref.epoch_ns, ref.epoch_utc)
    _check_blocks(blocks, block_s)
    if blocks:
        assert set(blocks[0]) == set(ref.channels)
    for topic, cd in ref.channels.items():
        t = np.concatenate([b[topic].t_ns for b in blocks]) if blocks else np.zeros(0, np.int64)
        v = np.concatenate([b[topic].values for b in blocks]) if blocks else cd.values[:0]
        assert np.array_equal(t, cd.t_ns), (topic, block_s)
        assert np.array_equal(v.view(np.uint64), cd.values.view(np.uint64)), (topic, block_s)
    assert dataclasses.asdict(rs.report) == dataclasses.asdict(ref.report)
    assert rs.report.issues == ref.report.issues  # same lines, same order
    assert rs.total_messages == ref.total_messages
    assert rs.events == ref.events
    assert rs.other_topics == ref.other_topics
    for k, t in ref.other_t_ns.items():
        assert np.array_equal(rs.other_t_ns[k], t)


@pytest.fixture(scope="module")
def long_sim(tmp_path_factory) -> Path:
    """2.5 h simulated: longer than the calibration window and the look-ahead."""
    assert 9000.0 > WINDOW_S and 9000.0 > LOOKAHEAD_S
    path = tmp_path_factory.mktemp("stream") / "long.mcap"
    simulate_recording(load_scenario("paper", scenario={"duration_s": 9000.0, "seed": 4}), path)
    return path


# 0.7 s: blocks with few gyro samples; 5 s puts edges on the 1 s epochs (horizon, sun,
# navigation and truth samples at an edge go to the later block together)
@pytest.mark.parametrize("block_s", [0.7, 5.0, 3600.0, math.inf])
def test_blocks_of_a_long_simulated_recording(long_sim, block_s) -> None:
    assert_stream_equals_read(long_sim, block_s)


def test_an_edge_on_an_epoch_keeps_the_epoch_together(long_sim) -> None:
    rs = open_recording(long_sim)
    edge = 5 * NS_PER_S
    for blk in rs.blocks(5.0):
        hor, sun = blk[S.HORIZON.topic], blk[S.SUN.topic]
        if len(hor) and hor.t_ns[0] == 10 * edge:  # the block starting on an epoch
            assert len(sun) and sun.t_ns[0] == hor.t_ns[0]
            assert blk[S.NAVIGATION.topic].t_ns[0] == hor.t_ns[0]
            break
    else:
        pytest.fail("no block starts at t = 50 s")


def test_time_span_from_the_indexes(long_sim) -> None:
    ref = read_recording(long_sim)
    rs = open_recording(long_sim)
    sensors = [ref.channels[t] for t in (S.GYRO.topic, S.HORIZON.topic, S.SUN.topic)]
    assert rs.time_span_ns == (
        min(int(c.t_ns[0]) for c in sensors),
        max(int(c.t_ns[-1]) for c in sensors),
    )
    assert rs.message_counts is not None
    assert rs.message_counts[S.TRUTH.topic] == len(ref.channels[S.TRUTH.topic])
    assert rs.message_counts[S.POSE_TOPIC] == ref.other_topics[S.POSE_TOPIC]
    rs.close()


def test_golden_and_legacy_recordings() -> None:
    data = Path(__file__).parent / "data"
    for name in ("golden_paper_60s.mcap", "legacy_v1_paper_60s.mcap"):
        for block_s in (0.1, 7.0, math.inf):  # 0.1 s: one gyro period
            assert_stream_equals_read(data / name, block_s)


def test_cut_long_recording_read_in_scan_order(long_sim, tmp_path) -> None:
    """No summary: the chunks are read in file order with the look-ahead."""
    blob = long_sim.read_bytes()
    for frac in (0.3, 0.77):
        cut = tmp_path / f"cut_{frac}.mcap"
        cut.write_bytes(blob[: int(len(blob) * frac)])
        for block_s in (7.0, 3600.0):
            assert_stream_equals_read(cut, block_s)


@pytest.fixture(scope="module")
def mid_sim(tmp_path_factory) -> Path:
    """2000 s simulated: longer than the look-ahead."""
    path = tmp_path_factory.mktemp("stream") / "mid.mcap"
    simulate_recording(load_scenario("paper", scenario={"duration_s": 2000.0, "seed": 6}), path)
    return path


@pytest.fixture(scope="module")
def fuzzed(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzz")
    intact = make_intact(d / "intact.mcap", 300.0, chunk_size=8 * 1024)
    rng = np.random.default_rng(77)
    out = []
    for k in range(30):
        cat = CATEGORIES[k % len(CATEGORIES)]
        p = d / f"{k:02d}_{cat}.mcap"
        p.write_bytes(damage(intact, cat, rng).blob)
        out.append(p)
    return out


@pytest.mark.parametrize("block_s", [1.0, 7.0, 60.0])
def test_damaged_files(fuzzed, block_s) -> None:
    from toolkit.errors import InputError

    for p in fuzzed if block_s > 1.0 else fuzzed[:10]:
        try:
            read_recording(p)
        except InputError as exc:
            with pytest.raises(InputError) as got:
                list(open_recording(p).blocks(block_s))
            assert str(got.value) == str(exc)
            continue
        assert_stream_equals_read(p, block_s)


def _rewrite(src: Path, dst: Path, order) -> None:
    """The messages of ``src`` in another file order, written by the mcap library."""
    with open(src, "rb") as fh:
        rd = make_reader(fh)
        summ = rd.get_summary()
        msgs = [
            (m.channel_id, m.log_time, m.data)
            for _s, _c, m in rd.iter_messages(log_time_order=False)
        ]
        md = list(rd.iter_metadata())
        att = list(rd.iter_attachments())
    with open(dst, "wb") as fh:
        w = Writer(fh, chunk_size=64 * 1024)
        w.start(profile="toolkit", library="test")
        for m in md:
            w.add_metadata(m.name, m.metadata)
        for a in att:
            w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        sid = {s.id: w.register_schema(s.name, s.encoding, s.data) for s in summ.schemas.values()}
        cid = {
            c.id: w.register_channel(c.topic, c.message_encoding, sid[c.schema_id], c.metadata)
            for c in summ.channels.values()
        }
        for i in order(len(msgs)):
            ch, t, data = msgs[i]
            w.add_message(cid[ch], t, data, t)
        w.finish()


def _halves_swapped(n: int):
    return list(range(n // 2, n)) + list(range(n // 2))


def test_chunks_out_of_time_order_with_a_true_index(mid_sim, tmp_path) -> None:
    """The mcap Writer's chunk index is right: the stream waits for the early chunks."""
    path = tmp_path / "swapped.mcap"
    _rewrite(mid_sim, path, _halves_swapped)
    ref = read_recording(path)
    assert ref.report.dropped_per_topic[S.GYRO.topic].get("out_of_order_fixed", 0) > 0
    for block_s in (7.0, 3600.0):
        assert_stream_equals_read(path, block_s)


def test_out_of_order_beyond_the_look_ahead_is_reported(long_sim, tmp_path) -> None:
    """Without an index the stream cannot wait for data it does not know about: the rows that
    come after their block was delivered are dropped and reported as lost, never silently."""
    full = tmp_path / "swapped.mcap"
    _rewrite(long_sim, full, _halves_swapped)  # halves longer than the calibration window
    blob = full.read_bytes()
    cut = tmp_path / "swapped_cut.mcap"
    cut.write_bytes(blob[: int(len(blob) * 0.98)])  # the summary is gone
    ref = read_recording(cut)
    rs = open_recording(cut)
    got = {t: 0 for t in ref.channels}
    for blk in rs.blocks(600.0):
        for t, cd in blk.items():
            got[t] += len(cd)
    rep = rs.report
    late = {t: d.get("late", 0) for t, d in rep.dropped_per_topic.items()}
    assert late[S.GYRO.topic] > 0
    assert rep.damaged and rep.lost_messages() >= sum(late.values())
    assert any("arrived after the block holding their time" in line for line in rep.issues)
    for t, cd in ref.channels.items():
        # every row read_recording keeps is delivered or counted late (the duplicates a
        # whole-file read removes among them are late rows here)
        assert got[t] <= len(cd) <= got[t] + late.get(t, 0), t


def test_a_first_hour_unlike_the_rest_is_said(tmp_path) -> None:
    """Gaps are judged with the first hour's nominal period; the end check says when the
    whole recording's median spacing is another (the rows are the same)."""
    from toolkit.telemetry.schema import ChannelData
    from toolkit.telemetry.writer import write_recording

    # 10 Hz for the first 2 h, then 20 Hz for 3 h: the whole median is 50 ms, the window's 100 ms
    t = np.concatenate(
        [np.arange(1, 72_001) * 100_000_000, 7_200 * NS_PER_S + np.arange(1, 216_001) * 50_000_000]
    ).astype(np.int64)
    v = np.random.default_rng(2).normal(scale=1e-4, size=(len(t), 3))
    path = tmp_path / "rates.mcap"
    write_recording(path, {S.GYRO.topic: ChannelData(S.GYRO, t, v)})
    ref = read_recording(path)
    rs = open_recording(path)
    blocks = list(rs.blocks(3600.0))
    rows = np.concatenate([b[S.GYRO.topic].t_ns for b in blocks])
    assert np.array_equal(rows, ref.channels[S.GYRO.topic].t_ns)
    said = [ln for ln in rs.report.issues if "nominal period of the first" in ln]
    assert len(said) == 1 and "0.050 s" in said[0] and "0.100 s" in said[0]
