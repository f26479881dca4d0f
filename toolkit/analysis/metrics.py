"""Per-filter summary metrics and the scenario measurements of issue 5.

:func:`summary_metrics` gives the numbers ``toolkit replay --summary-json``
reports per filter (keys ``rms_error_deg``, ``sigma_deg``, ``within_1sigma``,
``within_3sigma`` each ``{"roll", "pitch", "yaw"}``, ``nees_mean``,
``nis_mean``, ``rejected_measurements``), over a steady-state window found
from the data (:func:`toolkit.analysis.consistency.steady_state_window`)
unless one is given. The remaining functions are the measurements behind
the README's paper-vs-toolkit table: eclipse intervals and recovery, the control torque's
high-frequency content, transient times.

Inputs are arrays in SI (rad, rad/s, s); outputs in the unit their key names.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from toolkit import AXES, DEG
from toolkit.analysis.consistency import nees as _nees
from toolkit.analysis.consistency import (
    rms,
    steady_state_window,
    transient_time,
    within_fraction,
)
from toolkit.analysis.health import NisStats
from toolkit.analysis.summary import Axes3, FilterStats

F64 = NDArray[np.float64]

__all__ = [
    "AXES",
    "eclipse_intervals",
    "filter_summary",
    "first_difference_rms",
    "max_normalized_error",
    "recovery_time",
    "summary_metrics",
    "transient_times",
]


def _axes(v: ArrayLike) -> Axes3:
    return Axes3.of(np.asarray(v, dtype=np.float64).ravel()[:3])


def filter_summary(
    *,
    err_att_rad: ArrayLike | None,
    sigma_att_rad: ArrayLike,
    nees: ArrayLike | None = None,
    nees_dof: int | None = None,
    nis: ArrayLike | None = None,
    nis_dof: ArrayLike | None = None,
    rejected: ArrayLike | int | None = None,
    nis_stats: NisStats | None = None,
) -> FilterStats:
    """One filter's statistics from samples already restricted to the window.

    err_att_rad (n, 3) attitude error roll/pitch/yaw (rad) or None when there is
    no truth; sigma_att_rad (n, 3) the reported 1 sigma at the same samples;
    ``nees`` (k,) NEES samples computed by the caller (dimension ``nees_dof``);
    when None and errors exist, the attitude NEES with diag(sigma^2) is used
    (``nees_dof`` 3). ``nis`` (m,), ``nis_dof`` (m,) per attitude sample (NaN
    where no correction), or their aggregate ``nis_stats``; ``rejected`` (M, 3) the gate's
    rejections (counted over whatever the caller passes, normally the whole run) or their
    count.

    Per axis (NaN without truth): ``rms_error_deg``, ``sigma_deg`` (RMS of the reported
    sigma), ``within_1sigma``, ``within_3sigma`` (fractions); ``nees_mean`` against
    ``nees_dof``, ``nis_mean`` (mean NIS over corrections), ``nis_dof_mean`` (its
    expectation), ``rejected_measurements`` (axis-measurements), ``samples``.
    """
    s = np.asarray(sigma_att_rad, dtype=np.float64).reshape(-1, 3)
    nan3 = Axes3(math.nan, math.nan, math.nan)
    rms_err = within1 = within3 = nan3
    sigma = _axes(np.asarray(rms(s, axis=0)) / DEG) if len(s) else nan3
    nees_mean = nis_mean = nis_dof_mean = math.nan
    rejected_n = 0
    if err_att_rad is not None and len(s):
        e = np.asarray(err_att_rad, dtype=np.float64).reshape(-1, 3)
        rms_err = _axes(np.asarray(rms(e, axis=0)) / DEG)
        within1 = _axes(within_fraction(e, s, 1.0))
        within3 = _axes(within_fraction(e, s, 3.0))
        if nees is None:
            nees = _nees(e, np.einsum("ni,ij->nij", s * s, np.eye(3)))
            nees_dof = 3
    if nees is not None:
        v = np.asarray(nees, dtype=np.float64)
        v = v[np.isfinite(v)]
        if v.size:
            nees_mean = float(v.mean())
    if nis_stats is not None:
        nis_mean, nis_dof_mean = nis_stats.mean, nis_stats.dof_mean
    elif nis is not None:
        v = np.asarray(nis, dtype=np.float64)
        ok = np.isfinite(v)
        if ok.any():
            nis_mean = float(v[ok].mean())
            if nis_dof is not None:
                nis_dof_mean = float(np.asarray(nis_dof, dtype=np.float64)[ok].mean())
    if isinstance(rejected, (int, np.integer)):
        rejected_n = int(rejected)
    elif rejected is not None:
        rejected_n = int(np.count_nonzero(np.asarray(rejected, dtype=bool)))
    return FilterStats(
        rms_error_deg=rms_err,
        sigma_deg=sigma,
        within_1sigma=within1,
        within_3sigma=within3,
        nees_mean=nees_mean,
        nees_dof=nees_dof,
        nis_mean=nis_mean,
        nis_dof_mean=nis_dof_mean,
        rejected_measurements=rejected_n,
        samples=len(s),
    )


def summary_metrics(
    t_s: ArrayLike,
    err_rad: ArrayLike,
    sigma_rad: ArrayLike,
    *,
    window: tuple[float, float] | None = None,
    cov_att_rad2: ArrayLike | None = None,
    meas_t_s: ArrayLike | None = None,
    nis: ArrayLike | None = None,
    nis_dof: ArrayLike | None = None,
    rejected: ArrayLike | None = None,
    min_tail_s: float = 600.0,
) -> dict[str, Any]:
    """:func:`filter_summary` over a window found from the data (or given).

    t_s (N,) s; err_rad (N, 3) attitude error (estimate vs truth, roll/pitch/yaw)
    at those times; sigma_rad (N, 3) the filter's reported 1 sigma there.
    ``cov_att_rad2`` (N, 3, 3) optional full attitude covariance for the NEES
    (else diag(sigma^2)). ``meas_t_s`` (M,), ``nis`` (M,), ``nis_dof`` (M,),
    ``rejected`` (M, 3): per attitude-sample outputs of the filter.

    ``window`` (t0, t1) s; default :func:`steady_state_window` of the data; if
    none is found the whole run is used and ``steady_state`` is False. Adds
    ``window_s`` and ``steady_state`` to the keys of :func:`filter_summary`.
    """
    t = np.asarray(t_s, dtype=np.float64)
    e = np.asarray(err_rad, dtype=np.float64).reshape(t.size, 3)
    s = np.asarray(sigma_rad, dtype=np.float64).reshape(t.size, 3)
    steady = True
    if window is None:
        window = steady_state_window(t, e, s, min_tail_s=min_tail_s)
        if window is None:
            steady = False
            window = (float(t[0]), float(t[-1])) if t.size else (0.0, 0.0)
    t0, t1 = window
    m = (t >= t0) & (t <= t1)
    ne = None
    if cov_att_rad2 is not None:
        ne = _nees(e[m], np.asarray(cov_att_rad2, dtype=np.float64)[m])
    mm = None
    if meas_t_s is not None:
        tm = np.asarray(meas_t_s, dtype=np.float64)
        mm = (tm >= t0) & (tm <= t1)
    stats = filter_summary(
        err_att_rad=e[m],
        sigma_att_rad=s[m],
        nees=ne,
        nees_dof=3 if ne is not None else None,
        nis=None if nis is None or mm is None else np.asarray(nis, dtype=np.float64)[mm],
        nis_dof=None if nis_dof is None or mm is None else np.asarray(nis_dof)[mm],
        rejected=rejected,
    )
    out = stats.to_dict()
    out["window_s"] = [float(t0), float(t1)]
    out["steady_state"] = steady
    return out


def transient_times(
    t_s: ArrayLike,
    err_rad: ArrayLike,
    sigma_rad: ArrayLike,
    *,
    hold_s: float = 120.0,
    k_sigma: float = 1.0,
) -> dict[str, float | None]:
    """:func:`transient_time` per axis of (N, 3) errors and sigmas: ``{"roll": s, ...}``."""
    e = np.asarray(err_rad, dtype=np.float64)
    s = np.asarray(sigma_rad, dtype=np.float64)
    return {
        ax: transient_time(t_s, e[:, i], s[:, i], hold_s=hold_s, k_sigma=k_sigma)
        for i, ax in enumerate(AXES)
    }


def eclipse_intervals(t_s: ArrayLike, flag: ArrayLike) -> list[tuple[float, float]]:
    """Intervals ``[(t_enter, t_exit), ...]`` (s) where a sampled boolean flag is true.

    t_s (N,), flag (N,) (truth ``in_eclipse``). ``t_enter`` is the first true
    sample, ``t_exit`` the first false sample after it (or the last time if the
    run ends in eclipse).
    """
    t = np.asarray(t_s, dtype=np.float64)
    f = np.asarray(flag).astype(bool)
    if f.size == 0:
        return []
    d = np.diff(np.concatenate([[False], f, [False]]).astype(np.int8))
    starts = np.flatnonzero(d == 1)
    stops = np.flatnonzero(d == -1)
    return [(float(t[a]), float(t[min(b, t.size - 1)])) for a, b in zip(starts, stops, strict=True)]


def recovery_time(
    t_s: ArrayLike,
    err: ArrayLike,
    sigma: ArrayLike,
    t_return_s: float,
    *,
    hold_s: float = 120.0,
    k_sigma: float = 1.0,
) -> float | None:
    """Seconds after ``t_return_s`` (e.g. the sun's return) until the error is back in its band.

    :func:`transient_time` applied to the samples at or after ``t_return_s``;
    ``sigma`` is the reference band (for a fair recovery figure pass the
    steady-state sigma, not the still-inflated one). None if it never recovers.
    """
    t = np.asarray(t_s, dtype=np.float64)
    m = t >= t_return_s
    if m.sum() < 2:
        return None
    e = np.asarray(err, dtype=np.float64).ravel()
    s = np.broadcast_to(np.asarray(sigma, dtype=np.float64).ravel(), e.shape)
    r = transient_time(t[m], e[m], s[m], hold_s=hold_s, k_sigma=k_sigma)
    return None if r is None else r + float(t[m][0] - t_return_s)


def max_normalized_error(err: ArrayLike, sigma: ArrayLike, mask: ArrayLike | None = None) -> float:
    """max |err| / sigma over the samples selected by ``mask`` (all if None); NaN if none."""
    e = np.asarray(err, dtype=np.float64).ravel()
    s = np.broadcast_to(np.asarray(sigma, dtype=np.float64).ravel(), e.shape)
    m = np.ones(e.shape, bool) if mask is None else np.asarray(mask, dtype=bool).ravel()
    with np.errstate(invalid="ignore", divide="ignore"):
        z = np.abs(e[m]) / s[m]
    z = z[np.isfinite(z)]
    return float(z.max()) if z.size else float("nan")


def first_difference_rms(x: ArrayLike, axis: int = 0) -> F64:
    """RMS of the first difference along ``axis``: the high-frequency content of a signal.

    x (N, k) sampled uniformly (e.g. the control torque at the control rate,
    N m); returns (k,) in the unit of x per sample. White noise of variance
    s^2 gives sqrt(2) s; a slowly varying signal gives about its slope times
    the sample period, so this separates the torque chatter the LPF removes
    (paper Figs. 10-11) from the attitude-following part.
    """
    a = np.asarray(x, dtype=np.float64)
    return np.asarray(rms(np.diff(a, axis=axis), axis=axis))
