"""Damaged recordings: truncated, corrupted, summary-less. Partial results, exact counts, nothing invented.

The reference for what a damaged file still holds is the intact file, read with the
mcap library (its summary's chunk indexes and its own chunk parser).
"""

from __future__ import annotations

import struct
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk
from test_telemetry_fixtures import synthetic_channels, synthetic_events, synthetic_pose

from toolkit.config import filter_config, load_scenario
from toolkit.errors import InputError
from toolkit.telemetry.reader import read_recording
from toolkit.telemetry.writer import write_recording

DURATION_S = 120.0


@pytest.fixture(scope="module")
def intact(tmp_path_factory):
    rng = np.random.default_rng(21)
    sc = load_scenario("paper")
    chans = synthetic_channels(DURATION_S, rng)
    pt, pq = synthetic_pose(DURATION_S, rng)
    path = tmp_path_factory.mktemp("dmg") / "intact.mcap"
    write_recording(
        path,
        chans,
        scenario_toml=sc.source_toml,
        filter_config=filter_config(sc),
        events=synthetic_events(DURATION_S),
        pose_t_ns=pt,
        pose_q_BL=pq,
        chunk_size=8 * 1024,
    )
    blob = path.read_bytes()
    with open(path, "rb") as fh:
        rd = make_reader(fh)
        summ = rd.get_summary()
        topic_of = {cid: c.topic for cid, c in summ.channels.items()}
        chunks = []
        for ci in (
            summ.chunk_indexes
        ):  # per chunk: byte range and message count per topic (mcap's parser)
            fh.seek(ci.chunk_start_offset + 9)
            ch = Chunk.read(ReadDataStream(fh))
            cnt = Counter(
                topic_of[m.channel_id] for m in breakup_chunk(ch) if isinstance(m, Message)
            )
            chunks.append((ci.chunk_start_offset, ci.chunk_start_offset + ci.chunk_length, cnt))
        summary_start = struct.unpack_from("<Q", blob, len(blob) - 8 - 20)[0]
    rows = {
        t: Counter(zip(cd.t_ns.tolist(), map(bytes, cd.values), strict=False))
        for t, cd in chans.items()
    }
    assert len(chunks) > 10
    return dict(
        path=path, blob=blob, chans=chans, rows=rows, chunks=chunks, summary_start=summary_start
    )


def _check_subset(data, intact) -> dict[str, int]:
    """Every recovered row is an original row (as a multiset); returns kept counts per topic."""
    kept = {}
    for topic, cd in data.channels.items():
        got = Counter(zip(cd.t_ns.tolist(), map(bytes, cd.values), strict=False))
        assert not (got - intact["rows"][topic]), f"{topic}: invented rows"
        kept[topic] = len(cd)
    return kept


def _expected_complete(intact, cut: int) -> Counter:
    exp: Counter = Counter()
    for _a, b, cnt in intact["chunks"]:
        if b <= cut:
            exp.update(cnt)
    return exp


def _read(path: Path):
    try:
        return read_recording(path)
    except InputError as exc:
        assert "\n" not in str(exc) and str(path) in str(exc)
        return None


def test_cut_at_half_recovers_every_complete_chunk(intact, tmp_path):
    cut = len(intact["blob"]) // 2
    p = tmp_path / "half.mcap"
    p.write_bytes(intact["blob"][:cut])
    data = read_recording(p)
    rep = data.report
    assert rep.damaged and any("nothing readable after byte" in d for d in rep.damage)
    kept = _check_subset(data, intact)
    exp = _expected_complete(intact, cut)
    for topic in intact["chans"]:
        assert kept.get(topic, 0) == exp[topic], topic
        # a prefix: everything up to the last recovered time is there
        orig = intact["chans"][topic]
        got = data.channels[topic]
        np.testing.assert_array_equal(got.t_ns, orig.t_ns[: len(got)])
        np.testing.assert_array_equal(got.values, orig.values[: len(got)])
    assert data.scenario_toml is not None and data.filter_config is not None  # the head survives
    assert rep.lost_bytes > 0


