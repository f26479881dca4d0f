"""Closed-form steady state (docs/model.md eqs. 10-19, 51-53) against a numerical Riccati solution and published numbers."""

from __future__ import annotations

import ctypes
import glob
import os

import numpy as np
import pytest
import scipy.linalg as sl

from toolkit import DEG
from toolkit.errors import ConfigError
from toolkit.estimators.steady_state import (
    bias_dropout_variance,
    dropout_variance,
    steady_state,
)


@pytest.fixture
def single_thread_blas():
    """Run scipy's LAPACK single-threaded: on a loaded 2-core machine OpenBLAS's spinning
    threads make each tiny DARE ~40x slower (0.8 ms -> 38 ms measured)."""
    import scipy

    libs = glob.glob(
        os.path.join(os.path.dirname(scipy.__file__) + ".libs", "libscipy_openblas*.so")
    )
    lib = None
    if libs:
        try:
            lib = ctypes.CDLL(libs[0])
            old = lib.scipy_openblas_get_num_threads()
            lib.scipy_openblas_set_num_threads(1)
        except (OSError, AttributeError):
            lib = None
    yield
    if lib is not None:
        lib.scipy_openblas_set_num_threads(old)


def _model(sv: float, su: float, se: float, sn: float, t: float):
    """Single-axis model over one correction interval, state [angle error, bias error, readout].

    angle' = angle + T bias - e + e_new + w,  bias' = bias + w_b,  e' = e_new,  z = angle + n.
    Returned in units of sigma_n (angle) and T (time): the scaling is exact algebra and
    keeps the DARE well conditioned over many decades of parameters.
    """
    sv, su, se = sv * np.sqrt(t) / sn, su * t**1.5 / sn, se / sn
    qt, qtb, qb = sv**2 + su**2 / 3.0, su**2 / 2.0, su**2
    if se > 0:
        f = np.array([[1.0, 1.0, -1.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]])
        q = np.array([[qt + se**2, qtb, se**2], [qtb, qb, 0.0], [se**2, 0.0, se**2]])
        h = np.array([[1.0, 0.0, 0.0]])
    else:
        f = np.array([[1.0, 1.0], [0.0, 1.0]])
        q = np.array([[qt, qtb], [qtb, qb]])
        h = np.array([[1.0, 0.0]])
    return f, q, h, (sn, t)


def _riccati(sv: float, su: float, se: float, sn: float, t: float):
    """Prior and posterior steady-state covariance and gain from scipy's DARE, back in SI."""
    f, q, h, (sn_, t_) = _model(sv, su, se, sn, t)
    p_prior = sl.solve_discrete_are(f.T, h.T, q, np.array([[1.0]]))
    s = (h @ p_prior @ h.T)[0, 0] + 1.0
    k = (p_prior @ h.T)[:, 0] / s
    p_post = p_prior - np.outer(k, k) * s
    # back to SI: angle in sigma_n, bias in sigma_n / T
    scale = np.array([sn_, sn_ / t_, sn_][: len(k)])
    return p_prior * np.outer(scale, scale), p_post * np.outer(scale, scale), k, s * sn_**2


def _random_parameters(rng: np.random.Generator, n: int) -> list[tuple[float, ...]]:
    out = []
    for i in range(n):
        sn = 10 ** rng.uniform(-5, -2)  # 2 arcsec .. 0.6 deg
        t = 10 ** rng.uniform(-0.5, 1.7)  # 0.3 .. 50 s
        sv = sn / np.sqrt(t) * 10 ** rng.uniform(-3, 0.5)  # S_v 1e-3 .. 3
        su = sn / t**1.5 * 10 ** rng.uniform(-5, 0)  # S_u 1e-5 .. 1
        se = 0.0 if i % 2 == 0 else sn * 10 ** rng.uniform(-3, 0)  # S_e 0 or 1e-3 .. 1
        out.append((sv, su, se, sn, t))
    return out


def _rel(a: float, b: float) -> float:
    return abs(a - b) / abs(b)


def test_closed_forms_equal_riccati_over_1000_random_parameter_sets(single_thread_blas) -> None:
    rng = np.random.default_rng(20240601)
    worst = 0.0
    for sv, su, se, sn, t in _random_parameters(rng, 1000):
        pm, pp, k, s = _riccati(sv, su, se, sn, t)
        ss = steady_state(sv, su, se, sn, t)
        checks = [
            (ss.p_theta_prior, pm[0, 0]),
            (ss.p_theta_post, pp[0, 0]),
            (ss.p_bias_prior, pm[1, 1]),
            (ss.p_bias_post, pp[1, 1]),
            (ss.p_theta_bias_prior, pm[0, 1]),
            (ss.p_theta_bias_post, pp[0, 1]),
            (ss.gain_theta, k[0]),
            (ss.gain_bias, k[1] / t),  # k[1] in (sigma_n / T) per sigma_n of residual
            (ss.innovation_var, s),
        ]
        if se > 0:
            checks.append((ss.gain_readout, k[2]))
            # carried forward: readout of the correction sample out, a fresh one in
            checks.append((ss.p_theta_fwd, pp[0, 0] - 2 * pp[0, 2] + pp[2, 2] + se**2))
            checks.append((ss.p_theta_bias_fwd, pp[0, 1] - pp[1, 2]))
        else:
            checks.append((ss.p_theta_fwd, pp[0, 0]))
            checks.append((ss.p_theta_bias_fwd, pp[0, 1]))
        for got, ref in checks:
            worst = max(worst, _rel(float(got), float(ref)))
    assert worst < 1e-8, worst


