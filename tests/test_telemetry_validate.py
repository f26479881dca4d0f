"""Content validation on read: each problem produces its fix and its report line.

Files with problems the toolkit writer never produces (out of order, repeated times)
are written with the mcap library's own Writer, which also exercises the reader on a
foreign layout (schemas and channels inside chunks, no CRC on the data section).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from mcap.writer import Writer

from toolkit import NS_PER_S
from toolkit.errors import InputError
from toolkit.telemetry import schema as S
from toolkit.telemetry import validate as V
from toolkit.telemetry.reader import read_recording
from toolkit.telemetry.writer import write_recording

T = NS_PER_S // 10  # gyro period 0.1 s


def foreign(path, rows: list[tuple[S.ChannelSpec, int, list[float]]], payload=None) -> None:
    """Write ``rows`` (spec, t_ns, values) in the given order with the mcap library."""
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="other")
        ids = {}
        for spec, t, vals in rows:
            if spec.topic not in ids:
                sid = w.register_schema(spec.full_name, "protobuf", S.schema_data(spec))
                ids[spec.topic] = w.register_channel(spec.topic, "protobuf", sid)
            data = payload(spec, vals) if payload else S.encode_one(spec, vals)
            w.add_message(ids[spec.topic], log_time=t, data=data, publish_time=t)
        w.finish()


def gyro_rows(n: int, scale: float = 1e-4) -> list[tuple[S.ChannelSpec, int, list[float]]]:
    rng = np.random.default_rng(11)
    return [(S.GYRO, (k + 1) * T, list(rng.normal(scale=scale, size=3))) for k in range(n)]


def test_foreign_file_reads_like_ours(tmp_path):
    rows = gyro_rows(50)
    foreign(tmp_path / "f.mcap", rows)
    d = read_recording(tmp_path / "f.mcap")
    assert not d.report.damaged and d.report.issues == []
    np.testing.assert_array_equal(d.channels[S.GYRO.topic].values, [r[2] for r in rows])


def test_nan_rows_dropped(tmp_path):
    rows = gyro_rows(40)
    rows[5] = (S.GYRO, rows[5][1], [math.nan, 0.0, 0.0])
    rows[9] = (S.GYRO, rows[9][1], [0.0, math.inf, 0.0])
    foreign(tmp_path / "f.mcap", rows)
    d = read_recording(tmp_path / "f.mcap")
    g = d.channels[S.GYRO.topic]
    assert len(g) == 38 and np.isfinite(g.values).all()
    assert d.report.dropped_per_topic[S.GYRO.topic]["nan"] == 2
    assert any("/sensors/gyro: dropped 2 of 40 rows with NaN/inf" in s for s in d.report.issues)
    # a gap of 2 periods where row 5 was: recorded too
    assert (rows[4][1], rows[6][1]) in d.report.gaps[S.GYRO.topic]


def test_out_of_order_sorted(tmp_path):
    rows = gyro_rows(30)
    rows[10], rows[11] = rows[11], rows[10]
    rows.append(rows.pop(3))  # a row arriving very late
    foreign(tmp_path / "f.mcap", rows)
    d = read_recording(tmp_path / "f.mcap")
    g = d.channels[S.GYRO.topic]
    assert np.all(np.diff(g.t_ns) > 0) and len(g) == 30
    ref = sorted(rows, key=lambda r: r[1])
    np.testing.assert_array_equal(g.values, [r[2] for r in ref])
    assert d.report.dropped_per_topic[S.GYRO.topic]["out_of_order_fixed"] == 2
    assert any("sorted 2 out-of-order rows" in s for s in d.report.issues)
    assert S.GYRO.topic not in d.report.gaps
    raw = read_recording(tmp_path / "f.mcap", validate=False)  # without validation: file order
    np.testing.assert_array_equal(raw.channels[S.GYRO.topic].t_ns, [r[1] for r in rows])


def test_duplicates_and_conflicts(tmp_path):
    rows = gyro_rows(20)
    rows.insert(6, rows[5])  # exact duplicate
    rows.insert(9, (S.GYRO, rows[8][1], [1e-5, 2e-5, 3e-5]))  # same time, other values
    foreign(tmp_path / "f.mcap", rows)
    d = read_recording(tmp_path / "f.mcap")
    g = d.channels[S.GYRO.topic]
    assert len(g) == 20 and np.all(np.diff(g.t_ns) > 0)
    np.testing.assert_array_equal(g.values[7], rows[8][2])  # the first of the conflict kept
    dr = d.report.dropped_per_topic[S.GYRO.topic]
    assert dr["duplicate"] == 1 and dr["conflict"] == 1
    assert any("1 exact duplicate" in s for s in d.report.issues)
    assert any("different values dropped (first kept)" in s for s in d.report.issues)


def test_gaps_recorded_in_report_and_notes(tmp_path):
    n = 200
    t = (np.arange(n) + 1) * T
    t[120:] += 50 * T  # 5 s hole
    t[60:] += 3 * T  # 0.3 s hole (> 1.5 periods)
    cd = S.ChannelData(S.GYRO, t, np.zeros((n, 3)))
    write_recording(tmp_path / "g.mcap", {S.GYRO.topic: cd})
    d = read_recording(tmp_path / "g.mcap")
    gaps = d.report.gaps[S.GYRO.topic]
    assert gaps == [(int(t[59]), int(t[60])), (int(t[119]), int(t[120]))]
    notes = d.channels[S.GYRO.topic].notes
    assert len(notes) == 2 and "gap 6.000 s -> 6.400 s" in notes[0]
    assert any("2 gap(s) > 1.5 x nominal period 0.100 s" in s for s in d.report.issues)


def test_impossible_values_dropped(tmp_path):
    n = 20
    t = (np.arange(n) + 1) * NS_PER_S
    hz = np.zeros((n, 2))
    hz[3, 0] = 3.5  # roll beyond pi
    hz[4, 1] = 1.6  # pitch beyond pi/2
    hz[5, 1] = -1.5  # fine
    truth = np.zeros((n, len(S.TRUTH.fields)))
    truth[:, 3] = 1.0  # q_BI = identity
    truth[7, 3] = 1.01  # norm off by 1e-2
    truth[8, 3] = 1.0005  # within 1e-3: kept
    g = np.full((n * 10, 3), 1e-4)
    g[17] = [0.5, 0.9, 0.0]  # 9 rad/s on y (10.3 rad/s in norm): data, with no range stated
    chans = {
        S.HORIZON.topic: S.ChannelData(S.HORIZON, t, hz),
        S.TRUTH.topic: S.ChannelData(S.TRUTH, t, truth),
        S.GYRO.topic: S.ChannelData(S.GYRO, (np.arange(n * 10) + 1) * T, g),
    }
    write_recording(tmp_path / "i.mcap", chans)
    d = read_recording(tmp_path / "i.mcap")
    dr = d.report.dropped_per_topic
    assert dr[S.HORIZON.topic] == {"impossible": 2}
    assert dr[S.TRUTH.topic] == {"impossible": 1}
    assert S.GYRO.topic not in dr  # no hard-coded rate limit: a fast rotation is not refused
    assert len(d.channels[S.GYRO.topic]) == n * 10
    assert sum("impossible values" in s for s in d.report.issues) == 2


@pytest.mark.parametrize("record", ["toolkit.user", "toolkit.scenario"])
def test_gyro_range_from_the_metadata_drops_saturated_increments(tmp_path, record):
    """Increments at or beyond the stated range (per axis, over their own period) are saturated:
    dropped, counted, not damage; below it they are kept, however fast."""
    n = 200
    g = np.full((n, 3), 1e-4)
    g[17] = [0.5, 0.9, 0.0]  # 9 rad/s on y: at the range -> saturated
    g[18] = [0.5, -0.8999, 0.0]  # 8.999 rad/s: kept
    g[40] = [0.0, 0.0, -1.2]  # 12 rad/s: beyond
    t = (np.arange(n) + 1) * T
    t[100:] += 5 * T  # a gap: the first increment after it still uses one nominal period
    g[100] = [0.0, 0.95, 0.0]
    key = "import.gyro_range_rad_s" if record == "toolkit.user" else "gyro.range_rad_s"
    assert V.gyro_range_from_metadata({record: {key: "9.0"}}) == 9.0
    d = V.clean_channel(
        S.ChannelData(S.GYRO, t, g),
        t_gyro_s=None,
        dropped=(dr := {}),
        issues=(issues := []),
        gyro_range_rad_s=V.gyro_range_from_metadata({record: {key: "9.0"}}),
    )[0]
    assert dr == {"saturated": 3}
    assert len(d) == n - 3 and not np.isin(t[[17, 40, 100]], d.t_ns).any()
    assert any("3 saturated increments" in s and "+-9 rad/s" in s for s in issues)
    # through a file: the import's metadata record carries the range to the reader
    if record == "toolkit.user":
        write_recording(
            tmp_path / "r.mcap", {S.GYRO.topic: S.ChannelData(S.GYRO, t, g)}, metadata={key: "9.0"}
        )
        rd = read_recording(tmp_path / "r.mcap")
        assert rd.report.dropped_per_topic[S.GYRO.topic] == {"saturated": 3}
        assert not rd.report.damaged  # the sensor lost them, not the file
    assert V.gyro_range_from_metadata({"toolkit.user": {"import.gyro_range_rad_s": "x"}}) is None
    assert V.gyro_range_from_metadata({}) is None


def test_gyro_in_degrees_warns(tmp_path):
    """Earth pointing: the pitch rate is the orbital rate; increments 57x that look like degrees."""
    n_orb = 0.0011
    n = 600
    t = (np.arange(n) + 1) * T
    g = np.zeros((n, 3))
    g[:, 1] = -n_orb * 0.1 * 180 / math.pi  # degrees by mistake
    tn = (np.arange(60) + 1) * NS_PER_S
    r = 6.878e6
    ang = n_orb * tn / NS_PER_S
    nav = np.column_stack(
        [
            r * np.cos(ang),
            r * np.sin(ang),
            0 * ang,
            -r * n_orb * np.sin(ang),
            r * n_orb * np.cos(ang),
            0 * ang,
        ]
    )
    write_recording(
        tmp_path / "u.mcap",
        {
            S.GYRO.topic: S.ChannelData(S.GYRO, t, g),
            S.NAVIGATION.topic: S.ChannelData(S.NAVIGATION, tn, nav),
        },
    )
    d = read_recording(tmp_path / "u.mcap")
    assert any("look like degrees" in s for s in d.report.issues)
    g[:, 1] = -n_orb * 0.1  # radians: no warning
    write_recording(
        tmp_path / "u.mcap",
        {
            S.GYRO.topic: S.ChannelData(S.GYRO, t, g),
            S.NAVIGATION.topic: S.ChannelData(S.NAVIGATION, tn, nav),
        },
    )
    assert not any("degrees" in s for s in read_recording(tmp_path / "u.mcap").report.issues)


def test_foreign_payload_layout_falls_back_to_protobuf(tmp_path):
    """Fields in another order (valid protobuf) decode through the protobuf runtime."""
    cls = S.message_class(S.GYRO)

    def reordered(spec, vals):
        m = cls(dtheta_z_rad=vals[2])
        m2 = cls(dtheta_x_rad=vals[0], dtheta_y_rad=vals[1])
        return m.SerializeToString() + m2.SerializeToString()  # concatenation merges

    rows = gyro_rows(10)
    foreign(tmp_path / "f.mcap", rows, payload=reordered)
    d = read_recording(tmp_path / "f.mcap")
    np.testing.assert_array_equal(d.channels[S.GYRO.topic].values, [r[2] for r in rows])


def test_undecodable_and_unknown_channels(tmp_path):
    with open(tmp_path / "f.mcap", "wb") as fh:
        w = Writer(fh)
        w.start()
        sid = w.register_schema(S.GYRO.full_name, "protobuf", S.schema_data(S.GYRO))
        cid = w.register_channel(S.GYRO.topic, "protobuf", sid)
        other = w.register_channel("/camera", "json", 0)
        w.add_message(cid, log_time=1, data=S.encode_one(S.GYRO, [1e-4, 0, 0]), publish_time=1)
        w.add_message(cid, log_time=2, data=b"\xff\xff\xff", publish_time=2)
        w.add_message(other, log_time=3, data=b"{}", publish_time=3)
        w.finish()
    d = read_recording(tmp_path / "f.mcap")
    assert len(d.channels[S.GYRO.topic]) == 1
    assert d.report.dropped_per_topic[S.GYRO.topic] == {"undecodable": 1}
    assert d.report.unknown_topics == {"/camera": 1}
    # a message that does not decode is lost data (exit 3); an unknown channel is not
    assert d.report.damaged
    assert d.report.damage == ["/sensors/gyro: 1 rows lost (1 undecodable)"]


@pytest.mark.parametrize(
    "content, match",
    [
        (None, "not found"),
        (b"", "empty file"),
        (b"hello world, not mcap", "not an MCAP file"),
        (b"\x89MCA", "not an MCAP file"),
    ],
)
def test_unusable_files_raise_input_error(tmp_path, content, match):
    p = tmp_path / "x.mcap"
    if content is not None:
        p.write_bytes(content)
    with pytest.raises(InputError, match=match) as ei:
        read_recording(p)
    assert str(p) in str(ei.value) and "\n" not in str(ei.value)
    with pytest.raises(InputError, match="not a file"):
        read_recording(tmp_path)


def test_sensor_noise_check_removes_motion_and_flags_degrees() -> None:
    """The sensor-noise heuristic uses the gyro to remove motion; a degrees mix-up is flagged."""
    from toolkit.config import filter_config, load_scenario
    from toolkit.sim.closed_loop import simulate
    from toolkit.telemetry import schema as S
    from toolkit.telemetry.validate import _sensor_noise_vs_gyro, unit_warnings

    s = load_scenario("paper", scenario={"duration_s": 300.0, "seed": 5})
    ch = dict(simulate(s).channels)
    sig = filter_config(s).sigma_n
    noise = _sensor_noise_vs_gyro(ch)
    # recovers the sensor sigma within ~20 % although the body turns at the orbital rate
    assert np.allclose(noise, sig, rtol=0.2)
    assert not [w for w in unit_warnings(ch, t_gyro_s=0.1, sigma_n=sig) if "noise" in w]
    hor = ch[S.HORIZON.topic]
    vals = hor.values.copy()
    vals[:, 0] = np.rad2deg(vals[:, 0])  # roll written in degrees
    ch[S.HORIZON.topic] = S.ChannelData(hor.spec, hor.t_ns, vals)
    warns = [w for w in unit_warnings(ch, t_gyro_s=0.1, sigma_n=sig) if "noise" in w]
    assert len(warns) == 1 and "roll_rad" in warns[0] and "degrees" in warns[0]
