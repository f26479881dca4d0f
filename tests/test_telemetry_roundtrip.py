"""Writer <-> reader round trip, checked against the mcap library, mcap-protobuf-support and rerun."""

from __future__ import annotations

import hashlib
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from test_telemetry_fixtures import synthetic_channels, synthetic_events, synthetic_pose

from toolkit import __version__
from toolkit.config import filter_config, load_scenario
from toolkit.errors import InputError
from toolkit.telemetry import metadata as M
from toolkit.telemetry import records as R_
from toolkit.telemetry import recover as R
from toolkit.telemetry import schema as S
from toolkit.telemetry import writer as W
from toolkit.telemetry.reader import read_filter_config, read_recording, require_channels
from toolkit.telemetry.writer import Event, write_recording

DURATION_S = 300.0
EPOCH_NS = 1_773_964_800_000_000_000  # 2026-03-20T00:00:00Z


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    rng = np.random.default_rng(7)
    sc = load_scenario("paper")
    chans = synthetic_channels(DURATION_S, rng)
    pt, pq = synthetic_pose(DURATION_S, rng)
    ev = synthetic_events(DURATION_S)
    path = tmp_path_factory.mktemp("rec") / "rt.mcap"
    kw = dict(
        scenario_toml=sc.source_toml,
        filter_config=filter_config(sc),
        metadata={"operator": "test", "run": "7"},
        events=ev,
        pose_t_ns=pt,
        pose_q_BL=pq,
        chunk_size=64 * 1024,
        epoch_ns=EPOCH_NS,
    )
    summary = write_recording(path, chans, **kw)
    return dict(path=path, chans=chans, pose=(pt, pq), events=ev, sc=sc, kw=kw, summary=summary)


def test_round_trip_arrays_bitwise(recording):
    data = read_recording(recording["path"])
    assert not data.report.damaged, data.report.damage
    for topic, cd in recording["chans"].items():
        got = data.channels[topic]
        np.testing.assert_array_equal(got.t_ns, cd.t_ns)
        assert got.values.tobytes() == cd.values.tobytes(), topic  # bitwise
        assert data.report.messages_per_topic[topic] == len(cd)
    assert data.report.dropped_per_topic == {}
    assert data.total_messages == sum(recording["summary"].messages_per_topic.values())


def test_metadata_attachment_and_filter_config(recording):
    data = read_recording(recording["path"])
    sc = recording["sc"]
    assert data.scenario_toml == sc.source_toml
    md = data.metadata[S.METADATA_NAME]
    assert md["toolkit_version"] == __version__ and md["schema_version"] == S.SCHEMA_VERSION
    assert md["scenario_toml"] == sc.source_toml
    assert float(md["orbit.altitude_m"]) == sc.orbit.altitude_m
    assert data.metadata[W.USER_METADATA_NAME] == {"operator": "test", "run": "7"}
    assert data.filter_config == filter_config(sc)  # repr of floats round-trips exactly
    assert read_filter_config(data.metadata[W.FILTER_METADATA_NAME]) == filter_config(sc)
    with open(recording["path"], "rb") as fh:
        rd = make_reader(fh)
        att = list(rd.iter_attachments())
    assert [a.name for a in att] == [S.ATTACHMENT_NAME]
    assert att[0].media_type == "application/toml" and att[0].data.decode() == sc.source_toml
    assert att[0].create_time == 0 and att[0].log_time == 0


def test_events_round_trip(recording):
    data = read_recording(recording["path"])
    assert data.events == sorted(recording["events"], key=lambda e: e.t_ns)


