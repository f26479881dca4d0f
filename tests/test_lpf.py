"""Tustin low-pass of the rate estimate (docs/model.md eqs. 31-32) against scipy.signal."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from toolkit.errors import ConfigError
from toolkit.estimators.lpf import lowpass, lowpass_kernel, tustin_coefficients


@pytest.mark.parametrize(("t_s", "fc"), [(0.1, 1.0), (0.01, 0.5), (0.1, 4.0)])
def test_matches_scipy_bilinear_and_lfilter(t_s: float, fc: float) -> None:
    w = 2 * np.pi * fc
    b, a = signal.bilinear([w], [1.0, w], fs=1.0 / t_s)  # LPF(s) = w / (s + w), Tustin
    b0, b1, a1 = tustin_coefficients(t_s, fc)
    np.testing.assert_allclose([b0, b1], b / a[0], rtol=1e-14)
    np.testing.assert_allclose([1.0, a1], a / a[0], rtol=1e-14)
    x = np.random.default_rng(1).normal(size=(2000, 3))
    y, _ = lowpass(x, t_s, fc)
    np.testing.assert_allclose(y, signal.lfilter(b, a, x, axis=0), rtol=1e-12, atol=1e-14)


def test_resumable_unit_dc_gain_and_py_func() -> None:
    x = np.random.default_rng(2).normal(size=(1000, 3)) + np.array([1.0, -2.0, 0.5])
    whole, st_whole = lowpass(x, 0.1, 1.0)
    parts, st = [], None
    for lo in range(0, 1000, 7):
        y, st = lowpass(x[lo : lo + 7], 0.1, 1.0, st)
        parts.append(y)
    np.testing.assert_array_equal(np.vstack(parts), whole)
    np.testing.assert_array_equal(st.y_prev, st_whole.y_prev)
    const, _ = lowpass(np.ones((400, 3)), 0.1, 1.0)
    np.testing.assert_allclose(const[-1], 1.0, rtol=1e-12)
    # white rate noise is attenuated: output variance = sum of the squared impulse response
    b0, b1, a1 = tustin_coefficients(0.1, 1.0)
    h = signal.lfilter([b0, b1], [1.0, a1], np.r_[1.0, np.zeros(999)])
    noise = np.random.default_rng(3).normal(size=(200_000, 3))
    yn, _ = lowpass(noise, 0.1, 1.0)
    np.testing.assert_allclose(yn[100:].var(axis=0), np.sum(h**2), rtol=0.02)
    st = np.zeros(6)
    ref = np.empty_like(x)
    lowpass_kernel.py_func(x, b0, b1, a1, st, ref)
    np.testing.assert_allclose(whole, ref, rtol=1e-12, atol=1e-14)


def test_bad_arguments() -> None:
    with pytest.raises(ConfigError, match="cutoff_hz"):
        lowpass(np.zeros((3, 3)), 0.1, 0.0)
    with pytest.raises(ConfigError, match="t_s"):
        lowpass(np.zeros((3, 3)), -0.1, 1.0)
    _, st = lowpass(np.zeros((3, 3)), 0.1, 1.0)
    with pytest.raises(ConfigError, match="another"):
        lowpass(np.zeros((3, 3)), 0.1, 2.0, st)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        lowpass(np.zeros(3), 0.1, 1.0)
