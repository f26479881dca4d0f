"""Write a replay's products to a Rerun ``.rrd`` (the entity tree is documented in README.md).

Everything is logged on the ``sim_time`` timeline as durations (int64 ns since the
scenario epoch), bulk data with ``send_columns`` and styling with static
``SeriesLines`` / ``SeriesPoints``. Display units: angles in degrees, gyro biases in
deg/h, torque in µN m, wheel momentum in mN m s, scale factors in ppm, misalignments
in mrad; every entity name ends in its unit (``error_deg``, ``sigma_deg_per_h``).

Each 1 sigma envelope is logged twice: as ``rr.Measurements`` (values 0, variances
sigma^2), which the viewer draws as a translucent band around zero (the archetype is
marked unstable in rerun-sdk 0.41), and as two plain ``+1σ`` / ``−1σ`` lines that will
keep working if the band changes.

Aggregation. The viewer reduces the samples that fall on one pixel column; its default
averages them, which draws a step (the no-sun flag, chi-square bounds that change with
the dof) at levels that are not in the data. Steps and shades are therefore drawn with
aggregation off (they have few rows: their change points), and lines with min/max
aggregation, the same envelope the file's own decimation keeps.

Size. :func:`write_replay_rrd` keeps the file within a byte budget for any duration by
choosing one min/max time bucket for the recording (:mod:`toolkit.viz.decimation`);
the bucket is stated in the view titles and in the ``toolkit`` recording properties.
``window_s`` writes only an interval, at full resolution when it fits the budget.

Determinism. The recording id is derived from the inputs (a hash of the products), no
wall-clock start time is sent, so the same products give the same data. Rerun's row
and chunk ids and the blueprint's ids are time-based / random inside the SDK, so the
bytes of two files differ even when their content does not.
"""

from __future__ import annotations

import hashlib
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from toolkit import DEG, HOUR, NS_PER_S, __version__
from toolkit.atomic import atomic_path
from toolkit.errors import ConfigError
from toolkit.viz import style as S
from toolkit.viz.blueprint import AXES, Layout, build_blueprint, window_words
from toolkit.viz.decimation import (
    DEFAULT_BUDGET_BYTES,
    LADDER_STEPS,
    MAX_LINE_BUCKETS,
    Resolution,
    choose_bucket,
    median_dt_ns,
    resolution_at,
    step_rows,
)
from toolkit.viz.products import FilterProducts, ReplayProducts, crop
from toolkit.viz.rrd_file import rrd_stream
from toolkit.viz.series import (
    Derived,
    calibration_display,
    derive,
    euler_to_q_BL,
    intervals_ns,
    magnification,
    magnified_q_BL,
    unwrapped_deg,
)
from toolkit.viz.style import filter_color

#: one deg/h in rad/s (gyro biases are read in deg/h)
DEG_PER_H: float = DEG / HOUR
TIMELINE = "sim_time"

__all__ = [
    "DEFAULT_BUDGET_BYTES",
    "filter_color",
    "recording_id_for",
    "unwrapped_deg",
    "write_replay_rrd",
]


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


# ----------------------------------------------------------------------------- series


@dataclass(frozen=True, slots=True)
class _Series:
    """One entity's time series: rows chosen by ``mode`` (see toolkit.viz.decimation)."""

    path: str
    t_ns: np.ndarray
    kind: str  # "scalars" | "band" | "transform" | "arrows"
    mode: str
    style: Any
    data: tuple[np.ndarray, ...]

    def values_per_row(self) -> int:
        if self.kind == "scalars":
            v = self.data[0]
            return 1 if v.ndim == 1 else v.shape[1]
        return {"band": 2, "transform": 4, "arrows": 3}[self.kind]

    def key(self) -> np.ndarray:
        """The values whose min and max per bucket must survive."""
        if self.kind == "band":
            c, s = self.data
            return s if not np.any(c) else np.stack([c, s], axis=1)
        return self.data[0]

    def columns(self, rows: np.ndarray | slice) -> Any:
        if self.kind == "scalars":
            return rr.Scalars.columns(scalars=self.data[0][rows])
        if self.kind == "band":
            c, s = self.data
            return rr.Measurements.columns(values=c[rows], variances=s[rows] ** 2)
        if self.kind == "transform":
            return rr.Transform3D.columns(quaternion=self.data[0][rows])
        vec, present = self.data[0][rows], self.data[1][rows]
        return rr.Arrows3D.columns(vectors=vec[present]).partition(present.astype(np.int64))


#: a line is broken where its samples are further apart than this many median intervals
GAP_FACTOR: float = 10.0