def test_mcap_library_reads_everything(recording):
    """The mcap library's own reader and protobuf decoder agree with our reader."""
    data = read_recording(recording["path"])
    with open(recording["path"], "rb") as fh:
        rd = make_reader(fh, validate_crcs=True, decoder_factories=[DecoderFactory()])
        hdr = rd.get_header()
        assert hdr.profile == S.PROFILE
        summ = rd.get_summary()
        assert summ.statistics.message_count == data.total_messages
        per: dict[str, list] = {}
        last_t = -1
        for schema, channel, msg, dec in rd.iter_decoded_messages(log_time_order=False):
            assert msg.log_time >= last_t  # written in time order across channels
            last_t = msg.log_time
            assert msg.publish_time == msg.log_time
            per.setdefault(channel.topic, []).append((msg, dec, schema))
    for topic, cd in recording["chans"].items():
        rows = per[topic]
        assert [m.sequence for m, _, _ in rows] == list(range(len(cd)))
        vals = np.array([[float(getattr(d, f)) for f in cd.spec.field_names] for _, d, _ in rows])
        np.testing.assert_array_equal(vals, data.channels[topic].values)
        assert rows[0][2].encoding == "protobuf" and rows[0][2].name == cd.spec.full_name
    pt, pq = recording["pose"]
    poses = per[S.POSE_TOPIC]
    assert poses[0][2].name == "foxglove.PoseInFrame"
    np.testing.assert_array_equal([m.log_time for m, _, _ in poses], pt + EPOCH_NS)
    got_q = np.array(
        [
            [d.pose.orientation.x, d.pose.orientation.y, d.pose.orientation.z, d.pose.orientation.w]
            for _, d, _ in poses
        ]
    )
    np.testing.assert_array_equal(got_q, pq)
    assert all(d.frame_id == "lvlh" and d.pose.position.x == 0 for _, d, _ in poses)
    stamps = [d.timestamp.seconds * 10**9 + d.timestamp.nanos for _, d, _ in poses]
    assert stamps == (pt + EPOCH_NS).tolist()
    logs = per[S.EVENTS_TOPIC]
    assert [d.message for _, d, _ in logs] == [e.text for e in recording["events"]]
    assert logs[0][2].name == "foxglove.Log"


def test_chunked_indexed_summary(recording):
    with open(recording["path"], "rb") as fh:
        summ = make_reader(fh).get_summary()
    assert len(summ.chunk_indexes) > 3
    assert all(ci.compression == "zstd" for ci in summ.chunk_indexes)
    assert all(ci.message_index_offsets for ci in summ.chunk_indexes)
    assert len(summ.metadata_indexes) == 4 and len(summ.attachment_indexes) == 1
    starts = [ci.message_start_time for ci in summ.chunk_indexes]
    assert starts == sorted(starts)


def test_deterministic_bytes(recording, tmp_path):
    p2 = tmp_path / "again.mcap"
    # a fresh, equal copy of the inputs: same bytes out
    chans = {
        k: S.ChannelData(v.spec, v.t_ns.copy(), v.values.copy())
        for k, v in recording["chans"].items()
    }
    write_recording(p2, chans, **recording["kw"])
    assert p2.read_bytes() == recording["path"].read_bytes()


def test_ties_stable_by_channel_order(tmp_path):
    """Same time on two channels: the earlier channel of schema.CHANNELS comes first."""
    t = np.array([10, 20], dtype=np.int64)
    chans = {
        S.HORIZON.topic: S.ChannelData(S.HORIZON, t, np.zeros((2, 2))),
        S.GYRO.topic: S.ChannelData(S.GYRO, t, np.zeros((2, 3))),
    }
    p = tmp_path / "ties.mcap"
    write_recording(p, chans)
    with open(p, "rb") as fh:
        topics = [c.topic for _, c, _ in make_reader(fh).iter_messages(log_time_order=False)]
    assert topics == [S.GYRO.topic, S.HORIZON.topic, S.GYRO.topic, S.HORIZON.topic]


def test_input_never_modified(recording):
    before = hashlib.sha256(recording["path"].read_bytes()).hexdigest()
    mtime = recording["path"].stat().st_mtime_ns
    read_recording(recording["path"])
    assert hashlib.sha256(recording["path"].read_bytes()).hexdigest() == before
    assert recording["path"].stat().st_mtime_ns == mtime


@pytest.mark.parametrize("exc", [RuntimeError("disk full"), KeyboardInterrupt()])
def test_no_half_written_output(recording, tmp_path, monkeypatch, exc):
    """A failure mid-write (after part of the file went to the temporary) leaves nothing behind."""
    out = tmp_path / "out.mcap"
    real_fsync = W.os.fsync

    def boom(fd):
        raise exc

    monkeypatch.setattr(W.os, "fsync", boom)
    with pytest.raises(type(exc)):
        write_recording(out, recording["chans"], **recording["kw"])
    monkeypatch.setattr(W.os, "fsync", real_fsync)
    assert list(tmp_path.iterdir()) == []
    # an existing file under the final name survives a failed overwrite untouched
    out.write_bytes(b"old")
    monkeypatch.setattr(W.os, "fsync", boom)
    with pytest.raises(type(exc)):
        write_recording(out, recording["chans"], **recording["kw"])
    assert out.read_bytes() == b"old" and sorted(tmp_path.iterdir()) == [out]


