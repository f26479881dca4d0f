"""Steady-state covariance against the update interval T_up (paper Figs. 1-2, sec. III-E).

``toolkit covariance`` tabulates the closed-form steady-state covariances of
docs/model.md (eqs. 16-19: P_theta(-), P_theta(+), P_b(-), P_b(+)) for a range of T_up per
axis, with the sensor sigma for reference, and picks the paper's design
point: the largest T_up whose **post-update** attitude sigma
sqrt(P_theta(+)) meets the required accuracy on all three axes. P(+) is the
choice because it is the accuracy the paper quotes at T_up = 3 s (0.0070,
0.0086, 0.0049 deg, docs/model.md sec. 3.5); the pre-update
sqrt(P_theta(-)) is printed beside it as the worst case just before a
correction (it differs from P(+) by the factor zeta, under 2 % here).

Optional Monte Carlo points: the ensemble RMS of the SSKF's attitude error
(closed-loop simulation, see :mod:`toolkit.analysis.montecarlo`) at each T_up
that is a whole multiple of the attitude-sensor period.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from toolkit import DEG, atomic
from toolkit.config import FilterConfig, Scenario, filter_config
from toolkit.errors import ConfigError

AXES: tuple[str, str, str] = ("roll", "pitch", "yaw")
#: steady_state fields written per (T_up, axis), in this order when present
FIELDS: tuple[str, ...] = (
    "p_theta_prior",
    "p_theta_post",
    "p_bias_prior",
    "p_bias_post",
    "p_theta_bias_post",
    "gain_theta",
    "gain_bias",
    "gamma",
    "zeta",
    "s_e",
    "s_u",
    "s_v",
)

__all__ = [
    "covariance_vs_update_interval",
    "largest_t_update_meeting",
    "parse_t_update",
    "run_covariance_study",
]


def parse_t_update(spec: str, *, t_gyro_s: float | None = None) -> np.ndarray:
    """T_up values (s) from the CLI string ``"start:stop:count"`` (linspace) or ``"a,b,c"``.

    Raises ConfigError naming ``--t-update`` for anything else, for values that
    are not positive, or shorter than the gyro period ``t_gyro_s``.
    """
    s = str(spec).strip()
    try:
        if ":" in s:
            parts = s.split(":")
            if len(parts) != 3:
                raise ValueError
            a, b, n = float(parts[0]), float(parts[1]), int(parts[2])
            if n < 1 or b < a:
                raise ValueError
            vals = np.linspace(a, b, n)
        else:
            vals = np.array([float(x) for x in s.split(",") if x.strip()])
    except ValueError:
        raise ConfigError(
            f"--t-update '{spec}': use start:stop:count (e.g. 1:60:60) or a list like 1,3,10 (seconds)"
        ) from None
    if vals.size == 0 or not np.all(np.isfinite(vals)) or np.any(vals <= 0):
        raise ConfigError(f"--t-update '{spec}': every T_up must be a positive number of seconds")
    if t_gyro_s is not None and np.any(vals < t_gyro_s * (1 - 1e-9)):
        raise ConfigError(
            f"--t-update '{spec}': T_up must be at least the gyro period {t_gyro_s:g} s"
        )
    return np.unique(vals)


def _cfg(x: FilterConfig | Scenario) -> FilterConfig:
    return x if isinstance(x, FilterConfig) else filter_config(x)


def _fields_of(ss: Any) -> dict[str, np.ndarray]:
    if dataclasses.is_dataclass(ss):
        names = [f.name for f in dataclasses.fields(ss)]
    elif hasattr(ss, "_fields"):
        names = list(ss._fields)
    else:
        names = list(vars(ss))
    ordered = [n for n in FIELDS if n in names] + [n for n in names if n not in FIELDS]
    return {n: np.asarray(getattr(ss, n), dtype=np.float64) for n in ordered}


def covariance_vs_update_interval(
    filter_cfg_or_scenario: FilterConfig | Scenario, t_update_values: Sequence[float] | np.ndarray
) -> pl.DataFrame:
    """Closed-form steady state (docs/model.md eqs. 14-19) for each T_up and axis.

    One row per (T_up, axis), T_up ascending, axes roll, pitch, yaw. Columns:
    ``t_update_s`` (s), ``axis``, ``sigma_n`` (rad, that axis's sensor
    sigma) and every field of :func:`toolkit.estimators.steady_state.steady_state`
    (SI: rad^2, rad^2/s^2, rad^2/s, 1, 1/s), computed in one broadcast call so
    the values are exactly the estimator's.
    """
    from toolkit.estimators.steady_state import steady_state

    cfg = _cfg(filter_cfg_or_scenario)
    t_up = np.sort(np.asarray(t_update_values, dtype=np.float64).ravel())
    sn = np.asarray(cfg.sigma_n, dtype=np.float64)
    tt = np.broadcast_to(t_up[:, None], (t_up.size, 3))
    ss = steady_state(cfg.sigma_v, cfg.sigma_u, cfg.sigma_e, np.broadcast_to(sn, tt.shape), tt)
    cols: dict[str, Any] = {
        "t_update_s": tt.ravel().copy(),
        "axis": np.tile(np.array(AXES), t_up.size),
        "sigma_n": np.broadcast_to(sn, tt.shape).ravel().copy(),
    }
    for name, v in _fields_of(ss).items():
        if v.size == 1:
            v = np.broadcast_to(v, tt.shape)
        if v.shape != tt.shape:
            continue  # not a per-axis field
        cols[name] = v.ravel().copy()
    return pl.DataFrame(cols)


def largest_t_update_meeting(
    df: pl.DataFrame, required_deg: float, *, which: str = "post"
) -> float | None:
    """Largest T_up (s) whose attitude sigma meets ``required_deg`` on every axis; None if none.

    ``which`` = "post" uses sqrt(P_theta(+)) (the paper's quoted accuracy),
    "prior" sqrt(P_theta(-)) (just before a correction, conservative).
    """
    col = {"post": "p_theta_post", "prior": "p_theta_prior"}[which]
    req = (required_deg * DEG) ** 2
    ok = df.group_by("t_update_s").agg((pl.col(col) <= req).all().alias("ok")).filter(pl.col("ok"))
    if ok.height == 0:
        return None
    return float(ok["t_update_s"].max())


# --- Monte Carlo points ----------------------------------------------------------------------


def _mc_points(scenario: Scenario, t_up: np.ndarray, runs: int, progress: bool) -> pl.DataFrame:
    """Ensemble RMS of the SSKF attitude error per axis at each usable T_up (rad)."""
    from toolkit.analysis.montecarlo import run_campaign

    rows: list[dict[str, Any]] = []
    period = 1.0 / scenario.rates.attitude_sensor_hz
    for tu in t_up:
        k = tu / period
        if abs(k - round(k)) > 1e-9:
            continue  # the filters correct at sensor epochs only
        sc = scenario.replace(estimator={"t_update_s": float(tu)})
        res = run_campaign(sc, runs, progress=progress)
        m = res.metrics.filter(pl.col("filter") == "sskf")
        for ax in AXES:
            v = m[f"rms_error_deg_{ax}"].to_numpy()
            v = v[np.isfinite(v)]
            rows.append(
                {
                    "t_update_s": float(tu),
                    "axis": ax,
                    "mc_runs": int(v.size),
                    "mc_rms_error": float(np.sqrt(np.mean(v**2)) * DEG) if v.size else math.nan,
                }
            )
    schema = {
        "t_update_s": pl.Float64,
        "axis": pl.String,
        "mc_runs": pl.Int64,
        "mc_rms_error": pl.Float64,
    }
    return pl.DataFrame(rows, schema=schema)


# --- the command -----------------------------------------------------------------------------


def _atomic_write_text(path: Path, text: str) -> None:
    atomic.write_text(Path(path), text)


def records(df: pl.DataFrame) -> list[dict[str, Any]]:
    """One JSON-ready dict per (T_up, axis) row (floats as Python floats, NaN as null)."""
    out = []
    for r in df.iter_rows(named=True):
        out.append(
            {
                k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in r.items()
            }
        )
    return out


def _print_table(
    df: pl.DataFrame, cfg: FilterConfig, required_deg: float, best: float | None
) -> None:
    from rich.console import Console
    from rich.table import Table

    sn = np.asarray(cfg.sigma_n) / DEG
    tab = Table(
        title=(
            "Steady-state 1σ (deg) vs update interval (closed form, docs/model.md eqs. 16-17); sensor σ "
            f"roll {sn[0]:.4g}, pitch {sn[1]:.4g}, yaw {sn[2]:.4g} deg"
        )
    )
    tab.add_column("T_up (s)", justify="right")
    for ax in AXES:
        tab.add_column(f"σθ(+) {ax}", justify="right")
    tab.add_column("max σθ(−)", justify="right")
    tab.add_column("max σb(+) (deg/s)", justify="right")
    has_mc = "mc_rms_error" in df.columns
    if has_mc:
        tab.add_column("MC RMS roll/pitch/yaw (deg)", justify="right")
    tab.add_column(f"meets {required_deg:g}°", justify="center")
    req2 = (required_deg * DEG) ** 2
    for tu, g in df.group_by("t_update_s", maintain_order=True):
        g = g.sort("axis")  # pitch, roll, yaw
        by = {r["axis"]: r for r in g.iter_rows(named=True)}
        post = [math.sqrt(by[a]["p_theta_post"]) / DEG for a in AXES]
        prior = max(math.sqrt(by[a]["p_theta_prior"]) / DEG for a in AXES)
        bias = max(math.sqrt(by[a]["p_bias_post"]) / DEG for a in AXES)
        ok = all(by[a]["p_theta_post"] <= req2 for a in AXES)
        row = [f"{tu[0]:g}", *(f"{x:.4f}" for x in post), f"{prior:.4f}", f"{bias:.3g}"]
        if has_mc:
            mc = [by[a].get("mc_rms_error") for a in AXES]
            row.append(
                "/".join("-" if v is None or not math.isfinite(v) else f"{v / DEG:.4f}" for v in mc)
            )
        row.append("yes" if ok else "no")
        tab.add_row(*row, style="bold" if best is not None and tu[0] == best else None)
    con = Console()
    con.print(tab)
    if best is None:
        con.print(f"No T_up in the range meets {required_deg:g} deg (σθ(+)) on all axes.")
    else:
        con.print(
            f"Largest T_up meeting {required_deg:g} deg on all axes (post-update σθ(+), the "
            f"paper's criterion): [bold]{best:g} s[/bold]"
        )


def run_covariance_study(
    scenario: Scenario,
    *,
    t_update_s: str,
    required_deg: float,
    json_path: Path | None,
    rrd_path: Path | None,
    monte_carlo_runs: int = 0,
) -> int:
    """``toolkit covariance``: the table, the design point, optional JSON/.rrd; returns exit code 0."""
    if not (required_deg > 0 and math.isfinite(required_deg)):
        raise ConfigError(
            f"--required-deg must be a positive number of degrees, got {required_deg}"
        )
    if monte_carlo_runs < 0:
        raise ConfigError(f"--mc-runs must be >= 0, got {monte_carlo_runs}")
    cfg = filter_config(scenario)
    t_up = parse_t_update(t_update_s, t_gyro_s=cfg.t_gyro_s)
    df = covariance_vs_update_interval(cfg, t_up)
    if monte_carlo_runs > 0:
        mc = _mc_points(scenario, t_up, monte_carlo_runs, progress=True)
        df = df.join(mc, on=["t_update_s", "axis"], how="left")
    best = largest_t_update_meeting(df, required_deg)
    _print_table(df, cfg, required_deg, best)
    if json_path is not None:
        _atomic_write_text(Path(json_path), json.dumps(records(df), indent=1) + "\n")
    if rrd_path is not None:
        from toolkit.viz.covariance_rrd import write_covariance_rrd

        write_covariance_rrd(
            df,
            Path(rrd_path),
            required_deg=required_deg,
            best_t_update_s=best,
            scenario_t_update_s=cfg.t_update_s,
        )
    return 0
