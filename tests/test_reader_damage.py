"""Damaged recordings: every intact message recovered, exact or honest counts, nothing invented.

The reference for what a damaged file still holds is the intact file, read with the
mcap library (its summary's chunk indexes and its own chunk parser).
"""

from __future__ import annotations

import struct
import zlib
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
from toolkit.telemetry import schema as S
from toolkit.telemetry.reader import read_recording
from toolkit.telemetry.writer import write_recording

DURATION_S = 120.0
DATA = Path(__file__).parent / "data"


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
        for ci in summ.chunk_indexes:  # per chunk: byte range, message count per topic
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


def _write(tmp_path: Path, blob: bytes, name: str = "d.mcap") -> Path:
    p = tmp_path / name
    p.write_bytes(bytes(blob))
    return p


def _check_subset(data, intact) -> dict[str, int]:
    """Every recovered row is an original row (as a multiset); returns kept counts per topic."""
    kept = {}
    for topic, cd in data.channels.items():
        got = Counter(zip(cd.t_ns.tolist(), map(bytes, cd.values), strict=False))
        assert not (got - intact["rows"][topic]), f"{topic}: invented rows"
        kept[topic] = len(cd)
    return kept


def _expected_in(intact, keep) -> Counter:
    exp: Counter = Counter()
    for a, b, cnt in intact["chunks"]:
        if keep(a, b):
            exp.update(cnt)
    return exp


def _read(path: Path):
    try:
        return read_recording(path)
    except InputError as exc:
        assert "\n" not in str(exc) and str(path) in str(exc)
        return None


def test_cut_at_half_keeps_every_complete_chunk_and_the_cut_chunks_head(intact, tmp_path):
    cut = len(intact["blob"]) // 2
    data = read_recording(_write(tmp_path, intact["blob"][:cut]))
    rep = data.report
    assert rep.damaged and any("it is cut" in d for d in rep.damage)
    kept = _check_subset(data, intact)
    exp = _expected_in(intact, lambda a, b: b <= cut)
    for topic, orig in intact["chans"].items():
        assert kept.get(topic, 0) >= exp[topic], topic
        got = data.channels[topic]  # a prefix: everything up to the last recovered time
        np.testing.assert_array_equal(got.t_ns, orig.t_ns[: len(got)])
        np.testing.assert_array_equal(got.values, orig.values[: len(got)])
    assert data.scenario_toml is not None and data.filter_config is not None  # the head survives
    # nothing says how much followed the cut: a lower bound, an open lost span of real width
    assert not rep.counts_exact and rep.lost_time_span_open
    a, z = rep.lost_time_span_ns
    last = max(int(cd.t_ns[-1]) for cd in data.channels.values() if len(cd))
    assert a <= last + 10**9 and z > a
    assert rep.input_summary(data.total_messages)["lost_messages"] is None  # not a fake exact 0


@pytest.mark.parametrize("with_summary", [True, False])
def test_corrupt_middle_chunk_loses_only_damaged_groups(intact, tmp_path, with_summary):
    k = len(intact["chunks"]) // 2
    a, b, cnt = intact["chunks"][k]
    blob = bytearray(intact["blob"])
    mid = (a + b) // 2
    blob[mid : mid + 8] = bytes(x ^ 0xFF for x in blob[mid : mid + 8])
    if not with_summary:  # drop the summary: counts from the chunk's message indexes
        blob = blob[: intact["summary_start"]]
    data = read_recording(_write(tmp_path, blob))
    rep = data.report
    assert rep.damaged and any(f"chunk at byte {a}" in d for d in rep.damage)
    kept = _check_subset(data, intact)
    others = _expected_in(intact, lambda x, y: x != a)
    for topic in intact["chans"]:
        n0 = len(intact["chans"][topic])
        assert kept[topic] >= others[topic]  # every other chunk, whole
        lost = rep.dropped_per_topic.get(topic, {}).get("damaged", 0)
        assert kept[topic] + lost == n0, topic  # exact: summary or message indexes
        assert rep.exact_per_topic[topic]
    assert rep.counts_exact == with_summary or rep.counts_exact
    assert sum(kept.values()) >= sum(others[t] for t in intact["chans"])


