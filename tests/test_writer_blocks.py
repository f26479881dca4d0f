"""RecordingWriter: the same bytes as write_recording whatever the block split.

The reference is :func:`write_recording` with everything in one call (its bytes are
checked against the mcap library by the round-trip tests, and were checked equal to the
writer before RecordingWriter existed); the blocks split the same data at times,
including splits exactly at sample times and blocks far shorter than a chunk.
"""

from __future__ import annotations

import numpy as np
import pytest
from mcap.reader import make_reader
from test_telemetry_fixtures import synthetic_channels, synthetic_events, synthetic_pose

from toolkit import NS_PER_S
from toolkit.config import filter_config, load_scenario
from toolkit.errors import InputError
from toolkit.telemetry.schema import ChannelData
from toolkit.telemetry.writer import FrameChannel, RecordingWriter, estimate_frame, write_recording

DURATION_S = 400.0
EPOCH_NS = 1_773_964_800_000_000_000


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(8)
    sc = load_scenario("paper")
    chans = synthetic_channels(DURATION_S, rng)
    pt, pq = synthetic_pose(DURATION_S, rng)
    fr = estimate_frame("ekf", pt[::3] + 50_000_000, pq[::3])
    return {
        "chans": chans,
        "pose": (pt, pq),
        "frame": fr,
        "events": synthetic_events(DURATION_S),
        "kw": {
            "scenario_toml": sc.source_toml,
            "filter_config": filter_config(sc),
            "metadata": {"producer": "test"},
            "epoch_ns": EPOCH_NS,
        },
    }


def _cut(t: np.ndarray, lo: int, hi: int) -> slice:
    return slice(int(np.searchsorted(t, lo, side="left")), int(np.searchsorted(t, hi, side="left")))


def _blocks(data, edges_ns):
    """The data split at the edges: samples with lo <= t < hi in each block."""
    pt, pq = data["pose"]
    fr = data["frame"]
    bounds = [-1, *edges_ns, 1 << 62]
    for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):
        chans = {}
        for topic, cd in data["chans"].items():
            s = _cut(cd.t_ns, lo, hi)
            chans[topic] = ChannelData(cd.spec, cd.t_ns[s], cd.values[s])
        sp, sf = _cut(pt, lo, hi), _cut(fr.t_ns, lo, hi)
        ev = [e for e in data["events"] if lo <= e.t_ns < hi]
        yield (
            chans,
            (pt[sp], pq[sp]),
            FrameChannel(fr.topic, fr.child_frame_id, fr.t_ns[sf], fr.q_BL[sf]),
            ev,
        )


def _whole(data, path, chunk_size):
    pt, pq = data["pose"]
    write_recording(
        path,
        data["chans"],
        events=data["events"],
        pose_t_ns=pt,
        pose_q_BL=pq,
        frames=[data["frame"]],
        chunk_size=chunk_size,
        **data["kw"],
    )
    return path.read_bytes()


SPLITS = {
    # one block per 7 s, edges between sample times
    "7 s": np.arange(1, 60) * 7 * NS_PER_S + 30_000_000,
    # edges exactly at the 1 s epochs (horizon, sun, navigation, truth, events share them)
    "at epochs": np.arange(1, 40) * 10 * NS_PER_S,
    # ragged: from a tenth of a second (one gyro sample) to 2 minutes
    "ragged": np.cumsum([100_000_000, 1, 50 * NS_PER_S, 120 * NS_PER_S, 7 * NS_PER_S]),
}


@pytest.mark.parametrize("split", SPLITS)
@pytest.mark.parametrize("events_with_blocks", [False, True])
@pytest.mark.parametrize("chunk_size", [3000, 128 * 1024])
def test_blocks_give_the_bytes_of_one_call(data, tmp_path, split, events_with_blocks, chunk_size):
    ref = _whole(data, tmp_path / "whole.mcap", chunk_size)
    path = tmp_path / "blocks.mcap"
    up_front = [] if events_with_blocks else data["events"]
    if events_with_blocks:  # the first event must be known before the channel table
        up_front = data["events"][:1]
    with RecordingWriter(path, events=up_front, chunk_size=chunk_size, **data["kw"]) as w:
        for chans, (pt, pq), fr, ev in _blocks(data, SPLITS[split]):
            if events_with_blocks:
                ev = [e for e in ev if e is not data["events"][0]]
            else:
                ev = []
            w.write_block(chans, pose_t_ns=pt, pose_q_BL=pq, frames=[fr], events=ev)
        summary = w.close()
    assert path.read_bytes() == ref
    assert summary.bytes == len(ref)
    assert (
        sum(summary.messages_per_topic.values())
        == make_reader(open(path, "rb")).get_summary().statistics.message_count
    )


def test_a_block_reaching_back_is_refused_and_nothing_appears(data, tmp_path):
    path = tmp_path / "x.mcap"
    g = data["chans"]["/sensors/gyro"]
    with pytest.raises(InputError, match="blocks must be in time order"):
        with RecordingWriter(path, **data["kw"]) as w:
            w.write_block({g.topic: ChannelData(g.spec, g.t_ns[10:20], g.values[10:20])})
            w.write_block({g.topic: ChannelData(g.spec, g.t_ns[5:8], g.values[5:8])})
    assert not path.exists()
    assert not list(tmp_path.iterdir())  # no temporary file left


def test_a_channel_not_in_the_first_block_is_refused(data, tmp_path):
    path = tmp_path / "x.mcap"
    g = data["chans"]["/sensors/gyro"]
    h = data["chans"]["/sensors/horizon"]
    with pytest.raises(InputError, match="not in the first block"):
        with RecordingWriter(path, **data["kw"]) as w:
            w.write_block({g.topic: g})
            w.write_block({h.topic: h})
    assert not path.exists()


def test_samples_at_the_previous_blocks_last_time_are_merged(data, tmp_path):
    """A block may start at the time the previous one ended (a control tick and a sensor
    sample at the same instant from two simulator blocks): ties still go by channel order."""
    g = data["chans"]["/sensors/gyro"]
    h = data["chans"]["/sensors/horizon"]
    t_edge = int(h.t_ns[5])
    ref = tmp_path / "ref.mcap"
    write_recording(ref, {g.topic: g, h.topic: h}, **data["kw"])
    path = tmp_path / "x.mcap"
    with RecordingWriter(path, **data["kw"]) as w:
        gs, hs = g.t_ns <= t_edge, h.t_ns < t_edge  # gyro at t_edge in the first block,
        w.write_block(  # the horizon sample at t_edge in the second
            {
                g.topic: ChannelData(g.spec, g.t_ns[gs], g.values[gs]),
                h.topic: ChannelData(h.spec, h.t_ns[hs], h.values[hs]),
            }
        )
        w.write_block(
            {
                g.topic: ChannelData(g.spec, g.t_ns[~gs], g.values[~gs]),
                h.topic: ChannelData(h.spec, h.t_ns[~hs], h.values[~hs]),
            }
        )
    assert path.read_bytes() == ref.read_bytes()


def test_no_block_writes_an_empty_recording_like_write_recording(data, tmp_path):
    ref = tmp_path / "ref.mcap"
    write_recording(ref, {}, events=data["events"], **data["kw"])
    path = tmp_path / "x.mcap"
    with RecordingWriter(path, events=data["events"], **data["kw"]):
        pass
    assert path.read_bytes() == ref.read_bytes()
