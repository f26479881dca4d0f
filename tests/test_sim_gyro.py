"""Rate-integrating gyro model (eqs. 1-5): Allan deviation, exact discretization, telescoping."""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.sim.sensors import GyroParams, gyro_errors, gyro_measure, input_axis_matrix


def overlapping_avar(phi: np.ndarray, t_s: float, ms: np.ndarray) -> np.ndarray:
    """Overlapping Allan variance of the rate phi/T at tau = m T, from the accumulated angle."""
    th = np.concatenate([[0.0], np.cumsum(phi)])
    n = len(phi)
    out = []
    for m in ms:
        d = th[2 * m :] - 2.0 * th[m : n - m + 1] + th[: n - 2 * m + 1]
        out.append(np.mean(d * d) / (2.0 * (m * t_s) ** 2))
    return np.array(out)


@pytest.mark.slow
def test_allan_deviation_recovers_arw_and_rrw():
    # IEEE 952 slopes: AVAR = sv^2 / tau + su^2 tau / 3 for the rate phi / T. Parameters put the
    # crossover at tau = sqrt(3) sv / su = 1 s so both slopes span decades of a 1e5 s record.
    t_s, sv, su = 0.1, 1e-3, 1.7e-3
    p = GyroParams(t_gyro_s=t_s, sigma_v=sv, sigma_u=su, sigma_e=0.0)
    n = 1_000_000
    g = gyro_measure(np.zeros((n, 3)), p, np.random.default_rng(20260101))
    ms = np.unique(np.round(np.logspace(0, np.log10(n // 100), 20)).astype(int))
    tau = ms * t_s
    for ax in range(3):
        av = overlapping_avar(g.dtheta_B_rad[:, ax], t_s, ms)
        model = av
        for _ in range(3):  # least squares in relative error, reweighted by the fitted model
            a = np.stack([1.0 / tau, tau], axis=1) / model[:, None]
            coef = np.linalg.lstsq(a, av / model, rcond=None)[0]
            model = coef[0] / tau + coef[1] * tau
        sv_hat, su_hat = np.sqrt(coef[0]), np.sqrt(3.0 * coef[1])
        assert abs(sv_hat / sv - 1) < 0.10, (ax, sv_hat)
        assert abs(su_hat / su - 1) < 0.10, (ax, su_hat)


def test_joint_noise_covariance_is_the_exact_discretization():
    # strongly correlated case (sigma_u T^1.5 >> sigma_v T^0.5) so the cross term matters
    p = GyroParams(t_gyro_s=1.0, sigma_v=0.1, sigma_u=1.0, sigma_e=0.0)
    ss = np.random.default_rng(7).spawn(2)
    n = 200_000
    err = gyro_errors(n, p, ss[0], ss[1])
    alpha = np.diff(err.bias_B_rad_s, axis=0)
    expected = np.array([[0.1**2 + 1.0 / 3.0, 0.5], [0.5, 1.0]])
    np.testing.assert_allclose(p.noise_covariance(), expected, rtol=1e-15)
    for ax in range(3):
        c = np.cov(np.stack([err.angle_noise_B_rad[:, ax], alpha[:, ax]]))
        np.testing.assert_allclose(c, expected, rtol=0.02)


def test_increment_error_is_bias_at_period_start_plus_noise():
    p = GyroParams(
        t_gyro_s=0.1, sigma_v=1e-5, sigma_u=1e-6, sigma_e=2e-6, bias0_rad_s=(1e-4, -2e-4, 3e-4)
    )
    ss = np.random.default_rng(3).spawn(2)
    e = gyro_errors(1000, p, ss[0], ss[1])
    np.testing.assert_array_equal(e.bias_B_rad_s[0], p.bias0_rad_s)
    recon = 0.1 * e.bias_B_rad_s[:-1] + e.angle_noise_B_rad + np.diff(e.readout_rad, axis=0)
    np.testing.assert_allclose(e.error_B_rad, recon, rtol=0, atol=1e-18)


def test_readout_errors_telescope():
    sigma_e = 1e-6
    p = GyroParams(t_gyro_s=0.1, sigma_v=0.0, sigma_u=0.0, sigma_e=sigma_e)
    n = 400_000
    theta = np.full((n, 3), 1e-3)
    g = gyro_measure(theta, p, np.random.default_rng(11))
    err = g.dtheta_B_rad - theta
    cum = np.concatenate([np.zeros((1, 3)), np.cumsum(err, axis=0)])
    # the sum over any interval is e_end - e_start
    for a, b in [(0, 1), (5, 17), (1000, 300_000)]:
        np.testing.assert_allclose(cum[b] - cum[a], g.readout_rad[b] - g.readout_rad[a], atol=1e-15)
    # ... so its variance is 2 sigma_e^2 whatever the interval length
    for length in (1, 10, 1000):
        sums = cum[length::length] - cum[:-length:length][: len(cum[length::length])]
        var = sums.var()
        assert abs(var / (2 * sigma_e**2) - 1) < 0.05, (length, var)


def test_input_axis_matrix_and_deterministic_measure():
    sf = (100.0, -200.0, 50.0)
    mis = [[9.0, 1e-4, -2e-4], [3e-4, 9.0, 0.0], [0.0, -1e-4, 9.0]]
    a = input_axis_matrix(sf, mis)
    expected = np.array([[1 + 1e-4, 1e-4, -2e-4], [3e-4, 1 - 2e-4, 0.0], [0.0, -1e-4, 1 + 5e-5]])
    np.testing.assert_allclose(a, expected, rtol=0, atol=1e-15)
    p = GyroParams(t_gyro_s=0.1, sigma_v=0.0, sigma_u=0.0, sigma_e=0.0, A=tuple(map(tuple, a)))
    theta = np.random.default_rng(0).normal(size=(50, 3)) * 1e-3
    g = gyro_measure(theta, p, np.random.default_rng(1))
    np.testing.assert_allclose(g.dtheta_B_rad, theta @ a.T, atol=1e-18)
    p2 = GyroParams(t_gyro_s=0.1, sigma_v=1e-5, sigma_u=1e-7, sigma_e=1e-6)
    x1 = gyro_measure(theta, p2, np.random.default_rng(5)).dtheta_B_rad
    x2 = gyro_measure(theta, p2, np.random.default_rng(5)).dtheta_B_rad
    x3 = gyro_measure(theta, p2, np.random.default_rng(6)).dtheta_B_rad
    assert x1.tobytes() == x2.tobytes()
    assert not np.array_equal(x1, x3)