@pytest.mark.parametrize("with_summary", [True, False])
def test_corrupt_middle_chunk_loses_only_that_chunk(intact, tmp_path, with_summary):
    k = len(intact["chunks"]) // 2
    a, b, cnt = intact["chunks"][k]
    blob = bytearray(intact["blob"])
    mid = (a + b) // 2
    blob[mid : mid + 8] = bytes(x ^ 0xFF for x in blob[mid : mid + 8])
    if not with_summary:  # drop the summary: sequential scan, counts from the message indexes
        blob = blob[: intact["summary_start"]]
    p = tmp_path / "mid.mcap"
    p.write_bytes(bytes(blob))
    data = read_recording(p)
    rep = data.report
    assert rep.damaged
    assert any(f"chunk at byte {a}" in d for d in rep.damage)
    kept = _check_subset(data, intact)
    for topic in intact["chans"]:
        n0 = len(intact["chans"][topic])
        assert kept[topic] == n0 - cnt[topic]
        lost = rep.dropped_per_topic.get(topic, {}).get("damaged", 0)
        assert lost == cnt[topic]
        assert kept[topic] + lost == n0
    assert rep.lost_bytes >= b - a
    t0 = min(int(intact["chans"][t].t_ns.min()) for t in intact["chans"])
    assert rep.lost_time_span_ns is not None and rep.lost_time_span_ns[0] >= t0


def test_no_summary_section_is_not_damage(intact, tmp_path):
    blob = bytearray(intact["blob"])
    fpos = len(blob) - 8 - 29
    struct.pack_into("<QQI", blob, fpos + 9, 0, 0, 0)  # footer: "no summary"
    p = tmp_path / "nosum.mcap"
    p.write_bytes(bytes(blob))
    data = read_recording(p)
    assert not data.report.damaged, data.report.damage
    for topic, cd in intact["chans"].items():
        np.testing.assert_array_equal(data.channels[topic].values, cd.values)


def test_bad_summary_crc_falls_back_to_scan(intact, tmp_path):
    blob = bytearray(intact["blob"])
    blob[intact["summary_start"] + 20] ^= 0x55
    p = tmp_path / "crc.mcap"
    p.write_bytes(bytes(blob))
    data = read_recording(p)
    assert data.report.damaged and any("CRC" in d for d in data.report.damage)
    for topic, cd in intact["chans"].items():
        assert len(data.channels[topic]) == len(cd)


damage_ops = st.lists(
    st.tuples(st.floats(0.0, 1.0), st.binary(min_size=1, max_size=16)), min_size=0, max_size=3
)


@settings(
    derandomize=True,
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(cut=st.one_of(st.none(), st.floats(0.0, 1.0)), ops=damage_ops)
def test_random_damage_never_invents_and_never_crashes(intact, tmp_path, cut, ops):
    blob = bytearray(intact["blob"])
    n = len(blob)
    touched: list[tuple[int, int]] = []
    for frac, junk in ops:
        at = int(frac * (n - len(junk)))
        blob[at : at + len(junk)] = junk
        touched.append((at, at + len(junk)))
    cut_at = n if cut is None else int(cut * n)
    blob = blob[:cut_at]
    p = tmp_path / "rand.mcap"
    p.write_bytes(bytes(blob))
    data = _read(p)
    if data is None:
        return
    rep = data.report
    kept = _check_subset(data, intact)
    changed = bytes(blob) != intact["blob"]
    for topic in intact["chans"]:
        n0 = len(intact["chans"][topic])
        drops = sum(
            v for r, v in rep.dropped_per_topic.get(topic, {}).items() if r != "out_of_order_fixed"
        )
        assert kept.get(topic, 0) + drops <= n0 + 0  # nothing counted twice
        if kept.get(topic, 0) < n0:
            assert rep.damaged or rep.unknown_topics, (topic, rep.damage)
    if not changed:
        assert not rep.damaged
    summary_intact = cut_at == n and all(b <= intact["summary_start"] for _, b in touched)
    if summary_intact:  # exact accounting from the summary's statistics
        for topic in intact["chans"]:
            n0 = len(intact["chans"][topic])
            drops = sum(rep.dropped_per_topic.get(topic, {}).values())
            assert kept.get(topic, 0) + drops == n0, (topic, rep.dropped_per_topic.get(topic))
    head_end = intact["chunks"][0][0]
    if summary_intact or not any(a < head_end for a, _ in touched):
        # every chunk that no damage touched (and that lies before the cut) is recovered
        exp: Counter = Counter()
        for a, b, cnt in intact["chunks"]:
            if b <= cut_at and not any(x < b and y > a for x, y in touched):
                exp.update(cnt)
        for topic in intact["chans"]:
            assert kept.get(topic, 0) >= exp[topic], (topic, rep.damage)
