"""`toolkit covariance`: closed-form steady state vs T_up (paper Figs. 1-2) and the design point."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from toolkit import DEG
from toolkit.analysis.covariance import (
    covariance_vs_update_interval,
    largest_t_update_meeting,
    parse_t_update,
    run_covariance_study,
)
from toolkit.config import filter_config, load_scenario
from toolkit.errors import ConfigError
from toolkit.estimators import steady_state as steady  # noqa: E402


def _model_md(sv, su, se, sn, t):
    """docs/model.md eqs. 10-19 written out independently of the estimator module."""
    s_e, s_u, s_v = se / sn, t**1.5 * su / sn, t**0.5 * sv / sn
    g = math.sqrt(1 + s_e**2 + s_v**2 / 4 + s_u**2 / 48)
    z = g + s_u / 4 + 0.5 * math.sqrt(2 * g * s_u + s_v**2 + s_u**2 / 3)
    pb = (z - (1 + s_e**2) / z) * su * sn / math.sqrt(t)
    return {
        "p_theta_prior": (z * z - 1) * sn * sn,
        "p_theta_post": (1 - z**-2) * sn * sn,
        "p_bias_prior": pb + 0.5 * su * su * t,
        "p_bias_post": pb - 0.5 * su * su * t,
        "zeta": z,
        "gamma": g,
    }


def test_table_equals_steady_state_exactly_and_matches_model_md():
    cfg = filter_config(load_scenario("paper"))
    t_up = np.array([0.5, 1.0, 3.0, 10.0, 30.0, 60.0])
    df = covariance_vs_update_interval(cfg, t_up)
    assert df.height == 3 * t_up.size
    assert df["axis"].to_list()[:3] == ["roll", "pitch", "yaw"]
    for r in df.iter_rows(named=True):
        i = ("roll", "pitch", "yaw").index(r["axis"])
        sn = cfg.sigma_n[i]
        assert r["sigma_n"] == sn
        ss = steady.steady_state(cfg.sigma_v, cfg.sigma_u, cfg.sigma_e, sn, r["t_update_s"])
        for k in (
            "p_theta_prior",
            "p_theta_post",
            "p_bias_prior",
            "p_bias_post",
            "gain_theta",
            "gain_bias",
            "gamma",
            "zeta",
        ):
            assert r[k] == float(np.asarray(getattr(ss, k))), k  # bit for bit
        ref = _model_md(cfg.sigma_v, cfg.sigma_u, cfg.sigma_e, sn, r["t_update_s"])
        for k, v in ref.items():
            assert r[k] == pytest.approx(v, rel=1e-10), k


def test_paper_design_point_t_update_3s_meets_0p01_deg():
    s = load_scenario("paper")
    df = covariance_vs_update_interval(s, parse_t_update("1:60:60"))
    at3 = df.filter(pl.col("t_update_s") == 3.0).sort("axis")
    got = {r["axis"]: math.sqrt(r["p_theta_post"]) / DEG for r in at3.iter_rows(named=True)}
    # docs/model.md sec. 3.5: 0.0070 roll, 0.0086 pitch, 0.0049 yaw deg at T_up = 3 s
    assert got["roll"] == pytest.approx(0.0070, abs=5e-5)
    assert got["pitch"] == pytest.approx(0.0086, abs=5e-5)
    assert got["yaw"] == pytest.approx(0.0049, abs=5e-5)
    best = largest_t_update_meeting(df, 0.01)
    assert best is not None and best >= 3.0
    # monotone: every T_up up to the design point meets the requirement, the next one fails
    post = df.group_by("t_update_s").agg(pl.col("p_theta_post").max()).sort("t_update_s")
    ok = np.sqrt(post["p_theta_post"].to_numpy()) <= 0.01 * DEG
    assert ok[: int(best)].all() and not ok[int(best)]
    # larger T_up, larger steady-state covariance (paper item 4)
    assert np.all(np.diff(post["p_theta_post"].to_numpy()) > 0)
    assert largest_t_update_meeting(df, 1e-6) is None


def test_parse_t_update_forms_and_errors():
    np.testing.assert_allclose(parse_t_update("1:5:5"), [1, 2, 3, 4, 5])
    np.testing.assert_allclose(parse_t_update("10, 3,1"), [1, 3, 10])
    for bad in ("1:2", "a,b", "5:1:3", "0,1", "-1"):
        with pytest.raises(ConfigError, match="--t-update"):
            parse_t_update(bad)
    with pytest.raises(ConfigError, match="gyro period"):
        parse_t_update("0.05,1", t_gyro_s=0.1)


def test_run_covariance_study_json_and_rrd(tmp_path: Path, capsys):
    s = load_scenario("paper")
    jp, rp = tmp_path / "cov.json", tmp_path / "cov.rrd"
    rc = run_covariance_study(
        s, t_update_s="1,3,10,30", required_deg=0.01, json_path=jp, rrd_path=rp
    )
    assert rc == 0
    out = capsys.readouterr().out
    assert "Largest T_up meeting 0.01 deg" in out
    recs = json.loads(jp.read_text())
    assert len(recs) == 12 and {r["axis"] for r in recs} == {"roll", "pitch", "yaw"}
    cfg = filter_config(s)
    for r in recs:
        i = ("roll", "pitch", "yaw").index(r["axis"])
        ss = steady.steady_state(
            cfg.sigma_v, cfg.sigma_u, cfg.sigma_e, cfg.sigma_n[i], r["t_update_s"]
        )
        assert r["p_theta_post"] == float(
            np.asarray(ss.p_theta_post)
        )  # JSON round-trips floats exactly
        assert r["p_bias_prior"] == float(np.asarray(ss.p_bias_prior))
    assert rp.stat().st_size > 0 and not list(tmp_path.glob(".*.tmp"))
    rerun = shutil.which("rerun") or str(Path(__import__("sys").executable).with_name("rerun"))
    if Path(rerun).exists():
        printed = subprocess.run(
            [rerun, "rrd", "print", str(rp)], capture_output=True, text=True, timeout=60
        )
        assert printed.returncode == 0, printed.stderr
        for ent in (
            "/attitude/roll/sigma_theta_post",
            "/bias/yaw/sigma_bias_prior",
            "/attitude/pitch/required",
        ):
            assert ent in printed.stdout


def test_run_covariance_study_rejects_bad_flags(tmp_path: Path):
    s = load_scenario("paper")
    with pytest.raises(ConfigError, match="--required-deg"):
        run_covariance_study(s, t_update_s="1,3", required_deg=-1, json_path=None, rrd_path=None)
    with pytest.raises(ConfigError, match="--t-update"):
        run_covariance_study(s, t_update_s="x", required_deg=0.01, json_path=None, rrd_path=None)