def test_writer_rejects_bad_input(tmp_path):
    cd = S.ChannelData(S.GYRO, np.array([1], np.int64), np.zeros((1, 3)))
    with pytest.raises(InputError, match="unknown channel '/gyro'"):
        write_recording(tmp_path / "a.mcap", {"/gyro": cd})
    with pytest.raises(InputError, match="/sensors/horizon"):
        write_recording(tmp_path / "a.mcap", {S.HORIZON.topic: cd})
    neg = S.ChannelData(S.GYRO, np.array([-1], np.int64), np.zeros((1, 3)))
    with pytest.raises(InputError, match="negative"):
        write_recording(tmp_path / "a.mcap", {S.GYRO.topic: neg})
    with pytest.raises(InputError, match="together"):
        write_recording(tmp_path / "a.mcap", {S.GYRO.topic: cd}, pose_t_ns=np.array([1]))
    assert list(tmp_path.iterdir()) == []
    # a missing directory is created, as for every output
    write_recording(tmp_path / "new" / "dir" / "a.mcap", {S.GYRO.topic: cd})
    assert (tmp_path / "new" / "dir" / "a.mcap").is_file()
    (tmp_path / "f").write_text("x")
    with pytest.raises(InputError, match="is a file, not a directory"):
        write_recording(tmp_path / "f" / "a.mcap", {S.GYRO.topic: cd})


def test_event_like_objects_and_levels(tmp_path):
    class E:  # any object with t_ns, level, text
        def __init__(self, t, lv, tx):
            self.t_ns, self.level, self.text = t, lv, tx

    p = tmp_path / "ev.mcap"
    write_recording(p, {}, events=[E(5, "WARN", "w"), E(1, "error", "e"), E(3, "odd", "u")])
    ev = read_recording(p).events
    assert ev == [Event(1, "error", "e"), Event(3, "unknown", "u"), Event(5, "warning", "w")]


def test_require_channels(recording):
    data = read_recording(recording["path"], topics=[S.GYRO.topic])
    assert set(data.channels) == {S.GYRO.topic}
    require_channels(data, [S.GYRO.topic])
    with pytest.raises(InputError) as ei:
        require_channels(data, [S.GYRO.topic, S.HORIZON.topic])
    msg = str(ei.value)
    assert "/sensors/horizon is missing" in msg and "/sensors/gyro" in msg and "\n" not in msg


def test_topic_filter_matches_full_read(recording):
    full = read_recording(recording["path"])
    part = read_recording(recording["path"], topics=[S.SUN.topic])
    np.testing.assert_array_equal(
        part.channels[S.SUN.topic].values, full.channels[S.SUN.topic].values
    )


def test_read_filter_config_errors():
    fc = filter_config(load_scenario("paper"))
    md = W.filter_metadata(fc)
    assert "sigma_n_roll_rad" in md and "sigma_n" not in md  # one key per value
    assert read_filter_config({}) is None
    assert read_filter_config({W.FILTER_METADATA_NAME: md}) == fc
    with pytest.raises(InputError, match="sigma_n_pitch_rad"):
        read_filter_config({**md, "sigma_n_pitch_rad": "1,2"})
    with pytest.raises(InputError, match="'t_update_s' is missing"):
        read_filter_config({k: v for k, v in md.items() if k != "t_update_s"})
    legacy = M.encode_filter_legacy(fc)  # the form of recordings written before
    assert read_filter_config(legacy) == fc
    with pytest.raises(InputError, match="sigma_n"):
        read_filter_config({**legacy, "sigma_n": "1,2"})


def test_compiled_kernels_match_python_reference():
    rng = np.random.default_rng(3)
    # record copy kernel
    src = rng.integers(0, 256, 500).astype(np.uint8)
    lengths = rng.integers(1, 20, 20).astype(np.int64)
    starts = rng.integers(0, 480, 20).astype(np.int64)
    a = np.zeros(int(lengths.sum()), np.uint8)
    b = np.zeros_like(a)
    W._gather_records(src, starts, lengths, a)
    W._gather_records.py_func(src, starts, lengths, b)
    expected = np.concatenate([src[s : s + n] for s, n in zip(starts, lengths, strict=True)])
    np.testing.assert_array_equal(a, expected)
    np.testing.assert_array_equal(b, expected)
    # record walker on a real chunk: against the mcap library's parse
    chans = synthetic_channels(20.0, rng)
    payloads = S.encode_rows(S.GYRO, chans[S.GYRO.topic].values)
    recs = R_.message_records(4, chans[S.GYRO.topic].t_ns, payloads)
    buf = np.concatenate(
        [recs.reshape(-1), np.frombuffer(b"\x03" + (5).to_bytes(8, "little") + b"abcde", np.uint8)]
    )
    for fn in (R._walk_records, R._walk_records.py_func):
        chan, logt, poff, plen, roff, oop, ooff, olen, bad = fn(buf)
        assert bad == -1 and set(chan.tolist()) == {4}
        np.testing.assert_array_equal(logt, chans[S.GYRO.topic].t_ns)
        assert oop.tolist() == [3] and olen.tolist() == [5]
        raw = np.stack([buf[o : o + n] for o, n in zip(poff, plen, strict=True)])
        np.testing.assert_array_equal(raw, payloads)
        chan2, *_, bad2 = fn(buf[:-3])  # truncated last record: stops there
        assert bad2 == len(recs.reshape(-1)) and len(chan2) == len(chan)
    vals, ok = R.decode_fixed(S.GYRO, payloads)
    ref, ref_ok = S.decode_rows(S.GYRO, [bytes(p) for p in payloads])
    assert ok.all() and ref_ok.all()
    np.testing.assert_array_equal(vals, ref)


