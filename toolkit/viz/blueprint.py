"""The default Rerun blueprint of a replay: one tab per question, the answer first.

Tabs, in order (the first is what a newcomer sees on opening the file):

1. "Errors vs 1σ"   per axis and filter: the error on its own ±1σ band, with the
                    closed-form ±σ(+) (one filter per view, so bands never blend)
2. "σ vs closed form" per axis: every filter's reported 1σ and the closed-form σ(+)
                    and σ(−), on a tight scale
3. "Transient"      per axis: errors and ±1σ of every filter before the steady state
4. "Bias"           per axis: estimated against true bias; bias error ±1σ per filter;
                    the moving mean of (e_b/σ_b)² (the bias half of the state)
5. "Consistency"    moving-window NEES and NIS with their chi-square bounds, per-axis RMS
                    of the normalized innovations, NIS per correction with its bounds
6. "Innovations"    per axis and filter: innovations on their predicted ±1σ band
7. "Sensors"        sensor − truth per axis; the no-sun flag
8. "Control"        torque, pointing error, wheel and total angular momentum, error angle
9. "Calibration"    a calibrating filter's gyro scale factors and misalignments (if any)
10. "3D"            truth and estimates (error magnified), sun, nadir, Earth, eclipse cue
11. "Summary"       the summary table, the window rule, notes; the scenario or mapping
12. "Estimates"     estimated Euler angles per filter (what exists without truth)

Every time axis opens on its useful range: the statistics window for errors, σ,
consistency, innovations and estimates (titled "steady state" only when the summary
found one from the data, else "2nd half, not a steady state"), the start of the run for
the transient, the whole run for bias, sensors, control and calibration. Every y axis
opens on a range computed from the data over that window, so a transient never
flattens the rest; zooming out shows everything (each view's query spans the whole
recording). Eclipse and sun-sensor outage intervals are shaded grey on every time plot
(:data:`SHADE_ROOT`); the bucket of the min/max decimation is stated in the titles.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from toolkit import DEG, HOUR, NS_PER_S
from toolkit.viz.decimation import Resolution
from toolkit.viz.products import ReplayProducts
from toolkit.viz.series import (
    Derived,
    calibration_display,
    magnification,
    robust_abs,
    unwrapped_deg,
)
from toolkit.viz.style import color_name

#: attitude axes, in column order of every (N, 3) attitude array
AXES: tuple[str, str, str] = ("roll", "pitch", "yaw")
TIMELINE = "sim_time"
#: name of the first tab (the browser test looks for it)
ERRORS_TAB = "Errors vs 1σ"
#: entity root of the eclipse shades, one per view: /shade/{view key}
SHADE_ROOT = "/shade"
#: one deg/h in rad/s (gyro biases are read in deg/h)
DEG_PER_H = DEG / HOUR


@dataclass
class Layout:
    """What the blueprint needs the writer to log for it: the shades' y ranges (entity ->
    (lo, hi) in the view's unit) and the key of the 3D view (markdown)."""

    shades: dict[str, tuple[float, float]] = field(default_factory=dict)
    world_key: str = ""


def whole_recording(timeline: str = TIMELINE) -> rrb.VisibleTimeRange:
    """Visible time range covering all of ``timeline`` (infinite start and end)."""
    return rrb.VisibleTimeRange(
        timeline, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite()
    )


def time_axis(x_s: tuple[float, float] | None) -> rrb.TimeAxis:
    """The x axis opening on [x_s] (s; a duration timeline) or on the whole recording (None).

    The viewer's default for a view that is not told otherwise follows the time cursor,
    and a recording opened at its end would show only its last seconds.
    """
    if x_s is None:
        inf = rrb.TimeRangeBoundary.infinite()
        return rrb.TimeAxis(view_range=rr.TimeRange(start=inf, end=inf))
    return rrb.TimeAxis(
        view_range=rr.TimeRange(
            start=rrb.TimeRangeBoundary.absolute(seconds=float(x_s[0])),
            end=rrb.TimeRangeBoundary.absolute(seconds=float(x_s[1])),
        )
    )


