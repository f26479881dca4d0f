"""Absolute time: log_time = epoch + t (ns since the Unix epoch); the reader gives t back.

Independent references: numpy's datetime64 for ISO 8601 -> ns, the mcap library for the
log times in the file, and a recording written before format 2 (tests/data) for the
old layout.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from test_telemetry_fixtures import synthetic_channels, synthetic_events, synthetic_pose

from toolkit.config import (
    ConfigError,
    epoch_ns_of,
    filter_config,
    load_scenario,
    scenario_from_toml,
    utc_of_ns,
)
from toolkit.errors import InputError
from toolkit.telemetry import metadata as M
from toolkit.telemetry import schema as S
from toolkit.telemetry.reader import read_recording
from toolkit.telemetry.writer import write_recording

DATA = Path(__file__).parent / "data"
LEGACY = DATA / "legacy_v1_paper_60s.mcap"
GOLDEN = DATA / "golden_paper_60s.mcap"
EPOCH_NS = 1_773_964_800_000_000_000  # 2026-03-20T00:00:00Z


@pytest.mark.parametrize(
    "text",
    [
        "2026-03-20T00:00:00Z",
        "2027-03-01T12:00:00.250000Z",
        "1970-01-01T00:00:00",
        "2000-02-29T23:59:59+00:00",
    ],
)
def test_epoch_text_to_ns_matches_numpy(text: str) -> None:
    naive = text.removesuffix("Z").removesuffix("+00:00")
    ref = int(np.datetime64(naive, "ns").astype(np.int64))
    assert epoch_ns_of(text) == ref
    assert epoch_ns_of(utc_of_ns(ref)) == ref
    assert utc_of_ns(EPOCH_NS) == "2026-03-20T00:00:00Z"
    assert epoch_ns_of("2026-03-20T02:00:00+02:00") == EPOCH_NS  # an offset is converted


def test_epoch_before_1970_or_garbage_is_refused() -> None:
    with pytest.raises(ValueError):
        epoch_ns_of("1969-12-31T23:59:59Z")
    with pytest.raises(ConfigError, match=r"\[scenario\].epoch_utc"):
        load_scenario("paper", scenario={"epoch_utc": "yesterday"})


@pytest.fixture(scope="module")
def rec(tmp_path_factory):
    rng = np.random.default_rng(11)
    chans = synthetic_channels(120.0, rng)
    pt, pq = synthetic_pose(120.0, rng)
    ev = synthetic_events(120.0)
    p = tmp_path_factory.mktemp("ep") / "e.mcap"
    ws = write_recording(
        p, chans, events=ev, pose_t_ns=pt, pose_q_BL=pq, epoch_ns=EPOCH_NS, chunk_size=16 * 1024
    )
    return p, chans, pt, ev, ws


def test_log_times_are_epoch_plus_t(rec) -> None:
    p, chans, pt, ev, ws = rec
    assert ws.epoch_ns == EPOCH_NS and ws.t_start_ns < 10**12  # the summary's times stay relative
    per: dict[str, list[int]] = {}
    with open(p, "rb") as fh:
        rd = make_reader(fh)
        st = rd.get_summary().statistics
        for _sch, ch, msg in rd.iter_messages(log_time_order=False):
            assert msg.publish_time == msg.log_time
            per.setdefault(ch.topic, []).append(msg.log_time)
            assert ch.metadata == {M.CHANNEL_EPOCH_KEY: str(EPOCH_NS)}
        md = {m.name: m.metadata for m in rd.iter_metadata()}
    for topic, cd in chans.items():
        np.testing.assert_array_equal(per[topic], cd.t_ns + EPOCH_NS)
    np.testing.assert_array_equal(per[S.POSE_TOPIC], pt + EPOCH_NS)
    assert per[S.EVENTS_TOPIC] == sorted(e.t_ns + EPOCH_NS for e in ev)
    assert st.message_start_time >= EPOCH_NS
    assert md[M.TIME_NAME] == {"epoch_ns": str(EPOCH_NS), "epoch_utc": "2026-03-20T00:00:00Z"}


def test_reader_returns_times_relative_to_the_epoch(rec) -> None:
    p, chans, _pt, ev, _ws = rec
    data = read_recording(p)
    assert data.epoch_ns == EPOCH_NS and data.epoch_utc == "2026-03-20T00:00:00Z"
    for topic, cd in chans.items():
        np.testing.assert_array_equal(data.channels[topic].t_ns, cd.t_ns)
    assert [e.t_ns for e in data.events] == sorted(e.t_ns for e in ev)
    assert not data.report.damaged and not any("epoch" in i for i in data.report.issues)


def test_epoch_survives_a_lost_time_record(rec, tmp_path) -> None:
    """Each channel record repeats the epoch: a corrupt toolkit.time record costs nothing."""
    p, chans, *_ = rec
    blob = bytearray(p.read_bytes())
    i = blob.find(b"epoch_utc")
    blob[i : i + 9] = b"epoch_UTC"  # still a valid map, but the record is not the toolkit's
    j = blob.find(b"toolkit.time")
    blob[j : j + 12] = b"toolkit.tmie"
    q = tmp_path / "lost_time.mcap"
    q.write_bytes(bytes(blob))
    data = read_recording(q)
    assert data.epoch_ns == EPOCH_NS
    np.testing.assert_array_equal(data.channels[S.GYRO.topic].t_ns, chans[S.GYRO.topic].t_ns)


def test_recording_before_format_2_reads_with_epoch_0() -> None:
    old = read_recording(LEGACY)
    new = read_recording(GOLDEN)  # the same simulation, written with its epoch
    assert old.epoch_ns == 0 and old.epoch_utc == "1970-01-01T00:00:00Z"
    assert not old.report.damaged and not old.report.issues
    assert old.metadata[S.METADATA_NAME]["schema_version"] == "1"
    assert new.epoch_ns == load_scenario("paper").scenario.epoch_ns
    for topic, cd in new.channels.items():  # the filters see the same numbers
        np.testing.assert_array_equal(old.channels[topic].t_ns, cd.t_ns)
        np.testing.assert_allclose(old.channels[topic].values, cd.values, rtol=1e-9, atol=1e-300)
    assert old.filter_config == new.filter_config == filter_config(load_scenario("paper"))
    # its scenario (with the old [sun].epoch_utc) still loads, with that epoch
    sc = scenario_from_toml(old.scenario_toml)
    assert "[sun]" in old.scenario_toml and "epoch_utc" in old.scenario_toml.split("[sun]")[1]
    assert (
        sc.scenario.epoch_utc == "2026-03-20T00:00:00" and sc.sun.epoch_utc == sc.scenario.epoch_utc
    )
    with open(LEGACY, "rb") as fh:  # and its log times really are relative (the old layout)
        first = next(make_reader(fh).iter_messages(log_time_order=False))[2].log_time
    assert first < 10**12


def test_recording_before_format_2_replays(tmp_path) -> None:
    from toolkit.replay import ReplayOptions, replay_recording

    res = replay_recording(LEGACY, ReplayOptions(rrd_path=None, progress=False))
    ref = replay_recording(GOLDEN, ReplayOptions(rrd_path=None, progress=False))
    assert res.exit_code == ref.exit_code == 0
    for f in ("sskf", "ekf"):
        for ax, v in res.summary.filters[f].stats.rms_error_deg.to_dict().items():
            assert v == pytest.approx(ref.summary.filters[f].stats.rms_error_deg[ax], rel=1e-6)


def test_simulate_uses_the_scenario_epoch(tmp_path) -> None:
    from toolkit.flight import simulate_recording

    sc = load_scenario("paper", scenario={"duration_s": 5.0, "epoch_utc": "2027-03-01T12:00:00Z"})
    p = tmp_path / "s.mcap"
    simulate_recording(sc, p)
    e = epoch_ns_of("2027-03-01T12:00:00Z")
    with open(p, "rb") as fh:
        st = make_reader(fh).get_summary().statistics
    assert st.message_start_time == e and st.message_end_time == e + 5 * 10**9  # t = 0 .. 5 s
    data = read_recording(p)
    assert data.epoch_ns == e and int(data.channels[S.GYRO.topic].t_ns[-1]) == 5 * 10**9


def test_scenario_epoch_rule_for_old_files(tmp_path) -> None:
    # an old user file based on paper that set the sun's epoch keeps that epoch
    f = tmp_path / "old.toml"
    f.write_text('base = "paper"\n[sun]\nmodel = "ephemeris"\nepoch_utc = "2024-03-20T03:06:00"\n')
    sc = load_scenario(f)
    assert sc.scenario.epoch_utc == "2024-03-20T03:06:00" == sc.sun.epoch_utc
    assert "epoch_utc" not in sc.source_toml.split("[sun]")[1].split("[")[0]  # one home now
    # both given, the same instant: fine; different: refused, naming both keys
    g = tmp_path / "both.toml"
    g.write_text(
        '[scenario]\nepoch_utc = "2024-03-20T03:06:00Z"\n[sun]\nepoch_utc = "2024-03-20T03:06:00"\n'
    )
    assert load_scenario(g).scenario.epoch_ns == epoch_ns_of("2024-03-20T03:06:00Z")
    g.write_text(
        '[scenario]\nepoch_utc = "2025-01-01T00:00:00Z"\n[sun]\nepoch_utc = "2024-03-20T03:06:00"\n'
    )
    with pytest.raises(ConfigError, match=r"\[sun\].epoch_utc .* \[scenario\].epoch_utc"):
        load_scenario(g)


def test_writer_refuses_bad_epochs(tmp_path) -> None:
    cd = S.ChannelData(S.GYRO, np.array([1], np.int64), np.zeros((1, 3)))
    for bad in (-1, 1.5e18, True):
        with pytest.raises(InputError, match="epoch_ns"):
            write_recording(tmp_path / "a.mcap", {S.GYRO.topic: cd}, epoch_ns=bad)
    with pytest.raises(InputError, match="2\\*\\*63"):
        write_recording(tmp_path / "a.mcap", {S.GYRO.topic: cd}, epoch_ns=2**63 - 1)
    assert list(tmp_path.iterdir()) == []


def test_unparsable_time_record_is_an_issue_not_a_crash(tmp_path) -> None:
    rng = np.random.default_rng(2)
    p = tmp_path / "t.mcap"
    write_recording(p, synthetic_channels(10.0, rng), epoch_ns=EPOCH_NS)
    blob = bytearray(p.read_bytes())
    k = blob.find(b"toolkit.time")
    i = blob.find(b"epoch_ns", k) + len(b"epoch_ns") + 4  # the value, after its u32 length
    assert blob[i : i + 19] == str(EPOCH_NS).encode()
    blob[i] = ord("x")
    q = tmp_path / "u.mcap"
    q.write_bytes(bytes(blob))
    data = read_recording(q)
    assert data.epoch_ns == EPOCH_NS  # from the channel records
    assert any("toolkit.time" in x and "not an integer" in x for x in data.report.issues)
