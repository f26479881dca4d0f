"""``toolkit montecarlo --rrd``: ensemble RMS error against the filters' mean sigma over time.

Timeline ``sim_time`` (durations, int64 ns) like the replay recording; per
filter and axis ``/montecarlo/{filter}/{axis}/rms_error`` (RMS over runs of
the attitude error, deg) and ``/montecarlo/{filter}/{axis}/mean_sigma`` (mean
over runs of the reported 1 sigma, deg). A consistent filter's two curves lie
on top of each other after the transient. Written to a temporary file and renamed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import rerun as rr
import rerun.blueprint as rrb

from toolkit import DEG, NS_PER_S
from toolkit.viz.rrd_file import rrd_recording

AXES: tuple[str, str, str] = ("roll", "pitch", "yaw")
TIMELINE = "sim_time"
COLORS = {"rms_error": (30, 120, 230), "mean_sigma": (230, 120, 30)}


def _view(name: str, origin: str) -> rrb.TimeSeriesView:
    whole = rrb.VisibleTimeRange(
        TIMELINE, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite()
    )
    return rrb.TimeSeriesView(
        name=name,
        origin=origin,
        time_ranges=[whole],
        plot_legend=rrb.PlotLegend(corner="RightTop", visible=True),
    )


def write_montecarlo_rrd(ensemble: pl.DataFrame, path: Path, *, title: str = "") -> None:
    """Write the campaign's ensemble table (``CampaignResult.ensemble``) to ``path`` (.rrd)."""
    path = Path(path)
    filters = list(dict.fromkeys(ensemble["filter"].to_list()))
    with rrd_recording(path, "toolkit-montecarlo") as rec:
        bp = rrb.Blueprint(
            rrb.Tabs(
                *(
                    rrb.Vertical(
                        *(
                            _view(
                                f"{f} {ax}: ensemble RMS vs mean σ (deg)", f"/montecarlo/{f}/{ax}"
                            )
                            for ax in AXES
                        ),
                        name=f"{f}: RMS vs σ",
                    )
                    for f in filters
                )
            ),
            collapse_panels=True,
        )
        rec.send_blueprint(bp, make_active=True, make_default=True)
        if title:
            rec.log("/campaign", rr.TextDocument(title), static=True)
        for f in filters:
            g = ensemble.filter(pl.col("filter") == f).sort("t_s")
            t_ns = np.round(g["t_s"].to_numpy() * NS_PER_S).astype(np.int64)
            idx = [rr.TimeColumn(TIMELINE, duration=t_ns.astype("timedelta64[ns]"))]
            for ax in AXES:
                for key, col in (
                    ("rms_error", f"rms_error_rad_{ax}"),
                    ("mean_sigma", f"mean_sigma_rad_{ax}"),
                ):
                    ent = f"/montecarlo/{f}/{ax}/{key}"
                    rec.log(ent, rr.SeriesLines(names=key, colors=[COLORS[key]]), static=True)
                    rec.send_columns(
                        ent,
                        indexes=idx,
                        columns=rr.Scalars.columns(scalars=g[col].to_numpy() / DEG),
                    )
