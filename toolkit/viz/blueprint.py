"""The default Rerun blueprint of a replay: one tab per question, the answer first.

Tabs, in order (the first is what a newcomer sees on opening the file):

1. "Errors vs 1σ"  per axis, both filters' attitude error with their ±1σ band
                   and the SSKF's analytic steady-state ±σ (deg)
2. "Bias"          gyro-bias error with ±1σ per axis (deg/h)
3. "Consistency"   NEES and NIS with their 95 % chi-square bounds; innovations
4. "Sensors"       measurement error (sensor − truth) per axis; eclipse state
5. "Control"       torque, pointing error, wheel and total angular momentum
6. "3D"            the true body axes in LVLH
7. "Summary"       the summary table and the scenario
8. "Estimates"     estimated Euler angles and gyro bias (what exists without truth)

Every time-series view shows the whole ``sim_time`` range: the viewer's
default for a view that is not told otherwise follows the time cursor, and a
replay opened at its end would show only the last seconds.
"""

from __future__ import annotations

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from toolkit import DEG, HOUR, NS_PER_S
from toolkit.viz.products import ReplayProducts

#: attitude axes, in column order of every (N, 3) attitude array
AXES: tuple[str, str, str] = ("roll", "pitch", "yaw")
TIMELINE = "sim_time"
#: name of the first tab (the browser test looks for it)
ERRORS_TAB = "Errors vs 1σ"
#: legend corner of the zoomed error views: over the (clipped) initial transient, not
#: over the steady state the view is zoomed to
STEADY_LEGEND = "LeftTop"


def whole_recording() -> rrb.VisibleTimeRange:
    """Visible time range covering all of ``sim_time`` (infinite start and end)."""
    return rrb.VisibleTimeRange(
        TIMELINE, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite()
    )


def series_view(
    name: str,
    origin: str,
    contents: str | list[str] = "$origin/**",
    y_range: tuple[float, float] | None = None,
    legend: str = "RightTop",
) -> rrb.TimeSeriesView:
    """A time-series view over the whole recording (legend in the ``legend`` corner)."""
    return rrb.TimeSeriesView(
        name=name,
        origin=origin,
        contents=contents,
        time_ranges=[whole_recording()],
        axis_y=None if y_range is None else rrb.ScalarAxis(range=y_range, zoom_lock=False),
        axis_x=rrb.TimeAxis(
            view_range=rr.TimeRange(
                start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite()
            )
        ),
        plot_legend=rrb.PlotLegend(corner=legend, visible=True),
    )


def steady_state_range(
    products: ReplayProducts, axis: int, *, bias: bool = False
) -> tuple[float, float] | None:
    """Initial y range of an error view: the steady state, not the initial transient.

    A replay starts a few degrees off and converges to about 0.01 deg, so an
    auto-scaled plot shows only the transient. The range is
    ±max(4 median sigma, 1.2 |error|_99.9%) over the steady-state window (the second
    half of the run when the window is unknown), both filters together, in the
    logged unit (deg, or deg/h with ``bias``); the transient leaves the plot at
    the top and bottom, and zooming out shows it. None if nothing to go on.
    """
    scale = DEG / HOUR if bias else DEG
    sig_hi, err_hi = 0.0, 0.0
    for f in products.filters:
        t_s = np.asarray(f.t_ns, np.float64) / NS_PER_S
        if len(t_s) == 0:
            continue
        if products.steady_state_window_s is not None:
            lo, hi = products.steady_state_window_s
        else:
            lo, hi = 0.5 * (t_s[0] + t_s[-1]), t_s[-1]
        win = (t_s >= lo) & (t_s <= hi)
        if not win.any():
            continue
        sigma = (f.sigma_bias_rad_s if bias else f.sigma_att_rad)[win, axis] / scale
        sigma = sigma[np.isfinite(sigma)]
        if len(sigma):
            # the typical sigma: a dropout's growing sigma (eclipse yaw) must not flatten the view
            sig_hi = max(sig_hi, float(np.median(sigma)))
        err = f.err_bias_rad_s if bias else f.err_att_rad
        if err is not None:
            e = np.abs(err[win, axis]) / scale
            e = e[np.isfinite(e)]
            if len(e):
                err_hi = max(err_hi, float(np.quantile(e, 0.999)))
    half = max(4.0 * sig_hi, 1.2 * err_hi)
    if not np.isfinite(half) or half <= 0.0:
        return None
    return (-half, half)


def _window(products: ReplayProducts, t_s: np.ndarray) -> np.ndarray:
    """Mask of the steady-state window (the second half of ``t_s`` when it is unknown)."""
    if products.steady_state_window_s is not None:
        lo, hi = products.steady_state_window_s
    else:
        lo, hi = 0.5 * (t_s[0] + t_s[-1]), t_s[-1]
    return (t_s >= lo) & (t_s <= hi)