class _Views:
    """Builds time-series views that remember the shade each one asks for."""

    def __init__(self, products: ReplayProducts, layout: Layout):
        self.p = products
        self.layout = layout
        self.has_shade = products.eclipse is not None and bool(np.any(products.eclipse))

    def view(
        self,
        key: str,
        name: str,
        contents: list[str],
        *,
        y: tuple[float, float] | None,
        x: tuple[float, float] | None = None,
        legend: str | None = None,
        shade: bool = True,
        height_px: float = 190.0,
    ) -> rrb.TimeSeriesView:
        """A time-series view: ``contents`` (entity paths), initial y range ``y`` (widened by
        :func:`readable_range` for a plot about ``height_px`` tall), time range ``x`` (s;
        None: the whole run); legend in the corner ``legend`` or hidden (the title then
        names the colours)."""
        contents = list(contents)
        if y is not None:
            y = readable_range(y, height_px)
        if shade and self.has_shade and y is not None:
            path = f"{SHADE_ROOT}/{key}"
            self.layout.shades[path] = (float(y[0]), float(y[1]))
            contents.append(path)
        return rrb.TimeSeriesView(
            name=name,
            origin="/",
            contents=contents,
            time_ranges=[whole_recording()],
            axis_y=None if y is None else rrb.ScalarAxis(range=y, zoom_lock=False),
            axis_x=time_axis(x),
            plot_legend=rrb.PlotLegend(corner=legend or "RightTop", visible=legend is not None),
        )


# ----------------------------------------------------------------------------- ranges

#: the viewer labels y ticks only at multiples of a power of ten, and only when they are
#: at least about this far apart (px); a range between two such steps shows "0" alone
MIN_LABEL_PX: float = 20.0
#: a range is widened at most this much for its labels
MAX_WIDEN: float = 2.5


def readable_range(y: tuple[float, float], height_px: float = 190.0) -> tuple[float, float]:
    """``y`` widened (never narrowed) until at least two labelled ticks fall inside it.

    The viewer's plot draws labelled ticks at multiples of 10^k spaced at least
    MIN_LABEL_PX apart; a range of ±93 on a 180 px plot gets ticks every 100 and shows
    only "0". The range is widened to the next multiples of that step (symmetric ranges
    stay symmetric), so the axis reads -100, 0, 100; by at most MAX_WIDEN, else it is
    left as it is.
    """
    lo, hi = float(y[0]), float(y[1])
    if not (np.isfinite(lo) and np.isfinite(hi)) or hi <= lo:
        return (lo, hi)
    orig = (lo, hi)
    symmetric = abs(lo + hi) <= 1e-9 * (hi - lo)
    for _ in range(4):
        w = hi - lo
        step = 10.0 ** np.ceil(np.log10(MIN_LABEL_PX * w / max(height_px, 1.0)))
        inside = np.floor(hi / step + 1e-9) - np.ceil(lo / step - 1e-9) + 1
        if inside >= 2:
            # a plot too short for the next decade keeps its range (fewer labels, not a
            # flattened curve)
            return (lo, hi) if hi - lo <= MAX_WIDEN * (orig[1] - orig[0]) else orig
        if symmetric:
            lo, hi = -1.06 * step, 1.06 * step
        else:
            lo = min(lo, np.floor(lo / step) * step - 0.06 * step)
            hi = max(hi, np.ceil(hi / step) * step + 0.06 * step)
    return orig


def _mask(t_ns: np.ndarray, x_s: tuple[float, float] | None) -> np.ndarray:
    t = np.asarray(t_ns, np.float64) / NS_PER_S
    if x_s is None:
        return np.ones(len(t), bool)
    return (t >= x_s[0]) & (t <= x_s[1])


def _sym(half: float) -> tuple[float, float] | None:
    return (-half, half) if np.isfinite(half) and half > 0 else None


def _span(lo: float, hi: float, pad: float = 0.1, top: float = 0.0) -> tuple[float, float] | None:
    """[lo, hi] padded by ``pad`` of its width each side (and ``top`` more above)."""
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return None
    if hi <= lo:
        d = abs(hi) * 0.1 or 1.0
        return (lo - d, hi + d)
    d = hi - lo
    return (lo - pad * d, hi + (pad + top) * d)


def steady_state_range(
    products: ReplayProducts, axis: int, *, bias: bool = False
) -> tuple[float, float] | None:
    """Initial y range of an error view: the steady state, not the initial transient.

    ±max(4 median sigma, 1.2 |error|_99.9%) over the statistics window, all filters
    together, in the logged unit (deg, or deg/h with ``bias``). None if nothing to go on.
    """
    scale = DEG_PER_H if bias else DEG
    win = products.statistics_window_s()
    sig_hi, err_hi = 0.0, 0.0
    for f in products.filters:
        if len(f.t_ns) == 0:
            continue
        m = _mask(f.t_ns, win)
        if not m.any():
            continue
        sigma = (f.sigma_bias_rad_s if bias else f.sigma_att_rad)[m, axis] / scale
        sigma = sigma[np.isfinite(sigma)]
        if len(sigma):
            # the typical sigma: a dropout's growing sigma (eclipse yaw) must not flatten the view
            sig_hi = max(sig_hi, float(np.median(sigma)))
        err = f.err_bias_rad_s if bias else f.err_att_rad
        if err is not None:
            err_hi = max(err_hi, robust_abs(err[m, axis] / scale))
    return _sym(max(4.0 * sig_hi, 1.2 * err_hi))


