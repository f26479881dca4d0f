"""``toolkit montecarlo --rrd``: the ensemble against the filters' own sigma, as a Rerun recording.

Timeline ``sim_time`` (durations, int64 ns) like the replay recording. Per filter and axis
(``{f}`` the filter's name, ``{axis}`` roll, pitch, yaw; degrees):

- ``/montecarlo/{axis}/{f}/rms_error_deg``  RMS over runs of the attitude error
- ``/montecarlo/{axis}/{f}/mean_sigma_deg`` mean over runs of the reported 1 sigma
- ``/montecarlo/{axis}/{f}/spread_deg``     the 5-95 % envelope of the runs' errors
  (Measurements: the band between the quantiles), with ``spread_sigma_deg`` = ±1.645
  mean sigma, the envelope a consistent filter's runs fill
- ``/montecarlo/nees/{f}/attitude``, ``full``: the ensemble NEES (mean over runs, 3 and
  6 dof) with ``/montecarlo/nees/bounds_{dof}`` = ``chi2.ppf([0.025, 0.975], dof R) / R``
  for R runs (Bar-Shalom, Li & Kirubarajan, sec. 5.4)

Tabs: "RMS vs σ" (the whole run, both filters overlaid, zoomed to the steady state),
"Transient" (its own view), "Spread of the runs", "NEES", "Campaign" (the pooled table).
A consistent filter's RMS lies on its mean sigma, its spread on ±1.645 sigma, its NEES
inside the bounds. Written to a temporary file and renamed.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import rerun as rr
import rerun.blueprint as rrb
from scipy import special

from toolkit import DEG, NS_PER_S
from toolkit.viz.blueprint import readable_range, time_axis, whole_recording
from toolkit.viz.rrd_file import rrd_recording
from toolkit.viz.style import BAND_ALPHA, BOUND_COLOR, color_name, filter_color, lighter

AXES: tuple[str, str, str] = ("roll", "pitch", "yaw")
TIMELINE = "sim_time"
#: the spread envelope is the 5-95 % quantiles over runs: ±1.645 sigma for a Gaussian
SPREAD_Z = float(special.ndtri(0.95))


def _view(
    name: str, contents: list[str], *, y: tuple[float, float] | None, x: tuple[float, float] | None
) -> rrb.TimeSeriesView:
    return rrb.TimeSeriesView(
        name=name,
        origin="/",
        contents=contents,
        time_ranges=[whole_recording()],
        axis_y=None if y is None else rrb.ScalarAxis(range=readable_range(y), zoom_lock=False),
        axis_x=time_axis(x),
        plot_legend=rrb.PlotLegend(visible=False),  # the titles name the colours
    )


def _key(filters: list[str], labels: Mapping[str, str]) -> str:
    return ", ".join(f"{labels.get(f, f)} {color_name(f, i)}" for i, f in enumerate(filters))


def _steady_start_s(metrics: pl.DataFrame | None, t: np.ndarray) -> tuple[float, bool]:
    """Start of the steady state: the latest window start over runs and filters (else the
    second half of the run), and whether every run found its steady state from the data."""
    if metrics is not None and "window_t0_s" in metrics.columns and metrics.height:
        w = metrics["window_t0_s"].to_numpy().astype(float)
        w = w[np.isfinite(w)]
        found = "steady_state" in metrics.columns and bool(metrics["steady_state"].all())
        if w.size:
            return float(np.max(w)), found
    return float(t[0] + 0.5 * (t[-1] - t[0])), False


def _pooled_markdown(title: str, pooled: Mapping[str, Mapping[str, Mapping[str, float]]]) -> str:
    lines = [f"# {title}" if title else "# Monte Carlo", ""]
    if pooled:
        lines += [
            "| filter | axis | RMS error (deg) | RMS σ (deg) | RMS/σ | within 1σ | transient (s) |",
            "|---|---|---|---|---|---|---|",
        ]
        for f, axes in pooled.items():
            for ax, v in axes.items():
                lines.append(
                    f"| {f} | {ax} | {v['rms_error_deg']:.5f} | {v['sigma_deg']:.5f} | "
                    f"{v['ratio']:.3f} | {100 * v['within_1sigma']:.1f} % | "
                    f"{v['transient_mean_s']:.0f} |"
                )
        lines += ["", "Steady-state statistics pooled over the runs (each run's window)."]
    return "\n".join(lines)


def write_montecarlo_rrd(
    ensemble: pl.DataFrame,
    path: Path,
    *,
    title: str = "",
    labels: Mapping[str, str] | None = None,
    metrics: pl.DataFrame | None = None,
    pooled: Mapping[str, Any] | None = None,
) -> None:
    """Write the campaign's ensemble table (``CampaignResult.ensemble``) to ``path`` (.rrd).

    ``labels`` maps filter names to their display labels (the one label per filter);
    ``metrics`` (the per-run table) gives the steady-state start for the zoom and the
    transient view; ``pooled`` (label -> axis -> statistics) is shown as the campaign table.
    """
    path = Path(path)
    labels = dict(labels or {})
    filters = list(dict.fromkeys(ensemble["filter"].to_list()))
    groups = {f: ensemble.filter(pl.col("filter") == f).sort("t_s") for f in filters}
    t_all = groups[filters[0]]["t_s"].to_numpy()
    t0, t1 = float(t_all[0]), float(t_all[-1])
    steady, found = _steady_start_s(metrics, t_all)
    zoom = (
        "zoomed to the steady state" if found else "zoomed to the 2nd half (not every run settled)"
    )
    key = _key(filters, labels)
    with rrd_recording(path, "toolkit-montecarlo") as rec:
        rms_views, tr_views, spread_views = [], [], []
        for ax in AXES:
            hi_steady, hi_tr = 0.0, 0.0
            for f in filters:
                g = groups[f]
                t = g["t_s"].to_numpy()
                m = t >= steady
                for col in (f"rms_error_rad_{ax}", f"mean_sigma_rad_{ax}"):
                    v = g[col].to_numpy() / DEG
                    if np.isfinite(v[m]).any():
                        hi_steady = max(hi_steady, float(np.nanquantile(v[m], 0.99)))
                    if np.isfinite(v[~m]).any():
                        hi_tr = max(hi_tr, float(np.nanmax(v[~m])))
            rms_views.append(
                _view(
                    f"{ax.capitalize()}: ensemble RMS error (solid) and mean σ (light) (deg), "
                    f"{key} · {zoom}",
                    [
                        p
                        for f in filters
                        for p in (
                            f"/montecarlo/{ax}/{f}/rms_error_deg",
                            f"/montecarlo/{ax}/{f}/mean_sigma_deg",
                        )
                    ],
                    y=(0.0, 1.6 * hi_steady) if hi_steady > 0 else None,
                    x=None,
                )
            )
            tr_views.append(
                _view(
                    f"{ax.capitalize()} transient: ensemble RMS error (solid) and mean σ (light) (deg), {key}",
                    [
                        p
                        for f in filters
                        for p in (
                            f"/montecarlo/{ax}/{f}/rms_error_deg",
                            f"/montecarlo/{ax}/{f}/mean_sigma_deg",
                        )
                    ],
                    y=(0.0, 1.1 * max(hi_tr, hi_steady)) if max(hi_tr, hi_steady) > 0 else None,
                    x=(t0, min(t1, steady + max(60.0, 0.1 * (steady - t0)))),
                )
            )
            # one y range per axis for every filter: the spreads are compared side by side
            top = 0.0
            for f in filters:
                g = groups[f]
                m = g["t_s"].to_numpy() >= steady
                if not m.any():
                    continue
                lo = g[f"err_p05_rad_{ax}"].to_numpy()[m] / DEG
                hi = g[f"err_p95_rad_{ax}"].to_numpy()[m] / DEG
                s = SPREAD_Z * g[f"mean_sigma_rad_{ax}"].to_numpy()[m] / DEG
                top = max(top, float(np.nanquantile(np.abs(np.r_[lo, hi]), 0.99)))
                top = max(top, float(np.nanquantile(s, 0.99)))
            for f in filters:
                spread_views.append(
                    _view(
                        f"{labels.get(f, f)} {ax}: 5–95 % of the runs' errors (band) and "
                        f"±1.645 mean σ (grey) (deg)",
                        [
                            f"/montecarlo/{ax}/{f}/spread_deg",
                            f"/montecarlo/{ax}/{f}/spread_sigma_deg",
                        ],
                        y=(-1.3 * top, 1.3 * top) if top > 0 else None,
                        x=None,
                    )
                )
        nees_views = []
        runs = int(ensemble["nees_runs"].max()) if "nees_runs" in ensemble.columns else 0
        for key_col, dof, what in (("nees_att_mean", 3, "attitude"), ("nees_mean", 6, "full")):
            have = [
                f
                for f in filters
                if key_col in groups[f].columns and np.isfinite(groups[f][key_col].to_numpy()).any()
            ]
            if not have or runs < 1:
                continue
            lo, hi = special.chdtri(dof * runs, [0.975, 0.025]) / runs
            nees_views.append(
                _view(
                    f"Ensemble NEES, {what} ({dof} dof), mean over {runs} runs: {_key(have, labels)}; "
                    f"grey: 95 % bounds {lo:.2f}–{hi:.2f}",
                    [f"/montecarlo/nees/{f}/{what}" for f in have]
                    + [f"/montecarlo/nees/bounds_{dof}"],
                    y=(0.0, max(2.0 * hi, 1.5 * dof)),
                    x=(steady, t1),
                )
            )
        tabs = [
            rrb.Vertical(*rms_views, name="RMS vs σ"),
            rrb.Vertical(*tr_views, name="Transient"),
            rrb.Grid(*spread_views, grid_columns=len(filters), name="Spread of the runs"),
        ]
        if nees_views:
            tabs.append(rrb.Vertical(*nees_views, name="NEES"))
        tabs.append(rrb.TextDocumentView(name="Campaign", origin="/campaign"))
        rec.send_blueprint(
            rrb.Blueprint(rrb.Tabs(*tabs, active_tab=0), collapse_panels=True),
            make_active=True,
            make_default=True,
        )
        rec.log(
            "/campaign",
            rr.TextDocument(
                _pooled_markdown(title, pooled or {}), media_type=rr.MediaType.MARKDOWN
            ),
            static=True,
        )
        for i, f in enumerate(filters):
            rgb = filter_color(f, i)
            lab = labels.get(f, f)
            g = groups[f]
            t_ns = np.round(g["t_s"].to_numpy() * NS_PER_S).astype(np.int64)
            idx = [rr.TimeColumn(TIMELINE, duration=t_ns.astype("timedelta64[ns]"))]
            for ax in AXES:
                for name, col, color, width in (
                    ("rms_error_deg", f"rms_error_rad_{ax}", rgb, 1.8),
                    ("mean_sigma_deg", f"mean_sigma_rad_{ax}", lighter(rgb, 0.5), 3.0),
                ):
                    ent = f"/montecarlo/{ax}/{f}/{name}"
                    what = "RMS error" if name.startswith("rms") else "mean σ"
                    rec.log(
                        ent,
                        rr.SeriesLines(
                            names=f"{lab} {what}",
                            colors=[color],
                            widths=[width],
                            aggregation_policy="MinMax",
                        ),
                        static=True,
                    )
                    rec.send_columns(
                        ent,
                        indexes=idx,
                        columns=rr.Scalars.columns(scalars=g[col].to_numpy() / DEG),
                    )
                lo = g[f"err_p05_rad_{ax}"].to_numpy() / DEG
                hi = g[f"err_p95_rad_{ax}"].to_numpy() / DEG
                ok = np.isfinite(lo) & np.isfinite(hi)
                ent = f"/montecarlo/{ax}/{f}/spread_deg"
                rec.log(
                    ent,
                    rr.Measurements.from_fields(
                        names=[f"{lab} 5–95 % of the runs"],
                        colors=[(*rgb, BAND_ALPHA)],
                        widths=[0.5],
                    ),
                    static=True,
                )
                rec.send_columns(
                    ent,
                    indexes=[rr.TimeColumn(TIMELINE, duration=t_ns[ok].astype("timedelta64[ns]"))],
                    columns=rr.Measurements.columns(
                        values=0.5 * (lo[ok] + hi[ok]), variances=(0.5 * (hi[ok] - lo[ok])) ** 2
                    ),
                )
                s = SPREAD_Z * g[f"mean_sigma_rad_{ax}"].to_numpy() / DEG
                ent = f"/montecarlo/{ax}/{f}/spread_sigma_deg"
                rec.log(
                    ent,
                    rr.SeriesLines(
                        names=["+1.645 mean σ", "−1.645 mean σ"],
                        colors=[BOUND_COLOR] * 2,
                        widths=[1.5] * 2,
                        aggregation_policy="MinMax",
                    ),
                    static=True,
                )
                rec.send_columns(
                    ent, indexes=idx, columns=rr.Scalars.columns(scalars=np.stack([s, -s], axis=1))
                )
            for key_col, what in (("nees_att_mean", "attitude"), ("nees_mean", "full")):
                if key_col not in g.columns:
                    continue
                v = g[key_col].to_numpy()
                ok = np.isfinite(v)
                if not ok.any():
                    continue
                ent = f"/montecarlo/nees/{f}/{what}"
                rec.log(
                    ent,
                    rr.SeriesLines(
                        names=f"{lab} NEES {what}",
                        colors=[rgb],
                        widths=[1.5],
                        aggregation_policy="MinMax",
                    ),
                    static=True,
                )
                rec.send_columns(
                    ent,
                    indexes=[rr.TimeColumn(TIMELINE, duration=t_ns[ok].astype("timedelta64[ns]"))],
                    columns=rr.Scalars.columns(scalars=v[ok]),
                )
        if runs >= 1:
            tb = np.round(np.array([t0, t1]) * NS_PER_S).astype(np.int64)
            for dof in (3, 6):
                lo, hi = special.chdtri(dof * runs, [0.975, 0.025]) / runs
                ent = f"/montecarlo/nees/bounds_{dof}"
                rec.log(
                    ent,
                    rr.SeriesLines(
                        names=[f"95 % bounds ({dof} dof, {runs} runs)"] * 2,
                        colors=[BOUND_COLOR] * 2,
                        widths=[1.5] * 2,
                    ),
                    static=True,
                )
                rec.send_columns(
                    ent,
                    indexes=[rr.TimeColumn(TIMELINE, duration=tb.astype("timedelta64[ns]"))],
                    columns=rr.Scalars.columns(scalars=np.array([[lo, hi], [lo, hi]])),
                )
