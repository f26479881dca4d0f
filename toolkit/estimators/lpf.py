"""Rate estimate and its first-order low-pass filter (docs/model.md eqs. 29-32).

The rate estimate is ``omega_hat_k = theta_hat_k / T_gyro`` (eq. 30; the
filters report it as ``FilterOutput.rate_BI_B_rad_s``). The low-pass
``LPF(s) = w / (s + w)``, ``w = 2 pi f_c``, discretised with Tustin's rule
(eq. 32)::

    LPF(z) = (T w + T w z^-1) / ((T w + 2) + (T w - 2) z^-1)

i.e. ``y_k = b0 (x_k + x_{k-1}) - a1 y_{k-1}`` with ``b0 = T w / (T w + 2)`` and
``a1 = (T w - 2) / (T w + 2)``. It starts from rest (zero past input and
output, as ``scipy.signal.lfilter`` without ``zi``) and is resumable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from toolkit._jit import njit
from toolkit.errors import ConfigError
from toolkit.estimators.types import F64


@njit(cache=True)
def lowpass_kernel(
    x: np.ndarray, b0: float, b1: float, a1: float, st: np.ndarray, y: np.ndarray
) -> None:
    """First-order IIR ``y_k = b0 x_k + b1 x_{k-1} - a1 y_{k-1}`` per column; ``st`` = [x_prev(3), y_prev(3)]."""
    n = x.shape[0]
    for k in range(n):
        for j in range(3):
            v = b0 * x[k, j] + b1 * st[j] - a1 * st[3 + j]
            st[j] = x[k, j]
            st[3 + j] = v
            y[k, j] = v


@dataclass(frozen=True, slots=True)
class LowpassState:
    """Last input and output per axis, (3,) each, and the filter they belong to."""

    t_s: float
    cutoff_hz: float
    x_prev: F64
    y_prev: F64


def tustin_coefficients(t_s: float, cutoff_hz: float) -> tuple[float, float, float]:
    """(b0, b1, a1) of eq. 32 normalised to a0 = 1."""
    if not (math.isfinite(t_s) and t_s > 0):
        raise ConfigError(f"lowpass: sample period t_s must be > 0, got {t_s}")
    if not (math.isfinite(cutoff_hz) and cutoff_hz > 0):
        raise ConfigError(f"lowpass: cutoff_hz must be > 0, got {cutoff_hz}")
    tw = t_s * 2.0 * math.pi * cutoff_hz
    return tw / (tw + 2.0), tw / (tw + 2.0), (tw - 2.0) / (tw + 2.0)


def lowpass(
    x: ArrayLike, t_s: float, cutoff_hz: float, state: LowpassState | None = None
) -> tuple[F64, LowpassState]:
    """Low-pass ``x`` (N, 3) sampled every ``t_s`` seconds at cut-off ``cutoff_hz``; returns (y (N, 3), state).

    Units of ``y`` are those of ``x`` (e.g. rad/s for the body rate estimate).
    Running in consecutive blocks with the returned state equals one run.
    """
    xa = np.ascontiguousarray(x, dtype=np.float64)
    if xa.ndim != 2 or xa.shape[1] != 3:
        raise ValueError(f"lowpass: x must be (N, 3), got {xa.shape}")
    b0, b1, a1 = tustin_coefficients(t_s, cutoff_hz)
    st = np.zeros(6)
    if state is not None:
        if state.t_s != t_s or state.cutoff_hz != cutoff_hz:
            raise ConfigError("lowpass: the state belongs to another sample period or cut-off")
        st[:3] = state.x_prev
        st[3:] = state.y_prev
    y = np.empty_like(xa)
    lowpass_kernel(xa, b0, b1, a1, st, y)
    return y, LowpassState(t_s, cutoff_hz, st[:3].copy(), st[3:].copy())


__all__ = ["LowpassState", "lowpass", "tustin_coefficients"]
