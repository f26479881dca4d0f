"""Write a replay's products to a Rerun ``.rrd`` (the entity tree is documented in README.md).

Everything is logged on the ``sim_time`` timeline as durations (int64 ns since
the scenario epoch), bulk data with ``send_columns`` and styling with static
``SeriesLines`` / ``SeriesPoints``. Angles are logged in degrees and gyro
biases in deg/h, because those are what an engineer reads; every entity name
ends in its unit (``error_deg``, ``sigma_deg_per_h``).

Each 1 sigma envelope is logged twice: as ``rr.Measurements`` (values 0,
variances sigma^2), which the viewer draws as a translucent band around zero
(the archetype is marked unstable in rerun-sdk 0.41), and as two plain
``+1σ`` / ``-1σ`` lines that will keep working if the band changes.

Decimation. A one-day replay has 864,000 gyro-rate steps per filter and about
fifty gyro-rate series; logging them all would make a file of a few hundred MB
that the web viewer draws slowly, while a plot is at most a few thousand pixels
wide. Series with more than :data:`DECIMATE_ABOVE_ROWS` rows are therefore
reduced to the minimum and the maximum of each time bucket (min/max-preserving:
every peak of an error, every sawtooth tooth of a sigma between corrections
survives, and the envelope of the plot is exactly the envelope of the data).
The bucket is :data:`DECIMATION_BUCKET_S` for long runs, and shorter for a
short run sampled fast (span / :data:`DECIMATION_TARGET_BUCKETS`), so a
three-minute bench trial at 286 Hz keeps 4,000 buckets instead of 180
zig-zags. A series already sampled no faster than its bucket is left alone.
Boolean states are reduced to their change points, which is exact. Shorter
series are logged unchanged. The property ``toolkit/rerun_decimation`` says
what was done.

Determinism. The recording id is derived from the inputs (a hash of the
products), no wall-clock start time is sent, so the same products give the same
data. Rerun's row and chunk ids and the blueprint's ids are time-based / random
inside the SDK, so the bytes of two files differ even when their content does
not.
"""

from __future__ import annotations

import hashlib
import uuid
from collections.abc import Sequence
from pathlib import Path

import numba
import numpy as np
import rerun as rr

from toolkit import DEG, HOUR, NS_PER_S, __version__
from toolkit.viz.blueprint import AXES, build_blueprint
from toolkit.viz.products import FilterProducts, ReplayProducts
from toolkit.viz.rrd_file import rrd_recording

#: series longer than this are candidates for min/max decimation
DECIMATE_ABOVE_ROWS: int = 20_000
#: longest bucket of the min/max decimation (s): 1 Hz on the screen is plenty for a day
DECIMATION_BUCKET_S: float = 1.0
#: a decimated series keeps at least this many buckets (at most 2x rows): a short, fast
#: run gets buckets shorter than DECIMATION_BUCKET_S (more than a screen has pixels;
#: must be <= DECIMATE_ABOVE_ROWS / 2)
DECIMATION_TARGET_BUCKETS: int = 4_000
#: the 3D attitude view is sampled at most this often (s); attitude is smooth
TRANSFORM_STEP_S: float = 1.0
#: one deg/h in rad/s (gyro biases are read in deg/h)
DEG_PER_H: float = DEG / HOUR

#: filter colours (RGB); a filter not listed gets the next of FALLBACK_COLORS
FILTER_COLORS: dict[str, tuple[int, int, int]] = {
    "sskf": (31, 119, 180),  # blue
    "ekf": (230, 85, 13),  # orange
}
FALLBACK_COLORS: tuple[tuple[int, int, int], ...] = ((44, 160, 44), (148, 103, 189), (140, 86, 75))
#: roll/x red, pitch/y green, yaw/z blue (the usual axis colours)
AXIS_COLORS: tuple[tuple[int, int, int], ...] = ((214, 39, 40), (44, 160, 44), (31, 119, 180))
#: alpha of the translucent sigma band
BAND_ALPHA: int = 110
#: colour of chi-square bounds and analytic bounds
BOUND_COLOR: tuple[int, int, int] = (90, 90, 90)
REJECTED_COLOR: tuple[int, int, int] = (200, 0, 0)

TIMELINE = "sim_time"


# ----------------------------------------------------------------------------- decimation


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


def unwrapped_deg(angles_rad: np.ndarray) -> np.ndarray:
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