def test_no_summary_section_is_not_damage(intact, tmp_path):
    blob = bytearray(intact["blob"])
    fpos = len(blob) - 8 - 29
    struct.pack_into("<QQI", blob, fpos + 9, 0, 0, 0)  # footer: "no summary"
    data = read_recording(_write(tmp_path, blob))
    assert not data.report.damaged, data.report.damage
    for topic, cd in intact["chans"].items():
        np.testing.assert_array_equal(data.channels[topic].values, cd.values)


def test_bad_summary_crc_falls_back_to_scan(intact, tmp_path):
    blob = bytearray(intact["blob"])
    blob[intact["summary_start"] + 20] ^= 0x55
    data = read_recording(_write(tmp_path, blob))
    assert data.report.damaged and any("CRC" in d for d in data.report.damage)
    for topic, cd in intact["chans"].items():
        assert len(data.channels[topic]) == len(cd)


def test_summary_with_valid_crc_but_wrong_offsets(intact, tmp_path):
    """A chunk index pointing at the wrong byte (CRC recomputed) loses nothing: the data is
    scanned, the summary only counts."""
    blob = bytearray(intact["blob"])
    n = len(blob)
    fpos = n - 8 - 29
    pos = intact["summary_start"]
    while pos < fpos:
        op, ln = struct.unpack_from("<BQ", blob, pos)
        if op == 0x08:
            off = struct.unpack_from("<Q", blob, pos + 9 + 16)[0]
            struct.pack_into("<Q", blob, pos + 9 + 16, off + 123)
        pos += 9 + ln
    crc = zlib.crc32(
        bytes(blob[fpos : fpos + 25]), zlib.crc32(bytes(blob[intact["summary_start"] : fpos]))
    )
    struct.pack_into("<I", blob, fpos + 25, crc)
    data = read_recording(_write(tmp_path, blob))
    assert not data.report.damaged, data.report.damage
    for topic, cd in intact["chans"].items():
        np.testing.assert_array_equal(data.channels[topic].values, cd.values)


@pytest.mark.parametrize("edit", ["delete", "insert"])
def test_deletion_or_insertion_inside_a_chunk_keeps_the_next_chunk(intact, tmp_path, edit):
    k = len(intact["chunks"]) // 2
    a, b, cnt = intact["chunks"][k]
    blob = bytearray(intact["blob"])
    mid = (a + b) // 2
    if edit == "delete":
        del blob[mid : mid + 10]
    else:
        blob[mid:mid] = b"\x00\x05\x07"
    data = read_recording(_write(tmp_path, blob))
    rep = data.report
    kept = _check_subset(data, intact)
    others = _expected_in(intact, lambda x, y: x != a)
    for topic in intact["chans"]:
        n0 = len(intact["chans"][topic])
        assert kept[topic] >= others[topic], topic  # the next chunk is not lost with it
        lost = rep.dropped_per_topic.get(topic, {}).get("damaged", 0)
        assert kept[topic] + lost == n0  # the moved summary still counts exactly
    assert rep.counts_exact and any("moved" in i or "bytes from where" in i for i in rep.issues)


def test_one_byte_inserted_before_the_first_chunk(intact, tmp_path):
    """The channel table survives (its summary copy is found where the insertion moved it)."""
    first = intact["chunks"][0][0]
    blob = bytearray(intact["blob"])
    ch = blob.find(b"/sensors/horizon")  # inside a channel record
    assert 0 < ch < first
    blob[ch + 3 : ch + 3] = b"\x42"
    data = read_recording(_write(tmp_path, blob))
    for topic, cd in intact["chans"].items():
        np.testing.assert_array_equal(data.channels[topic].values, cd.values)
    assert data.report.counts_exact