def test_dropout_variance_is_the_riccati_propagation() -> None:
    """At tau = T_up the open-loop growth lands on P(-); sub-steps of the model give the same curve."""
    rng = np.random.default_rng(7)
    for sv, su, se, sn, t in _random_parameters(rng, 50):
        ss = steady_state(sv, su, se, sn, t)
        assert _rel(float(dropout_variance(ss, sv, su, se, t)), float(ss.p_theta_prior)) < 1e-9
        assert float(dropout_variance(ss, sv, su, se, 0.0)) == float(ss.p_theta_post)
        assert _rel(float(bias_dropout_variance(ss, su, t)), float(ss.p_bias_prior)) < 1e-9
        # propagate [angle - readout, bias] from the forwarded posterior in 10 small steps
        p = np.array(
            [[ss.p_theta_fwd - se**2, ss.p_theta_bias_fwd], [ss.p_theta_bias_fwd, ss.p_bias_post]]
        )
        tau = 2.7 * t
        dt = tau / 10
        f = np.array([[1.0, dt], [0.0, 1.0]])
        q = np.array(
            [[sv**2 * dt + su**2 * dt**3 / 3, su**2 * dt**2 / 2], [su**2 * dt**2 / 2, su**2 * dt]]
        )
        for _ in range(10):
            p = f @ p @ f.T + q
        assert _rel(float(dropout_variance(ss, sv, su, se, tau)), p[0, 0] + se**2) < 1e-9


def test_crassidis_junkins_example_3_3() -> None:
    """Crassidis & Junkins, Optimal Estimation of Dynamic Systems, Ex. 3.3 (docs/model.md sec. 3.5)."""
    ss = steady_state(np.sqrt(10) * 1e-7, np.sqrt(10) * 1e-10, 0.0, 17e-6, 1.0)
    assert _rel(float(ss.p_theta_prior), 5.713155241224e-12) < 1e-9
    assert _rel(float(ss.p_theta_post), 5.602402998815e-12) < 1e-9
    assert _rel(float(ss.p_bias_prior), 1.052888912944e-16) < 1e-9


def test_paper_predictions_at_t_up_3s() -> None:
    """Unhelkar & Hablani at T_up = 3 s: sigma(+) = 0.0070, 0.0086, 0.0049 deg; sigma_b ~ 3.5e-6 deg/s."""
    sn = np.array([0.0667, 0.1, 0.0333]) * DEG
    ss = steady_state(7.27e-6, 5.0e-10, 1.0e-6, sn, 3.0)
    assert ss.p_theta_post.shape == (3,)
    np.testing.assert_array_equal(
        np.round(np.sqrt(ss.p_theta_post) / DEG, 4), [0.0070, 0.0086, 0.0049]
    )
    assert np.all(np.sqrt(ss.p_theta_post) < 0.01 * DEG)  # the paper's requirement
    np.testing.assert_allclose(np.sqrt(ss.p_bias_post) / DEG, 3.5e-6, rtol=0.02)


def test_larger_update_interval_gives_larger_covariance() -> None:
    """Paper Figs. 1-2: P(-) and P(+) grow with T_up."""
    t = np.array([1.0, 3.0, 10.0, 30.0])
    ss = steady_state(7.27e-6, 5.0e-10, 1.0e-6, 0.1 * DEG, t)
    assert np.all(np.diff(ss.p_theta_prior) > 0)
    assert np.all(np.diff(ss.p_theta_post) > 0)
    assert np.all(ss.p_theta_prior > ss.p_theta_post)


def test_broadcasting_and_bad_input() -> None:
    sn = np.array([[1e-3, 2e-3, 3e-3], [1e-4, 2e-4, 3e-4]])
    ss = steady_state(1e-6, 1e-9, 0.0, sn, 3.0)
    assert ss.zeta.shape == (2, 3)
    one = steady_state(1e-6, 1e-9, 0.0, 2e-4, 3.0)
    assert float(one.p_theta_post) == ss.p_theta_post[1, 1]
    with pytest.raises(ConfigError, match="sigma_n"):
        steady_state(1e-6, 1e-9, 0.0, 0.0, 3.0)
