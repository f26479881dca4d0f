"""``toolkit covariance --rrd``: steady-state sigma against T_up as a Rerun recording.

T_up is its own timeline ``t_update`` (a duration in seconds), so the viewer
draws paper Figs. 1-2 as curves over T_up: per axis the attitude sigma before
and after a correction (deg), the sensor sigma and the required accuracy for
reference, the bias sigma (deg/s), and the Monte Carlo RMS points when the
study ran them. Written to a temporary file and renamed.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import polars as pl
import rerun as rr
import rerun.blueprint as rrb

from toolkit import DEG
from toolkit.viz.rrd_file import rrd_recording

AXES: tuple[str, str, str] = ("roll", "pitch", "yaw")
TIMELINE = "t_update"
COLORS = {
    "sigma_theta_prior": (230, 120, 30),
    "sigma_theta_post": (30, 120, 230),
    "sensor_sigma": (120, 120, 120),
    "required": (200, 30, 30),
    "mc_rms": (20, 160, 60),
    "sigma_bias_prior": (230, 120, 30),
    "sigma_bias_post": (30, 120, 230),
}


def _whole() -> rrb.VisibleTimeRange:
    return rrb.VisibleTimeRange(
        TIMELINE, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite()
    )


def _view(name: str, origin: str) -> rrb.TimeSeriesView:
    return rrb.TimeSeriesView(
        name=name,
        origin=origin,
        time_ranges=[_whole()],
        plot_legend=rrb.PlotLegend(corner="RightTop", visible=True),
    )


def blueprint() -> rrb.Blueprint:
    """Two tabs: attitude sigma per axis (Fig. 1) and bias sigma per axis (Fig. 2)."""
    return rrb.Blueprint(
        rrb.Tabs(
            rrb.Vertical(
                *(_view(f"σθ {ax} vs T_up (deg)", f"/attitude/{ax}") for ax in AXES),
                name="Attitude σ vs T_up",
            ),
            rrb.Vertical(
                *(_view(f"σb {ax} vs T_up (deg/s)", f"/bias/{ax}") for ax in AXES),
                name="Bias σ vs T_up",
            ),
        ),
        collapse_panels=True,
    )


def write_covariance_rrd(
    df: pl.DataFrame,
    path: Path,
    *,
    required_deg: float | None = None,
    best_t_update_s: float | None = None,
) -> None:
    """Write the study table ``df`` (from ``covariance_vs_update_interval``) to ``path`` (.rrd).

    Entities (deg, deg/s): ``/attitude/{axis}/sigma_theta_prior``,
    ``/attitude/{axis}/sigma_theta_post``, ``/attitude/{axis}/sensor_sigma``,
    ``/attitude/{axis}/required`` (when given), ``/attitude/{axis}/mc_rms`` (when
    the table has ``mc_rms_error``), ``/bias/{axis}/sigma_bias_prior`` and
    ``/bias/{axis}/sigma_bias_post``; ``/design_point`` a text note.
    """
    path = Path(path)
    with rrd_recording(path, "toolkit-covariance") as rec:
        rec.send_blueprint(blueprint(), make_active=True, make_default=True)
        for ax in AXES:
            g = df.filter(pl.col("axis") == ax).sort("t_update_s")
            t = g["t_update_s"].to_numpy()
            idx = [rr.TimeColumn(TIMELINE, duration=t)]
            series = {
                f"/attitude/{ax}/sigma_theta_prior": np.sqrt(g["p_theta_prior"].to_numpy()) / DEG,
                f"/attitude/{ax}/sigma_theta_post": np.sqrt(g["p_theta_post"].to_numpy()) / DEG,
                f"/attitude/{ax}/sensor_sigma": g["sigma_n"].to_numpy() / DEG,
                f"/bias/{ax}/sigma_bias_prior": np.sqrt(g["p_bias_prior"].to_numpy()) / DEG,
                f"/bias/{ax}/sigma_bias_post": np.sqrt(g["p_bias_post"].to_numpy()) / DEG,
            }
            if required_deg is not None:
                series[f"/attitude/{ax}/required"] = np.full(t.size, float(required_deg))
            for ent, vals in series.items():
                key = ent.rsplit("/", 1)[1]
                rec.log(ent, rr.SeriesLines(names=key, colors=[COLORS[key]]), static=True)
                rec.send_columns(ent, indexes=idx, columns=rr.Scalars.columns(scalars=vals))
            if "mc_rms_error" in g.columns:
                mc = g["mc_rms_error"].to_numpy()
                ok = np.isfinite(mc)
                if ok.any():
                    ent = f"/attitude/{ax}/mc_rms"
                    rec.log(
                        ent,
                        rr.SeriesPoints(names="Monte Carlo RMS", colors=[COLORS["mc_rms"]]),
                        static=True,
                    )
                    rec.send_columns(
                        ent,
                        indexes=[rr.TimeColumn(TIMELINE, duration=t[ok])],
                        columns=rr.Scalars.columns(scalars=mc[ok] / DEG),
                    )
        note = (
            f"largest T_up meeting {required_deg:g} deg (sigma_theta(+), all axes): "
            + ("none" if best_t_update_s is None else f"{best_t_update_s:g} s")
            if required_deg is not None
            and not (isinstance(required_deg, float) and math.isnan(required_deg))
            else "no requirement given"
        )
        rec.log("/design_point", rr.TextDocument(note), static=True)