def robust_range(
    products: ReplayProducts,
    series: list[tuple[np.ndarray | None, np.ndarray | None]],
    *,
    from_zero: bool = False,
    window: tuple[float, float] | None | str = "statistics",
) -> tuple[float, float] | None:
    """±1.2 x the 99.9 % quantile of |value| over the window (``(0, ...)`` with ``from_zero``).

    ``series`` is (t_ns (N,), values (N,) or (N, k)) pairs in the logged unit. None
    (auto-scale) when there is nothing finite and non-zero to go on.
    """
    win = products.statistics_window_s() if window == "statistics" else window
    hi = 0.0
    for t_ns, v in series:
        if t_ns is None or v is None or len(t_ns) == 0:
            continue
        hi = max(hi, robust_abs(np.asarray(v, np.float64)[_mask(t_ns, win)]))
    if not np.isfinite(hi) or hi <= 0.0:
        return None
    return (0.0, 1.2 * hi) if from_zero else (-1.2 * hi, 1.2 * hi)


def _quantile_span(
    series: list[tuple[np.ndarray, np.ndarray]], win: tuple[float, float] | None, q: float = 0.001
) -> tuple[float, float]:
    """(q, 1 - q) quantiles of the finite values over the window, all series together."""
    vals = [np.asarray(v, np.float64)[_mask(t, win)].ravel() for t, v in series if len(t)]
    a = np.concatenate(vals) if vals else np.zeros(0)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return (np.nan, np.nan)
    return float(np.quantile(a, q)), float(np.quantile(a, 1.0 - q))


def _all_zero(v: np.ndarray | None) -> bool:
    """True for a column that is absent or identically zero (an importer's fill, not data)."""
    return v is None or not np.any(np.asarray(v) != 0.0)


def transient_span_s(products: ReplayProducts) -> tuple[float, float] | None:
    """The part of the run before the statistics window, plus a margin (s)."""
    span = products.time_span_ns()
    win = products.statistics_window_s()
    if span is None or win is None:
        return None
    t0 = span[0] / NS_PER_S
    end = win[0] if products.window_found else t0 + 0.5 * (span[1] - span[0]) / NS_PER_S
    end = min(span[1] / NS_PER_S, end + max(60.0, 0.1 * (end - t0)))
    return (t0, end) if end > t0 else None


# ----------------------------------------------------------------------------- words


def window_words(products: ReplayProducts) -> str:
    """How the statistics window is named in titles: honest about a fallback."""
    if products.window_found:
        return "steady state"
    return "2nd half, not a steady state" if products.has_truth else "2nd half (no truth)"


def colour_key(filters) -> str:  # noqa: ANN001 - list[FilterProducts]
    """'SSKF blue, EKF orange': the legend of a multi-filter view, said in its title."""
    return ", ".join(f"{f.label} {color_name(f.name, i)}" for i, f in enumerate(filters))


def _fmt_stat(x: float, spec: str = ".2f") -> str:
    return format(x, spec) if np.isfinite(x) else "–"


def tight_sigma_span(products: ReplayProducts, axis: int) -> tuple[float, float]:
    """[lo, hi] (deg) around the steady values of one axis' sigma: every filter's 5 % and
    50 % quantiles over the statistics window outside eclipses, and the closed-form
    sigma(+) and sigma(-), so that a 2 % difference between them shows (a transient or an
    eclipse leaves the plot at the top)."""
    win = products.statistics_window_s()
    vals: list[float] = []
    for f in products.filters:
        m = _mask(f.t_ns, win)
        if products.eclipse is not None and products.truth_t_ns is not None and len(f.t_ns):
            tt = products.truth_t_ns
            i = np.clip(np.searchsorted(tt, f.t_ns), 0, len(tt) - 1)
            m &= ~np.asarray(products.eclipse)[i]
        s = f.sigma_att_rad[m, axis] / DEG
        s = s[np.isfinite(s)]
        if s.size:
            # the low quantile and the median: a slowly converging EKF's early sigma (its
            # high quantile) would widen the scale the comparison needs
            vals += [float(np.quantile(s, q)) for q in (0.05, 0.5)]
    cf = products.closed_form()
    if cf is not None:
        vals += [float(cf[0][axis]) / DEG, float(cf[1][axis]) / DEG]
    if not vals:
        return (np.nan, np.nan)
    lo, hi = min(vals), max(vals)
    # at least 3 % of the level wide: a flat line is not magnified into noise
    pad = max(0.5 * (0.03 * hi - (hi - lo)), 0.0)
    return lo - pad, hi + pad