def test_a_kept_duplicate_is_not_a_loss(tmp_path):
    rng = np.random.default_rng(4)
    chans = synthetic_channels(20.0, rng)
    g = chans[S.GYRO.topic]
    dup = S.ChannelData(
        S.GYRO, np.insert(g.t_ns, 5, g.t_ns[5]), np.insert(g.values, 5, g.values[5], axis=0)
    )
    chans[S.GYRO.topic] = dup
    p = tmp_path / "dup.mcap"
    write_recording(p, chans)
    data = read_recording(p)
    rep = data.report
    assert not rep.damaged and rep.lost_messages() == 0 and rep.counts_exact
    s = rep.input_summary(data.total_messages)
    assert s["lost_messages"] == 0 and s["duplicates_dropped"] == 1


def test_a_channel_that_lost_everything_is_still_counted(tmp_path):
    """The sun channel's two messages sit in one chunk; destroying it leaves the channel
    listed with 0 kept and exactly 2 lost."""
    rng = np.random.default_rng(5)
    chans = synthetic_channels(60.0, rng)
    sun = chans[S.SUN.topic]
    chans[S.SUN.topic] = S.ChannelData(S.SUN, sun.t_ns[:2], sun.values[:2])
    p = tmp_path / "sun.mcap"
    write_recording(p, chans, chunk_size=8192)
    blob = bytearray(p.read_bytes())
    with open(p, "rb") as fh:
        ci = make_reader(fh).get_summary().chunk_indexes[0]
    for i in range(ci.chunk_start_offset + 60, ci.chunk_start_offset + ci.chunk_length):
        blob[i] = 0  # the first chunk's compressed data, gone
    data = read_recording(_write(tmp_path, blob))
    rep = data.report
    assert rep.messages_per_topic[S.SUN.topic] == 0
    assert rep.dropped_per_topic[S.SUN.topic]["damaged"] == 2 and rep.exact_per_topic[S.SUN.topic]


def test_old_files_without_check_records_keep_unverified_messages(tmp_path):
    """A recording written before format 2 has no check records: a damaged chunk keeps the
    messages that parse, decode and are in time order, flagged unverified."""
    blob = bytearray((DATA / "legacy_v1_paper_60s.mcap").read_bytes())
    with open(DATA / "legacy_v1_paper_60s.mcap", "rb") as fh:
        ci = make_reader(fh).get_summary().chunk_indexes[0]
    i = ci.chunk_start_offset + ci.chunk_length - 200
    blob[i] ^= 0x01
    data = read_recording(_write(tmp_path, blob))
    rep = data.report
    assert rep.damaged
    if rep.unverified_messages:  # zstd decoded past the flip: values may be wrong, and said so
        assert any("cannot be verified" in x for x in rep.issues)
        assert (
            rep.input_summary(data.total_messages)["unverified_messages"] == rep.unverified_messages
        )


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
    data = _read(_write(tmp_path, blob, "rand.mcap"))
    if data is None:
        return
    rep = data.report
    kept = _check_subset(data, intact)
    changed = bytes(blob) != intact["blob"]
    for topic in intact["chans"]:
        n0 = len(intact["chans"][topic])
        lost = rep.dropped_per_topic.get(topic, {}).get("damaged", 0)
        assert kept.get(topic, 0) + lost <= n0  # nothing counted twice
        if kept.get(topic, 0) < n0:
            assert rep.damaged or rep.unknown_topics, (topic, rep.damage)
        if rep.exact_per_topic.get(topic):
            assert kept.get(topic, 0) + lost == n0, (topic, rep.damage)  # exact means exact
    if not changed:
        assert not rep.damaged
    assert rep.lost_messages_min <= sum(len(c) for c in intact["chans"].values()) * 2
    head_end = intact["chunks"][0][0]
    if not any(a < head_end for a, _ in touched):
        # every chunk that no damage touched (and that lies before the cut) is recovered
        exp = _expected_in(
            intact, lambda a, b: b <= cut_at and not any(x < b and y > a for x, y in touched)
        )
        for topic in intact["chans"]:
            assert kept.get(topic, 0) >= exp[topic], (topic, rep.damage)
