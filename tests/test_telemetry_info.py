"""``toolkit info``: the dict, the JSON/table output and the exit codes."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_telemetry_fixtures import synthetic_channels, synthetic_events, synthetic_pose

from toolkit.cli import main
from toolkit.config import filter_config, load_scenario
from toolkit.errors import EXIT_DAMAGED, EXIT_OK, EXIT_USAGE, InputError
from toolkit.telemetry import schema as S
from toolkit.telemetry.info import info_dict, run_info
from toolkit.telemetry.writer import write_recording


@pytest.fixture(scope="module")
def rec(tmp_path_factory):
    rng = np.random.default_rng(5)
    sc = load_scenario("paper")
    chans = synthetic_channels(400.0, rng)
    pt, pq = synthetic_pose(400.0, rng)
    p = tmp_path_factory.mktemp("info") / "i.mcap"
    write_recording(
        p,
        chans,
        scenario_toml=sc.source_toml,
        filter_config=filter_config(sc),
        events=synthetic_events(400.0),
        pose_t_ns=pt,
        pose_q_BL=pq,
        chunk_size=16 * 1024,
    )
    return p, chans


def test_info_dict(rec):
    p, chans = rec
    d = info_dict(p)
    assert d["scenario"] == "paper" and not d["damaged"]
    g = d["channels"][S.GYRO.topic]
    assert g["messages"] == len(chans[S.GYRO.topic]) and g["schema"] == S.GYRO.full_name
    assert g["rate_hz"] == pytest.approx(10.0)
    assert g["first_ns"] == int(chans[S.GYRO.topic].t_ns[0]) and g["last_ns"] == int(
        chans[S.GYRO.topic].t_ns[-1]
    )
    # the synthetic sun sensor is silent 29 s of every 100 s; the 4th silence runs to the end: 3 gaps
    assert len(d["channels"][S.SUN.topic]["gaps"]) == 3
    assert d["channels"][S.POSE_TOPIC]["messages"] == 400
    assert "scenario_toml" in d["metadata"][S.METADATA_NAME]
    json.dumps(d)  # JSON-able


def test_run_info_json_and_exit_codes(rec, tmp_path, capsys):
    p, _ = rec
    assert run_info(p, as_json=True) == EXIT_OK
    out = json.loads(capsys.readouterr().out)
    assert out["channels"][S.HORIZON.topic]["messages"] == 400
    assert run_info(p, as_json=False) == EXIT_OK
    assert "/sensors/gyro" in capsys.readouterr().out
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    assert run_info(cut, as_json=False) == EXIT_DAMAGED
    assert "damage" in capsys.readouterr().out
    assert main(["info", str(cut), "--json"]) == EXIT_DAMAGED
    bad = tmp_path / "bad.mcap"
    bad.write_text("no")
    with pytest.raises(InputError):
        info_dict(bad)
    assert main(["info", str(bad)]) == EXIT_USAGE
    assert "not an MCAP file" in capsys.readouterr().err


def test_info_times_the_viewer_channels_too(rec, tmp_path):
    """/truth/pose, /truth/frame and /events get rate, time span and drop count like the rest."""
    p, chans = rec
    d = info_dict(p)
    for topic in (S.POSE_TOPIC, S.FRAME_TOPIC):
        c = d["channels"][topic]
        assert c["messages"] == 400 and c["rate_hz"] == pytest.approx(1.0)
        assert c["first_ns"] == 10**9 and c["last_ns"] == 400 * 10**9 and c["dropped"] == {}
    ev = d["channels"][S.EVENTS_TOPIC]
    assert ev["schema"] == "foxglove.Log" and ev["messages"] >= 2 and ev["first_ns"] is not None
    # a damaged chunk: the pose channel's losses show up in its own row
    blob = bytearray(p.read_bytes())
    from mcap.reader import make_reader

    with open(p, "rb") as fh:
        ci = make_reader(fh).get_summary().chunk_indexes[3]
    for i in range(ci.chunk_start_offset + 60, ci.chunk_start_offset + ci.chunk_length):
        blob[i] = 0
    q = tmp_path / "dmg.mcap"
    q.write_bytes(bytes(blob))
    d2 = info_dict(q)
    assert d2["damaged"] and d2["counts_exact"]
    assert d2["channels"][S.POSE_TOPIC]["dropped"].get("damaged", 0) > 0
    lost = sum(c["dropped"].get("damaged", 0) for c in d2["channels"].values())
    assert lost == d2["lost_messages_min"]