def robust_range(
    products: ReplayProducts,
    series: list[tuple[np.ndarray | None, np.ndarray | None]],
    *,
    from_zero: bool = False,
) -> tuple[float, float] | None:
    """Initial y range of a view whose initial transient would flatten the rest.

    ``series`` is (t_ns (N,), values (N,) or (N, k)) pairs in the logged unit.
    The range is ±1.2 x the 99.9 % quantile of |value| over the steady-state
    window (all series and columns together), or (0, that) with ``from_zero``.
    None (auto-scale) when there is nothing finite and non-zero to go on.
    """
    hi = 0.0
    for t_ns, v in series:
        if t_ns is None or v is None or len(t_ns) == 0:
            continue
        win = _window(products, np.asarray(t_ns, np.float64) / NS_PER_S)
        a = np.abs(np.asarray(v, np.float64)[win])
        a = a[np.isfinite(a)]
        if len(a):
            hi = max(hi, float(np.quantile(a, 0.999)))
    if not np.isfinite(hi) or hi <= 0.0:
        return None
    return (0.0, 1.2 * hi) if from_zero else (-1.2 * hi, 1.2 * hi)


def _all_zero(v: np.ndarray | None) -> bool:
    """True for a column that is absent or identically zero (an importer's fill, not data)."""
    return v is None or not np.any(np.asarray(v) != 0.0)


def _upper_range(upper_bounds: list[float], factor: float) -> tuple[float, float] | None:
    """(0, factor x the largest chi-square upper bound), None without bounds."""
    finite = [float(b) for b in upper_bounds if np.isfinite(b) and b > 0]
    return (0.0, factor * max(finite)) if finite else None


def _shared_nees_bounds(products: ReplayProducts) -> list[str]:
    """NEES bound entities to show: one when every filter has the same (dof, bounds)."""
    have = [f for f in products.filters if f.nees is not None and f.nees_bounds is not None]
    if len({(f.nees_dof, tuple(f.nees_bounds)) for f in have}) == 1:
        have = have[:1]  # identical lines: one legend entry, not one per filter
    return [f"/consistency/{f.name}/nees_bounds" for f in have]


