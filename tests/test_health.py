"""Can a replay be trusted: gross inconsistency (exit 4) with its likely cause, overconfidence.

The cause is found by comparing the gyro's and the attitude sensor's rotations: checked here on
synthetic data made wrong on purpose (a gyro in deg read as rad, an attitude relative to LVLH
with a navigation that does not turn, swapped axes), and end to end through the CLI.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from synthetic import make_data, paper_config

from toolkit import DEG
from toolkit.analysis import health
from toolkit.estimators.filters import run_filters


@pytest.fixture(scope="module")
def moving():
    cfg = paper_config()
    return cfg, make_data(np.random.default_rng(2), duration_s=600.0, cfg=cfg, wobble_deg=20.0)


def test_consistent_data_passes(moving) -> None:
    cfg, d = moving
    outs = run_filters(d.inputs, cfg, ("sskf", "ekf"))
    v = health.gross_check(outs, d.inputs)
    assert v.ok and v.why == ""


@pytest.mark.parametrize(
    ("factor", "needle"),
    [
        (1.0 / 57.29577951308232, "[gyro].unit"),
        (57.29577951308232, "[gyro].unit"),
        (1000.0, "[time].unit"),
    ],
)
def test_unit_mismatch_fails_and_names_the_unit(moving, factor, needle) -> None:
    cfg, d = moving
    bad = dataclasses.replace(d.inputs, gyro_dtheta_B_rad=d.inputs.gyro_dtheta_B_rad * factor)
    outs = run_filters(bad, cfg, ("sskf", "ekf"))
    v = health.gross_check(outs, bad)
    assert not v.ok
    assert needle in v.why, v.why


def test_attitude_relative_to_a_frame_the_navigation_does_not_turn(moving) -> None:
    """LVLH-relative angles with a constant navigation frame (the orbit missing): the sensor sees
    the body hold still in L while the gyro sees it turn with the orbit."""
    cfg = paper_config()
    d = make_data(np.random.default_rng(4), duration_s=3000.0, cfg=cfg, wobble_deg=0.0)
    bad = dataclasses.replace(
        d.inputs, meas_C_LI=np.broadcast_to(d.inputs.init_C_LI, d.inputs.meas_C_LI.shape).copy()
    )
    outs = run_filters(bad, cfg, ("sskf",))
    v = health.gross_check(outs, bad)
    assert not v.ok and "rotating frame" in v.why and "[navigation]" in v.why, v.why


def test_swapped_axes_are_named(moving) -> None:
    cfg, d = moving
    dth = d.inputs.gyro_dtheta_B_rad[:, [1, 0, 2]] * np.array([1.0, -1.0, 1.0])  # x <-> y
    bad = dataclasses.replace(d.inputs, gyro_dtheta_B_rad=np.ascontiguousarray(dth))
    outs = run_filters(bad, cfg, ("sskf",))
    v = health.gross_check(outs, bad)
    assert not v.ok and "different axes" in v.why, v.why


def test_overconfidence_flags_the_axis_and_the_bound() -> None:
    rng = np.random.default_rng(1)
    t = np.arange(0.0, 20000.0)
    sig = np.full((t.size, 3), 0.01 * DEG)
    err = rng.standard_normal((t.size, 3)) * sig * np.array([1.0, 2.5, 1.0])
    nis = rng.chisquare(3, 2000)
    out = health.overconfidence(t, err, sig, nis, np.full(2000, 3))
    assert set(out) == {"pitch"}
    assert out["pitch"]["rms_over_sigma"] == pytest.approx(2.5, rel=0.05)
    assert out["pitch"]["bound"] < 1.1  # white errors: many independent samples, a tight bound
    out = health.overconfidence(
        t, err / np.array([1.0, 2.5, 1.0]), sig, nis * 1.3, np.full(2000, 3)
    )
    assert set(out) == {"nis"} and out["nis"]["dof"] == 3.0


def test_correlated_errors_get_a_wider_bound_but_never_beyond_1_5() -> None:
    """An error correlated over 300 s holds few independent samples: RMS/sigma 1.15 is scatter,
    not overconfidence; 1.6 always is."""
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 20000.0)
    a = np.exp(-1.0 / 300.0)
    x = np.zeros((t.size, 3))
    w = rng.standard_normal((t.size, 3)) * np.sqrt(1 - a * a)
    for k in range(1, t.size):
        x[k] = a * x[k - 1] + w[k]
    x /= np.sqrt(np.mean(x**2, axis=0))
    sig = np.ones((t.size, 3))
    nodof = np.zeros(0, np.int64)
    assert health.overconfidence(t, 1.15 * x, sig, np.zeros(0), nodof) == {}
    out = health.overconfidence(t, 1.6 * x, sig, np.zeros(0), nodof)
    assert set(out) == {"roll", "pitch", "yaw"} and out["roll"]["bound"] <= 1.5


def test_replay_exits_4_and_says_why_on_stderr(tmp_path, capsys) -> None:
    """A table whose gyro is in deg/s imported as rad/s: the replay writes its outputs, prints
    the verdict on stderr, puts it in the summary and exits 4."""
    import json
    from pathlib import Path

    from toolkit.cli import main
    from toolkit.telemetry.importer import run_import

    data = Path(__file__).parent / "data" / "broad_02_slice.parquet"
    import polars as pl

    df = pl.read_parquet(data)
    deg = df.with_columns(
        [(pl.col(c) * (180.0 / np.pi)).alias(c) for c in ("imu_gyr_x", "imu_gyr_y", "imu_gyr_z")]
    )
    src = tmp_path / "deg.parquet"
    deg.write_parquet(src)
    rec = tmp_path / "deg.mcap"
    assert run_import(src, rec, mapping="broad", seed=0) == 0  # the mapping says rad/s
    capsys.readouterr()
    js = tmp_path / "s.json"
    rc = main(["replay", str(rec), "-o", str(tmp_path / "d.rrd"), "--summary-json", str(js), "-q"])
    err = capsys.readouterr().err
    assert rc == 4
    assert "could not follow the data" in err and "[gyro].unit" in err, err
    s = json.loads(js.read_text())
    assert s["consistency"]["ok"] is False and "[gyro].unit" in s["consistency"]["why"]
    assert (tmp_path / "d.rrd").stat().st_size > 0
