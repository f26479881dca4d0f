"""The study recordings: the Monte Carlo ensemble views and the covariance-vs-T_up views."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest
from scipy import stats
from test_viz_rrd import blueprint_entities, blueprint_views, column, read_rrd

from toolkit import DEG, HOUR, NS_PER_S
from toolkit.analysis.covariance import covariance_vs_update_interval, largest_t_update_meeting
from toolkit.analysis.montecarlo import run_campaign, toy_run
from toolkit.config import filter_config, load_scenario
from toolkit.estimators.filters import label
from toolkit.viz.covariance_rrd import write_covariance_rrd
from toolkit.viz.montecarlo_rrd import write_montecarlo_rrd


@pytest.fixture(scope="module")
def campaign():
    s = load_scenario("paper", scenario={"duration_s": 1200.0})
    return s, run_campaign(s, 6, workers=1, run_fn=toy_run)


def test_ensemble_spread_and_nees_against_the_runs(campaign):
    s, res = campaign
    runs = [toy_run(s, i, s.scenario.seed) for i in range(6)]
    g = res.ensemble.filter(pl.col("filter") == "sskf").sort("t_s")
    e = np.stack([r.err_rad["sskf"][:, 2] for r in runs])  # (runs, T) yaw
    np.testing.assert_allclose(
        g["err_p05_rad_yaw"].to_numpy(), np.quantile(e, 0.05, axis=0), rtol=1e-12
    )
    np.testing.assert_allclose(
        g["err_p95_rad_yaw"].to_numpy(), np.quantile(e, 0.95, axis=0), rtol=1e-12
    )
    np.testing.assert_allclose(
        g["mean_error_rad_yaw"].to_numpy(), e.mean(axis=0), rtol=1e-9, atol=1e-18
    )
    # the toy's covariance is diagonal: the ensemble attitude NEES is the mean of sum (e/sigma)^2
    z2 = np.stack([np.sum((r.err_rad["sskf"] / r.sigma_rad["sskf"]) ** 2, axis=1) for r in runs])
    np.testing.assert_allclose(g["nees_att_mean"].to_numpy(), z2.mean(axis=0), rtol=1e-12)
    assert (g["nees_runs"] == 6).all()
    # no 6-dof NEES from the toy: the column is there, all NaN
    assert g["nees_mean"].is_nan().all()


def test_montecarlo_views_open_on_the_whole_run_with_one_name_per_filter(tmp_path, campaign):
    _, res = campaign
    path = tmp_path / "mc.rrd"
    labels = {f: label(f) for f in ("sskf", "ekf")}
    write_montecarlo_rrd(
        res.ensemble,
        path,
        title="toy",
        labels=labels,
        metrics=res.metrics,
        pooled={label(f): res.pooled(f) for f in ("sskf", "ekf")},
    )
    views = blueprint_views(path)
    ents = blueprint_entities(path)
    rms = next(n for n in views if n.startswith("Roll: ensemble RMS error"))
    assert "SSKF blue" in rms and "EKF orange" in rms
    assert not [n for n in views if "sskf" in n or "ekf " in n]  # labels, never names
    # the whole run: the time axis is not the viewer's default 60 s around the cursor
    assert views[rms]["x"] is None
    assert ents[f"{views[rms]['entity']}/TimeAxis"]["TimeAxis:view_range"] == [
        {"start": None, "end": None}
    ]
    tr = next(n for n in views if n.startswith("Roll transient"))
    assert views[tr]["x"][1] < 0.5 * 1200.0
    data = read_rrd(path)
    g = res.ensemble.filter(pl.col("filter") == "ekf").sort("t_s")
    spread = data["/montecarlo/pitch/ekf/spread_deg"]
    c = column(spread, "Measurements:values")[:, 0]
    half = np.sqrt(column(spread, "Measurements:variances")[:, 0])
    np.testing.assert_allclose(
        c - half, g["err_p05_rad_pitch"].to_numpy() / DEG, rtol=1e-9, atol=1e-12
    )
    np.testing.assert_allclose(
        c + half, g["err_p95_rad_pitch"].to_numpy() / DEG, rtol=1e-9, atol=1e-12
    )
    b = column(data["/montecarlo/nees/bounds_3"], "Scalars:scalars")[0]
    np.testing.assert_allclose(b, stats.chi2.ppf([0.025, 0.975], 18) / 6, rtol=1e-12)
    text = data["/campaign"]["static"]["TextDocument:text"][0]
    assert "| SSKF | roll |" in text and "| EKF | yaw |" in text


def test_covariance_views_are_zoomed_to_the_requirement_and_mark_the_choice(tmp_path):
    s = load_scenario("paper")
    cfg = filter_config(s)
    df = covariance_vs_update_interval(cfg, np.linspace(1, 60, 60))
    best = largest_t_update_meeting(df, 0.01)
    assert best == 5.0  # the largest T_up whose sigma(+) (docs/model.md eq. 17) meets 0.01 deg
    path = tmp_path / "cov.rrd"
    write_covariance_rrd(
        df, path, required_deg=0.01, best_t_update_s=best, scenario_t_update_s=cfg.t_update_s
    )
    views = blueprint_views(path)
    roll = next(n for n in views if n.startswith("Roll attitude σ vs T_up"))
    assert "chosen T_up = 5 s" in roll and "scenario's 3 s" in roll
    v = views[roll]
    # the sensor sigma (0.067 deg) is left out: the requirement sits mid-plot
    assert "/attitude/roll/sensor_sigma" not in v["contents"]
    lo, hi = v["y"]
    assert lo == 0.0 and 0.012 < hi < 0.04
    data = read_rrd(path, timeline="T_up")
    chosen = data["/design/chosen"]
    np.testing.assert_array_equal(chosen["t"], [5 * NS_PER_S, 5 * NS_PER_S])  # a vertical line
    assert chosen["static"]["SeriesLines:aggregation_policy"] == [1]  # Off: both ends drawn
    marker = data["/attitude/pitch/chosen"]
    g = df.filter((pl.col("axis") == "pitch") & (pl.col("t_update_s") == 5.0))
    np.testing.assert_allclose(
        column(marker, "Scalars:scalars")[0, 0], np.sqrt(g["p_theta_post"][0]) / DEG, rtol=1e-12
    )
    # the bias in deg/h, as the replay's views
    bias = column(data["/bias/yaw/sigma_bias_post"], "Scalars:scalars")[:, 0]
    gy = df.filter(pl.col("axis") == "yaw").sort("t_update_s")
    np.testing.assert_allclose(
        bias, np.sqrt(gy["p_bias_post"].to_numpy()) / (DEG / HOUR), rtol=1e-12
    )
    # the gap between sigma(-) and sigma(+): zeta - 1 in percent
    z = column(data["/attitude/zeta_percent/roll"], "Scalars:scalars")[:, 0]
    gr = df.filter(pl.col("axis") == "roll").sort("t_update_s")
    np.testing.assert_allclose(
        z, 100 * (np.sqrt(gr["p_theta_prior"] / gr["p_theta_post"]).to_numpy() - 1), rtol=1e-12
    )
    assert 0.0 < z[2] < 2.0  # under 2 % at T_up = 3 s (docs/model.md eq. 15, sec. 3.5: zeta)
    assert Path(path).stat().st_size > 0
