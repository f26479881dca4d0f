"""Replay: both filters on the same logged sensors, scored against truth, written out."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from toolkit import DEG
from toolkit.analysis.evaluation import evaluate_filter
from toolkit.config import filter_config, load_scenario
from toolkit.errors import InputError
from toolkit.estimators.filters import run_filters
from toolkit.flight import simulate_recording
from toolkit.inputs import filter_inputs_from_channels
from toolkit.replay import ReplayOptions, replay_recording
from toolkit.telemetry import schema
from toolkit.telemetry.reader import read_recording
from toolkit.telemetry.writer import write_recording


@pytest.fixture(scope="module")
def short_recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    p = tmp_path_factory.mktemp("rec") / "short.mcap"
    s = load_scenario("paper", scenario={"duration_s": 1500.0, "seed": 7})
    simulate_recording(s, p)
    return p


def test_summary_json_has_the_contract_keys(short_recording: Path, tmp_path: Path) -> None:
    out = tmp_path / "s.json"
    pq = tmp_path / "t.parquet"
    res = replay_recording(short_recording, ReplayOptions(summary_json_path=out, parquet_path=pq))
    s = json.loads(out.read_text())
    assert s["truth"] is True and res.exit_code == 0
    assert {"duration_s", "truth", "steady_state_window_s", "filters", "input"} <= set(s)
    assert set(s["filters"]) == {"sskf", "ekf"}
    for f in s["filters"].values():
        for key in ("rms_error_deg", "sigma_deg", "within_1sigma", "within_3sigma"):
            assert set(f[key]) == {"roll", "pitch", "yaw"}
        for key in ("within_1sigma", "within_3sigma"):
            assert all(0.0 <= v <= 1.0 for v in f[key].values())
        assert {"nees_mean", "nis_mean", "rejected_measurements"} <= set(f)
    assert {"messages", "lost_messages", "damaged"} <= set(s["input"])
    assert s["input"]["lost_messages"] == 0 and s["input"]["damaged"] is False
    df = pl.read_parquet(pq)
    assert set(df["filter"].unique()) == {"sskf", "ekf"}
    # the table holds what the summary was computed from
    sk = df.filter(pl.col("filter") == "sskf")
    assert np.array_equal(sk["err_roll_rad"].to_numpy(), res.evaluations["sskf"].err_att_rad[:, 0])


def test_recording_without_truth_replays(short_recording: Path, tmp_path: Path) -> None:
    data = read_recording(short_recording)
    no_truth = {t: c for t, c in data.channels.items() if t != schema.TRUTH.topic}
    p = tmp_path / "no_truth.mcap"
    write_recording(p, no_truth, scenario_toml=data.scenario_toml, filter_config=data.filter_config)
    out = tmp_path / "s.json"
    res = replay_recording(p, ReplayOptions(summary_json_path=out, rrd_path=tmp_path / "n.rrd"))
    s = json.loads(out.read_text())
    assert s["truth"] is False
    for name, f in s["filters"].items():
        assert all(v is None for v in f["rms_error_deg"].values())
        assert f["nees_mean"] is None
        assert np.isfinite(f["nis_mean"])
        assert res.evaluations[name].err_att_rad is None
        assert np.all(np.isfinite(res.evaluations[name].sigma_att_rad))
    assert (tmp_path / "n.rrd").stat().st_size > 0


def test_same_inputs_for_both_filters(short_recording: Path) -> None:
    data = read_recording(short_recording)
    inp = filter_inputs_from_channels(data.channels)
    gyro = data.channels[schema.GYRO.topic]
    assert np.array_equal(inp.gyro_dtheta_B_rad, gyro.values)
    # yaw comes from the sun sensor, roll/pitch from the horizon sensor, at the same epochs here
    assert np.array_equal(
        inp.meas_euler_BL_rad[:, 2], data.channels[schema.SUN.topic].col("yaw_rad")
    )


def test_replay_equals_flight(tmp_path: Path) -> None:
    """Closing the loop with the SSKF and replaying the recording gives the logged estimate."""
    s = load_scenario(
        "paper", scenario={"duration_s": 600.0, "seed": 3}, estimator={"onboard": "sskf"}
    )
    p = tmp_path / "flight.mcap"
    simulate_recording(s, p)
    data = read_recording(p)
    inp = filter_inputs_from_channels(data.channels)
    out = run_filters(inp, data.filter_config, ("sskf",))["sskf"]
    ob = data.channels[schema.ONBOARD.topic]
    idx = np.searchsorted(out.t_ns, ob.t_ns)
    have = (idx < len(out.t_ns)) & (out.t_ns[np.minimum(idx, len(out.t_ns) - 1)] == ob.t_ns)
    assert have.sum() == len(ob) - 1  # every tick but t = 0 (no gyro sample yet) is a gyro time
    q_log = ob.cols("q_BI_x", "q_BI_y", "q_BI_z", "q_BI_w")[have]
    q_rep = out.q_BI[idx[have]]
    sign = np.sign(np.sum(q_log * q_rep, axis=1))[:, None]
    assert np.abs(q_log - sign * q_rep).max() < 1e-12
    b_log = ob.cols("gyro_bias_x_rad_s", "gyro_bias_y_rad_s", "gyro_bias_z_rad_s")[have]
    assert np.abs(b_log - out.bias_B_rad_s[idx[have]]).max() < 1e-12
    # and the loop was really closed by that filter: pointing stays at the estimator's accuracy
    truth = data.channels[schema.TRUTH.topic]
    late = truth.t_s > 300
    assert np.abs(truth.cols("roll_rad", "pitch_rad", "yaw_rad")[late]).max() < 0.05 * DEG


@pytest.mark.slow
def test_paper_scenario_meets_requirement_and_sigma() -> None:
    """Issue: three orbits of the paper's scenario; RMS under 0.01 deg and 0.7-1.3 x reported sigma.

    One run has few independent samples (the error's correlation time is hundreds
    of seconds), so the per-run ratio is checked per seed and the 0.01 deg
    requirement on the RMS pooled over three seeds (nine orbits); the tight
    statistics are the Monte Carlo tests'.
    """
    sq = {"sskf": [], "ekf": []}
    for seed in (1, 2, 3):
        s = load_scenario("paper", scenario={"seed": seed})
        assert s.scenario.duration_s >= 3 * s.orbit.period_s
        from toolkit.sim.closed_loop import simulate

        sim = simulate(s)
        inp = filter_inputs_from_channels(sim.channels)
        for name, o in run_filters(inp, filter_config(s), ("sskf", "ekf")).items():
            e = evaluate_filter(o, sim.channels, inp)
            m = e.t_ns * 1e-9 > 2000.0  # after the transient (a third of an orbit)
            rms = np.sqrt(np.mean(e.err_att_rad[m] ** 2, axis=0))
            sig = np.sqrt(np.mean(e.sigma_att_rad[m] ** 2, axis=0))
            assert np.all((rms / sig > 0.7) & (rms / sig < 1.3)), (name, seed, rms / sig)
            sq[name].append(np.mean(e.err_att_rad[m] ** 2, axis=0))
    for name, v in sq.items():
        pooled_deg = np.sqrt(np.mean(v, axis=0)) / DEG
        assert np.all(pooled_deg < 0.01), (name, pooled_deg)


def test_truncated_recording_replays_what_is_left_and_exits_3(
    short_recording: Path, tmp_path: Path
) -> None:
    """Cut at 60 %: the recovered prefix replays, exit 3, the summary says what was lost."""
    from toolkit.cli import main

    raw = short_recording.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(raw[: int(0.6 * len(raw))])
    before = cut.read_bytes()
    js = tmp_path / "cut.json"
    rc = main(
        ["replay", str(cut), "-o", str(tmp_path / "cut.rrd"), "--summary-json", str(js), "-q"]
    )
    assert rc == 3
    assert cut.read_bytes() == before  # the input is never modified
    s = json.loads(js.read_text())
    inp = s["input"]
    assert inp["damaged"] is True and inp["lost_bytes"] > 0 and inp["damage"]
    assert inp["lost_messages_exact"] is False
    intact = read_recording(short_recording).report.messages_per_topic
    got = inp["messages_per_topic"]
    assert 0 < got[schema.GYRO.topic] < intact[schema.GYRO.topic]
    # what was recovered is a prefix of the run, replayed up to the damage
    assert s["duration_s"] < 0.7 * 1500.0
    assert (tmp_path / "cut.rrd").stat().st_size > 0


def test_rrd_of_a_replay_holds_the_filter_arrays(short_recording: Path, tmp_path: Path) -> None:
    """Issue 4: `rerun rrd verify` passes and the logged error and sigma equal the filter arrays."""
    import subprocess

    import rerun as rr

    rrd = tmp_path / "r.rrd"
    res = replay_recording(short_recording, ReplayOptions(rrd_path=rrd))
    from toolkit.viz.view import rerun_executable

    r = subprocess.run(
        [str(rerun_executable()), "rrd", "verify", str(rrd)], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    got: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for chunk in rr.chunk.RrdReader(rrd).stream():
        if chunk.is_static:
            continue
        rb = chunk.to_record_batch()
        names = [
            n for n in rb.schema.names if n != "sim_time" and not n.startswith("rerun.controls")
        ]
        t = rb.column("sim_time").cast("int64").to_numpy()
        v = np.array(rb.column(names[0]).to_pylist(), dtype=float)
        prev = got.get(chunk.entity_path)
        got[chunk.entity_path] = (t, v) if prev is None else (np.r_[prev[0], t], np.r_[prev[1], v])
    for name, e in res.evaluations.items():
        for i, ax in enumerate(("roll", "pitch", "yaw")):
            t, v = got[f"/att_error/{ax}/{name}/error_deg"]
            order = np.argsort(t, kind="stable")
            assert np.array_equal(t[order], e.t_ns)
            assert np.allclose(v[order].ravel(), e.err_att_rad[:, i] / DEG, rtol=1e-12, atol=0)
            t, v = got[f"/att_error/{ax}/{name}/sigma_deg"]
            order = np.argsort(t, kind="stable")
            # two series (+sigma, -sigma) per row
            assert np.allclose(
                v[order].reshape(len(t), -1)[:, 0], e.sigma_att_rad[:, i] / DEG, rtol=1e-12
            )


@pytest.mark.parametrize(
    ("value", "needle"),
    [("2.5", "whole multiple"), ("0", "positive"), ("nan", "positive"), ("-3", "positive")],
)
def test_t_update_flag_is_checked_against_the_sensors(
    short_recording: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    value: str,
    needle: str,
) -> None:
    from toolkit.cli import main

    rc = main(
        ["replay", str(short_recording), "-o", str(tmp_path / "x.rrd"), "--t-update", value, "-q"]
    )
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "--t-update" in err and needle in err and "\n" not in err
    assert not (tmp_path / "x.rrd").exists()


def test_block_size_changes_nothing(short_recording: Path, tmp_path: Path) -> None:
    """Replay block by block (toolkit.pipeline): blocks of 37 s, of 500 s and the whole record
    in one block give the same summary numbers and the same per-sample table, bitwise (the
    filters resume exactly; samples after the last navigation sample wait for the next block;
    evaluation carries the last output row across the block edge)."""
    res = {}
    for b in (37.0, 500.0, 1e9):
        js = tmp_path / f"s{b:g}.json"
        pq = tmp_path / f"t{b:g}.parquet"
        r = replay_recording(
            short_recording,
            ReplayOptions(
                summary_json_path=js,
                parquet_path=pq,
                block_s=b,
                keep_arrays=False,
                filters=("sskf", "ekf", "ekf-cal"),
            ),
        )
        d = json.loads(js.read_text())
        res[b] = (d, pl.read_parquet(pq), r)
    base_json, base_table, _ = res[1e9]

    def same(a, b, path=""):
        # the NIS means are sums over the per-block tables: equal to the last bit or two
        if isinstance(a, dict):
            assert set(a) == set(b), path
            for k in a:
                same(a[k], b[k], f"{path}.{k}")
        elif isinstance(a, float) and isinstance(b, float):
            assert a == pytest.approx(b, rel=1e-12, abs=0.0), path
        else:
            assert a == b, path

    for b in (37.0, 500.0):
        d, table, _ = res[b]
        same(d["filters"], base_json["filters"])
        assert d["steady_state_window_s"] == base_json["steady_state_window_s"]
        assert table.equals(base_table), b
    # the calibration columns are held across block edges, not NaN at each block's start
    cal = base_table.filter(pl.col("filter") == "ekf-cal")["cal_scale_factor_x"].to_numpy()
    assert np.isnan(cal).sum() < 5 and "cal_scale_factor_x" in res[37.0][1].columns


def test_kept_arrays_equal_a_whole_run(short_recording: Path) -> None:
    """keep_arrays: the concatenated block outputs equal one run of the filters over all inputs."""
    res = replay_recording(short_recording, ReplayOptions(block_s=123.0, keep_arrays=True))
    data = read_recording(short_recording)
    whole = run_filters(
        filter_inputs_from_channels(data.channels), res.filter_config, ("sskf", "ekf")
    )
    for n, o in whole.items():
        for f in ("t_ns", "q_BI", "sigma_att_rad", "nis", "cov_post"):
            np.testing.assert_array_equal(getattr(res.outputs[n], f), getattr(o, f), err_msg=f)


def test_channel_starting_after_the_head_is_replayed(short_recording: Path, tmp_path: Path) -> None:
    """A streamed replay checks its channels on the blocks it reads ahead; a sensor that only
    starts later (listed in the summary's statistics) is replayed, not refused, and gives
    what one whole-record block gives. A channel with no message at all is still refused."""
    data = read_recording(short_recording)
    chans = dict(data.channels)
    hor = chans[schema.HORIZON.topic]
    keep = hor.t_ns >= 700 * 10**9  # nothing in the first two 300 s blocks
    chans[schema.HORIZON.topic] = schema.ChannelData(hor.spec, hor.t_ns[keep], hor.values[keep])
    p = tmp_path / "late.mcap"
    write_recording(p, chans, scenario_toml=data.scenario_toml, filter_config=data.filter_config)
    out = {}
    for b in (300.0, 1e9):
        js = tmp_path / f"late{b:g}.json"
        r = replay_recording(p, ReplayOptions(block_s=b, summary_json_path=js, keep_arrays=False))
        out[b] = (json.loads(js.read_text()), r.exit_code)
    # 700 s on the gyros alone may well fail the health check (exit 4): the same either way
    assert out[300.0][1] == out[1e9][1]
    out = {b: d for b, (d, _rc) in out.items()}
    assert out[300.0]["filters"]["sskf"]["rms_error_deg"] == pytest.approx(
        out[1e9]["filters"]["sskf"]["rms_error_deg"], rel=1e-12
    )
    chans[schema.HORIZON.topic] = schema.ChannelData(hor.spec, hor.t_ns[:0], hor.values[:0])
    q = tmp_path / "none.mcap"
    write_recording(q, chans, scenario_toml=data.scenario_toml, filter_config=data.filter_config)
    with pytest.raises(InputError, match="horizon"):
        replay_recording(q, ReplayOptions(block_s=300.0, keep_arrays=False))


def test_window_and_budget_reach_the_rrd(
    short_recording: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """--window and --rrd-budget-mb through a replay: a drill-down window of a record whose
    statistics are strided holds every evaluation row of the interval (read back from the
    replay's table parts), and the budget bounds the file."""
    from test_viz_rrd import column, read_rrd

    import toolkit.pipeline as P

    monkeypatch.setattr(P, "MAX_SAMPLES", 500)  # a long record in miniature: strided sample
    w, pq = tmp_path / "w.rrd", tmp_path / "t.parquet"
    r = replay_recording(
        short_recording,
        ReplayOptions(rrd_path=w, parquet_path=pq, rrd_window_s=(600.0, 900.0), keep_arrays=False),
    )
    assert r.summary.statistics_stride > 1
    rows = pl.read_parquet(pq).filter(
        (pl.col("filter") == "sskf") & (pl.col("t_s") >= 600.0) & (pl.col("t_s") <= 900.0)
    )
    err = read_rrd(w)["/att_error/roll/sskf/error_deg"]
    assert len(err["t"]) == rows.height == 301  # every 1 Hz row of the 300 s window
    np.testing.assert_allclose(
        column(err, "Scalars:scalars")[:, 0], rows["err_roll_rad"].to_numpy() / DEG, rtol=1e-12
    )
    whole = tmp_path / "whole.rrd"
    replay_recording(short_recording, ReplayOptions(rrd_path=whole, keep_arrays=False))
    budget = whole.stat().st_size * 0.85 / 1e6  # the fixed part (blueprint, 3D) is most of it
    small = tmp_path / "small.rrd"
    replay_recording(
        short_recording, ReplayOptions(rrd_path=small, rrd_budget_mb=budget, keep_arrays=False)
    )
    assert small.stat().st_size <= budget * 1e6
