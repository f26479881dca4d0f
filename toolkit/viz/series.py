"""Derived series the views draw beside the raw ones: moving-window consistency statistics
with their chi-square bounds, eclipse intervals, the attitude error magnified for the 3D view.

Pure numpy/scipy over the arrays of :mod:`toolkit.viz.products`; no rerun.

Moving-window means (Bar-Shalom, Li & Kirubarajan, sec. 5.4). For ``n`` independent
chi-square samples with ``d_k`` degrees of freedom the sum is chi-square with
``sum d_k`` dof, so a consistent filter's window mean lies within
``chi2.ppf([0.025, 0.975], sum d_k) / n`` 95 % of the time. Innovations of a
consistent filter are white, so NIS samples are independent. Consecutive NEES
samples are not (the estimation error has a correlation time tau): a window of
``W`` seconds holds about ``n_eff = W / (2 tau)`` independent samples (the rule of
:func:`toolkit.analysis.consistency.steady_state_window`), and the bounds use
``n_eff``, which the views state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import special

from toolkit import DEG
from toolkit import rotations as rot
from toolkit.analysis.consistency import correlation_time

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

#: NIS window: this many corrections (at most a tenth of the run's, at least MIN_WINDOW)
NIS_WINDOW_SAMPLES: int = 100
MIN_WINDOW: int = 10
#: NEES window: this many correlation times of the NEES
NEES_WINDOW_TAUS: float = 10.0


@dataclass(frozen=True, slots=True)
class WindowedMean:
    """A centred moving mean over ``window`` samples and its two-sided bounds per sample.

    t_ns (K,) times of the finite input samples; mean, lo, hi (K,); window (samples),
    window_s (its typical length in s), n_eff_per_sample (1 for independent samples).
    """

    t_ns: I64
    mean: F64
    lo: F64
    hi: F64
    window: int
    window_s: float
    n_eff_per_sample: float

    def fraction_inside(self) -> float:
        """Fraction of window positions whose mean is inside its bounds (NaN if none)."""
        ok = np.isfinite(self.mean)
        if not ok.any():
            return float("nan")
        m = self.mean[ok]
        return float(np.mean((m >= self.lo[ok]) & (m <= self.hi[ok])))


def _centred_sums(x: F64, w: int) -> tuple[F64, F64]:
    """Sums and counts over the centred windows [i - w//2, i - w//2 + w) (clipped at the ends)."""
    n = len(x)
    c = np.concatenate([[0.0], np.cumsum(x)])
    i = np.arange(n)
    lo = np.clip(i - w // 2, 0, n)
    hi = np.clip(i - w // 2 + w, 0, n)
    return c[hi] - c[lo], (hi - lo).astype(np.float64)


def windowed_chi2_mean(
    t_ns: np.ndarray,
    x: np.ndarray,
    dof: np.ndarray | float,
    window: int,
    *,
    n_eff_per_sample: float = 1.0,
    p: float = 0.95,
) -> WindowedMean:
    """Moving mean of chi-square samples ``x`` (dof per sample) with its ``p`` bounds.

    Only finite samples count; the window is ``window`` of them, centred (shorter at the
    ends, where the bounds widen accordingly). With ``n_eff_per_sample`` < 1 the bounds
    are those of the mean of ``n_eff = n * n_eff_per_sample`` independent samples of the
    window's mean dof (correlated samples, module doc).
    """
    t = np.asarray(t_ns, np.int64)
    v = np.asarray(x, np.float64)
    d = np.broadcast_to(np.asarray(dof, np.float64), v.shape)
    ok = np.isfinite(v) & np.isfinite(d) & (d > 0)
    t, v, d = t[ok], v[ok], d[ok]
    if len(v) == 0:
        z = np.zeros(0)
        return WindowedMean(t, z, z, z, window, float("nan"), n_eff_per_sample)
    w = max(1, min(int(window), len(v)))
    s, n = _centred_sums(v, w)
    sd, _ = _centred_sums(d, w)
    mean = s / n
    n_eff = np.maximum(n * n_eff_per_sample, 1.0)
    k = sd / n * n_eff  # the window's dof, scaled to the independent samples it holds
    q = (1.0 - p) / 2.0
    # chdtri(k, y): the x with P(chi2_k > x) = y (scipy.special: no scipy.stats import cost)
    # the window's dof takes few distinct values (constant away from the ends and the
    # eclipses): the quantiles once per value
    ku, inv = np.unique(k, return_inverse=True)
    lo = special.chdtri(ku, 1.0 - q)[inv] / n_eff
    hi = special.chdtri(ku, q)[inv] / n_eff
    dt = float(np.median(np.diff(t))) / 1e9 if len(t) > 1 else 0.0
    return WindowedMean(t, mean, lo, hi, w, w * dt, n_eff_per_sample)


def nis_window(n_samples: int) -> int:
    """The NIS window (samples): NIS_WINDOW_SAMPLES, at most a tenth of the run, at least MIN_WINDOW."""
    return int(max(MIN_WINDOW, min(NIS_WINDOW_SAMPLES, n_samples // 10)))


def nees_correlation_time_s(t_ns: np.ndarray, nees: np.ndarray, mask: np.ndarray | None) -> float:
    """Correlation time (s) of a NEES series over ``mask`` (the statistics window)."""
    t = np.asarray(t_ns, np.int64)
    v = np.asarray(nees, np.float64)
    keep = np.isfinite(v) if mask is None else (np.isfinite(v) & mask)
    if keep.sum() < 8:
        return float("nan")
    ts = t[keep] / 1e9
    d = np.diff(ts)
    if not np.all(d > 0):
        return float("nan")
    return correlation_time(ts, v[keep])


def nees_window(t_ns: np.ndarray, tau_s: float) -> tuple[int, float]:
    """(window in samples, independent samples per sample) for a NEES series with
    correlation time ``tau_s``: NEES_WINDOW_TAUS correlation times, n_eff = W / (2 tau)."""
    t = np.asarray(t_ns, np.int64)
    if len(t) < 2 or not np.isfinite(tau_s) or tau_s <= 0:
        return nis_window(len(t)), 1.0
    dt = float(np.median(np.diff(t))) / 1e9
    w = int(max(MIN_WINDOW, min(len(t), round(NEES_WINDOW_TAUS * tau_s / dt))))
    return w, float(min(1.0, dt / (2.0 * tau_s)))


def fraction_within(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """Fraction of finite samples of ``x`` with lo <= x <= hi (NaN if none)."""
    v, a, b = (np.asarray(z, np.float64) for z in (x, lo, hi))
    ok = np.isfinite(v) & np.isfinite(a) & np.isfinite(b)
    return float(np.mean((v[ok] >= a[ok]) & (v[ok] <= b[ok]))) if ok.any() else float("nan")


def intervals_ns(t_ns: np.ndarray, flag: np.ndarray) -> list[tuple[int, int]]:
    """[start, end] times of each run of True in ``flag``: from its first sample to the first
    sample after it (or its last sample at the end of the data)."""
    t = np.asarray(t_ns, np.int64)
    f = np.asarray(flag, bool)
    if len(t) == 0:
        return []
    d = np.diff(np.concatenate([[0], f.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    return [(int(t[a]), int(t[min(b, len(t) - 1)])) for a, b in zip(starts, stops, strict=True)]


def magnified_q_BL(q_true_BL: np.ndarray, err_att_rad: np.ndarray, factor: float) -> F64:
    """Estimated attitude with its error magnified: ``C = exp(-[k e x]) C_true`` (scalar-last).

    ``err_att_rad`` is the body-frame error ``e`` of ``C_est = exp(-[e x]) C_true``
    (:func:`toolkit.rotations.attitude_error_B`), so ``factor`` 1 gives the estimate itself.
    """
    c_true = rot.quat_to_dcm(np.asarray(q_true_BL, np.float64))
    e = np.nan_to_num(np.asarray(err_att_rad, np.float64)) * factor
    return rot.dcm_to_quat(rot.rotation_vector_to_dcm(e) @ c_true)


#: the 3D view magnifies the attitude error at most this much (a 0.01 deg error -> 10 deg)
MAX_MAGNIFY: float = 1000.0
#: ... so that the typical error shows as about this angle (deg)
MAGNIFIED_DEG: float = 10.0


def magnification(products) -> float:  # noqa: ANN001 - ReplayProducts
    """The power of ten (1 to MAX_MAGNIFY) nearest to showing the filters' median error
    angle over the statistics window as MAGNIFIED_DEG: x1000 for a 0.012 deg steady state,
    x100 for a 0.3 deg bench error (x1000 would turn it by most of a circle)."""
    win = products.statistics_window_s()
    med = []
    for f in products.filters:
        if f.err_angle_rad is None or len(f.t_ns) == 0:
            continue
        t = f.t_ns / 1e9
        m = np.ones(len(t), bool) if win is None else (t >= win[0]) & (t <= win[1])
        e = f.err_angle_rad[m]
        e = e[np.isfinite(e)]
        if e.size:
            med.append(float(np.median(e)) / DEG)
    if not med or max(med) <= 0:
        return MAX_MAGNIFY
    k = np.round(np.log10(MAGNIFIED_DEG / max(med)))
    return float(np.clip(10.0**k, 1.0, MAX_MAGNIFY))


def euler_to_q_BL(euler_BL_rad: np.ndarray) -> F64:
    """3-2-1 Euler angles of B rel. L (N, 3) rad -> q_BL (N, 4) scalar-last (NaN rows -> identity)."""
    e = np.nan_to_num(np.asarray(euler_BL_rad, np.float64))
    return rot.dcm_to_quat(rot.euler321_to_dcm(e))


def unwrapped_deg(angles_rad: np.ndarray) -> F64:
    """Euler angles (N, 3) rad -> deg, each column unwrapped across the +-180 deg cut.

    A body turning through the cut (bench data, large attitudes) would otherwise
    draw full-height vertical lines; small angles are unchanged. NaN rows stay
    NaN and do not break the unwrapping of the rows around them.
    """
    a = np.array(angles_rad, dtype=np.float64, copy=True)
    for j in range(a.shape[1]):
        ok = np.isfinite(a[:, j])
        if ok.sum() > 1:
            a[ok, j] = np.unwrap(a[ok, j])
    return a / DEG


def calibration_display(state: str) -> tuple[str, str, float, str]:
    """(entity name, unit, factor, title) of a calibration state: scale factors in ppm,
    misalignments in mrad; e.g. ``misalignment_xy_rad`` -> ("misalignment_xy", "mrad",
    1e3, "Misalignment xy")."""
    name = state.removesuffix("_rad")
    kind, _, ax = name.rpartition("_")
    unit, factor = ("ppm", 1e6) if name.startswith("scale") else ("mrad", 1e3)
    return name, unit, factor, f"{kind.replace('_', ' ').capitalize()} {ax}"


def robust_abs(values: np.ndarray, q: float = 0.999) -> float:
    """The ``q`` quantile of |finite values| (0 when there is none)."""
    a = np.abs(np.asarray(values, np.float64))
    a = a[np.isfinite(a)]
    return float(np.quantile(a, q)) if a.size else 0.0


# ----------------------------------------------------------------------------- per replay


@dataclass(frozen=True, slots=True)
class FilterDerived:
    """One filter's derived series (see :func:`derive`)."""

    nees: WindowedMean | None
    nis: WindowedMean | None
    #: per axis: moving mean of (innovation / predicted sigma)^2 (1 dof per sample)
    innov: tuple[WindowedMean | None, ...]
    #: fraction of the NIS samples in the statistics window inside their per-sample bounds
    nis_inside: float
    #: moving mean over the NEES window of the per-axis (e_b / sigma_b)^2 (expected 1)
    bias_nees: WindowedMean | None
    #: its mean over the statistics window
    bias_nees_mean: float


@dataclass(frozen=True, slots=True)
class Derived:
    """The derived series of a replay: per filter, and the shared window parameters."""

    filters: dict[str, FilterDerived]
    nees_tau_s: float
    nees_window_s: float
    nees_n_eff: float
    nis_window: int


def _in_window(t_ns: np.ndarray, window_s: tuple[float, float] | None) -> np.ndarray:
    t = np.asarray(t_ns, np.float64) / 1e9
    if window_s is None:
        return np.ones(len(t), bool)
    return (t >= window_s[0]) & (t <= window_s[1])


def derive(products) -> Derived:  # noqa: ANN001 - ReplayProducts (no import cycle with products)
    """Moving-window consistency series of every filter of ``products`` (module doc).

    One NEES window for all filters: NEES_WINDOW_TAUS times the longest NEES correlation
    time over the statistics window (the most conservative n_eff); one NIS window of
    :func:`nis_window` corrections.
    """
    win = products.statistics_window_s()
    taus = []
    for f in products.filters:
        if f.nees is not None and len(f.nees) > 8:
            taus.append(nees_correlation_time_s(f.nees_t_ns, f.nees, _in_window(f.nees_t_ns, win)))
    taus = [x for x in taus if np.isfinite(x)]
    tau = max(taus) if taus else float("nan")
    out: dict[str, FilterDerived] = {}
    nees_w_s, n_eff, nis_w = float("nan"), float("nan"), MIN_WINDOW
    for f in products.filters:
        nees = None
        if f.nees is not None and len(f.nees):
            w, per = nees_window(f.nees_t_ns, tau)
            nees = windowed_chi2_mean(f.nees_t_ns, f.nees, f.nees_dof, w, n_eff_per_sample=per)
            nees_w_s, n_eff = nees.window_s, w * per
        used = np.isfinite(f.nis) & (np.asarray(f.nis_dof) > 0)
        nis_w = nis_window(int(used.sum()))
        nis = windowed_chi2_mean(f.nis_t_ns, np.where(used, f.nis, np.nan), f.nis_dof, nis_w)
        innov = []
        for j in range(3):
            with np.errstate(invalid="ignore", divide="ignore"):
                z2 = (f.innovation_rad[:, j] / f.innovation_sigma_rad[:, j]) ** 2
            ok = np.isfinite(z2)
            innov.append(
                windowed_chi2_mean(f.nis_t_ns, z2, 1.0, nis_window(int(ok.sum())))
                if ok.sum() >= MIN_WINDOW
                else None
            )
        inside = float("nan")
        if used.any() and f.nis_bounds:
            d = np.asarray(f.nis_dof)
            lo = np.array([f.nis_bounds.get(int(k), (np.nan, np.nan))[0] for k in d])
            hi = np.array([f.nis_bounds.get(int(k), (np.nan, np.nan))[1] for k in d])
            m = used & _in_window(f.nis_t_ns, win)
            inside = fraction_within(f.nis[m], lo[m], hi[m])
        bias_nees, bias_mean = None, float("nan")
        if f.err_bias_rad_s is not None and len(f.t_ns) > MIN_WINDOW:
            with np.errstate(invalid="ignore", divide="ignore"):
                z2 = np.mean((f.err_bias_rad_s / f.sigma_bias_rad_s) ** 2, axis=1)
            w = nees_window(f.t_ns, tau)[0] if np.isfinite(tau) else nis_window(len(f.t_ns))
            bias_nees = windowed_chi2_mean(f.t_ns, z2, 1.0, w)
            m = _in_window(f.t_ns, win) & np.isfinite(z2)
            bias_mean = float(np.mean(z2[m])) if m.any() else float("nan")
        out[f.name] = FilterDerived(nees, nis, tuple(innov), inside, bias_nees, bias_mean)
    return Derived(out, tau, nees_w_s, n_eff, nis_w)


__all__ = [
    "Derived",
    "FilterDerived",
    "WindowedMean",
    "calibration_display",
    "derive",
    "euler_to_q_BL",
    "fraction_within",
    "intervals_ns",
    "magnification",
    "magnified_q_BL",
    "nees_correlation_time_s",
    "nees_window",
    "nis_window",
    "robust_abs",
    "unwrapped_deg",
    "windowed_chi2_mean",
]
