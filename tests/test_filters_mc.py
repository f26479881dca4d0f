"""Seeded Monte Carlo: both filters' errors against their reported sigma; NEES/NIS; yaw dropout.

Data: tests/synthetic.py (paper noise model, Earth-pointing-like body, 10 Hz gyro,
1 Hz sensors), true initial gyro bias ~ N(0, (3e-6 deg/s)^2) per axis, which is
also the EKF's initial bias sigma (so its NEES can be judged from the start of
the statistics window).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2
from synthetic import DEG, attitude_errors, make_data, paper_config

from toolkit.estimators.ekf import run_ekf
from toolkit.estimators.sskf import run_sskf, sskf_params_and_steady_state
from toolkit.estimators.steady_state import dropout_variance

SEED = 20260101
RUNS = 30
DURATION_S = 5000.0
T_STATS_S = 2000.0  # the SSKF pitch loop (gain 0.0074 per 3 s) settles in ~5 x 400 s


def _campaign(seed: int, runs: int, duration_s: float, **data_kw):
    cfg = paper_config()
    rng = np.random.default_rng(seed)
    res = {"sskf": [], "ekf": []}
    for _ in range(runs):
        d = make_data(
            rng,
            duration_s=duration_s,
            cfg=cfg,
            bias0_rad_s=rng.normal(size=3) * 3e-6 * DEG,
            **data_kw,
        )
        for run in (run_sskf, run_ekf):
            out, _ = run(d.inputs, cfg)
            res[out.name].append((out, attitude_errors(out.q_BI, d.C_BI_true), d))
    return cfg, res


@pytest.fixture(scope="module")
def campaign():
    return _campaign(SEED, RUNS, DURATION_S)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["sskf", "ekf"])
def test_rms_error_matches_reported_sigma(campaign, name: str) -> None:
    _, res = campaign
    out0 = res[name][0][0]
    sel = out0.t_ns * 1e-9 > T_STATS_S
    err = np.concatenate([e[sel] for _, e, _ in res[name]])
    sig = np.concatenate([o.sigma_att_rad[sel] for o, _, _ in res[name]])
    ratio = np.sqrt(np.mean(err**2, axis=0)) / np.sqrt(np.mean(sig**2, axis=0))
    inside = np.mean(np.abs(err) < sig, axis=0)
    assert np.all(np.abs(ratio - 1.0) < 0.10), ratio
    assert np.all(np.abs(inside - 0.6827) < 0.05), inside


@pytest.mark.slow
def test_sskf_rms_error_matches_sigma_with_large_readout_noise() -> None:
    """S_e = 1 (sigma_e = sigma_n): only 1 - (1 + S_e^2) zeta^-2 of each correction may be
    carried forward (docs/model.md eqs. 13, 54, the paper's third gain); carrying all of (1 - zeta^-2) r, as
    the filter did before, gave an RMS error 1.28 x its reported sigma on every axis."""
    sn = 0.05 * DEG
    cfg = paper_config(sigma_e=sn, sigma_n=(sn, sn, sn))
    rng = np.random.default_rng(SEED + 2)
    err, sig = [], []
    for _ in range(20):
        d = make_data(rng, duration_s=1200.0, cfg=cfg)  # true bias 0 = the initial estimate
        out, _ = run_sskf(d.inputs, cfg)
        sel = out.t_ns * 1e-9 > 300.0  # attitude gain ~0.5 per 3 s: settled in seconds
        err.append(attitude_errors(out.q_BI, d.C_BI_true)[sel])
        sig.append(out.sigma_att_rad[sel])
    err, sig = np.concatenate(err), np.concatenate(sig)
    ratio = np.sqrt(np.mean(err**2, axis=0)) / np.sqrt(np.mean(sig**2, axis=0))
    assert np.all(np.abs(ratio - 1.0) < 0.10), ratio
    # and the saw-tooth itself, not only its mean: errors inside 1 sigma 68 % of the time
    inside = np.mean(np.abs(err) < sig, axis=0)
    assert np.all(np.abs(inside - 0.6827) < 0.05), inside


@pytest.mark.slow
def test_ekf_nees_and_nis_inside_chi_square_bounds(campaign) -> None:
    _, res = campaign
    nees, nis, dof = [], [], []
    for out, err, d in res["ekf"]:
        used = out.meas_used & (d.inputs.meas_t_ns * 1e-9 > T_STATS_S)
        k = np.searchsorted(out.t_ns, d.inputs.meas_t_ns[used])
        assert np.array_equal(
            out.t_ns[k], d.inputs.meas_t_ns[used]
        )  # sensor and gyro clocks coincide
        x = np.hstack([err[k], out.bias_B_rad_s[k] - d.bias_true_meas[used]])
        cov = out.cov_post[used]
        nees.append(np.einsum("ti,ti->t", x, np.linalg.solve(cov, x[..., None])[..., 0]))
        nis.append(out.nis[used])
        dof.append(out.nis_dof[used])
        # a 4-sigma gate on a consistent filter rejects about 6e-5 of the axes
        assert out.rejected.mean() < 1e-3
    nees, nis, dof = np.array(nees), np.array(nis), np.array(dof)  # (runs, epochs)
    n = nees.shape[0]
    lo6, hi6 = chi2.ppf([0.025, 0.975], n * 6) / n
    mean_nees = nees.mean(axis=0)
    # ensemble sum of NIS per epoch against chi-square of the summed dof (N * 3 unless gated)
    sum_nis, sum_dof = nis.sum(axis=0), dof.sum(axis=0)
    inside_nis = (sum_nis > chi2.ppf(0.025, sum_dof)) & (sum_nis < chi2.ppf(0.975, sum_dof))
    # the NIS at different epochs is independent: about 95 % of the epochs fall inside
    assert np.mean(inside_nis) > 0.90
    # the NEES is not: its bias half barely changes within a run (the bias is learned over
    # days), so the epochs' ensemble means move together and the time average is the robust
    # statistic; the per-epoch means must still mostly sit inside the bounds
    assert lo6 < mean_nees.mean() < hi6, mean_nees.mean()
    assert np.mean((mean_nees > lo6) & (mean_nees < hi6)) > 0.75
    # innovations of a consistent filter are white: the grand total obeys the bound of all samples
    lo, hi = chi2.ppf([0.025, 0.975], dof.sum())
    assert lo < nis.sum() < hi, (nis.sum() / dof.sum(), lo / dof.sum(), hi / dof.sum())


@pytest.mark.slow
def test_sskf_innovations_match_the_analytic_innovation_sigma(campaign) -> None:
    _, res = campaign
    nis = np.concatenate(
        [o.nis[o.meas_used & (d.inputs.meas_t_ns * 1e-9 > T_STATS_S)] for o, _, d in res["sskf"]]
    )
    assert abs(nis.mean() / 3.0 - 1.0) < 0.05


GAP = (2500.0, 4300.0)  # 1800 s without yaw (the paper's eclipse)


@pytest.fixture(scope="module")
def dropout():
    return _campaign(SEED + 1, 20, 5600.0, yaw_gap_s=GAP)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["sskf", "ekf"])
def test_yaw_dropout_bounded_by_growing_sigma_and_recovers(dropout, name: str) -> None:
    cfg, res = dropout
    t = res[name][0][0].t_ns * 1e-9
    gap = (t > GAP[0]) & (t < GAP[1])
    err = np.array([e[:, 2] for _, e, _ in res[name]])
    sig = np.array([o.sigma_att_rad[:, 2] for o, _, _ in res[name]])
    ratio = np.abs(err[:, gap]) / sig[:, gap]
    assert ratio.max() < 4.0
    assert np.mean(ratio < 3.0) > 0.99
    rms_ratio = np.sqrt(np.mean(err[:, gap] ** 2)) / np.sqrt(np.mean(sig[:, gap] ** 2))
    # the SSKF's per-axis formula ignores the roll/yaw coupling through the orbit rate, so it
    # is conservative in a long gap; the EKF's 6x6 covariance carries it
    assert (0.6 if name == "sskf" else 0.8) < rms_ratio < 1.15, rms_ratio
    _, ss = sskf_params_and_steady_state(cfg)
    end = np.flatnonzero(t < GAP[1])[-1]
    assert np.all(sig[:, end] > 2.0 * np.sqrt(ss.p_theta_post[2]))
    if name == "sskf":
        # the sigma is the dropout formula from the last yaw correction before the gap
        out, _, d = res[name][0]
        t_m = d.inputs.meas_t_ns * 1e-9
        t_last = t_m[out.meas_used & (t_m < GAP[0])].max()
        tau = t[gap] - t_last
        p = dropout_variance(ss, cfg.sigma_v, cfg.sigma_u, cfg.sigma_e, tau[:, None])[:, 2]
        np.testing.assert_allclose(sig[0, gap] ** 2, p, rtol=1e-9)
    # recovery: 600 s after the sun returns, errors and sigma are back to the steady state
    rec = t > GAP[1] + 600.0
    rms = np.sqrt(np.mean(err[:, rec] ** 2))
    np.testing.assert_allclose(
        np.sqrt(np.mean(sig[:, rec] ** 2)), np.sqrt(ss.p_theta_post[2]), rtol=0.05
    )
    assert 0.8 < rms / np.sqrt(np.mean(sig[:, rec] ** 2)) < 1.2
