"""``toolkit covariance --rrd``: steady-state sigma against T_up as a Rerun recording.

T_up is its own timeline ``T_up`` (a duration in seconds: the x axis reads "+10s"), so
the viewer draws paper Figs. 1-2 as curves over T_up. Per axis (degrees; bias in deg/h,
as the replay views):

- ``/attitude/{axis}/sigma_theta_post``, ``sigma_theta_prior``: the attitude sigma after
  and before a correction; ``required`` the required accuracy; ``mc_rms`` the Monte Carlo
  RMS points when the study ran them; ``sensor_sigma`` the sensor sigma (logged for
  reference, left out of the default view: it is several times larger and would squeeze
  the curves into the bottom of the plot)
- ``/attitude/zeta_percent/{axis}``: sigma(-)/sigma(+) - 1 in percent (the factor zeta - 1
  of docs/model.md eqs. 15-17), where the two curves that coincide on any common scale differ
- ``/bias/{axis}/sigma_bias_post``, ``sigma_bias_prior`` (deg/h)
- ``/design/chosen`` a vertical line at the chosen T_up (the largest meeting the
  requirement) and ``/design/scenario`` at the scenario's; ``/attitude/{axis}/chosen`` a
  marker on sigma(+) there; ``/design_point`` the choice in words

The views are zoomed to the requirement (a tight linear scale: the viewer has no log
axis) and name their colours in the title. Written to a temporary file and renamed.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import polars as pl
import rerun as rr
import rerun.blueprint as rrb

from toolkit import DEG, HOUR, NS_PER_S
from toolkit.viz.blueprint import readable_range, time_axis, whole_recording
from toolkit.viz.rrd_file import rrd_recording

AXES: tuple[str, str, str] = ("roll", "pitch", "yaw")
TIMELINE = "T_up"
DEG_PER_H = DEG / HOUR
COLORS = {
    "sigma_theta_prior": (230, 120, 30),  # orange
    "sigma_theta_post": (30, 120, 230),  # blue
    "sensor_sigma": (120, 120, 120),
    "required": (200, 30, 30),  # red
    "mc_rms": (20, 160, 60),  # green
    "sigma_bias_prior": (230, 120, 30),
    "sigma_bias_post": (30, 120, 230),
    "chosen": (0, 0, 0),
    "scenario": (150, 150, 150),
}
AXIS_COLORS = ((214, 39, 40), (44, 160, 44), (31, 119, 180))
NAMES = {
    "sigma_theta_post": "σθ(+) after a correction",
    "sigma_theta_prior": "σθ(−) before a correction",
    "sensor_sigma": "sensor σ",
    "required": "requirement",
    "sigma_bias_post": "σb(+)",
    "sigma_bias_prior": "σb(−)",
}


def _view(name: str, contents: list[str], y: tuple[float, float] | None, height: float = 190.0):
    return rrb.TimeSeriesView(
        name=name,
        origin="/",
        contents=contents,
        time_ranges=[whole_recording(TIMELINE)],
        axis_y=None
        if y is None
        else rrb.ScalarAxis(range=readable_range(y, height), zoom_lock=False),
        axis_x=time_axis(None),
        plot_legend=rrb.PlotLegend(visible=False),  # the titles name the colours
    )


def _time(t_s: np.ndarray) -> list[rr.TimeColumn]:
    t_ns = np.round(np.asarray(t_s, np.float64) * NS_PER_S).astype(np.int64)
    return [rr.TimeColumn(TIMELINE, duration=t_ns.astype("timedelta64[ns]"))]


def _zeta_percent(g: pl.DataFrame) -> np.ndarray:
    """sigma(-)/sigma(+) - 1 (%) per row: zeta - 1 (docs/model.md eqs. 15-17)."""
    return 100.0 * (np.sqrt(g["p_theta_prior"].to_numpy() / g["p_theta_post"].to_numpy()) - 1.0)


def _finite(x: float | None) -> bool:
    return x is not None and isinstance(x, (int, float)) and math.isfinite(x)


def write_covariance_rrd(
    df: pl.DataFrame,
    path: Path,
    *,
    required_deg: float | None = None,
    best_t_update_s: float | None = None,
    scenario_t_update_s: float | None = None,
) -> None:
    """Write the study table ``df`` (from ``covariance_vs_update_interval``) to ``path`` (.rrd).

    ``best_t_update_s`` is the chosen T_up (the largest meeting ``required_deg`` on every
    axis, ``covariance.largest_t_update_meeting``), ``scenario_t_update_s`` the scenario's;
    each is marked when given.
    """
    path = Path(path)
    req = float(required_deg) if _finite(required_deg) else None
    best = float(best_t_update_s) if _finite(best_t_update_s) else None
    scen = float(scenario_t_update_s) if _finite(scenario_t_update_s) else None
    per_axis = {ax: df.filter(pl.col("axis") == ax).sort("t_update_s") for ax in AXES}
    sens = {ax: float(per_axis[ax]["sigma_n"][0]) / DEG for ax in AXES}
    # the attitude views' top: the requirement's neighbourhood, not the sensor sigma
    prior_max = max(float(np.sqrt(per_axis[ax]["p_theta_prior"].max())) / DEG for ax in AXES)
    top = 1.15 * (min(prior_max, 3.0 * req) if req else prior_max)
    if req:
        top = max(top, 1.3 * req)
    z_top = max(float(np.max(_zeta_percent(per_axis[ax]))) for ax in AXES)
    marks = []
    if best is not None:
        marks.append(f"chosen T_up = {best:g} s black")
    if scen is not None and scen != best:
        marks.append(f"scenario's {scen:g} s grey")
    mark_words = ("; " + ", ".join(marks)) if marks else ""
    att_views, bias_views = [], []
    for ax in AXES:
        contents = [f"/attitude/{ax}/{k}" for k in ("sigma_theta_post", "sigma_theta_prior")]
        words = "σθ(+) blue, σθ(−) orange"
        if req:
            contents.append(f"/attitude/{ax}/required")
            words += f", requirement {req:g}° red"
        if (
            "mc_rms_error" in df.columns
            and np.isfinite(per_axis[ax]["mc_rms_error"].to_numpy()).any()
        ):
            contents.append(f"/attitude/{ax}/mc_rms")
            words += ", Monte Carlo RMS green"
        contents += ["/design/chosen", "/design/scenario", f"/attitude/{ax}/chosen"]
        att_views.append(
            _view(
                f"{ax.capitalize()} attitude σ vs T_up (deg; x: T_up in s): {words}{mark_words} "
                f"· sensor σ {sens[ax]:.3g}° off scale",
                contents,
                (0.0, top),
            )
        )
        g = per_axis[ax]
        b_hi = float(np.sqrt(g["p_bias_prior"].max())) / DEG_PER_H
        b_lo = float(np.sqrt(g["p_bias_post"].min())) / DEG_PER_H
        bias_views.append(
            _view(
                f"{ax.capitalize()} gyro-bias σ vs T_up (deg/h; x: T_up in s): σb(+) blue, "
                f"σb(−) orange{mark_words}",
                [
                    f"/bias/{ax}/sigma_bias_post",
                    f"/bias/{ax}/sigma_bias_prior",
                    "/design/chosen_bias",
                    "/design/scenario_bias",
                ],
                (0.9 * b_lo, 1.1 * b_hi),
            )
        )
    zeta = _view(
        "σθ(−)/σθ(+) − 1 (%) vs T_up (x: T_up in s): roll red, pitch green, yaw blue — the "
        "gap between the two curves above",
        [f"/attitude/zeta_percent/{ax}" for ax in AXES] + ["/design/chosen_zeta"],
        (0.0, 1.15 * z_top),
        height=150.0,
    )
    note = "no requirement given"
    if req is not None:
        note = f"Largest T_up whose σθ(+) meets {req:g}° on every axis: " + (
            "none in the range" if best is None else f"{best:g} s"
        )
    if scen is not None:
        note += f"; the scenario's T_up is {scen:g} s"
    with rrd_recording(path, "toolkit-covariance") as rec:
        rec.send_blueprint(
            rrb.Blueprint(
                rrb.Tabs(
                    rrb.Vertical(
                        *att_views, zeta, row_shares=[3, 3, 3, 2], name="Attitude σ vs T_up"
                    ),
                    rrb.Vertical(*bias_views, name="Bias σ vs T_up"),
                    rrb.TextDocumentView(name="Design point", origin="/design_point"),
                ),
                collapse_panels=True,
            ),
            make_active=True,
            make_default=True,
        )
        for j, ax in enumerate(AXES):
            g = per_axis[ax]
            t = g["t_update_s"].to_numpy()
            series = {
                f"/attitude/{ax}/sigma_theta_prior": np.sqrt(g["p_theta_prior"].to_numpy()) / DEG,
                f"/attitude/{ax}/sigma_theta_post": np.sqrt(g["p_theta_post"].to_numpy()) / DEG,
                f"/attitude/{ax}/sensor_sigma": g["sigma_n"].to_numpy() / DEG,
                f"/bias/{ax}/sigma_bias_prior": np.sqrt(g["p_bias_prior"].to_numpy()) / DEG_PER_H,
                f"/bias/{ax}/sigma_bias_post": np.sqrt(g["p_bias_post"].to_numpy()) / DEG_PER_H,
            }
            if req is not None:
                series[f"/attitude/{ax}/required"] = np.full(t.size, req)
            for ent, vals in series.items():
                k = ent.rsplit("/", 1)[1]
                rec.log(
                    ent,
                    rr.SeriesLines(names=NAMES[k], colors=[COLORS[k]], widths=[2.0]),
                    static=True,
                )
                rec.send_columns(ent, indexes=_time(t), columns=rr.Scalars.columns(scalars=vals))
            post = np.sqrt(g["p_theta_post"].to_numpy())
            ent = f"/attitude/zeta_percent/{ax}"
            rec.log(
                ent,
                rr.SeriesLines(
                    names=f"{ax} σθ(−)/σθ(+) − 1", colors=[AXIS_COLORS[j]], widths=[2.0]
                ),
                static=True,
            )
            rec.send_columns(
                ent,
                indexes=_time(t),
                columns=rr.Scalars.columns(scalars=_zeta_percent(g)),
            )
            if "mc_rms_error" in g.columns:
                mc = g["mc_rms_error"].to_numpy()
                ok = np.isfinite(mc)
                if ok.any():
                    ent = f"/attitude/{ax}/mc_rms"
                    rec.log(
                        ent,
                        rr.SeriesPoints(
                            names="Monte Carlo RMS", colors=[COLORS["mc_rms"]], marker_sizes=5.0
                        ),
                        static=True,
                    )
                    rec.send_columns(
                        ent, indexes=_time(t[ok]), columns=rr.Scalars.columns(scalars=mc[ok] / DEG)
                    )
            if best is not None:
                i = int(np.argmin(np.abs(t - best)))
                ent = f"/attitude/{ax}/chosen"
                rec.log(
                    ent,
                    rr.SeriesPoints(
                        names="chosen T_up",
                        colors=[COLORS["chosen"]],
                        marker_sizes=6.0,
                        markers="diamond",
                    ),
                    static=True,
                )
                rec.send_columns(
                    ent,
                    indexes=_time(t[i : i + 1]),
                    columns=rr.Scalars.columns(scalars=post[i : i + 1] / DEG),
                )
        # vertical lines: two rows at the same T_up, drawn with aggregation off
        b_top = max(float(np.sqrt(per_axis[ax]["p_bias_prior"].max())) / DEG_PER_H for ax in AXES)
        for name, t_mark, color in (
            ("chosen", best, COLORS["chosen"]),
            ("scenario", scen, COLORS["scenario"]),
        ):
            if t_mark is None or (name == "scenario" and t_mark == best):
                continue
            for suffix, height in (("", top), ("_bias", 1.2 * b_top), ("_zeta", 1.2 * z_top)):
                if name == "scenario" and suffix == "_zeta":
                    continue
                ent = f"/design/{name}{suffix}"
                rec.log(
                    ent,
                    rr.SeriesLines(
                        names=f"{'chosen' if name == 'chosen' else 'scenario'} T_up {t_mark:g} s",
                        colors=[color],
                        widths=[2.0],
                        aggregation_policy="Off",
                    ),
                    static=True,
                )
                rec.send_columns(
                    ent,
                    indexes=_time(np.array([t_mark, t_mark])),
                    columns=rr.Scalars.columns(scalars=[0.0, height]),
                )
        rec.log("/design_point", rr.TextDocument(note), static=True)
