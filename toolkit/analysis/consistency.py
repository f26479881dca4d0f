"""Filter consistency statistics: chi-square bounds, NEES, 1-sigma fractions, windows.

Pure numpy/scipy functions over arrays; no I/O. Errors and sigmas are in the
same unit (rad for attitude, rad/s for bias); times in seconds.

NaN handling: a sample with NaN in any used component is ignored by the
statistics (eclipse yaw, missing truth), never propagated into a mean.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import special

F64 = NDArray[np.float64]

__all__ = [
    "chi2_bounds",
    "correlation_time",
    "nees",
    "rms",
    "steady_state_window",
    "transient_time",
    "within_fraction",
]


def chi2_bounds(dof: int, n: int = 1, p: float = 0.95) -> tuple[float, float]:
    """Two-sided ``p`` bounds for the mean of ``n`` independent chi-square(``dof``) samples.

    The sum of n NEES (or NIS) samples of a consistent filter is chi-square
    with ``n * dof`` degrees of freedom, so the mean lies in
    ``chi2.ppf([(1-p)/2, (1+p)/2], n*dof) / n`` with probability ``p``
    (Bar-Shalom, Li & Kirubarajan, sec. 5.4). Its expectation is ``dof``.
    """
    if dof < 1 or n < 1:
        raise ValueError(f"chi2_bounds: dof and n must be >= 1, got dof={dof}, n={n}")
    if not 0.0 < p < 1.0:
        raise ValueError(f"chi2_bounds: p must be in (0, 1), got {p}")
    k = dof * n
    lo, hi = special.chdtri(k, [(1.0 + p) / 2.0, (1.0 - p) / 2.0])
    return float(lo) / n, float(hi) / n


def nees(err: ArrayLike, cov: ArrayLike) -> F64:
    """Normalized estimation error squared ``e_k^T P_k^-1 e_k`` per sample.

    err (N, d), cov (N, d, d) in consistent units; returns (N,). Rows with a
    NaN in ``err`` or ``cov`` give NaN. Solved with a Cholesky-free
    ``np.linalg.solve`` (P is small and well conditioned here).
    """
    e = np.asarray(err, dtype=np.float64)
    p = np.asarray(cov, dtype=np.float64)
    if e.ndim != 2 or p.shape != (e.shape[0], e.shape[1], e.shape[1]):
        raise ValueError(f"nees: err must be (N, d) and cov (N, d, d); got {e.shape} and {p.shape}")
    out = np.full(e.shape[0], np.nan)
    good = np.isfinite(e).all(axis=1) & np.isfinite(p).all(axis=(1, 2))
    if good.any():
        x = np.linalg.solve(p[good], e[good][..., None])[..., 0]
        out[good] = np.einsum("ij,ij->i", e[good], x)
    return out


def within_fraction(err: ArrayLike, sigma: ArrayLike, k_sigma: float = 1.0) -> F64:
    """Fraction of samples with ``|err| <= k_sigma * sigma``, per column.

    err, sigma (N, k) (sigma may broadcast); returns (k,). NaN samples are
    skipped; a column with no finite sample gives NaN. A consistent Gaussian
    error gives 0.683 for k_sigma = 1 and 0.997 for 3.
    """
    e = np.asarray(err, dtype=np.float64)
    s = np.broadcast_to(np.asarray(sigma, dtype=np.float64), e.shape)
    if e.ndim == 1:
        e, s = e[:, None], s[:, None]
    ok = np.isfinite(e) & np.isfinite(s)
    inside = (np.abs(e) <= k_sigma * s) & ok
    n = ok.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, inside.sum(axis=0) / np.maximum(n, 1), np.nan)


def rms(x: ArrayLike, axis: int | None = 0) -> F64 | float:
    """Root mean square along ``axis``, ignoring NaN (NaN if nothing finite)."""
    a = np.asarray(x, dtype=np.float64)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN slice -> NaN, as documented
        r = np.sqrt(np.nanmean(a * a, axis=axis))
    return float(r) if np.ndim(r) == 0 else r


# --- windows found from the data ------------------------------------------------------------


def _moving_mean(x: F64, w: int) -> F64:
    """Centred moving mean of (N, k) over ``w`` samples, NaN-aware; edges use what exists."""
    ok = np.isfinite(x)
    xs = np.where(ok, x, 0.0)
    c = np.concatenate([np.zeros((1, x.shape[1])), np.cumsum(xs, axis=0)])
    cn = np.concatenate([np.zeros((1, x.shape[1])), np.cumsum(ok, axis=0)])
    n = x.shape[0]
    i = np.arange(n)
    lo = np.clip(i - w // 2, 0, n)
    hi = np.clip(i - w // 2 + w, 0, n)
    s = c[hi] - c[lo]
    cnt = cn[hi] - cn[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(cnt > 0, s / np.maximum(cnt, 1), np.nan)


def _dt(t: F64) -> float:
    d = np.diff(t)
    if d.size == 0 or not np.all(d > 0):
        raise ValueError("times must be strictly ascending with at least two samples")
    return float(np.median(d))


def correlation_time(t_s: ArrayLike, z: ArrayLike) -> float:
    """Correlation time (s) of a stationary series: first lag where its autocorrelation < 1/e.

    t_s (N,) uniformly sampled, z (N,) (NaN dropped by zero-filling after
    de-meaning). Falls back to the record length when the autocorrelation never
    drops below 1/e. Used to size smoothing windows to the filter's own error
    dynamics (the SSKF's attitude error decorrelates over about T_up / (1 - zeta^-2)).
    """
    t = np.asarray(t_s, dtype=np.float64)
    x = np.asarray(z, dtype=np.float64)
    dt = _dt(t)
    x = np.where(np.isfinite(x), x - np.nanmean(x), 0.0)
    n = x.size
    nfft = 1 << (2 * n - 1).bit_length()
    f = np.fft.rfft(x, nfft)
    ac = np.fft.irfft(f * np.conj(f), nfft)[:n]
    if ac[0] <= 0:
        return dt
    ac = ac / ac[0]
    below = np.flatnonzero(ac < math.exp(-1.0))
    return float(below[0] * dt) if below.size else float(n * dt)


def steady_state_window(
    t_s: ArrayLike,
    err: ArrayLike,
    sigma: ArrayLike,
    *,
    min_tail_s: float = 600.0,
    window_s: float | None = None,
    sigma_tol: float = 0.25,
    z2_max: float | None = None,
) -> tuple[float, float] | None:
    """The steady-state part ``(t0, t_end)`` of a run, found from the data; None if there is none.

    t_s (N,) s ascending; err, sigma (N, k) same unit (e.g. attitude error per
    axis and the filter's reported 1 sigma). The rule, per axis, then the
    latest over axes:

    1. *Sigma converged*: the earliest time after which the reported sigma
       stays within ``sigma_tol`` (relative) of its median over the last
       quarter of the run. A steady-state filter's analytic sigma converges at
       once; an EKF's after its covariance transient; a dropout (eclipse yaw)
       pushes t0 past the recovery.
    2. *Error consistent*: the normalized error z = err / sigma, squared and
       smoothed by a centred moving mean over ``window_s`` (default: twice the
       correlation time of z over the last third of the run, at least 20
       samples), stays below ``z2_max`` from t0 on. ``z2_max`` defaults to
       the upper 99.9 % bound of the mean of ``n_eff`` chi-square(1) samples,
       ``n_eff = window / correlation time`` (>= 1): a consistent filter
       exceeds it rarely, a decaying transient (z of hundreds) for as long as
       it lasts.

    Returns None when ``t_end - t0 < min_tail_s`` (never steady, or too short).
    """
    t = np.asarray(t_s, dtype=np.float64)
    e = np.asarray(err, dtype=np.float64)
    if e.ndim == 1:
        e = e[:, None]
    s = np.broadcast_to(np.asarray(sigma, dtype=np.float64).reshape(e.shape[0], -1), e.shape)
    if t.shape != (e.shape[0],):
        raise ValueError(f"steady_state_window: t_s {t.shape} does not match err {e.shape}")
    n = t.size
    if n < 4:
        return None
    dt = _dt(t)
    t_end = float(t[-1])
    with np.errstate(invalid="ignore", divide="ignore"):
        z = e / s
    tail3 = slice(2 * n // 3, n)
    tau = max(
        (
            correlation_time(t[tail3], z[tail3, j])
            for j in range(e.shape[1])
            if np.isfinite(z[tail3, j]).sum() > 3
        ),
        default=dt,
    )
    w_s = window_s if window_s is not None else 2.0 * tau
    w = max(20, int(round(w_s / dt)))
    if z2_max is None:
        # a window of W s holds about W / (2 tau) independent samples of z^2 (z^2 of a
        # Gauss-Markov z decorrelates over tau / 2; halving again keeps it conservative),
        # and the run has about T / W windows: a consistent run stays below with 99 %
        n_eff = max(1, int(w * dt / (2.0 * max(tau, dt))))
        n_win = max(1.0, (t_end - float(t[0])) / (w * dt))
        z2_max = float(special.chdtri(n_eff, 0.01 / n_win)) / n_eff
    z2 = _moving_mean(z * z, w)

    t0 = float(t[0])
    q = slice(3 * n // 4, n)
    for j in range(e.shape[1]):
        sj = s[:, j]
        ref = np.nanmedian(sj[q]) if np.isfinite(sj[q]).any() else np.nan
        if not np.isfinite(ref) or ref <= 0:
            return None
        bad_sigma = ~(np.abs(sj - ref) <= sigma_tol * ref)  # NaN counts as not converged
        bad_err = ~(z2[:, j] <= z2_max)
        # trailing NaN error samples (e.g. truth ends early) must not veto the window
        finite = np.isfinite(z[:, j])
        if not finite.any():
            continue
        last = np.flatnonzero(finite)[-1]
        bad = bad_sigma | bad_err
        bad[last + 1 :] = False
        idx = np.flatnonzero(bad)
        if idx.size:
            if idx[-1] + 1 >= n:
                return None
            t0 = max(t0, float(t[idx[-1] + 1]))
    if t_end - t0 < min_tail_s:
        return None
    return t0, t_end


def transient_time(
    t_s: ArrayLike,
    err: ArrayLike,
    sigma: ArrayLike,
    *,
    hold_s: float = 120.0,
    k_sigma: float = 1.0,
) -> float | None:
    """Time (s, from ``t_s[0]``) for the error to enter its ``k_sigma`` band and stay there.

    t_s (N,), err (N,), sigma (N,) same unit. "Smoothed |err| in the band" is
    taken over a forward window: the transient ends at the earliest ``t`` for
    which the RMS of ``err`` over ``[t, t + hold_s]`` is at most ``k_sigma``
    times the RMS of ``sigma`` over the same window, i.e. the error has come
    down to its 1-sigma level and holds there for ``hold_s`` (an isolated dip
    through zero during a transient does not count). Used for the paper's
    "the recursive filter converges about 200 s sooner" (Fig. 12). None if the
    band is never reached with ``hold_s`` of data left.
    """
    t = np.asarray(t_s, dtype=np.float64)
    e = np.asarray(err, dtype=np.float64).ravel()
    s = np.broadcast_to(np.asarray(sigma, dtype=np.float64).ravel(), e.shape)
    if t.shape != e.shape:
        raise ValueError(f"transient_time: t_s {t.shape} does not match err {e.shape}")
    n = t.size
    if n < 2:
        return None
    ok = np.isfinite(e) & np.isfinite(s)
    ce = np.concatenate([[0.0], np.cumsum(np.where(ok, e * e, 0.0))])
    cs = np.concatenate([[0.0], np.cumsum(np.where(ok, s * s, 0.0))])
    cn = np.concatenate([[0], np.cumsum(ok)])
    i = np.arange(n)
    j = np.searchsorted(t, t + hold_s, side="right")  # window [t_i, t_i + hold_s]
    full = t[np.minimum(j, n) - 1] >= t + hold_s - 0.5 * _dt(t)
    cnt = cn[j] - cn[i]
    with np.errstate(invalid="ignore", divide="ignore"):
        inside = (ce[j] - ce[i]) <= (k_sigma**2) * (cs[j] - cs[i])
    cand = np.flatnonzero(inside & full & (cnt > 0))
    if cand.size == 0:
        return None
    return float(t[cand[0]] - t[0])