def break_gaps(t_ns: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A NaN row 1 ns after each sample followed by a gap of more than GAP_FACTOR median
    intervals, so the viewer does not draw a straight line across missing data (a
    moving mean of yaw innovations across a sun outage, a bench trial's lost markers)."""
    if len(t_ns) < 3:
        return t_ns, values
    d = np.diff(t_ns)
    gap = np.flatnonzero(d > GAP_FACTOR * np.median(d))
    if gap.size == 0:
        return t_ns, values
    t = np.insert(t_ns, gap + 1, t_ns[gap] + 1)
    nan = np.full((gap.size,) + values.shape[1:], np.nan)
    return t, np.insert(values, gap + 1, nan, axis=0)


def _colors(colors: Any) -> Any:
    """Colours as an (n, 3|4) uint8 array: the SDK converts that ~60x faster than tuples
    (2 ms per style, ~0.3 s a replay)."""
    a = np.asarray(colors)
    if a.dtype.kind in "iu" and a.ndim in (1, 2) and a.shape[-1] in (3, 4):
        return np.atleast_2d(a.astype(np.uint8))
    return colors


def _lines_style(
    names: str | Sequence[str],
    colors: Any,
    k: int,
    *,
    width: float = 1.5,
    step: bool = False,
) -> rr.SeriesLines:
    return rr.SeriesLines(
        names=names,
        colors=_colors(colors),
        widths=[width] * k,
        interpolation_mode="StepAfter" if step else None,
        # a step has few rows (its change points): every one drawn; a line keeps its
        # per-pixel envelope, as the min/max decimation does
        aggregation_policy="Off" if step else "MinMax",
    )


class _Collect:
    """Every series of a replay (products + derived), before the resolution is chosen."""

    def __init__(self, products: ReplayProducts, derived: Derived):
        self.p = products
        self.d = derived
        self.out: list[_Series] = []
        self.static: list[tuple[str, Any]] = []

    # -- primitives ---------------------------------------------------------------------

    def lines(
        self,
        path: str,
        t_ns: np.ndarray | None,
        values: np.ndarray | None,
        *,
        names: str | Sequence[str],
        colors: Any,
        width: float = 1.5,
        step: bool = False,
        mode: str = "minmax",
    ) -> None:
        """Scalars (N,) or (N, k) at ``path`` drawn as lines (step: change points, exact)."""
        if t_ns is None or values is None or len(t_ns) == 0:
            return
        t = np.asarray(t_ns, np.int64)
        v = np.asarray(values, np.float64)
        k = 1 if v.ndim == 1 else v.shape[1]
        if step:
            rows = step_rows(v)
            t, v, mode = t[rows], v[rows], "step"
        elif mode == "minmax":
            t, v = break_gaps(t, v)
        style = _lines_style(names, colors, k, width=width, step=step)
        self.out.append(_Series(path, t, "scalars", mode, style, (v,)))

    def points(
        self,
        path: str,
        t_ns: np.ndarray,
        values: np.ndarray,
        *,
        names: str,
        color: Sequence[int],
        size: float = 1.5,
        mode: str = "dots",
    ) -> None:
        """Scalars (N,) at ``path`` drawn as translucent dots (bucketed: min/max per dot bucket)."""
        v = np.asarray(values, np.float64)
        ok = np.isfinite(v)
        if not ok.any():
            return
        style = rr.SeriesPoints(
            names=names,
            colors=_colors([(*color[:3], S.DOT_ALPHA)]),
            marker_sizes=size,
            markers="circle",
        )
        self.out.append(
            _Series(path, np.asarray(t_ns, np.int64)[ok], "scalars", mode, style, (v[ok],))
        )

    def band(
        self,
        path: str,
        t_ns: np.ndarray,
        sigma: np.ndarray,
        *,
        name: str,
        rgb: Sequence[int],
        center: np.ndarray | None = None,
    ) -> None:
        """A translucent ±sigma band around ``center`` (0 when None): Measurements."""
        s = np.asarray(sigma, np.float64)
        c = np.zeros_like(s) if center is None else np.asarray(center, np.float64)
        ok = np.isfinite(s) & np.isfinite(c)
        if not ok.any():
            return
        style = rr.Measurements.from_fields(
            names=[name], colors=_colors([(*rgb[:3], S.BAND_ALPHA)]), widths=[0.5]
        )
        self.out.append(
            _Series(path, np.asarray(t_ns, np.int64)[ok], "band", "minmax", style, (c[ok], s[ok]))
        )

    def sigma(
        self, base: str, t_ns: np.ndarray, sigma: np.ndarray, *, unit: str, label: str, rgb
    ) -> None:
        """``{base}/sigma_band_{unit}`` (the band) and ``{base}/sigma_{unit}`` (±σ lines)."""
        s = np.asarray(sigma, np.float64)
        ok = np.isfinite(s)
        if not ok.any():
            return
        t, s = np.asarray(t_ns, np.int64)[ok], s[ok]
        self.band(f"{base}/sigma_band_{unit}", t, s, name=f"{label} ±1σ", rgb=rgb)
        light = S.lighter(rgb)
        self.lines(
            f"{base}/sigma_{unit}",
            t,
            np.stack([s, -s], axis=1),
            names=[f"{label} +1σ", f"{label} −1σ"],
            colors=[light, light],
            width=1.0,
        )

    def horizontal(
        self,
        path: str,
        t0: int,
        t1: int,
        levels: Sequence[float],
        *,
        names,
        rgb,
        width: float = 1.0,
    ) -> None:
        """Constant levels across [t0, t1] (two rows per series)."""
        vals = np.tile(np.asarray(levels, np.float64), (2, 1))
        self.lines(
            path,
            np.array([t0, t1], np.int64),
            vals,
            names=list(names),
            colors=[tuple(rgb)] * len(levels),
            width=width,
            mode="full",
        )

    # -- groups -------------------------------------------------------------------------

    def filter(self, f: FilterProducts, index: int) -> None:
        rgb = filter_color(f.name, index)
        t = np.asarray(f.t_ns, np.int64)
        if len(t) == 0:
            return
        t0, t1 = int(t[0]), int(t[-1])
        for j, axis in enumerate(AXES):
            base = f"/att_error/{axis}/{f.name}"
            if f.err_att_rad is not None:
                self.lines(
                    f"{base}/error_deg",
                    t,
                    f.err_att_rad[:, j] / DEG,
                    names=f"{f.label} {axis} error",
                    colors=rgb,
                    width=1.3,
                )
            s = f.sigma_att_rad[:, j] / DEG
            self.sigma(base, t, s, unit="deg", label=f.label, rgb=rgb)
            self.lines(f"/sigma/{axis}/{f.name}/sigma_deg", t, s, names=f"{f.label} 1σ", colors=rgb)
            for key, arr, color in (
                ("post", f.analytic_sigma_post_rad, S.BOUND_COLOR),
                ("prior", f.analytic_sigma_prior_rad, S.PRIOR_COLOR),
            ):
                if arr is not None:
                    sv = float(arr[j]) / DEG
                    sign = "+" if key == "post" else "−"
                    self.horizontal(
                        f"{base}/analytic_sigma_{key}_deg",
                        t0,
                        t1,
                        [sv, -sv],
                        names=[f"closed-form ±σ({sign})"] * 2,
                        rgb=color,
                        width=1.5,
                    )
            bbase = f"/bias_error/{axis}/{f.name}"
            if f.err_bias_rad_s is not None:
                self.lines(
                    f"{bbase}/error_deg_per_h",
                    t,
                    f.err_bias_rad_s[:, j] / DEG_PER_H,
                    names=f"{f.label} bias {'xyz'[j]} error",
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
            self.lines(
                f"/bias/{axis}/{f.name}/estimate_deg_per_h",
                t,
                f.bias_B_rad_s[:, j] / DEG_PER_H,
                names=f"{f.label} estimate",
                colors=rgb,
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
                colors=list(S.AXIS_COLORS),
            )
        bd = self.d.filters[f.name].bias_nees
        if bd is not None:
            self.lines(
                f"/bias/consistency/{f.name}/nbe2",
                bd.t_ns,
                bd.mean,
                names=f"{f.label} (e_b/σ_b)²",
                colors=rgb,
            )
        self.consistency(f, index, rgb)
        self.calibration(f, rgb)

    def consistency(self, f: FilterProducts, index: int, rgb) -> None:
        base = f"/consistency/{f.name}"
        d = self.d.filters[f.name]
        if f.nees is not None and f.nees_t_ns is not None and len(f.nees_t_ns):
            ok = np.isfinite(f.nees)
            self.lines(
                f"{base}/nees",
                np.asarray(f.nees_t_ns, np.int64)[ok],
                f.nees[ok],
                names=f"{f.label} NEES (dof {f.nees_dof})",
                colors=rgb,
            )
        if d.nees is not None and len(d.nees.mean):
            self.lines(
                f"{base}/nees_mean",
                d.nees.t_ns,
                d.nees.mean,
                names=f"{f.label} NEES moving mean",
                colors=rgb,
                width=1.8,
            )
            if not any(s.path == "/consistency/nees_mean_bounds" for s in self.out):
                self.lines(
                    "/consistency/nees_mean_bounds",
                    d.nees.t_ns,
                    np.stack([d.nees.lo, d.nees.hi], axis=1),
                    names=["95 % bounds of the mean"] * 2,
                    colors=[S.BOUND_COLOR] * 2,
                )
        tm = np.asarray(f.nis_t_ns, np.int64)
        used = np.isfinite(f.nis) & (np.asarray(f.nis_dof) > 0)
        if used.any():
            self.points(f"{base}/nis", tm[used], f.nis[used], names=f"{f.label} NIS", color=rgb)
            if f.nis_bounds:
                dof = np.asarray(f.nis_dof)[used]
                lo = np.array([f.nis_bounds.get(int(k), (np.nan, np.nan))[0] for k in dof])
                hi = np.array([f.nis_bounds.get(int(k), (np.nan, np.nan))[1] for k in dof])
                # piecewise constant (the dof changes in eclipse): change points, drawn exactly
                self.lines(
                    f"{base}/nis_bounds",
                    tm[used],
                    np.stack([lo, hi], axis=1),
                    names=["95 % χ² bounds per correction"] * 2,
                    colors=[S.BOUND_COLOR] * 2,
                    width=1.5,
                    step=True,
                )
        if len(d.nis.mean):
            self.lines(
                f"{base}/nis_mean",
                d.nis.t_ns,
                d.nis.mean,
                names=f"{f.label} NIS moving mean",
                colors=rgb,
                width=1.8,
            )
            self.lines(
                f"{base}/nis_mean_bounds",
                d.nis.t_ns,
                np.stack([d.nis.lo, d.nis.hi], axis=1),
                names=["95 % χ² bounds of the mean"] * 2,
                colors=[S.BOUND_COLOR] * 2,
            )
        for j, axis in enumerate(AXES):
            w = d.innov[j]
            if w is not None and len(w.mean):
                self.lines(
                    f"/consistency/{axis}/{f.name}/innov_rms",
                    w.t_ns,
                    np.sqrt(w.mean),
                    names=f"{f.label} RMS(r/σ)",
                    colors=rgb,
                )
                if not any(s.path == f"/consistency/{axis}/innov_rms_bounds" for s in self.out):
                    self.lines(
                        f"/consistency/{axis}/innov_rms_bounds",
                        w.t_ns,
                        np.sqrt(np.stack([w.lo, w.hi], axis=1)),
                        names=["95 % bounds"] * 2,
                        colors=[S.BOUND_COLOR] * 2,
                    )
            ibase = f"/innovation/{axis}/{f.name}"
            r = f.innovation_rad[:, j] / DEG
            ok = np.isfinite(r)
            if not ok.any():
                continue
            self.points(
                f"{ibase}/residual_deg",
                tm[ok],
                r[ok],
                names=f"{f.label} {axis} innovation",
                color=rgb,
            )
            self.sigma(
                ibase,
                tm[ok],
                f.innovation_sigma_rad[ok, j] / DEG,
                unit="deg",
                label=f.label,
                rgb=rgb,
            )
            rej = ok & f.rejected[:, j]
            if rej.any():
                self.points(
                    f"{ibase}/rejected_deg",
                    tm[rej],
                    r[rej],
                    names=f"{f.label} {axis} rejected",
                    color=S.REJECTED_COLOR,
                    size=4.0,
                    mode="full",
                )

    def calibration(self, f: FilterProducts, rgb) -> None:
        if f.calibration is None or f.calibration_t_ns is None:
            return
        tc = np.asarray(f.calibration_t_ns, np.int64)
        for k, state in enumerate(f.calibration_names):
            nm, unit, scale, _ = calibration_display(state)
            est = f.calibration[:, k] * scale
            self.band(
                f"/calibration/{nm}/{f.name}/band_{unit}",
                tc,
                f.calibration_sigma[:, k] * scale,
                name=f"{f.label} ±1σ",
                rgb=rgb,
                center=est,
            )
            self.lines(
                f"/calibration/{nm}/{f.name}/estimate_{unit}",
                tc,
                est,
                names=f"{f.label} estimate",
                colors=rgb,
            )

    def references(self) -> None:
        """Lines shared by the filters: closed forms, true bias and calibration, expectations."""
        p = self.p
        span = p.time_span_ns()
        if span is None:
            return
        t0, t1 = span
        cf = p.closed_form()
        if cf is not None:
            for j, axis in enumerate(AXES):
                self.horizontal(
                    f"/sigma/{axis}/closed_form_post_deg",
                    t0,
                    t1,
                    [cf[0][j] / DEG],
                    names=["closed-form σ(+)"],
                    rgb=S.BOUND_COLOR,
                    width=2.0,
                )
                self.horizontal(
                    f"/sigma/{axis}/closed_form_prior_deg",
                    t0,
                    t1,
                    [cf[1][j] / DEG],
                    names=["closed-form σ(−)"],
                    rgb=S.PRIOR_COLOR,
                    width=2.0,
                )
        if p.true_bias_B_rad_s is not None and p.truth_t_ns is not None:
            for j, axis in enumerate(AXES):
                self.lines(
                    f"/bias/{axis}/true_deg_per_h",
                    p.truth_t_ns,
                    p.true_bias_B_rad_s[:, j] / DEG_PER_H,
                    names="true bias",
                    colors=S.TRUTH_COLOR,
                    width=2.0,
                )
        if any(d.bias_nees is not None for d in self.d.filters.values()):
            self.horizontal(
                "/bias/consistency/expected",
                t0,
                t1,
                [1.0],
                names=["expected (consistent)"],
                rgb=S.TRUTH_COLOR,
            )
        cal = next((f for f in p.filters if f.calibration is not None), None)
        if cal is not None and p.true_calibration is not None:
            for k, state in enumerate(cal.calibration_names):
                nm, unit, scale, _ = calibration_display(state)
                self.horizontal(
                    f"/calibration/{nm}/true_{unit}",
                    t0,
                    t1,
                    [float(p.true_calibration[k]) * scale],
                    names=["truth"],
                    rgb=S.TRUTH_COLOR,
                    width=2.0,
                )

    def sensors(self) -> None:
        p = self.p
        if p.meas_error_rad is not None and p.meas_t_ns is not None:
            for j, axis in enumerate(AXES):
                self.points(
                    f"/sensors/meas_error/{axis}_deg",
                    p.meas_t_ns,
                    p.meas_error_rad[:, j] / DEG,
                    names=f"{axis} sensor − truth",
                    color=S.AXIS_COLORS[j],
                )
        if p.eclipse is not None and p.truth_t_ns is not None:
            self.lines(
                "/sensors/eclipse",
                p.truth_t_ns,
                np.asarray(p.eclipse, np.float64),
                names="no sun: eclipse or outage (1)",
                colors=(60, 60, 60),
                step=True,
            )

    def control(self) -> None:
        p = self.p
        ax = list(S.AXIS_COLORS)
        if p.control_t_ns is not None:
            if p.torque_B_Nm is not None:
                self.lines(
                    "/control/torque_B_uNm",
                    p.control_t_ns,
                    p.torque_B_Nm * 1e6,
                    names=[f"torque {a} (µN m)" for a in "xyz"],
                    colors=ax,
                )
            if p.wheel_momentum_B_Nms is not None:
                self.lines(
                    "/control/wheel_momentum_B_mNms",
                    p.control_t_ns,
                    p.wheel_momentum_B_Nms * 1e3,
                    names=[f"wheel h {a} (mN m s)" for a in "xyz"],
                    colors=ax,
                )
        if p.truth_t_ns is None:
            return
        tt = p.truth_t_ns
        if p.pointing_error_rad is not None:
            self.lines(
                "/control/pointing_error_deg",
                tt,
                unwrapped_deg(p.pointing_error_rad),
                names=[f"{a} (deg)" for a in AXES],
                colors=ax,
            )
        if p.h_total_I is not None and np.any(p.h_total_I):
            self.lines(
                "/control/h_total_I_Nms",
                tt,
                p.h_total_I,
                names=[f"H_I {a} (N m s)" for a in "xyz"],
                colors=ax,
            )
            if p.h_total_rel_change is not None:
                rel = np.asarray(p.h_total_rel_change, np.float64)
                with np.errstate(divide="ignore", invalid="ignore"):
                    lg = np.where(rel > 0, np.log10(rel), np.nan)
                ok = np.isfinite(lg)
                self.lines(
                    "/control/h_total_rel_change_log10",
                    tt[ok],
                    lg[ok],
                    names="log₁₀ |ΔH|/|H|",
                    colors=(60, 60, 60),
                )

    def world(self) -> None:
        """3D: reference axes, the true body and the estimates turning in them, sun, nadir, Earth."""
        p = self.p
        eye = np.eye(3)
        self.static.append(("/world", rr.ViewCoordinates.FRD))  # LVLH: x along track, z nadir
        sub = "L" if p.is_lvlh else p.reference_frame
        what = ("velocity", "−orbit normal", "nadir") if p.is_lvlh else ("", "", "")
        self.static.append(
            (
                "/world/lvlh_axes",
                rr.Arrows3D(
                    vectors=eye * 1.7, colors=[(150, 150, 150)] * 3, radii=0.008, show_labels=False
                ),
            )
        )
        self.static.append(
            (
                "/world/lvlh_labels",
                rr.Points3D(
                    positions=eye * 1.85,
                    radii=0.001,
                    colors=[(120, 120, 120)] * 3,
                    labels=[f"{a}_{sub} {w}".strip() for a, w in zip("xyz", what, strict=True)],
                ),
            )
        )
        if p.is_lvlh:
            self.static.append(
                (
                    "/world/earth",
                    rr.Ellipsoids3D(
                        centers=[[0.0, 0.0, 9.0]],
                        half_sizes=[[6.5, 6.5, 6.5]],
                        colors=[S.EARTH_RGBA],
                        fill_mode="solid",
                        labels=["Earth (not to scale)"],
                        show_labels=False,
                    ),
                )
            )
            self.static.append(
                (
                    "/world/nadir",
                    rr.Arrows3D(
                        vectors=[[0.0, 0.0, 2.4]],
                        colors=[(40, 70, 140)],
                        radii=0.012,
                        labels=["nadir"],
                        show_labels=True,
                    ),
                )
            )
        span = p.time_span_ns()
        if span is None:
            return
        n_f = [f for f in p.filters if len(f.t_ns)]
        if p.truth_q_BL is not None and p.truth_t_ns is not None and len(p.truth_t_ns):
            tt = np.asarray(p.truth_t_ns, np.int64)
            # q_BL is passive (maps L components to B); Rerun wants the child (B) -> parent (L)
            # transform, v_L = C_LB v_B = R(q_BL).as_matrix() v_B, i.e. the same xyzw quaternion
            self.out.append(
                _Series("/world/body", tt, "transform", "sample", None, (np.asarray(p.truth_q_BL),))
            )
            self.static += [
                (
                    "/world/body/axes",
                    rr.Arrows3D(
                        vectors=eye, colors=list(S.AXIS_COLORS), radii=0.03, show_labels=False
                    ),
                ),
                (
                    "/world/body/labels",
                    rr.Points3D(
                        positions=eye * 1.1,
                        radii=0.001,
                        colors=list(S.AXIS_COLORS),
                        labels=["x_B", "y_B", "z_B"],
                    ),
                ),
                (
                    "/world/body/bus",
                    rr.Boxes3D(
                        half_sizes=[[0.2, 0.15, 0.12]],
                        colors=[(150, 150, 165, 110)],
                        fill_mode="solid",
                    ),
                ),
            ]
        for i, f in enumerate(n_f):
            rgb = filter_color(f.name, p.filters.index(f))
            if f.err_att_rad is not None and p.truth_q_BL is not None:
                idx = np.clip(np.searchsorted(p.truth_t_ns, f.t_ns), 0, len(p.truth_t_ns) - 1)
                k = magnification(p)
                q = magnified_q_BL(np.asarray(p.truth_q_BL)[idx], f.err_att_rad, k)
                tag = f"{f.label} ×{k:g}"
            elif f.est_euler_BL_rad is not None:
                q = euler_to_q_BL(f.est_euler_BL_rad)
                tag = f"{f.label} estimate"
            else:
                continue
            self.out.append(
                _Series(f"/world/est_{f.name}", f.t_ns, "transform", "sample", None, (q,))
            )
            # the labels stack above the x tip, one per filter, in the filter's colour
            tip = np.array([[1.35, 0.0, -0.3 * (i + 1)]])
            self.static += [
                (
                    f"/world/est_{f.name}/axes",
                    rr.Arrows3D(
                        vectors=eye * 0.95, colors=[rgb] * 3, radii=0.016, show_labels=False
                    ),
                ),
                (
                    f"/world/est_{f.name}/label",
                    rr.Points3D(positions=tip, radii=0.001, colors=[rgb], labels=[tag]),
                ),
            ]
        if p.sun_L is not None and p.truth_t_ns is not None:
            tt = np.asarray(p.truth_t_ns, np.int64)
            dark = np.zeros(len(tt), bool) if p.eclipse is None else np.asarray(p.eclipse, bool)
            vec = np.asarray(p.sun_L, np.float64) * 2.2
            fin = np.all(np.isfinite(vec), axis=1)
            for path, present, color, label in (
                ("/world/sun", fin & ~dark, S.SUN_COLOR, "sun"),
                (
                    "/world/sun_hidden",
                    fin & dark,
                    S.SUN_HIDDEN_COLOR,
                    "sun hidden: eclipse or outage",
                ),
            ):
                style = rr.Arrows3D.from_fields(
                    colors=[color], radii=[0.02], labels=[label], show_labels=True
                )
                self.out.append(_Series(path, tt, "arrows", "sample", style, (vec, present)))

    def run(self) -> _Collect:
        for i, f in enumerate(self.p.filters):
            self.filter(f, i)
        self.references()
        self.sensors()
        self.control()
        self.world()
        return self


# ----------------------------------------------------------------------------- emitting


def _shade_series(layout: Layout, products: ReplayProducts) -> list[_Series]:
    """Grey Measurements filling each view's y range during eclipses / outages (NaN between)."""
    if products.eclipse is None or products.truth_t_ns is None:
        return []
    iv = intervals_ns(products.truth_t_ns, products.eclipse)
    if not iv:
        return []
    t = np.array([x for a, b in iv for x in (a, b, b + 1)], np.int64)
    out = []
    for path, (lo, hi) in layout.shades.items():
        c, h = 0.5 * (lo + hi), 0.5 * (hi - lo)
        vals = np.tile([c, c, np.nan], len(iv))
        sig = np.tile([h, h, np.nan], len(iv))
        style = rr.Measurements.from_fields(
            names=["no sun (eclipse / outage)"],
            colors=[S.SHADE_RGBA],
            widths=[0.0],
            aggregation_policy="Off",
        )
        out.append(_Series(path, t, "band", "full", style, (vals, sig)))
    return out


def _emit(rec: rr.RecordingStream, s: _Series, res: Resolution) -> None:
    if s.style is not None:
        rec.log(s.path, s.style, static=True)
    rows = (
        res.rows(s.mode, s.t_ns, s.key())
        if s.kind != "transform" and s.kind != "arrows"
        else (res.rows(s.mode, s.t_ns, None))
    )
    rec.send_columns(s.path, indexes=_time(s.t_ns[rows]), columns=s.columns(rows))


def _md(text: str) -> str:
    """Plain text for a markdown document: field names like ``omega_BI_B_*`` are not emphasis."""
    for c in ("\\", "*", "_", "`", "[", "]", "<", ">"):
        text = text.replace(c, "\\" + c)
    return text


def _texts(
    products: ReplayProducts, res: Resolution, layout: Layout, budget: int | None, window_s
) -> dict[str, str]:
    p = products
    w = p.statistics_window_s()
    lines = []
    if p.summary_table:
        lines.append(p.summary_table)
    lines.append("")
    if w is not None:
        kind = (
            "a steady state found from the data"
            if p.window_found
            else (
                "**not a steady state**: none was found, so the views open on the second half"
                if p.has_truth
                else "the second half of the run (no truth to find a steady state)"
            )
        )
        lines.append(f"**Statistics window** {w[0]:.0f}–{w[1]:.0f} s: {kind}.")
    if window_s is not None:
        lines.append(
            f"**Drill-down file**: only {window_s[0]:g}–{window_s[1]:g} s of the run "
            f"({res.describe()}); the statistics above are the whole run's."
        )
    lines.append(
        "**Time resolution of this file**: lines "
        + (
            "every sample"
            if res.bucket_ns is None
            else f"min/max per {res.describe('minmax')} (envelopes exact)"
        )
        + f"; dots a regular subsample, {res.describe('dots')}; 3D every "
        f"{res.describe('sample')}"
        + (f"; size budget {budget / 1e6:g} MB" if budget is not None else "")
        + ". The Parquet table has every sample."
    )
    if p.notes:
        lines.append("")
        lines.append("**Notes**")
        lines += [f"- {_md(n)}" for n in p.notes]
    out = {"/summary": "\n\n".join(x for x in lines if x is not None)}
    if p.import_info or p.mapping_toml:
        parts = ["# Imported recording", ""]
        for k, val in sorted(p.import_info.items()):
            parts.append(f"- **{_md(k.removeprefix('import.'))}**: {_md(val)}")
        if p.mapping_toml:
            parts += ["", "## Mapping", "", f"```toml\n{p.mapping_toml}\n```"]
        if p.scenario_toml:
            parts += [
                "",
                "## Scenario (filled in by the import)",
                "",
                f"```toml\n{p.scenario_toml}\n```",
            ]
        out["/scenario"] = "\n".join(parts)
    elif p.scenario_toml:
        out["/scenario"] = f"```toml\n{p.scenario_toml}\n```"
    out["/world_key"] = layout.world_key
    return out


def _properties(
    products: ReplayProducts, res: Resolution, budget: int | None, window_s
) -> dict[str, str]:
    p = products
    props = {str(k): str(v) for k, v in sorted(p.properties.items())}
    props.setdefault("toolkit_version", __version__)
    props["truth_present"] = str(p.has_truth).lower()
    props["filters"] = ", ".join(f"{f.name} ({f.label})" for f in p.filters)
    w = p.statistics_window_s()
    if w is not None:
        props["steady_state_window_s"] = f"{w[0]:g} .. {w[1]:g}"
    props["statistics_window"] = window_words(p)
    props["display_units"] = (
        "angles deg, gyro bias deg/h, torque µN m, wheel momentum mN m s, total momentum N m s, "
        "scale factors ppm, misalignments mrad"
    )
    props["rerun_decimation"] = (
        "none (every sample logged)"
        if res.bucket_ns is None
        else f"min/max per {res.describe('minmax')} bucket (envelopes exact)"
    ) + f"; dots min/max per {res.describe('dots')}; 3D every {res.describe('sample')}"
    props["rerun_bucket_s"] = "0" if res.bucket_ns is None else f"{res.bucket_ns / NS_PER_S:g}"
    props["rerun_budget_bytes"] = "none" if budget is None else str(int(budget))
    if window_s is not None:
        props["rerun_window_s"] = f"{window_s[0]:g} .. {window_s[1]:g}"
    return props


def write_replay_rrd(
    path: Path,
    products: ReplayProducts,
    *,
    budget_bytes: int | None = DEFAULT_BUDGET_BYTES,
    window_s: tuple[float, float] | None = None,
    max_line_buckets: int | None = MAX_LINE_BUCKETS,
) -> Resolution:
    """Write ``products`` to the Rerun recording ``path`` (.rrd), with the default blueprint.

    ``budget_bytes``: the file stays within it for any duration (None: no limit): the
    finest min/max bucket whose estimated size fits is chosen, and if the written file
    still comes out larger, the next coarser one. An overview also keeps at most
    ``max_line_buckets`` buckets per line over the run (None: no such floor), because
    the web viewer decodes every row it is sent. ``window_s`` (t0, t1) in s on
    ``sim_time`` writes only that interval, at every sample when it fits the budget,
    for drilling down into a long run. Returns the resolution used.

    Written to a temporary name beside ``path`` and renamed at the end
    (``toolkit.atomic``), so a crash never leaves a half-written file under the final
    name. Raises ToolkitError (one line) when ``path`` cannot be written, ConfigError
    for a window without samples or a budget too small for even the coarsest bucket.
    """
    path = Path(path)
    if window_s is not None:
        try:
            products = crop(products, float(window_s[0]), float(window_s[1]))
        except ValueError as exc:
            raise ConfigError(f"--window {window_s[0]:g}:{window_s[1]:g}: {exc}") from None
        if products.time_span_ns() is None:
            raise ConfigError(
                f"--window {window_s[0]:g}:{window_s[1]:g}: no sample in that interval; give "
                "times in s on the recording's sim_time"
            )
    if budget_bytes is not None and budget_bytes <= 0:
        raise ConfigError(f"--rrd-budget-mb must be positive, got {budget_bytes / 1e6:g}")
    span = products.time_span_ns() or (0, 0)
    span_ns = max(1, span[1] - span[0])
    derived = derive(products)
    col = _Collect(products, derived).run()
    sizes = [
        (
            s.mode,
            len(s.t_ns),
            int(s.t_ns[-1] - s.t_ns[0]) if len(s.t_ns) else 0,
            median_dt_ns(s.t_ns),
            s.values_per_row(),
        )
        for s in col.out
    ]
    # an overview keeps at most MAX_LINE_BUCKETS buckets per line; a drill-down window, every
    # sample that fits the budget
    floor_ns = 0 if window_s is not None or not max_line_buckets else span_ns // max_line_buckets
    index, res = choose_bucket(sizes, span_ns, budget_bytes, min_bucket_ns=floor_ns)
    rid = recording_id_for(products)
    with atomic_path(path) as tmp:
        while True:
            bp, layout = build_blueprint(products, derived, res)
            with rrd_stream(tmp, rid, shown_as=path) as rec:
                rec.send_blueprint(bp, make_active=True, make_default=True)
                rec.send_recording_name(products.recording)
                for ent, arch in col.static:
                    rec.log(ent, arch, static=True)
                for s in col.out + _shade_series(layout, products):
                    _emit(rec, s, res)
                for ent, text in _texts(products, res, layout, budget_bytes, window_s).items():
                    rec.log(
                        ent, rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True
                    )
                rec.send_property(
                    "toolkit", rr.AnyValues(**_properties(products, res, budget_bytes, window_s))
                )
            size = tmp.stat().st_size
            if budget_bytes is None or size <= budget_bytes:
                return res
            if index + 1 >= LADDER_STEPS:
                raise ConfigError(
                    f"{path}: the .rrd needs {size / 1e6:.1f} MB even at the coarsest bucket "
                    f"({res.describe()}); raise --rrd-budget-mb above {budget_bytes / 1e6:g}"
                )
            index += 1
            res = resolution_at(index, span_ns)