# ----------------------------------------------------------------------------- the tabs


class _Tabs:
    """One method per tab of the default blueprint (module doc)."""

    def __init__(self, products: ReplayProducts, derived: Derived, res: Resolution):
        self.p = products
        self.d = derived
        self.res = res
        self.layout = Layout()
        self.v = _Views(products, self.layout)
        self.fs = products.filters
        self.win = products.statistics_window_s()
        self.words = window_words(products)
        self.dec = res.note("minmax", self.fs[0].t_ns if self.fs else None)
        self.cf_owner = next(
            (f.name for f in self.fs if f.analytic_sigma_post_rad is not None), None
        )

    def errors(self) -> rrb.Grid:
        """Per axis (rows) and filter (columns): the error on its own ±1σ band."""
        p, fs = self.p, self.fs
        views = []
        for j, axis in enumerate(AXES):
            y = steady_state_range(p, j)
            for f in fs:
                base = f"/att_error/{axis}/{f.name}"
                contents = [f"{base}/sigma_band_deg", f"{base}/error_deg"]
                if self.cf_owner is not None:
                    contents.append(f"/att_error/{axis}/{self.cf_owner}/analytic_sigma_post_deg")
                what = "error ±1σ" if p.has_truth else "±1σ (no truth)"
                grey = ", grey σ(+)" if self.cf_owner is not None else ""
                views.append(
                    self.v.view(
                        f"err_{axis}_{f.name}",
                        f"{f.label} {axis} {what}{grey} (deg) · {self.words}{self.dec}",
                        contents,
                        y=y,
                        x=self.win,
                    )
                )
        return rrb.Grid(*views, grid_columns=max(1, len(fs)), name=ERRORS_TAB)

    def sigma(self) -> rrb.Vertical:
        """Per axis: every filter's reported sigma and the closed forms, on a tight scale."""
        p, fs = self.p, self.fs
        cf = p.closed_form()
        views = []
        for j, axis in enumerate(AXES):
            lo, hi = tight_sigma_span(p, j)
            contents = [f"/sigma/{axis}/{f.name}/sigma_deg" for f in fs]
            if cf is not None:
                contents += [
                    f"/sigma/{axis}/closed_form_post_deg",
                    f"/sigma/{axis}/closed_form_prior_deg",
                ]
            views.append(
                self.v.view(
                    f"sigma_{axis}",
                    f"{axis.capitalize()} reported 1σ (deg): {colour_key(fs)}"
                    + ("; closed-form σ(+) dark grey, σ(−) light grey" if cf is not None else "")
                    + f" · tight scale · {self.words}{self.dec}",
                    contents,
                    y=_span(lo, hi, 0.25),
                    x=self.win,
                )
            )
        return rrb.Vertical(*views, name="σ vs closed form")

    def transient(self) -> rrb.Vertical:
        """Per axis: errors and ±1σ lines of every filter before the statistics window."""
        p, fs = self.p, self.fs
        tr = transient_span_s(p)
        first = "before the steady state" if p.window_found else "first half of the run"
        views = []
        for j, axis in enumerate(AXES):
            series, contents = [], []
            for f in fs:
                series.append((f.t_ns, f.sigma_att_rad[:, j] / DEG))
                contents.append(f"/att_error/{axis}/{f.name}/sigma_deg")
                if f.err_att_rad is not None:
                    series.append((f.t_ns, f.err_att_rad[:, j] / DEG))
                    contents.append(f"/att_error/{axis}/{f.name}/error_deg")
            hi = max((robust_abs(s[_mask(t, tr)], 1.0) for t, s in series if len(t)), default=0.0)
            views.append(
                self.v.view(
                    f"transient_{axis}",
                    f"{axis.capitalize()} {'error and ' if p.has_truth else ''}±1σ lines (deg), "
                    f"{first}: {colour_key(fs)}{self.dec}",
                    contents,
                    y=_sym(1.1 * hi),
                    x=tr,
                )
            )
        return rrb.Vertical(*views, name="Transient")

    def bias(self) -> rrb.Vertical:
        """Per axis: estimates against the true bias, and each filter's bias error ±1σ; the
        moving mean of (e_b/sigma_b)^2 (the bias half of the state)."""
        p, fs, d = self.p, self.fs, self.d
        views = []
        for j, axis in enumerate(AXES):
            est = [(f.t_ns, f.bias_B_rad_s[:, j] / DEG_PER_H) for f in fs]
            truth = p.true_bias_B_rad_s is not None and p.truth_t_ns is not None
            if truth:
                est.append((p.truth_t_ns, p.true_bias_B_rad_s[:, j] / DEG_PER_H))
            lo, hi = _quantile_span(est, self.win)
            contents = [f"/bias/{axis}/{f.name}/estimate_deg_per_h" for f in fs]
            if truth:
                contents.append(f"/bias/{axis}/true_deg_per_h")
            views.append(
                self.v.view(
                    f"bias_est_{axis}",
                    f"Gyro bias {'xyz'[j]} (deg/h): {colour_key(fs)}"
                    + (", truth black" if truth else "")
                    + self.dec,
                    contents,
                    y=_span(lo, hi, 0.15),
                )
            )
            yb = steady_state_range(p, j, bias=True)
            for f in fs:
                base = f"/bias_error/{axis}/{f.name}"
                views.append(
                    self.v.view(
                        f"bias_err_{axis}_{f.name}",
                        f"{f.label} bias {'xyz'[j]} {'error ' if p.has_truth else ''}±1σ "
                        f"(deg/h){self.dec}",
                        [f"{base}/sigma_band_deg_per_h"]
                        + ([f"{base}/error_deg_per_h"] if f.err_bias_rad_s is not None else []),
                        y=yb,
                    )
                )
        parts: list = [rrb.Grid(*views, grid_columns=1 + len(fs))]
        have = [f for f in fs if d.filters[f.name].bias_nees is not None]
        if have:
            means = ", ".join(
                f"{f.label} {_fmt_stat(d.filters[f.name].bias_nees_mean)}" for f in have
            )
            vals = [
                (d.filters[f.name].bias_nees.t_ns, d.filters[f.name].bias_nees.mean) for f in have
            ]
            hi = max(2.0, 1.2 * _quantile_span(vals, None, 0.002)[1])
            parts.append(
                self.v.view(
                    "bias_nees",
                    f"Bias consistency: moving mean of (e_b/σ_b)² per axis ({colour_key(have)}), "
                    f"1 if consistent (black); mean over the {self.words}: {means}",
                    [f"/bias/consistency/{f.name}/nbe2" for f in have]
                    + ["/bias/consistency/expected"],
                    y=(0.0, hi),
                    height_px=90.0,
                )
            )
        return rrb.Vertical(*parts, row_shares=[4, 1][: len(parts)], name="Bias")

    def consistency(self) -> rrb.Vertical:
        """Moving-window NEES and NIS with their bounds, per-axis RMS of the normalized
        innovations, NIS per correction with its per-sample bounds."""
        fs, d = self.fs, self.d
        parts: list = []
        shares: list[float] = []
        nees_f = [f for f in fs if d.filters[f.name].nees is not None]
        if nees_f:
            dof = nees_f[0].nees_dof
            ups = [float(np.nanmax(d.filters[f.name].nees.hi)) for f in nees_f]
            means = [
                _quantile_span(
                    [(d.filters[f.name].nees.t_ns, d.filters[f.name].nees.mean)], self.win, 0.005
                )[1]
                for f in nees_f
            ]
            top = max([*ups, *[m for m in means if np.isfinite(m)], 2.0 * dof])
            parts.append(
                self.v.view(
                    "nees",
                    f"NEES ({dof} dof) moving mean over {d.nees_window_s:.0f} s: "
                    f"{colour_key(nees_f)}; grey: 95 % bounds for n_eff = {d.nees_n_eff:.0f} "
                    f"independent samples (NEES correlation time {d.nees_tau_s:.0f} s)",
                    [f"/consistency/{f.name}/nees_mean" for f in nees_f]
                    + ["/consistency/nees_mean_bounds"],
                    y=(0.0, 1.15 * top),
                    x=self.win,
                    height_px=150.0,
                )
            )
            shares.append(3)
        nis_f = [f for f in fs if len(d.filters[f.name].nis.mean)]
        if nis_f:
            ups = [float(np.nanmax(d.filters[f.name].nis.hi)) for f in nis_f]
            parts.append(
                self.v.view(
                    "nis",
                    f"NIS moving mean over {d.nis_window} corrections: {colour_key(nis_f)}; "
                    "grey: its 95 % χ² bounds (dof = axes used)",
                    [f"/consistency/{f.name}/nis_mean" for f in nis_f]
                    + [f"/consistency/{nis_f[0].name}/nis_mean_bounds"],
                    y=(0.0, 1.6 * max(ups)),
                    x=self.win,
                    height_px=150.0,
                )
            )
            shares.append(3)
            inn = []
            for j, axis in enumerate(AXES):
                have = [f for f in fs if d.filters[f.name].innov[j] is not None]
                if not have:
                    continue
                hi = max(float(np.nanmax(np.sqrt(d.filters[f.name].innov[j].hi))) for f in have)
                inn.append(
                    self.v.view(
                        f"innov_rms_{axis}",
                        f"{axis.capitalize()} RMS(innovation/σ) over {d.nis_window}, 1 if consistent",
                        [f"/consistency/{axis}/{f.name}/innov_rms" for f in have]
                        + [f"/consistency/{axis}/innov_rms_bounds"],
                        y=(0.0, max(2.0, 1.4 * hi)),
                        x=self.win,
                        height_px=90.0,
                    )
                )
            if inn:
                parts.append(rrb.Horizontal(*inn))
                shares.append(2)
            inside = ", ".join(
                f"{f.label} {100 * d.filters[f.name].nis_inside:.1f} %"
                for f in nis_f
                if np.isfinite(d.filters[f.name].nis_inside)
            )
            ups = [hi for f in nis_f for _, hi in f.nis_bounds.values()]
            parts.append(
                self.v.view(
                    "nis_raw",
                    f"NIS per correction ({colour_key(nis_f)}), 95 % bounds grey: inside "
                    f"{inside} over the {self.words}" + self.res.note("dots", nis_f[0].nis_t_ns),
                    [f"/consistency/{f.name}/nis" for f in nis_f]
                    + [f"/consistency/{nis_f[0].name}/nis_bounds"],
                    y=(0.0, 1.6 * max(ups)) if ups else None,
                    x=self.win,
                    height_px=150.0,
                )
            )
            shares.append(3)
        return rrb.Vertical(*parts, row_shares=shares or None, name="Consistency")

    def innovations(self) -> rrb.Grid:
        """Per axis and filter: the innovations (dots) on their predicted ±1σ band."""
        fs = self.fs
        views = []
        for j, axis in enumerate(AXES):
            sig = [
                float(np.nanmedian(f.innovation_sigma_rad[_mask(f.nis_t_ns, self.win), j]))
                for f in fs
                if np.isfinite(f.innovation_sigma_rad[_mask(f.nis_t_ns, self.win), j]).any()
            ]
            res_hi = [
                robust_abs(f.innovation_rad[_mask(f.nis_t_ns, self.win), j] / DEG) for f in fs
            ]
            # a rejected innovation is the outlier to see: it stays on the plot
            rej_hi = [
                float(np.nanmax(np.abs(f.innovation_rad[f.rejected[:, j], j]))) / DEG
                for f in fs
                if f.rejected[:, j].any()
                and np.isfinite(f.innovation_rad[f.rejected[:, j], j]).any()
            ]
            half = max(
                [4.0 * s / DEG for s in sig]
                + [1.2 * r for r in res_hi]
                + [1.1 * r for r in rej_hi]
                + [0.0]
            )
            for f in fs:
                if not np.isfinite(f.innovation_rad[:, j]).any():
                    continue
                base = f"/innovation/{axis}/{f.name}"
                views.append(
                    self.v.view(
                        f"innov_{axis}_{f.name}",
                        f"{f.label} {axis} innovation, predicted ±1σ (deg), rejected red"
                        + self.res.note("dots", f.nis_t_ns),
                        [f"{base}/sigma_band_deg", f"{base}/residual_deg", f"{base}/rejected_deg"],
                        y=_sym(half),
                        x=self.win,
                    )
                )
        return rrb.Grid(*views, grid_columns=max(1, len(fs)), name="Innovations")

    def sensors(self) -> rrb.Vertical | None:
        """Sensor − truth per axis, and the no-sun flag."""
        p = self.p
        views, shares = [], []
        if p.meas_error_rad is not None and p.meas_t_ns is not None:
            for j, axis in enumerate(AXES):
                e = p.meas_error_rad[:, j] / DEG
                if not np.isfinite(e).any():
                    continue
                views.append(
                    self.v.view(
                        f"sensor_{axis}",
                        f"{axis.capitalize()} sensor − truth (deg)"
                        + self.res.note("dots", p.meas_t_ns),
                        [f"/sensors/meas_error/{axis}_deg"],
                        y=robust_range(p, [(p.meas_t_ns, e)], window=None),
                        height_px=140.0,
                    )
                )
                shares.append(3)
        if p.eclipse is not None:
            views.append(
                self.v.view(
                    "no_sun",
                    "No sun for the sun sensor: eclipse or outage (1 = no sun)",
                    ["/sensors/eclipse"],
                    y=(-0.15, 1.15),
                    height_px=90.0,
                )
            )
            shares.append(2)
        return rrb.Vertical(*views, row_shares=shares, name="Sensors") if views else None

    def control(self) -> rrb.Grid | None:
        """Torque, pointing, wheel and total momentum, momentum conservation, error angle."""
        p, fs = self.p, self.fs
        frame = p.reference_frame
        views = []
        xyz = ": x red, y green, z blue"
        if not _all_zero(p.torque_B_Nm):
            views.append(
                self.v.view(
                    "torque",
                    f"Control torque (µN m, body){xyz}" + self.res.note("minmax", p.control_t_ns),
                    ["/control/torque_B_uNm"],
                    y=robust_range(p, [(p.control_t_ns, p.torque_B_Nm * 1e6)]),
                )
            )
        if p.pointing_error_rad is not None:
            title = (
                f"Pointing error: true Euler angles B rel. {frame} (deg)"
                if p.is_lvlh
                else f"True attitude: Euler angles B rel. {frame} (deg, 3-2-1)"
            )
            views.append(
                self.v.view(
                    "pointing",
                    f"{title}: roll red, pitch green, yaw blue"
                    + self.res.note("minmax", p.truth_t_ns),
                    ["/control/pointing_error_deg"],
                    # zoom only where the command is zero (LVLH): a bench attitude is large
                    y=robust_range(p, [(p.truth_t_ns, p.pointing_error_rad / DEG)])
                    if p.is_lvlh
                    else None,
                )
            )
        if not _all_zero(p.wheel_momentum_B_Nms):
            views.append(
                self.v.view(
                    "wheels",
                    f"Wheel momentum (mN m s, body){xyz}" + self.res.note("minmax", p.control_t_ns),
                    ["/control/wheel_momentum_B_mNms"],
                    y=robust_range(p, [(p.control_t_ns, p.wheel_momentum_B_Nms * 1e3)]),
                )
            )
        # an importer fills the momentum with zeros when the source has none: nothing to show
        if not _all_zero(p.h_total_I):
            lo, hi = _quantile_span([(p.truth_t_ns, p.h_total_I)], None, 0.0)
            views.append(
                self.v.view(
                    "h_total",
                    f"Total angular momentum (N m s, ECI){xyz}"
                    + self.res.note("minmax", p.truth_t_ns),
                    ["/control/h_total_I_Nms"],
                    y=_span(lo, hi, 0.1),
                )
            )
            rel = np.asarray(p.h_total_rel_change, np.float64)
            pos = rel[np.isfinite(rel) & (rel > 0)]
            if pos.size:
                lg = np.log10(pos)
                views.append(
                    self.v.view(
                        "h_rel",
                        "Momentum conservation: log₁₀ |H(t) − H(0)| / |H(0)|"
                        + self.res.note("minmax", p.truth_t_ns),
                        ["/control/h_total_rel_change_log10"],
                        y=_span(float(lg.min()), float(lg.max()), 0.1),
                    )
                )
        have = [f for f in fs if f.err_angle_rad is not None]
        if have:
            views.append(
                self.v.view(
                    "error_angle",
                    f"Total attitude error angle (deg): {colour_key(have)} · {self.words}{self.dec}",
                    [f"/att_error/total/{f.name}/angle_deg" for f in have],
                    y=robust_range(
                        p, [(f.t_ns, f.err_angle_rad / DEG) for f in have], from_zero=True
                    ),
                )
            )
        return rrb.Grid(*views, grid_columns=2, name="Control") if views else None

    def calibration(self) -> rrb.Grid | None:
        """A calibrating filter's gyro scale factors (ppm) and misalignments (mrad), ±1σ."""
        p = self.p
        cal_f = [f for f in self.fs if f.calibration is not None and len(f.calibration_names)]
        if not cal_f:
            return None
        views = []
        for k, state in enumerate(cal_f[0].calibration_names):
            nm, unit, scale, title = calibration_display(state)
            series = [(f.calibration_t_ns, f.calibration[:, k] * scale) for f in cal_f]
            lo, hi = _quantile_span(series, self.win, 0.01)
            if p.true_calibration is not None:
                tv = float(p.true_calibration[k]) * scale
                lo, hi = min(lo, tv), max(hi, tv)
            sig = [
                float(np.nanmedian(f.calibration_sigma[_mask(f.calibration_t_ns, self.win), k]))
                * scale
                for f in cal_f
            ]
            s = max([x for x in sig if np.isfinite(x)] + [0.0])
            contents = []
            for f in cal_f:
                contents += [
                    f"/calibration/{nm}/{f.name}/band_{unit}",
                    f"/calibration/{nm}/{f.name}/estimate_{unit}",
                ]
            if p.true_calibration is not None:
                contents.append(f"/calibration/{nm}/true_{unit}")
            views.append(
                self.v.view(
                    f"cal_{nm}",
                    f"{title} ({unit}): {colour_key(cal_f)} estimate ±1σ"
                    + (", truth black" if p.true_calibration is not None else "")
                    + self.res.note("minmax", cal_f[0].calibration_t_ns),
                    contents,
                    y=_span(lo - 3 * s, hi + 3 * s, 0.1),
                )
            )
        return rrb.Grid(*views, grid_columns=3, name="Calibration")

    def world(self) -> rrb.Vertical:
        """The 3D view, and its key (a 3D view has no legend)."""
        p, fs = self.p, self.fs
        frame = p.reference_frame
        key = [
            "**3D**, the time cursor's instant (scrub or play the time line); axes of "
            + ("LVLH: x velocity, y −orbit normal, z nadir" if p.is_lvlh else f"the {frame} frame"),
            "thin grey: reference axes; red/green/blue: true body axes x_B, y_B, z_B",
        ]
        if p.truth_q_BL is not None and any(f.err_att_rad is not None for f in fs):
            key.append(
                f"estimated body axes with the attitude error magnified ×{magnification(p):g}: "
                + colour_key(fs)
            )
        elif fs:
            key.append(f"estimated body axes (no truth): {colour_key(fs)}")
        if p.sun_L is not None:
            key.append("yellow: sun direction; dark grey: sun hidden (eclipse or sensor outage)")
        else:
            key.append(f"no sun arrow: {p.sun_note or 'the recording has no scenario'}")
        if p.is_lvlh:
            key.append("blue sphere below: Earth (not to scale); dark blue arrow: nadir")
        self.layout.world_key = "\n".join(f"- {k}" for k in key)
        return rrb.Vertical(
            rrb.Spatial3DView(
                name="3D",
                origin="/world",
                # LVLH is x along track, y -orbit normal, z nadir: look from the +y side and
                # above (up is -z), so that x points right, nadir down and y at the viewer
                eye_controls=rrb.EyeControls3D(
                    position=(2.0, 4.0, -1.7),
                    look_target=(0.3, 0.0, 0.5),
                    eye_up=(0.0, 0.0, -1.0),
                ),
            ),
            rrb.TextDocumentView(name="Key", origin="/world_key"),
            row_shares=[4, 1],
            name="3D",
        )

    def summary(self) -> rrb.Horizontal:
        return rrb.Horizontal(
            rrb.TextDocumentView(name="Summary", origin="/summary"),
            rrb.TextDocumentView(
                name="Import and mapping" if self.p.mapping_toml else "Scenario",
                origin="/scenario",
            ),
            name="Summary",
        )

    def estimates(self) -> rrb.Grid | None:
        """Estimated Euler angles, one view per filter (inside a view the colour is the axis)."""
        p = self.p
        have = [f for f in self.fs if f.est_euler_BL_rad is not None]
        if not have:
            return None
        y = robust_range(p, [(f.t_ns, unwrapped_deg(f.est_euler_BL_rad)) for f in have])
        views = [
            self.v.view(
                f"est_{f.name}",
                f"{f.label} estimate rel. {p.reference_frame} (deg): roll red, pitch green, "
                f"yaw blue · {self.words}{self.dec}",
                [f"/estimate/{f.name}/euler_BL_deg"],
                y=y if p.is_lvlh else None,
                x=self.win,
            )
            for f in have
        ]
        return rrb.Grid(*views, grid_columns=len(views), name="Estimates")


def build_blueprint(
    products: ReplayProducts, derived: Derived, res: Resolution
) -> tuple[rrb.Blueprint, Layout]:
    """The default blueprint for ``products`` (views for absent data are left out), and what
    the writer must log for it (the shades, the 3D key)."""
    t = _Tabs(products, derived, res)
    tabs = [t.errors(), t.sigma(), t.transient(), t.bias(), t.consistency(), t.innovations()]
    tabs += [x for x in (t.sensors(), t.control(), t.calibration()) if x is not None]
    tabs += [t.world(), t.summary()]
    est = t.estimates()
    if est is not None:
        tabs.append(est)
    bp = rrb.Blueprint(
        rrb.Tabs(*tabs, active_tab=0),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed"),
        auto_layout=False,
        auto_views=False,
    )
    return bp, t.layout


__all__ = [
    "AXES",
    "ERRORS_TAB",
    "SHADE_ROOT",
    "Layout",
    "build_blueprint",
    "robust_range",
    "steady_state_range",
    "transient_span_s",
    "readable_range",
    "time_axis",
    "whole_recording",
    "window_words",
]
