"""Consistency statistics and summary metrics against closed forms and seeded statistics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from toolkit import DEG
from toolkit.analysis.consistency import (
    chi2_bounds,
    correlation_time,
    nees,
    rms,
    steady_state_window,
    transient_time,
    within_fraction,
)
from toolkit.analysis.metrics import (
    eclipse_intervals,
    filter_summary,
    first_difference_rms,
    max_normalized_error,
    recovery_time,
    summary_metrics,
    transient_times,
)


def _ar1(rng: np.random.Generator, n: int, dt: float, tau: float, k: int = 1) -> np.ndarray:
    """Unit-variance first-order Gauss-Markov series, correlation time tau (exact discretization)."""
    a = math.exp(-dt / tau)
    w = rng.standard_normal((n, k)) * math.sqrt(1 - a * a)
    x = np.empty((n, k))
    x[0] = rng.standard_normal(k)
    for i in range(1, n):
        x[i] = a * x[i - 1] + w[i]
    return x


# --- chi-square bounds -------------------------------------------------------------------------


def test_chi2_bounds_one_sample_one_dof_is_squared_normal_quantile():
    # chi2(1) = N(0,1)^2, so its 2.5 % / 97.5 % quantiles are norm.ppf(0.5 +- 0.475/... )^2
    lo, hi = chi2_bounds(1, 1, 0.95)
    assert lo == pytest.approx(stats.norm.ppf(0.5 + 0.025 / 2) ** 2, rel=1e-9)
    assert hi == pytest.approx(stats.norm.ppf(0.5 + 0.975 / 2) ** 2, rel=1e-9)


def test_chi2_bounds_large_n_approaches_normal_approximation():
    lo, hi = chi2_bounds(3, 10_000, 0.95)
    half = 1.959964 * math.sqrt(2 * 3 / 10_000)
    assert lo == pytest.approx(3 - half, abs=2e-3)
    assert hi == pytest.approx(3 + half, abs=2e-3)


def test_chi2_bounds_coverage_seeded():
    rng = np.random.default_rng(11)
    dof, n = 2, 25
    lo, hi = chi2_bounds(dof, n, 0.9)
    means = rng.chisquare(dof, size=(20_000, n)).mean(axis=1)
    cover = np.mean((means >= lo) & (means <= hi))
    assert cover == pytest.approx(0.9, abs=0.01)


def test_chi2_bounds_rejects_bad_arguments():
    with pytest.raises(ValueError):
        chi2_bounds(0)
    with pytest.raises(ValueError):
        chi2_bounds(1, 1, 1.5)


# --- NEES, fractions, RMS ----------------------------------------------------------------------


def test_nees_equals_explicit_inverse_and_has_mean_dof():
    rng = np.random.default_rng(3)
    n, d = 4000, 3
    a = rng.standard_normal((n, d, d))
    cov = a @ a.transpose(0, 2, 1) + 0.5 * np.eye(d)
    chol = np.linalg.cholesky(cov)
    err = np.einsum("nij,nj->ni", chol, rng.standard_normal((n, d)))
    got = nees(err, cov)
    ref = np.array([e @ np.linalg.inv(p) @ e for e, p in zip(err[:50], cov[:50], strict=True)])
    np.testing.assert_allclose(got[:50], ref, rtol=1e-9)
    lo, hi = chi2_bounds(d, n, 0.999)
    assert lo < got.mean() < hi


def test_nees_nan_rows_stay_nan_and_shape_is_checked():
    err = np.array([[1.0, 0.0], [np.nan, 1.0]])
    cov = np.broadcast_to(np.eye(2), (2, 2, 2)).copy()
    out = nees(err, cov)
    assert out[0] == 1.0 and np.isnan(out[1])
    with pytest.raises(ValueError):
        nees(err, np.eye(2))


def test_within_fraction_gaussian_and_nan_skipped():
    rng = np.random.default_rng(5)
    sig = np.array([1.0, 2.0, 0.5])
    e = rng.standard_normal((50_000, 3)) * sig
    e[:100, 0] = np.nan
    f1 = within_fraction(e, sig, 1.0)
    f3 = within_fraction(e, sig, 3.0)
    np.testing.assert_allclose(f1, stats.norm.cdf(1) - stats.norm.cdf(-1), atol=0.006)
    np.testing.assert_allclose(f3, stats.norm.cdf(3) - stats.norm.cdf(-3), atol=0.002)
    assert np.isnan(within_fraction(np.full((3, 1), np.nan), 1.0))[0]


def test_rms_closed_form_and_nan():
    x = np.array([[3.0, 1.0], [4.0, np.nan]])
    np.testing.assert_allclose(rms(x, axis=0), [math.sqrt(12.5), 1.0])
    assert rms(np.array([3.0, 4.0]), axis=None) == pytest.approx(math.sqrt(12.5))


def test_correlation_time_of_gauss_markov():
    rng = np.random.default_rng(8)
    dt, tau = 1.0, 30.0
    x = _ar1(rng, 60_000, dt, tau)[:, 0]
    # autocorrelation exp(-lag/tau) crosses 1/e at lag = tau
    assert correlation_time(np.arange(x.size) * dt, x) == pytest.approx(tau, rel=0.15)


# --- windows ---------------------------------------------------------------------------------


def test_steady_state_window_after_decaying_transient():
    rng = np.random.default_rng(21)
    dt, tau, n = 1.0, 20.0, 8000
    t = np.arange(n) * dt
    sigma = np.full((n, 3), 1e-4)
    a0, t_dec = 1000.0, 150.0  # transient starts at 1000 sigma, decays over 150 s
    z = _ar1(rng, n, dt, tau, 3) + a0 * np.exp(-t / t_dec)[:, None]
    win = steady_state_window(t, z * sigma, sigma)
    assert win is not None
    t0, t1 = win
    assert t1 == t[-1]
    # the transient is below 3 sigma after t_dec*ln(1000/3) = 871 s, below 0.3 sigma at 1217 s
    assert t_dec * math.log(a0 / 5) < t0 < t_dec * math.log(a0 / 0.2)


def test_steady_state_window_waits_for_sigma_to_converge():
    rng = np.random.default_rng(22)
    dt, n = 1.0, 6000
    t = np.arange(n) * dt
    s_ss = 2e-5
    sigma = s_ss * (1 + 10 * np.exp(-t / 200.0))[:, None] * np.ones(3)
    err = _ar1(rng, n, dt, 10.0, 3) * sigma
    t0, _ = steady_state_window(t, err, sigma)
    # sigma within 25 % of its final value from 200 ln(40) = 738 s on
    assert t0 == pytest.approx(200 * math.log(40), abs=3.0)


def test_steady_state_window_none_when_error_never_consistent():
    rng = np.random.default_rng(23)
    n = 4000
    t = np.arange(n) * 1.0
    sigma = np.ones((n, 3))
    err = np.cumsum(rng.standard_normal((n, 3)), axis=0) + 20 * t[:, None] / n * 10  # drifting away
    assert steady_state_window(t, err, sigma) is None
    # too short a tail is also None
    assert steady_state_window(t[:100], np.zeros((100, 3)), sigma[:100]) is None


def test_transient_time_matches_closed_form_for_exponential_decay():
    dt, n = 0.5, 20_000
    t = np.arange(n) * dt
    a, big_t, hold = 500.0, 120.0, 100.0
    err = a * np.exp(-t / big_t)
    sigma = np.ones(n)
    # mean over [t, t+h] of a^2 exp(-2s/T) = a^2 e^{-2t/T} (T / 2h)(1 - e^{-2h/T}) = 1
    expected = big_t / 2 * math.log(a * a * big_t / (2 * hold) * (1 - math.exp(-2 * hold / big_t)))
    got = transient_time(t, err, sigma, hold_s=hold)
    assert got == pytest.approx(expected, abs=2 * dt)
    # a 3-sigma band is entered earlier, by T ln 3 for the same decay shape
    got3 = transient_time(t, err, sigma, hold_s=hold, k_sigma=3.0)
    assert got - got3 == pytest.approx(big_t * math.log(3), abs=2 * dt)


def test_transient_time_none_when_never_inside():
    t = np.arange(1000.0)
    assert transient_time(t, np.full(1000, 5.0), np.ones(1000)) is None


# --- metrics -----------------------------------------------------------------------------------


def test_summary_metrics_of_consistent_gaussian_errors():
    rng = np.random.default_rng(31)
    n = 20_000
    t = np.arange(n) * 1.0
    sig = np.array([0.007, 0.0086, 0.0049]) * DEG
    err = rng.standard_normal((n, 3)) * sig
    sigma = np.broadcast_to(sig, (n, 3))
    tm = t[::3]
    nis_v = rng.chisquare(3, tm.size)
    rej = np.zeros((tm.size, 3), bool)
    rej[5, 1] = rej[9, 2] = True
    m = summary_metrics(
        t, err, sigma, meas_t_s=tm, nis=nis_v, nis_dof=np.full(tm.size, 3), rejected=rej
    )
    assert m["steady_state"] is True
    for i, ax in enumerate(("roll", "pitch", "yaw")):
        assert m["rms_error_deg"][ax] == pytest.approx(sig[i] / DEG, rel=0.02)
        assert m["sigma_deg"][ax] == pytest.approx(sig[i] / DEG, rel=1e-12)
        assert m["within_1sigma"][ax] == pytest.approx(0.6827, abs=0.01)
        assert m["within_3sigma"][ax] == pytest.approx(0.9973, abs=0.002)
    assert m["nees_mean"] == pytest.approx(3.0, rel=0.03)
    assert m["nis_mean"] == pytest.approx(3.0, rel=0.05)
    assert m["nis_dof_mean"] == 3.0
    assert m["rejected_measurements"] == 2


def test_summary_metrics_explicit_window_and_full_covariance():
    t = np.arange(10.0)
    err = np.tile([1.0, 0.0, 0.0], (10, 1))
    sigma = np.ones((10, 3))
    cov = np.broadcast_to(np.diag([4.0, 1.0, 1.0]), (10, 3, 3))
    m = summary_metrics(t, err, sigma, window=(2.0, 5.0), cov_att_rad2=cov)
    assert m["samples"] == 4 and m["window_s"] == [2.0, 5.0]
    assert m["nees_mean"] == pytest.approx(0.25)


def test_transient_times_per_axis():
    t = np.arange(0, 4000, 1.0)
    err = np.stack([100 * np.exp(-t / 50), 100 * np.exp(-t / 100), np.full(t.size, 10.0)], axis=1)
    out = transient_times(t, err, np.ones_like(err), hold_s=60)
    assert out["roll"] < out["pitch"] and out["yaw"] is None
    assert out["pitch"] == pytest.approx(2 * out["roll"], rel=0.05)


def test_eclipse_intervals_and_recovery():
    t = np.arange(0.0, 100.0)
    f = (t >= 10) & (t < 30) | (t >= 90)
    assert eclipse_intervals(t, f) == [(10.0, 30.0), (90.0, 99.0)]
    assert eclipse_intervals(t, np.zeros(100, bool)) == []
    # after the return at 30 s the error decays as 50 e^{-(t-30)/5}; recovery from 30 s on
    tt = np.arange(0.0, 400.0, 0.5)
    err = np.where(tt < 30, 50.0, 50 * np.exp(-(tt - 30) / 5))
    r = recovery_time(tt, err, 1.0, 30.0, hold_s=20)
    ref = transient_time(tt[tt >= 30], err[tt >= 30], np.ones((tt >= 30).sum()), hold_s=20)
    assert r == pytest.approx(ref) and 5 < r < 30


def test_max_normalized_error_with_mask():
    e = np.array([1.0, -6.0, 2.0, np.nan])
    s = np.array([1.0, 2.0, 1.0, 1.0])
    assert max_normalized_error(e, s) == 3.0
    assert max_normalized_error(e, s, mask=[True, False, True, True]) == 2.0


def test_first_difference_rms_of_white_noise_and_sine():
    rng = np.random.default_rng(41)
    x = rng.standard_normal((100_000, 2)) * [1.0, 3.0]
    np.testing.assert_allclose(
        first_difference_rms(x), np.sqrt(2) * np.array([1.0, 3.0]), rtol=0.01
    )
    dt, w = 0.5, 2 * math.pi / 300
    s = np.sin(w * np.arange(0, 30_000, dt))[:, None]
    # RMS of the difference of a slow sine ~ w dt / sqrt(2)
    assert first_difference_rms(s)[0] == pytest.approx(w * dt / math.sqrt(2), rel=1e-3)


def test_filter_summary_without_truth_and_with_caller_nees():
    sig = np.full((10, 3), 0.01 * DEG)
    m = filter_summary(
        err_att_rad=None,
        sigma_att_rad=sig,
        nees=np.array([5.0, 7.0, np.nan]),
        nees_dof=6,
        nis=np.array([np.nan, 2.0, 4.0]),
        nis_dof=np.array([0, 2, 2]),
        rejected=np.array([[True, False, False]]),
    )
    assert math.isnan(m.rms_error_deg["roll"]) and math.isnan(m.within_1sigma["yaw"])
    assert m.sigma_deg["pitch"] == pytest.approx(0.01)
    assert m.nees_mean == 6.0 and m.nees_dof == 6
    assert m.nis_mean == 3.0 and m.nis_dof_mean == 2.0
    assert m.rejected_measurements == 1