def minmax_indices(t_ns: np.ndarray, values: np.ndarray, bucket_ns: int) -> np.ndarray:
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


def change_point_indices(state: np.ndarray) -> np.ndarray:
    """Rows where a piecewise-constant state changes, plus the first and last row (exact for steps)."""
    s = np.asarray(state)
    if len(s) == 0:
        return np.zeros(0, np.int64)
    change = np.flatnonzero(s[1:] != s[:-1]) + 1
    return np.unique(np.concatenate([[0], change, [len(s) - 1]])).astype(np.int64)


def step_rows(state: np.ndarray) -> np.ndarray:
    """Change points plus the last row of every constant segment (sorted, unique).

    The change points alone are exact under step interpolation, but the viewer
    averages the samples that share a pixel: a one-sample dip (a rejected
    measurement) averaged with its recovery would be held at the average until the
    next change. The segment ends pin every level back at its own value.
    """
    cp = change_point_indices(state)
    return np.unique(np.concatenate([cp, cp[1:] - 1])).astype(np.int64)


class _Decimator:
    """Decides per series whether to decimate, and remembers what it did (for the properties)."""

    def __init__(
        self,
        bucket_s: float = DECIMATION_BUCKET_S,
        above_rows: int = DECIMATE_ABOVE_ROWS,
        target_buckets: int = DECIMATION_TARGET_BUCKETS,
    ):
        self.bucket_ns = int(round(bucket_s * NS_PER_S))
        self.above_rows = above_rows
        self.target_buckets = target_buckets
        self.decimated: list[str] = []
        self.buckets_ns: list[int] = []

    def bucket_for(self, t_ns: np.ndarray) -> int:
        """Bucket (ns) for a series spanning t_ns: DECIMATION_BUCKET_S, or shorter for a short run."""
        span = int(t_ns[-1]) - int(t_ns[0])
        return max(1, min(self.bucket_ns, span // self.target_buckets))

    def needed(self, t_ns: np.ndarray) -> bool:
        n = len(t_ns)
        if n <= self.above_rows:
            return False
        span = int(t_ns[-1]) - int(t_ns[0])
        return span / (n - 1) < self.bucket_for(t_ns)

    def rows(self, path: str, t_ns: np.ndarray, values: np.ndarray) -> np.ndarray | slice:
        """Rows of (t_ns, values) to log at ``path``."""
        if not self.needed(t_ns):
            return slice(None)
        bucket = self.bucket_for(t_ns)
        self.decimated.append(path)
        self.buckets_ns.append(bucket)
        return minmax_indices(t_ns, values, bucket)

    def describe(self) -> str:
        """One line for the ``rerun_decimation`` property."""
        if not self.decimated:
            return "none (every sample logged)"
        lo, hi = min(self.buckets_ns) / NS_PER_S, max(self.buckets_ns) / NS_PER_S
        size = f"{hi:.4g} s" if lo == hi else f"{lo:.4g}-{hi:.4g} s"
        return (
            f"{len(self.decimated)} series longer than {self.above_rows} rows reduced to "
            f"min/max per {size} bucket (envelopes exact); others unchanged"
        )


# ----------------------------------------------------------------------------- helpers


def filter_color(name: str, index: int) -> tuple[int, int, int]:
    """The RGB colour a filter is drawn in (also used by the blueprint and the browser test)."""
    if name in FILTER_COLORS:
        return FILTER_COLORS[name]
    return FALLBACK_COLORS[index % len(FALLBACK_COLORS)]


def _lighter(rgb: Sequence[int], f: float = 0.45) -> tuple[int, int, int]:
    return tuple(int(round(c + (255 - c) * f)) for c in rgb)  # type: ignore[return-value]


def _time(t_ns: np.ndarray) -> list[rr.TimeColumn]:
    return [rr.TimeColumn(TIMELINE, duration=np.asarray(t_ns, np.int64).astype("timedelta64[ns]"))]


def recording_id_for(products: ReplayProducts) -> str:
    """A UUID derived from the products (same inputs -> same recording id)."""
    h = hashlib.blake2b(digest_size=16)
    h.update(products.recording.encode())
    for k in sorted(products.properties):
        h.update(f"{k}={products.properties[k]};".encode())
    for f in products.filters:
        h.update(f.name.encode())
        for arr in (f.t_ns, f.sigma_att_rad, f.err_att_rad):
            if arr is not None:
                h.update(np.ascontiguousarray(arr).tobytes())
    if products.truth_t_ns is not None:
        h.update(np.ascontiguousarray(products.truth_t_ns).tobytes())
    return str(uuid.UUID(bytes=h.digest(), version=4))


class _Writer:
    """Logs one ReplayProducts into one RecordingStream."""

    def __init__(self, rec: rr.RecordingStream, products: ReplayProducts):
        self.rec = rec
        self.p = products
        self.dec = _Decimator()

    # -- primitives ---------------------------------------------------------------------

    def lines(
        self,
        path: str,
        t_ns: np.ndarray,
        values: np.ndarray,
        *,
        names: str | Sequence[str],
        colors: Sequence[int] | Sequence[Sequence[int]],
        width: float = 1.5,
        step: bool = False,
        decimate: bool = True,
    ) -> None:
        """Scalars (N,) or (N, k) at ``path`` as lines, styled statically."""
        values = np.asarray(values, np.float64)
        if len(t_ns) == 0:
            return
        rows = self.dec.rows(path, t_ns, values) if decimate else slice(None)
        k = 1 if values.ndim == 1 else values.shape[1]
        self.rec.log(
            path,
            rr.SeriesLines(
                names=names,
                colors=colors,
                widths=[width] * k,
                interpolation_mode="StepAfter" if step else None,
            ),
            static=True,
        )
        self.rec.send_columns(
            path, indexes=_time(t_ns[rows]), columns=rr.Scalars.columns(scalars=values[rows])
        )

    def points(
        self,
        path: str,
        t_ns: np.ndarray,
        values: np.ndarray,
        *,
        names: str | Sequence[str],
        colors: Sequence[int] | Sequence[Sequence[int]],
        size: float = 2.0,
        decimate: bool = True,
    ) -> None:
        """Scalars (N,) at ``path`` as markers (sparse or noisy samples)."""
        values = np.asarray(values, np.float64)
        if len(t_ns) == 0:
            return
        rows = self.dec.rows(path, t_ns, values) if decimate else slice(None)
        self.rec.log(
            path,
            rr.SeriesPoints(names=names, colors=colors, marker_sizes=size, markers="circle"),
            static=True,
        )
        self.rec.send_columns(
            path, indexes=_time(t_ns[rows]), columns=rr.Scalars.columns(scalars=values[rows])
        )

    def sigma(
        self,
        base: str,
        t_ns: np.ndarray,
        sigma: np.ndarray,
        *,
        unit: str,
        label: str,
        rgb: Sequence[int],
    ) -> None:
        """The ±1σ envelope of one axis: a translucent band and two fallback lines.

        ``{base}/sigma_band_{unit}``: Measurements(values 0, variances sigma^2);
        ``{base}/sigma_{unit}``: two series +sigma and -sigma.
        """
        sigma = np.asarray(sigma, np.float64)
        ok = np.isfinite(sigma)
        t, s = t_ns[ok], sigma[ok]
        if len(t) == 0:
            return
        band = f"{base}/sigma_band_{unit}"
        rows = self.dec.rows(band, t, s)
        t, s = t[rows], s[rows]
        self.rec.log(
            band,
            rr.Measurements.from_fields(
                names=[f"{label} ±1σ band"],
                colors=[(*rgb, BAND_ALPHA)],
                widths=[0.5],
            ),
            static=True,
        )
        self.rec.send_columns(
            band,
            indexes=_time(t),
            columns=rr.Measurements.columns(values=np.zeros_like(s), variances=s * s),
        )
        self.lines(
            f"{base}/sigma_{unit}",
            t,
            np.stack([s, -s], axis=1),
            names=[f"{label} +1σ", f"{label} −1σ"],
            colors=[_lighter(rgb), _lighter(rgb)],
            width=1.0,
            decimate=False,
        )

    def horizontal(
        self,
        path: str,
        t0: int,
        t1: int,
        levels: Sequence[float],
        *,
        names: Sequence[str],
        rgb: Sequence[int],
        width: float = 1.0,
    ) -> None:
        """Constant levels drawn across [t0, t1] (two samples per series)."""
        vals = np.tile(np.asarray(levels, np.float64), (2, 1))
        self.lines(
            path,
            np.array([t0, t1], np.int64),
            vals,
            names=list(names),
            colors=[tuple(rgb)] * len(levels),
            width=width,
            decimate=False,
        )

    # -- groups -------------------------------------------------------------------------

    def filter(self, f: FilterProducts, index: int) -> None:
        rgb = filter_color(f.name, index)
        t = np.asarray(f.t_ns, np.int64)
        t0, t1 = (int(t[0]), int(t[-1])) if len(t) else (0, 0)
        for j, axis in enumerate(AXES):
            base = f"/att_error/{axis}/{f.name}"
            if f.err_att_rad is not None:
                self.lines(
                    f"{base}/error_deg",
                    t,
                    f.err_att_rad[:, j] / DEG,
                    names=f"{f.label} {axis} error",
                    colors=rgb,
                    width=1.2,
                )
            self.sigma(base, t, f.sigma_att_rad[:, j] / DEG, unit="deg", label=f.label, rgb=rgb)
            if f.analytic_sigma_post_rad is not None and len(t):
                s = float(f.analytic_sigma_post_rad[j]) / DEG
                self.horizontal(
                    f"{base}/analytic_sigma_post_deg",
                    t0,
                    t1,
                    [s, -s],
                    names=[f"{f.label} analytic ±σ P(+)"] * 2,
                    rgb=BOUND_COLOR,
                )
            if f.analytic_sigma_prior_rad is not None and len(t):
                s = float(f.analytic_sigma_prior_rad[j]) / DEG
                self.horizontal(
                    f"{base}/analytic_sigma_prior_deg",
                    t0,
                    t1,
                    [s, -s],
                    names=[f"{f.label} analytic ±σ P(−)"] * 2,
                    rgb=_lighter(BOUND_COLOR, 0.4),
                )

            bbase = f"/bias_error/{axis}/{f.name}"
            if f.err_bias_rad_s is not None:
                self.lines(
                    f"{bbase}/error_deg_per_h",
                    t,
                    f.err_bias_rad_s[:, j] / DEG_PER_H,
                    names=f"{f.label} {axis} bias error",
                    colors=rgb,
                )
            self.sigma(
                bbase,
                t,
                f.sigma_bias_rad_s[:, j] / DEG_PER_H,
                unit="deg_per_h",
                label=f.label,
                rgb=rgb,
            )

        if f.err_angle_rad is not None:
            self.lines(
                f"/att_error/total/{f.name}/angle_deg",
                t,
                f.err_angle_rad / DEG,
                names=f"{f.label} total error angle",
                colors=rgb,
            )
        if f.est_euler_BL_rad is not None:
            self.lines(
                f"/estimate/{f.name}/euler_BL_deg",
                t,
                unwrapped_deg(f.est_euler_BL_rad),
                names=[f"{f.label} {a}" for a in AXES],
                colors=list(AXIS_COLORS),
            )
        self.lines(
            f"/estimate/{f.name}/bias_B_deg_per_h",
            t,
            f.bias_B_rad_s / DEG_PER_H,
            names=[f"{f.label} b_{a}" for a in "xyz"],
            colors=list(AXIS_COLORS),
        )
        self.consistency(f, rgb)

    def consistency(self, f: FilterProducts, rgb: Sequence[int]) -> None:
        base = f"/consistency/{f.name}"
        if f.nees is not None and f.nees_t_ns is not None and len(f.nees_t_ns):
            ok = np.isfinite(f.nees)
            tn = np.asarray(f.nees_t_ns, np.int64)
            self.lines(
                f"{base}/nees",
                tn[ok],
                f.nees[ok],
                names=f"{f.label} NEES (dof {f.nees_dof})",
                colors=rgb,
            )
            if f.nees_bounds is not None:
                # the bounds depend on the dof only, not the filter: one neutral legend entry
                self.horizontal(
                    f"{base}/nees_bounds",
                    int(tn[0]),
                    int(tn[-1]),
                    list(f.nees_bounds),
                    names=[f"NEES 95 % χ² bounds (dof {f.nees_dof})"] * 2,
                    rgb=BOUND_COLOR,
                    width=1.5,
                )
        tm = np.asarray(f.nis_t_ns, np.int64)
        ok = np.isfinite(f.nis) & (np.asarray(f.nis_dof) > 0)
        if ok.any():
            self.points(
                f"{base}/nis", tm[ok], f.nis[ok], names=f"{f.label} NIS", colors=rgb, size=1.0
            )
            if f.nis_bounds:
                dof = np.asarray(f.nis_dof)[ok]
                lo = np.array([f.nis_bounds.get(int(d), (np.nan, np.nan))[0] for d in dof])
                hi = np.array([f.nis_bounds.get(int(d), (np.nan, np.nan))[1] for d in dof])
                both = np.stack([lo, hi], axis=1)
                # bounds are piecewise constant (they change with the dof in eclipse): change points are exact
                rows = step_rows(dof)
                self.lines(
                    f"{base}/nis_bounds",
                    tm[ok][rows],
                    both[rows],
                    names=[f"{f.label} NIS 95 % χ² bounds"] * 2,
                    colors=[rgb] * 2,
                    width=1.5,
                    step=True,
                    decimate=False,
                )
        for j, axis in enumerate(AXES):
            ibase = f"/innovation/{axis}/{f.name}"
            r = f.innovation_rad[:, j] / DEG
            used = np.isfinite(r)
            if not used.any():
                continue
            self.points(
                f"{ibase}/residual_deg",
                tm[used],
                r[used],
                names=f"{f.label} {axis} residual",
                colors=rgb,
            )
            self.sigma(
                ibase,
                tm[used],
                f.innovation_sigma_rad[used, j] / DEG,
                unit="deg",
                label=f.label,
                rgb=rgb,
            )
            rej = used & f.rejected[:, j]
            if rej.any():
                self.points(
                    f"{ibase}/rejected_deg",
                    tm[rej],
                    r[rej],
                    names=f"{f.label} {axis} rejected",
                    colors=REJECTED_COLOR,
                    size=4.0,
                    decimate=False,
                )

    def sensors(self) -> None:
        p = self.p
        if p.meas_error_rad is not None and p.meas_t_ns is not None:
            tm = np.asarray(p.meas_t_ns, np.int64)
            for j, axis in enumerate(AXES):
                e = p.meas_error_rad[:, j] / DEG
                ok = np.isfinite(e)
                self.points(
                    f"/sensors/meas_error/{axis}_deg",
                    tm[ok],
                    e[ok],
                    names=f"{axis} sensor − truth",
                    colors=AXIS_COLORS[j],
                    size=1.5,
                )
        if p.eclipse is not None and p.truth_t_ns is not None:
            rows = step_rows(p.eclipse)
            self.lines(
                "/sensors/eclipse",
                np.asarray(p.truth_t_ns, np.int64)[rows],
                np.asarray(p.eclipse, np.float64)[rows],
                names="no sun: eclipse or outage (1)",
                colors=(60, 60, 60),
                step=True,
                decimate=False,
            )

    def control(self) -> None:
        p = self.p
        if p.control_t_ns is not None:
            tc = np.asarray(p.control_t_ns, np.int64)
            if p.torque_B_Nm is not None:
                self.lines(
                    "/control/torque_B_Nm",
                    tc,
                    p.torque_B_Nm,
                    names=[f"torque {a}" for a in "xyz"],
                    colors=list(AXIS_COLORS),
                )
            if p.wheel_momentum_B_Nms is not None:
                self.lines(
                    "/control/wheel_momentum_B_Nms",
                    tc,
                    p.wheel_momentum_B_Nms,
                    names=[f"wheel h {a}" for a in "xyz"],
                    colors=list(AXIS_COLORS),
                )
        if p.truth_t_ns is None:
            return
        tt = np.asarray(p.truth_t_ns, np.int64)
        if p.pointing_error_rad is not None:
            self.lines(
                "/control/pointing_error_deg",
                tt,
                unwrapped_deg(p.pointing_error_rad),
                names=[f"pointing {a}" for a in AXES],
                colors=list(AXIS_COLORS),
            )
        if p.h_total_I is not None:
            self.lines(
                "/control/h_total_I_Nms",
                tt,
                p.h_total_I,
                names=[f"H_I {a}" for a in "xyz"],
                colors=list(AXIS_COLORS),
            )
        if p.h_total_rel_change is not None:
            self.lines(
                "/control/h_total_rel_change",
                tt,
                p.h_total_rel_change,
                names="|H(t) − H(0)| / |H(0)|",
                colors=(60, 60, 60),
            )

    def world(self) -> None:
        """3D: LVLH axes at the origin, the true body axes rotating in it (Transform3D)."""
        p = self.p
        eye = np.eye(3)
        self.rec.log("/world", rr.ViewCoordinates.FRD, static=True)  # LVLH: x along track, z nadir
        frame = p.reference_frame
        sub = "L" if p.is_lvlh else frame
        what = ("velocity", "−orbit normal", "nadir") if p.is_lvlh else ("", "", "")
        # twice the body axes' length: their labels (drawn mid-arrow) then do not sit on the
        # body axes' labels while the attitude error is a fraction of a degree
        self.rec.log(
            "/world/lvlh_axes",
            rr.Arrows3D(
                vectors=eye * 2.0,
                colors=[_lighter(c, 0.5) for c in AXIS_COLORS],
                labels=[
                    f"{a}_{sub} ({w})" if w else f"{a}_{sub}"
                    for a, w in zip("xyz", what, strict=True)
                ],
                radii=0.015,
            ),
            static=True,
        )
        if p.truth_q_BL is None or p.truth_t_ns is None or len(p.truth_t_ns) == 0:
            return
        tt = np.asarray(p.truth_t_ns, np.int64)
        step_ns = int(TRANSFORM_STEP_S * NS_PER_S)
        # attitude is smooth: a 1 s grid is enough for the 3D view (keep the last sample)
        grid = np.searchsorted(tt, np.arange(int(tt[0]), int(tt[-1]) + 1, step_ns))
        rows = np.unique(np.concatenate([grid[grid < len(tt)], [len(tt) - 1]]))
        # q_BL is passive (maps L components to B); Rerun wants the child (B) -> parent (L)
        # transform, v_L = C_LB v_B = R(q_BL).as_matrix() v_B, i.e. the same xyzw quaternion
        self.rec.send_columns(
            "/world/body",
            indexes=_time(tt[rows]),
            columns=rr.Transform3D.columns(quaternion=np.asarray(p.truth_q_BL)[rows]),
        )
        self.rec.log(
            "/world/body/axes",
            rr.Arrows3D(
                vectors=eye, colors=list(AXIS_COLORS), labels=["x_B", "y_B", "z_B"], radii=0.025
            ),
            static=True,
        )
        self.rec.log(
            "/world/body/bus",
            rr.Boxes3D(
                half_sizes=[[0.2, 0.15, 0.12]], colors=[(150, 150, 165, 110)], fill_mode="solid"
            ),
            static=True,
        )

    def texts(self) -> None:
        p = self.p
        if p.summary_table:
            self.rec.log(
                "/summary",
                rr.TextDocument(p.summary_table, media_type=rr.MediaType.MARKDOWN),
                static=True,
            )
        if p.scenario_toml:
            self.rec.log(
                "/scenario",
                rr.TextDocument(
                    f"```toml\n{p.scenario_toml}\n```", media_type=rr.MediaType.MARKDOWN
                ),
                static=True,
            )

    def properties(self) -> None:
        p = self.p
        self.rec.send_recording_name(p.recording)
        props = {str(k): str(v) for k, v in sorted(p.properties.items())}
        props.setdefault("toolkit_version", __version__)
        props["truth_present"] = str(p.has_truth).lower()
        props["filters"] = ", ".join(f"{f.name} ({f.label})" for f in p.filters)
        if p.steady_state_window_s is not None:
            props["steady_state_window_s"] = (
                f"{p.steady_state_window_s[0]:g} .. {p.steady_state_window_s[1]:g}"
            )
        props["display_units"] = "angles in deg, gyro bias in deg/h, torque N m, momentum N m s"
        props["rerun_decimation"] = self.dec.describe()
        self.rec.send_property("toolkit", rr.AnyValues(**props))

    def run(self) -> None:
        for i, f in enumerate(self.p.filters):
            self.filter(f, i)
        self.sensors()
        self.control()
        self.world()
        self.texts()
        self.properties()  # last: it reports the decimation done above


def write_replay_rrd(path: Path, products: ReplayProducts) -> None:
    """Write ``products`` to the Rerun recording ``path`` (.rrd), with the default blueprint.

    Written to a temporary name beside ``path`` and renamed at the end
    (``toolkit.atomic``), so a crash never leaves a half-written file under the
    final name. Raises ToolkitError (one line) when ``path`` cannot be written.
    """
    with rrd_recording(Path(path), recording_id_for(products)) as rec:
        rec.send_blueprint(build_blueprint(products), make_active=True, make_default=True)
        _Writer(rec, products).run()
