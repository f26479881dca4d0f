"""Which rows of a series go into the ``.rrd``: min/max buckets, step change points, samples.

A plot is a few thousand pixels wide; a one-day replay has 86,400 rows per series at
1 Hz and a month 2.6 M. The writer keeps the file within a size budget (bytes) by
choosing one **time bucket** for the whole recording (:func:`choose_bucket`, from
:data:`BUCKET_LADDER_S`): every series sampled faster than the bucket keeps only the
minimum and the maximum of each bucket (:func:`minmax_indices`), so every peak of an
error and every tooth of a sigma sawtooth survives and the envelope of the plot is
exactly the envelope of the data; a series already as slow as the bucket is logged
whole. Dots (innovations, sensor errors, NIS per correction) are drawn one by one by
the viewer: they keep a regular 1-in-k subsample, at most 2 x :data:`DOT_BUCKETS` per
series and no more than one per line bucket (a subsample keeps the share of dots inside
a band, which min/max would not; the statistics use every sample).
Piecewise-constant states keep their change points (:func:`step_rows`), which is exact.
Attitude for the 3D view is smooth and is sampled (:func:`sample_rows`).

The size of a choice is estimated from row counts (an upper bound per series) with
per-row and per-value byte costs measured on rerun-sdk 0.41 files
(:data:`ROW_BYTES`, :data:`VALUE_BYTES`); the writer checks the real size afterwards
and moves one bucket up the ladder if the estimate was short.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

from toolkit import NS_PER_S

#: candidate buckets (s), finest first; None (every sample) is tried before them
BUCKET_LADDER_S: tuple[float, ...] = (
    0.001,
    0.002,
    0.005,
    0.01,
    0.02,
    0.05,
    0.1,
    0.2,
    0.5,
    1.0,
    2.0,
    5.0,
    10.0,
    15.0,
    30.0,
    60.0,
    120.0,
    300.0,
    600.0,
    900.0,
    1800.0,
    3600.0,
    7200.0,
    21600.0,
    86400.0,
)
#: an overview file keeps at most this many min/max buckets per line over the run: a plot
#: is at most a few thousand pixels wide, and the web viewer decodes every row it is sent
#: (the demo's first frame: 39 s at every sample, 30 s at 5 s buckets, under load); the
#: drill-down ``window`` writes every sample of its interval instead
MAX_LINE_BUCKETS: int = 10_000
#: dots: at most 2 x DOT_BUCKETS per series (a regular subsample)
DOT_BUCKETS: int = 1000
#: the 3D view's attitude is sampled at most this often (s): attitude is smooth
TRANSFORM_STEP_S: float = 1.0
#: the default size budget of a replay's .rrd (bytes); `toolkit replay --rrd-budget-mb`
DEFAULT_BUDGET_BYTES: int = 150_000_000
#: bytes on disk per logged row and per float value in a row, per series (its static style
#: and chunk headers) and per file (blueprint, texts): rerun-sdk 0.41, fitted to the demo's
#: .rrd written at every sample, 5 s and 30 s buckets (45.5, 21.7, 5.4 MB; the estimate
#: from these constants is within 6 % of each, and the writer checks the real size)
ROW_BYTES: float = 15.0
VALUE_BYTES: float = 5.5
SERIES_BYTES: float = 8_000.0
FIXED_BYTES: float = 400_000.0
#: the estimate is aimed below the budget by this factor (the real size is checked)
BUDGET_MARGIN: float = 0.9


# ----------------------------------------------------------------------------- row choice


@numba.njit(cache=True)
def _minmax_indices_1d(t_ns, y, bucket_ns):  # pragma: no cover - compiled; .py_func is tested
    """Indices of the min and max finite sample of ``y`` per time bucket, ascending.

    t_ns (N,) int64 ascending, y (N,) float64, bucket_ns > 0. A bucket holding
    only NaN keeps its first sample so that gaps stay gaps.
    """
    n = t_ns.shape[0]
    out = np.empty(2 * n, np.int64)
    k = 0
    if n == 0:
        return out[:0]
    t0 = t_ns[0]
    i = 0
    while i < n:
        b = (t_ns[i] - t0) // bucket_ns
        first = i
        imin = -1
        imax = -1
        while i < n and (t_ns[i] - t0) // bucket_ns == b:
            v = y[i]
            if v == v:  # not NaN
                if imin < 0 or v < y[imin]:
                    imin = i
                if imax < 0 or v > y[imax]:
                    imax = i
            i += 1
        if imin < 0:
            out[k] = first
            k += 1
        elif imin == imax:
            out[k] = imin
            k += 1
        elif imin < imax:
            out[k] = imin
            out[k + 1] = imax
            k += 2
        else:
            out[k] = imax
            out[k + 1] = imin
            k += 2
    return out[:k]


def minmax_indices(t_ns: np.ndarray, values: np.ndarray, bucket_ns: int) -> NDArray[np.int64]:
    """Rows to keep so that each bucket's min and max of every column survive.

    t_ns (N,) int64 ascending; values (N,) or (N, k) float; returns sorted unique
    int64 row indices (the union over columns).
    """
    t_ns = np.ascontiguousarray(t_ns, np.int64)
    v = np.asarray(values, np.float64)
    if v.ndim == 1:
        return _minmax_indices_1d(t_ns, np.ascontiguousarray(v), int(bucket_ns))
    keep = np.zeros(len(t_ns), bool)  # union over columns; a mask is O(N), np.unique sorts
    for j in range(v.shape[1]):
        keep[_minmax_indices_1d(t_ns, np.ascontiguousarray(v[:, j]), int(bucket_ns))] = True
    return np.flatnonzero(keep)


def change_point_indices(state: np.ndarray) -> NDArray[np.int64]:
    """Rows where a piecewise-constant state changes, plus the first and last row (exact for steps)."""
    s = np.asarray(state)
    if len(s) == 0:
        return np.zeros(0, np.int64)
    change = np.flatnonzero(np.any((s[1:] != s[:-1]).reshape(len(s) - 1, -1), axis=1)) + 1
    return np.unique(np.concatenate([[0], change, [len(s) - 1]])).astype(np.int64)


def step_rows(state: np.ndarray) -> NDArray[np.int64]:
    """Change points plus the last row of every constant segment (sorted, unique).

    The change points alone are exact under step interpolation; the segment ends also
    pin each level at its own value at both ends, so no renderer that joins or averages
    neighbouring samples can draw a level that is not in the data.
    """
    cp = change_point_indices(state)
    return np.unique(np.concatenate([cp, cp[1:] - 1])).astype(np.int64)


def sample_rows(t_ns: np.ndarray, step_ns: int) -> NDArray[np.int64]:
    """The first row at or after each multiple of ``step_ns`` from the start, and the last row."""
    t = np.asarray(t_ns, np.int64)
    if len(t) == 0:
        return np.zeros(0, np.int64)
    grid = np.searchsorted(t, np.arange(int(t[0]), int(t[-1]) + 1, int(step_ns)))
    return np.unique(np.concatenate([grid[grid < len(t)], [len(t) - 1]])).astype(np.int64)


def median_dt_ns(t_ns: np.ndarray) -> float:
    """Median sample interval (ns); infinite for fewer than two samples."""
    t = np.asarray(t_ns, np.int64)
    return float(np.median(np.diff(t))) if len(t) > 1 else float("inf")


# ----------------------------------------------------------------------------- the choice


#: how a series is reduced: min/max per bucket, min/max per (at least) the dot bucket,
#: change points of a step, samples of a smooth attitude, or every row
MODES = ("minmax", "dots", "step", "sample", "full")


@dataclass(frozen=True, slots=True)
class Resolution:
    """The recording's time resolution: the bucket of lines, of dots and of the 3D view.

    ``bucket_ns`` None means every sample is logged. ``span_ns`` is the run's span.
    """

    bucket_ns: int | None
    span_ns: int

    def dots_stride(self, n: int, dt_ns: float) -> int:
        """Dots keep every k-th sample: at most 2 x DOT_BUCKETS dots over the run, and no
        more than one per line bucket. A regular subsample keeps the dots' distribution
        (what share lies inside a band), which a min/max choice would not."""
        k = int(np.ceil(n / (2 * DOT_BUCKETS))) if n > 2 * DOT_BUCKETS else 1
        if self.bucket_ns is not None and np.isfinite(dt_ns) and dt_ns > 0:
            k = max(k, int(np.ceil(self.bucket_ns / dt_ns)))
        return max(1, k)

    @property
    def transform_step_ns(self) -> int:
        step = int(round(TRANSFORM_STEP_S * NS_PER_S))
        return step if self.bucket_ns is None else max(step, self.bucket_ns)

    def bucket_for(self, mode: str) -> int | None:
        """The bucket (ns) applied to a series of ``mode``; None: not bucketed."""
        if mode == "minmax":
            return self.bucket_ns
        if mode == "sample":
            return self.transform_step_ns
        return None

    def rows(self, mode: str, t_ns: np.ndarray, values: np.ndarray | None) -> np.ndarray | slice:
        """Rows of a series of ``mode`` to log (a slice for all of them)."""
        if mode == "dots":
            return slice(None, None, self.dots_stride(len(t_ns), median_dt_ns(t_ns)))
        b = self.bucket_for(mode)
        if b is None or len(t_ns) < 3 or median_dt_ns(t_ns) >= b:
            return slice(None)
        if mode == "sample":
            return sample_rows(t_ns, b)
        return minmax_indices(t_ns, values, b)

    def describe(self, mode: str = "minmax") -> str:
        """The bucket in words, e.g. '5 s' (or 'every sample')."""
        if mode == "dots":
            return f"at most {2 * DOT_BUCKETS} dots per series"
        b = self.bucket_for(mode)
        return "every sample" if b is None else seconds_text(b / NS_PER_S)

    def note(self, mode: str, t_ns: np.ndarray | None) -> str:
        """' · min/max per 5 s' when a series of ``mode`` on ``t_ns`` is bucketed (dots:
        ' · 1 in 4 dots shown'), else ''."""
        if mode == "dots":
            if t_ns is None:
                return ""
            k = self.dots_stride(len(t_ns), median_dt_ns(t_ns))
            return f" · 1 in {k} dots shown" if k > 1 else ""
        b = self.bucket_for(mode)
        if b is None or t_ns is None or len(t_ns) < 3 or median_dt_ns(t_ns) >= b:
            return ""
        return f" · min/max per {seconds_text(b / NS_PER_S)}"


def seconds_text(s: float) -> str:
    """A bucket length for a title: '0.5 s', '15 s', '2 min', '1 h'."""
    if s >= 3600 and s % 3600 == 0:
        return f"{s / 3600:g} h"
    if s >= 120 and s % 60 == 0:
        return f"{s / 60:g} min"
    return f"{s:g} s"


def max_rows(mode: str, n: int, span_ns: int, dt_ns: float, res: Resolution) -> int:
    """Upper bound of the rows a series keeps at resolution ``res`` (for the size estimate)."""
    if mode == "dots":
        return int(np.ceil(n / res.dots_stride(n, dt_ns)))
    b = res.bucket_for(mode)
    if b is None or n < 3 or dt_ns >= b:
        return n
    buckets = span_ns // b + 1
    if mode == "sample":
        return int(min(n, buckets + 1))
    return int(min(n, 2 * buckets))


def estimate_bytes(series: Iterable[tuple[str, int, int, float, int]], res: Resolution) -> float:
    """Estimated .rrd size: series are (mode, rows, span_ns, median dt_ns, values per row)."""
    total = FIXED_BYTES
    for mode, n, span, dt, k in series:
        total += SERIES_BYTES + max_rows(mode, n, span, dt, res) * (ROW_BYTES + VALUE_BYTES * k)
    return total


def choose_bucket(
    series: list[tuple[str, int, int, float, int]],
    span_ns: int,
    budget_bytes: float | None,
    *,
    min_bucket_ns: int = 0,
) -> tuple[int, Resolution]:
    """The finest resolution, no finer than ``min_bucket_ns``, whose estimated size fits
    ``budget_bytes`` (x BUDGET_MARGIN).

    Returns (ladder index, resolution); index 0 is "every sample", i the bucket
    BUCKET_LADDER_S[i - 1]. The coarsest step is returned when nothing fits.
    """
    ladder: list[int | None] = [None] + [int(round(b * NS_PER_S)) for b in BUCKET_LADDER_S]
    start = 0
    if min_bucket_ns > 0:
        # every sample is kept only when every series is already that slow
        start = next(
            (i for i in range(1, len(ladder)) if ladder[i] >= min_bucket_ns), len(ladder) - 1
        )
        if all(dt >= ladder[start] for _, n, _, dt, _ in series if n >= 3):
            start = 0
    for i in range(start, len(ladder)):
        res = Resolution(ladder[i], span_ns)
        if budget_bytes is None or estimate_bytes(series, res) <= BUDGET_MARGIN * budget_bytes:
            return i, res
    return len(ladder) - 1, Resolution(ladder[-1], span_ns)


def resolution_at(index: int, span_ns: int) -> Resolution:
    """The resolution of ladder step ``index`` (0: every sample)."""
    if index <= 0:
        return Resolution(None, span_ns)
    b = BUCKET_LADDER_S[min(index, len(BUCKET_LADDER_S)) - 1]
    return Resolution(int(round(b * NS_PER_S)), span_ns)


LADDER_STEPS: int = len(BUCKET_LADDER_S) + 1

__all__ = [
    "BUCKET_LADDER_S",
    "DEFAULT_BUDGET_BYTES",
    "DOT_BUCKETS",
    "LADDER_STEPS",
    "MAX_LINE_BUCKETS",
    "Resolution",
    "change_point_indices",
    "choose_bucket",
    "estimate_bytes",
    "max_rows",
    "median_dt_ns",
    "minmax_indices",
    "resolution_at",
    "sample_rows",
    "seconds_text",
    "step_rows",
]