def build_blueprint(products: ReplayProducts) -> rrb.Blueprint:
    """The default blueprint for ``products`` (views for absent data are left out)."""
    truth = products.has_truth
    what = "error vs ±1σ" if truth else "±1σ (no truth in the recording)"
    names = [f.name for f in products.filters]
    frame = products.reference_frame

    def each(template: str) -> list[str]:
        # Rerun's query language has no single-segment wildcard: spell out every filter
        return [template.format(f=n) for n in names]

    # The fallback ±1σ lines and P(−) are logged but left out of the default views: the
    # band draws the same envelope, and a dozen legend entries would cover the plot.
    errors = rrb.Vertical(
        *[
            series_view(
                f"{axis.capitalize()} {what} (deg), zoomed to the steady state",
                f"/att_error/{axis}",
                [
                    "$origin/**",
                    *each(f"- /att_error/{axis}/{{f}}/sigma_deg"),
                    *each(f"- /att_error/{axis}/{{f}}/analytic_sigma_prior_deg"),
                ],
                steady_state_range(products, j),
                legend=STEADY_LEGEND,
            )
            for j, axis in enumerate(AXES)
        ],
        name=ERRORS_TAB,
    )
    bias = rrb.Vertical(
        *[
            series_view(
                f"{axis.capitalize()} gyro-bias {'error vs ' if truth else ''}±1σ (deg/h)",
                f"/bias_error/{axis}",
                ["$origin/**", *each(f"- /bias_error/{axis}/{{f}}/sigma_deg_per_h")],
                steady_state_range(products, j, bias=True),
                legend=STEADY_LEGEND,
            )
            for j, axis in enumerate(AXES)
        ],
        name="Bias",
    )
    consistency_views: list = []
    if any(f.nees is not None for f in products.filters):
        consistency_views.append(
            series_view(
                "NEES with 95 % bounds",
                "/consistency",
                [*each("/consistency/{f}/nees"), *_shared_nees_bounds(products)],
                # zoomed to the bounds: the initial transient is off the scale
                _upper_range([f.nees_bounds[1] for f in products.filters if f.nees_bounds], 3.0),
            )
        )
    consistency_views.append(
        series_view(
            "NIS with 95 % bounds",
            "/consistency",
            [*each("/consistency/{f}/nis"), *each("/consistency/{f}/nis_bounds")],
            _upper_range([hi for f in products.filters for _, hi in f.nis_bounds.values()], 2.0),
        )
    )
    consistency_views.append(
        rrb.Horizontal(
            *[
                series_view(
                    f"{axis.capitalize()} innovation ±1σ (deg)",
                    f"/innovation/{axis}",
                    ["$origin/**", *each(f"- /innovation/{axis}/{{f}}/sigma_deg")],
                )
                for axis in AXES
            ]
        )
    )
    consistency = rrb.Vertical(*consistency_views, name="Consistency")

    sensors = rrb.Vertical(
        *[
            series_view(
                f"{axis.capitalize()} sensor − truth (deg)", f"/sensors/meas_error/{axis}_deg"
            )
            for axis in AXES
        ],
        # the flag is 0/1: a fixed range keeps both levels and the step visible
        series_view(
            "No sun for the sun sensor: eclipse or outage (1 = no sun)",
            "/sensors/eclipse",
            y_range=(-0.15, 1.15),
        ),
        row_shares=[3, 3, 3, 2],
        name="Sensors",
    )
    control_views = []
    if not _all_zero(products.torque_B_Nm):
        control_views.append(
            series_view(
                "Control torque (N m, body), zoomed to the steady state",
                "/control/torque_B_Nm",
                y_range=robust_range(products, [(products.control_t_ns, products.torque_B_Nm)]),
            )
        )
    if products.pointing_error_rad is not None:
        control_views.append(
            series_view(
                f"Pointing error: true Euler angles B rel. {frame} (deg)"
                if products.is_lvlh
                else f"True attitude: Euler angles B rel. {frame} (deg, 3-2-1)",
                "/control/pointing_error_deg",
                # zoom only where the command is zero (LVLH): a bench attitude is large
                y_range=robust_range(
                    products, [(products.truth_t_ns, products.pointing_error_rad / DEG)]
                )
                if products.is_lvlh
                else None,
            )
        )
    if not _all_zero(products.wheel_momentum_B_Nms):
        control_views.append(
            series_view("Wheel momentum (N m s, body)", "/control/wheel_momentum_B_Nms")
        )
    # an importer fills the momentum with zeros when the source has none: nothing to show
    if not _all_zero(products.h_total_I):
        control_views.append(
            series_view("Total angular momentum (N m s, ECI)", "/control/h_total_I_Nms")
        )
        control_views.append(
            series_view(
                "Total angular momentum: relative change |H(t) − H(0)| / |H(0)|",
                "/control/h_total_rel_change",
            )
        )
    if any(f.err_angle_rad is not None for f in products.filters):
        control_views.append(
            series_view(
                "Total error angle (deg), zoomed to the steady state",
                "/att_error/total",
                y_range=robust_range(
                    products,
                    [
                        (f.t_ns, None if f.err_angle_rad is None else f.err_angle_rad / DEG)
                        for f in products.filters
                    ],
                    from_zero=True,
                ),
            )
        )
    control = rrb.Grid(*control_views, grid_columns=2, name="Control")
    world = rrb.Spatial3DView(
        # a tab's title is its view's name: keep it short (the labels say which axes are which)
        name="3D",
        origin="/world",
        # LVLH is x along track, y -orbit normal, z nadir: look from behind, left and above
        # (up is -z) so that nadir points down the screen
        eye_controls=rrb.EyeControls3D(
            position=(-2.6, -2.2, -1.6), look_target=(0.4, 0.0, 0.4), eye_up=(0.0, 0.0, -1.0)
        ),
    )
    summary = rrb.Horizontal(
        rrb.TextDocumentView(name="Summary", origin="/summary"),
        rrb.TextDocumentView(name="Scenario", origin="/scenario"),
        name="Summary",
    )
    # one column per filter: inside a view the colour is the axis (roll/x red, pitch/y green,
    # yaw/z blue), so two filters in one view would be six lines in three colours
    estimates = rrb.Grid(
        *[
            series_view(
                f"{f.label}: estimated roll, pitch, yaw rel. {frame} (deg)",
                f"/estimate/{f.name}/euler_BL_deg",
            )
            for f in products.filters
        ],
        *[
            series_view(
                f"{f.label}: estimated gyro bias (deg/h, body)",
                f"/estimate/{f.name}/bias_B_deg_per_h",
            )
            for f in products.filters
        ],
        grid_columns=max(1, len(products.filters)),
        name="Estimates",
    )
    tabs = [errors, bias, consistency]
    if products.meas_error_rad is not None or products.eclipse is not None:
        tabs.append(sensors)
    if control_views:
        tabs.append(control)
    tabs += [world, summary, estimates]
    return rrb.Blueprint(
        rrb.Tabs(*tabs, active_tab=0),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed"),
        auto_layout=False,
        auto_views=False,
    )