def test_readme_documents_every_field():
    text = (Path(__file__).resolve().parents[1] / "recordings" / "README.md").read_text()
    for ch in S.CHANNELS:
        assert ch.topic in text and ch.message in text
        for f in ch.fields:
            assert f"`{f.name}`" in text, f"{ch.topic}.{f.name} missing from recordings/README.md"
    for name in (
        S.POSE_TOPIC,
        S.FRAME_TOPIC,
        S.EVENTS_TOPIC,
        "/estimate/<filter>/frame",
        "toolkit.time",
        S.METADATA_NAME,
        W.FILTER_METADATA_NAME,
        S.ATTACHMENT_NAME,
    ):
        assert name in text


def _rerun() -> str:
    # the rerun CLI ships with rerun-sdk, a core dependency: missing is a failure, not a skip
    from toolkit.viz.view import rerun_executable

    return rerun_executable()


def test_rerun_mcap_info_and_convert(recording, tmp_path):
    exe = _rerun()
    info = subprocess.run(
        [exe, "mcap", "info", str(recording["path"])], capture_output=True, text=True, timeout=120
    )
    assert info.returncode == 0, info.stderr
    for topic in list(recording["chans"]) + [S.POSE_TOPIC, S.EVENTS_TOPIC]:
        assert topic in info.stdout
    assert "toolkit" in info.stdout  # profile
    rrd = tmp_path / "rt.rrd"
    conv = subprocess.run(
        [exe, "mcap", "convert", str(recording["path"]), "-o", str(rrd)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert conv.returncode == 0, conv.stderr
    assert rrd.stat().st_size > 0
    pr = subprocess.run(
        [exe, "rrd", "print", str(rrd)], capture_output=True, text=True, timeout=300
    )
    assert pr.returncode == 0, pr.stderr
    rows: dict[tuple[str, str], int] = {}
    for m in re.finditer(r"with (\d+) rows .*? - (\S+) - data columns: \[([^\]]*)\]", pr.stdout):
        key = (m.group(2), m.group(3))
        rows[key] = rows.get(key, 0) + int(m.group(1))
    for topic, cd in recording[
        "chans"
    ].items():  # every message became one row of its protobuf struct
        assert rows[(topic, f"{cd.spec.full_name}:message")] == len(cd)
    pose_rows = sum(
        n
        for (ent, cols), n in rows.items()
        if ent == S.POSE_TOPIC and "InstancePoses3D:quaternions" in cols
    )
    assert pose_rows == len(recording["pose"][0])
    full = subprocess.run(
        [exe, "rrd", "print", "-vvv", str(rrd)], capture_output=True, text=True, timeout=300
    )
    assert full.returncode == 0, full.stderr
    for ch in S.CHANNELS:  # the protobuf field names survive as struct fields
        for f in ch.fields:
            assert f'"{f.name}"' in full.stdout, f.name


def test_foxglove_schema_sets_equal_mcap_protobuf_support() -> None:
    """The writer builds the foxglove FileDescriptorSets itself; they equal the mcap library's."""
    from foxglove_schemas_protobuf.Log_pb2 import Log
    from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
    from mcap_protobuf.schema import build_file_descriptor_set

    from toolkit.telemetry.foxglove import schema_data as _foxglove_schema

    for cls in (PoseInFrame, Log):
        assert _foxglove_schema(cls) == build_file_descriptor_set(cls).SerializeToString()


def test_reader_does_not_import_the_writer() -> None:
    """The record layout is shared from telemetry.records; the reader needs nothing of the writer."""
    import ast

    src = (Path(__file__).resolve().parents[1] / "toolkit" / "telemetry" / "reader.py").read_text()
    mods = set()
    for node in ast.walk(ast.parse(src)):
        if isinstance(node, ast.ImportFrom) and node.module:
            mods.add(node.module)
            mods.update(f"{node.module}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            mods.update(a.name for a in node.names)
    assert not any(m.startswith("toolkit.telemetry.writer") for m in mods), mods
