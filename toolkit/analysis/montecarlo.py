"""Seeded Monte Carlo campaigns: local process pool or a Dask cluster, same numbers either way.

One run = disperse the scenario (``[dispersions]``), simulate the closed loop
(in memory, no MCAP), build the filters' inputs from the sensor and
navigation channels only, run the SSKF and the EKF on the same inputs, score
both against truth (errors, 1-sigma fractions, NEES, NIS, transient times).

Determinism: run ``i`` draws everything from
``np.random.SeedSequence([base_seed, i])`` (one child stream for the
dispersions, one for the simulator), and the parent assembles results in run
order, so the table does not depend on the backend, the worker count or the
completion order (tests check ``df.equals`` between serial and Dask).
"""

from __future__ import annotations

import functools
import math
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
from numpy.typing import NDArray

from toolkit import AXES, atomic
from toolkit.analysis.consistency import steady_state_window
from toolkit.analysis.metrics import filter_summary, transient_times
from toolkit.config import Scenario
from toolkit.errors import ConfigError, ToolkitError
from toolkit.parallel import run_tasks

F64 = NDArray[np.float64]
#: the filters a campaign runs unless told otherwise
FILTERS: tuple[str, ...] = ("sskf", "ekf")

__all__ = [
    "CampaignResult",
    "RunResult",
    "disperse",
    "run_campaign",
    "run_montecarlo_cli",
    "run_one",
]


@dataclass(slots=True)
class RunResult:
    """One run: its metrics rows (one per filter) and its time series at the truth times.

    t_s (T,) s; err_rad[filter] (T, 3) attitude error roll/pitch/yaw (rad);
    sigma_rad[filter] (T, 3) reported 1 sigma (rad); nees_att[filter] (T,) the 3-dof
    attitude NEES and nees[filter] (T,) the 6-dof [attitude, bias] NEES where a sensor epoch
    with truth falls on t_s (NaN elsewhere; empty dicts when the run function has none).
    """

    index: int
    rows: list[dict[str, Any]]
    t_s: F64
    err_rad: dict[str, F64]
    sigma_rad: dict[str, F64]
    wall_s: float = 0.0
    nees_att: dict[str, F64] = field(default_factory=dict)
    nees: dict[str, F64] = field(default_factory=dict)


@dataclass(slots=True)
class CampaignResult:
    """A campaign: per-run metrics and the ensemble time series.

    ``metrics``: one row per (run, filter); columns ``run``, ``filter``, the
    dispersed initial conditions, ``rms_error_deg_{axis}``, ``sigma_deg_{axis}``,
    ``within_1sigma_{axis}``, ``within_3sigma_{axis}``, ``transient_s_{axis}``,
    ``nees_mean`` (6 dof: attitude and bias), ``nees_att_mean`` (3 dof), ``bias_z2_mean``
    (the bias half: mean over axes and samples of (e_b / sigma_b)^2, 1 for a consistent
    filter), ``nis_mean``, ``rejected_measurements``, ``window_t0_s``, ``steady_state``;
    for a calibrating filter ``cal_z_{name}``: (estimate - truth) / sigma of each
    calibration state at the end of the run.
    ``ensemble``: one row per (filter, t_s): ``rms_error_rad_{axis}`` = RMS over
    runs of the error at t, ``mean_sigma_rad_{axis}`` = mean over runs of the
    reported sigma at t, ``runs`` = runs with a finite error there; the spread
    envelope and the ensemble NEES (see :func:`_ensemble`).
    """

    scenario: str
    runs: int
    base_seed: int
    metrics: pl.DataFrame
    ensemble: pl.DataFrame
    wall_s: float = 0.0
    run_wall_s: list[float] = field(default_factory=list)

    def pooled(self, filt: str) -> dict[str, dict[str, float]]:
        """Per axis: the RMS over runs of each run's steady-state RMS error and sigma (deg)."""
        m = self.metrics.filter(pl.col("filter") == filt)
        out: dict[str, dict[str, float]] = {}
        for ax in AXES:
            e = m[f"rms_error_deg_{ax}"].to_numpy()
            s = m[f"sigma_deg_{ax}"].to_numpy()
            ok = np.isfinite(e) & np.isfinite(s)
            er = float(np.sqrt(np.mean(e[ok] ** 2))) if ok.any() else math.nan
            sr = float(np.sqrt(np.mean(s[ok] ** 2))) if ok.any() else math.nan
            tr = m[f"transient_s_{ax}"].to_numpy().astype(float)
            out[ax] = {
                "rms_error_deg": er,
                "sigma_deg": sr,
                "ratio": er / sr if sr > 0 else math.nan,
                "within_1sigma": float(np.nanmean(m[f"within_1sigma_{ax}"].to_numpy())),
                "transient_mean_s": float(np.nanmean(tr)) if np.isfinite(tr).any() else math.nan,
            }
        return out


# --- one run -------------------------------------------------------------------------------------


def disperse(scenario: Scenario, rng: np.random.Generator) -> tuple[Scenario, dict[str, float]]:
    """The scenario with its ``[dispersions]`` applied (1 sigma each, Gaussian), and the draws.

    Initial Euler angles (deg), initial body rate (orbit rates), initial gyro
    bias (deg/s) get additive Gaussian offsets per axis; the true attitude
    sensor sigmas are scaled by ``1 + f N(0, 1)`` (floored at 10 %) with ``f``
    = ``sensor_sigma_fraction`` while the filters keep the nominal model, so
    a dispersed sensor shows up as filter mismatch. Draws happen in a fixed
    order whether or not a dispersion is zero, so streams never shift.
    """
    d = scenario.dispersions
    de = rng.standard_normal(3) * d.euler_deg
    dw = rng.standard_normal(3) * d.omega_orbit_rates
    db = rng.standard_normal(3) * d.bias_initial_deg_s
    ds = np.maximum(1.0 + rng.standard_normal(3) * d.sensor_sigma_fraction, 0.1)
    init, gyro, sens = scenario.initial, scenario.gyro, scenario.attitude_sensors
    euler = [float(a + b) for a, b in zip(init.euler_deg, de, strict=True)]
    omega = [float(a + b) for a, b in zip(init.omega_BI_B_orbit_rates, dw, strict=True)]
    bias = [float(a + b) for a, b in zip(gyro.bias_initial_deg_s, db, strict=True)]
    sig = [sens.sigma_roll_deg * ds[0], sens.sigma_pitch_deg * ds[1], sens.sigma_yaw_deg * ds[2]]
    sc = scenario.replace(
        initial={"euler_deg": euler, "omega_BI_B_orbit_rates": omega},
        gyro={"bias_initial_deg_s": bias},
        attitude_sensors={
            "sigma_roll_deg": float(sig[0]),
            "sigma_pitch_deg": float(sig[1]),
            "sigma_yaw_deg": float(sig[2]),
        },
    )
    draws = {}
    for i, ax in enumerate(AXES):
        draws[f"euler0_deg_{ax}"] = euler[i]
        draws[f"omega0_orbit_rates_{ax}"] = omega[i]
        draws[f"bias0_deg_s_{ax}"] = bias[i]
        draws[f"sensor_sigma_deg_{ax}"] = float(sig[i])
    return sc, draws


def _flatten(prefix: str, d: dict[str, Any]) -> dict[str, Any]:
    return {f"{prefix}_{k}": v for k, v in d.items()}


def _rows(
    i: int,
    draws: dict[str, float],
    t_s: F64,
    err: dict[str, F64],
    sigma: dict[str, F64],
    extra: dict[str, dict[str, Any]],
) -> list[dict[str, Any]]:
    """Metrics rows of one run; both filters scored over the same steady-state window."""
    wins = [steady_state_window(t_s, err[f], sigma[f]) for f in err]
    # every filter over the same window: the latest settling of them all
    steady = all(w is not None for w in wins)
    if steady:
        t0 = max(w[0] for w in wins)  # type: ignore[index]
    else:  # no steady state found for some filter: the second half of the run
        t0 = float(t_s[0] + 0.5 * (t_s[-1] - t_s[0]))
    m = t_s >= t0
    rows = []
    for f in err:
        ex = extra.get(f, {})
        s = filter_summary(
            err_att_rad=err[f][m],
            sigma_att_rad=sigma[f][m],
            nis=ex.get("nis"),
            nis_dof=ex.get("nis_dof"),
            rejected=ex.get("rejected"),
        )
        tr = transient_times(t_s - t_s[0], err[f], sigma[f])
        row: dict[str, Any] = {"run": i, "filter": f, **draws}
        sd = s.to_dict()
        for k in ("rms_error_deg", "sigma_deg", "within_1sigma", "within_3sigma"):
            row.update(_flatten(k, sd[k]))
        row.update(
            {f"transient_s_{ax}": (math.nan if v is None else float(v)) for ax, v in tr.items()}
        )
        row["nees_mean"] = s.nees_mean
        for key in ("nees", "nees_att"):
            v = ex.get(key)
            if v is not None:  # NEES at sensor epochs in the window
                vt = np.asarray(v)[(ex["nees_t_s"] >= t0) & np.isfinite(v)]
                row[f"{key}_mean"] = float(vt.mean()) if vt.size else math.nan
        if "err_bias" in ex:  # the bias half of the state: (e_b / sigma_b)^2, expectation 1
            z2 = (ex["err_bias"][m] / ex["sigma_bias"][m]) ** 2
            row["bias_z2_mean"] = float(np.mean(z2)) if z2.size else math.nan
        for name, z in ex.get("cal_z", {}).items():
            row[f"cal_z_{name}"] = float(z)
        nis = ex.get("nis")
        if nis is not None:  # NIS over the window only
            tm = ex["meas_t_s"]
            v = np.asarray(nis)[(tm >= t0) & np.isfinite(nis)]
            row["nis_mean"] = float(v.mean()) if v.size else math.nan
        else:
            row["nis_mean"] = math.nan
        row["rejected_measurements"] = s.rejected_measurements
        row["window_t0_s"] = float(t0)
        row["steady_state"] = steady
        rows.append(row)
    return rows


def run_one(
    scenario: Scenario, i: int, base_seed: int, filters: tuple[str, ...] = FILTERS
) -> RunResult:
    """Run ``i`` of a campaign: disperse, simulate, replay through the filters, score."""
    from toolkit.analysis.evaluation import evaluate_filter
    from toolkit.config import filter_config
    from toolkit.estimators.filters import run_filters
    from toolkit.flight import make_onboard
    from toolkit.inputs import filter_inputs_from_channels
    from toolkit.sim.closed_loop import simulate
    from toolkit.sim.sensors import GyroParams

    t_wall = time.perf_counter()
    ss = np.random.SeedSequence([int(base_seed), int(i)])
    s_disp, s_sim = ss.spawn(2)
    sc, draws = disperse(scenario, np.random.default_rng(s_disp))
    sim = simulate(sc, onboard=make_onboard(sc), rng=np.random.default_rng(s_sim))
    ch = sim.channels
    inputs = filter_inputs_from_channels(ch)
    # the filters keep the nominal noise model: a dispersed sensor is a mismatch they must live with
    cfg = filter_config(scenario)
    err, sigma, extra, nees_att, nees = {}, {}, {}, {}, {}
    t_s = None
    for name, out in run_filters(inputs, cfg, filters).items():
        ev = evaluate_filter(out, ch, inputs)
        t_s = ev.t_ns * 1e-9
        err[name] = np.asarray(ev.err_att_rad, dtype=np.float64)
        sigma[name] = np.asarray(ev.sigma_att_rad, dtype=np.float64)
        nees_att[name], nees[name] = _on_grid(ev.t_ns, ev.nees_t_ns, ev.nees_att, ev.nees)
        extra[name] = {
            "nis": out.nis,
            "nis_dof": out.nis_dof,
            "rejected": out.rejected,
            "meas_t_s": inputs.meas_t_ns * 1e-9,
            "nees": ev.nees,
            "nees_att": ev.nees_att,
            "nees_t_s": None if ev.nees_t_ns is None else ev.nees_t_ns * 1e-9,
            "err_bias": ev.err_bias_rad_s,
            "sigma_bias": ev.sigma_bias_rad_s,
        }
        if out.calibration is not None:
            extra[name]["cal_z"] = calibration_z(out, np.asarray(GyroParams.from_scenario(sc).A))
    assert t_s is not None
    rows = _rows(i, draws, t_s, err, sigma, extra)
    return RunResult(i, rows, t_s, err, sigma, time.perf_counter() - t_wall, nees_att, nees)


def _on_grid(
    t_ns: NDArray[np.int64],
    nees_t_ns: NDArray[np.int64] | None,
    *series: NDArray[np.float64] | None,
) -> tuple[F64, ...]:
    """NEES series at their own epochs -> on the evaluation grid ``t_ns`` (NaN elsewhere)."""
    out = []
    for v in series:
        g = np.full(len(t_ns), np.nan)
        if v is not None and nees_t_ns is not None and len(nees_t_ns):
            i = np.searchsorted(t_ns, nees_t_ns)
            ok = (i < len(t_ns)) & (t_ns[np.minimum(i, len(t_ns) - 1)] == nees_t_ns)
            g[i[ok]] = np.asarray(v, np.float64)[ok]
        out.append(g)
    return tuple(out)


def calibration_z(out: Any, a_true: F64) -> dict[str, float]:
    """(estimate - truth) / sigma of each calibration state at the end of a run."""
    from toolkit.estimators.ekf_cal import CALIBRATION_NAMES, MISALIGNMENT_INDEX

    truth = [a_true[i, i] - 1.0 for i in range(3)] + [a_true[r, c] for r, c in MISALIGNMENT_INDEX]
    est, sig = out.calibration[-1], out.calibration_sigma[-1]
    return {
        n: float((e - t) / s) for n, e, t, s in zip(CALIBRATION_NAMES, est, truth, sig, strict=True)
    }


def toy_run(scenario: Scenario, i: int, base_seed: int) -> RunResult:
    """A cheap stand-in for :func:`run_one` with the same seeding and outputs (backend tests).

    Errors are first-order Gauss-Markov (correlation time 60 s) with the
    closed-form sigma 1e-4 rad, plus an initial transient of 30 sigma decaying
    over 100 s; two pseudo-filters "sskf" and "ekf" differ in transient speed.
    """
    t_wall = time.perf_counter()
    ss = np.random.SeedSequence([int(base_seed), int(i)])
    s_disp, s_sim = ss.spawn(2)
    _, draws = disperse(scenario, np.random.default_rng(s_disp))
    rng = np.random.default_rng(s_sim)
    n = int(scenario.scenario.duration_s) + 1
    t = np.arange(n, dtype=np.float64)
    a = math.exp(-1.0 / 60.0)
    sig = 1e-4
    err, sigma, nees_att = {}, {}, {}
    for f, t_dec in (("sskf", 150.0), ("ekf", 60.0)):
        w = rng.standard_normal((n, 3)) * math.sqrt(1 - a * a)
        x = np.empty((n, 3))
        x[0] = rng.standard_normal(3)
        for k in range(1, n):
            x[k] = a * x[k - 1] + w[k]
        err[f] = sig * (x + 30.0 * np.exp(-t / t_dec)[:, None])
        sigma[f] = np.full((n, 3), sig)
        # the covariance is diagonal (sig^2 I): the attitude NEES is the sum of (e / sig)^2
        nees_att[f] = np.sum((err[f] / sigma[f]) ** 2, axis=1)
    rows = _rows(i, draws, t, err, sigma, {})
    return RunResult(i, rows, t, err, sigma, time.perf_counter() - t_wall, nees_att, {})


# --- the campaign --------------------------------------------------------------------------------


#: the spread envelope of the runs' errors: these quantiles over runs at each time
SPREAD_QUANTILES: tuple[float, float] = (0.05, 0.95)


def nanquantile0(x: NDArray[np.float64], qs: Sequence[float]) -> NDArray[np.float64]:
    """``np.nanquantile(x, qs, axis=0)`` (linear interpolation, NumPy's default), vectorised:
    NumPy falls back to a Python loop per column when there are NaNs (1.9 s for 16 one-orbit
    runs). NaNs sort last; each column's quantile interpolates between its finite values."""
    xs = np.sort(x, axis=0)
    n = np.isfinite(xs).sum(axis=0)
    out = np.full((len(qs),) + xs.shape[1:], np.nan)
    ok = n > 0
    for k, q in enumerate(qs):
        pos = q * (np.maximum(n, 1) - 1)
        lo = np.floor(pos).astype(np.int64)
        hi = np.minimum(lo + 1, np.maximum(n - 1, 0))
        frac = pos - lo
        a = np.take_along_axis(xs, lo[None], axis=0)[0]
        b = np.take_along_axis(xs, hi[None], axis=0)[0]
        # NumPy's lerp: a + (b - a) * frac, written as it does for the same last bits
        v = np.where(frac >= 0.5, b - (b - a) * (1 - frac), a + (b - a) * frac)
        out[k] = np.where(ok, v, np.nan)
    return out


def _ensemble(results: list[RunResult]) -> pl.DataFrame:
    """Ensemble statistics over the runs at the common times, per filter.

    Columns per axis: ``rms_error_rad`` (RMS over runs of the error), ``mean_sigma_rad``
    (mean over runs of the reported sigma), ``mean_error_rad`` (mean over runs),
    ``err_p05_rad`` / ``err_p95_rad`` (the 5 % and 95 % quantiles over runs of the error:
    the spread envelope; a consistent filter's is about ±1.645 sigma). Per time: ``runs``
    (runs with a finite error on every axis), ``nees_att_mean`` / ``nees_mean`` (mean over
    runs of the 3-dof attitude and 6-dof NEES where the runs have one, NaN elsewhere) and
    ``nees_runs`` (runs averaged there): the ensemble NEES of Bar-Shalom sec. 5.4, whose
    95 % bounds are ``chi2.ppf([0.025, 0.975], dof * nees_runs) / nees_runs``.
    """
    t = results[0].t_s
    n = min(r.t_s.size for r in results)
    t = t[:n]
    frames = []
    for f in results[0].err_rad:
        e2 = np.zeros((n, 3))
        cnt = np.zeros((n, 3))
        ssum = np.zeros((n, 3))
        esum = np.zeros((n, 3))
        for r in results:  # run order: the sums are the same whatever finished first
            e = r.err_rad[f][:n]
            ok = np.isfinite(e)
            e2 += np.where(ok, e * e, 0.0)
            esum += np.where(ok, e, 0.0)
            cnt += ok
            ssum += np.where(ok, r.sigma_rad[f][:n], 0.0)
        stack = np.stack([r.err_rad[f][:n] for r in results])  # (runs, n, 3), run order
        with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN times -> NaN, as documented
            rmse = np.sqrt(e2 / cnt)
            msig = ssum / cnt
            mean = esum / cnt
            lo, hi = nanquantile0(stack, SPREAD_QUANTILES)
        cols: dict[str, Any] = {"filter": [f] * n, "t_s": t}
        for j, ax in enumerate(AXES):
            cols[f"rms_error_rad_{ax}"] = rmse[:, j]
            cols[f"mean_sigma_rad_{ax}"] = msig[:, j]
            cols[f"mean_error_rad_{ax}"] = mean[:, j]
            cols[f"err_p05_rad_{ax}"] = lo[:, j]
            cols[f"err_p95_rad_{ax}"] = hi[:, j]
        cols["runs"] = cnt.min(axis=1).astype(np.int64)
        for key, col in (("nees_att", "nees_att_mean"), ("nees", "nees_mean")):
            got = [getattr(r, key).get(f) for r in results]
            if any(g is None for g in got):
                cols[col] = np.full(n, np.nan)
                if key == "nees_att":
                    cols["nees_runs"] = np.zeros(n, np.int64)
                continue
            v = np.stack([g[:n] for g in got])
            ok = np.isfinite(v)
            k = ok.sum(axis=0)
            with np.errstate(invalid="ignore", divide="ignore"):
                cols[col] = np.where(
                    k > 0, np.where(ok, v, 0.0).sum(axis=0) / np.maximum(k, 1), np.nan
                )
            if key == "nees_att":
                cols["nees_runs"] = k.astype(np.int64)
        frames.append(pl.DataFrame(cols))
    return pl.concat(frames)


def _progress(total: int, enabled: bool):
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    prog = Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        disable=not enabled,
        transient=False,
    )
    return prog


def run_campaign(
    scenario: Scenario,
    runs: int,
    *,
    base_seed: int | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = False,
    run_fn: Callable[[Scenario, int, int], RunResult] | None = None,
    filters: tuple[str, ...] = FILTERS,
) -> CampaignResult:
    """Run ``runs`` seeded runs of ``scenario`` and assemble the tables.

    base_seed defaults to the scenario's seed; run i uses SeedSequence([base_seed, i]).
    Backend: ``scheduler`` (a Dask scheduler address, e.g. ``tcp://host:8786``)
    uses that cluster through ``distributed.Client``; otherwise a local
    ``ProcessPoolExecutor`` (spawn context) with ``workers`` processes
    (default: CPU count), or in-process when ``workers == 1``. ``run_fn`` (a
    module-level function, for pickling) replaces :func:`run_one`; ``filters`` names the
    filters each run replays (``sskf``, ``ekf``, ``ekf-cal``).
    """
    if runs < 1:
        raise ConfigError(f"--runs must be >= 1, got {runs}")
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    seed = int(scenario.scenario.seed if base_seed is None else base_seed)
    from toolkit.estimators.filters import spec

    for f in filters:
        spec(f)  # an unknown name fails before any run
    fn = run_fn or functools.partial(run_one, filters=tuple(filters))
    t0 = time.perf_counter()
    with _progress(runs, progress) as prog:
        task = prog.add_task(f"Monte Carlo {scenario.scenario.name}", total=runs)
        ordered: list[RunResult] = run_tasks(
            fn,
            [(scenario, i, seed) for i in range(runs)],
            workers=workers,
            scheduler=scheduler,
            done=lambda: prog.advance(task),
        )
    metrics = pl.DataFrame([row for r in ordered for row in r.rows])
    return CampaignResult(
        scenario=scenario.scenario.name,
        runs=runs,
        base_seed=seed,
        metrics=metrics,
        ensemble=_ensemble(ordered),
        wall_s=time.perf_counter() - t0,
        run_wall_s=[r.wall_s for r in ordered],
    )


# --- the command ---------------------------------------------------------------------------------


def _atomic_parquet(df: pl.DataFrame, path: Path) -> None:
    path = Path(path)
    if not path.parent.exists():
        raise ToolkitError(
            f"{path}: directory {path.parent} does not exist; create it or choose another -o"
        )
    with atomic.atomic_path(path) as tmp:
        df.write_parquet(tmp)


def ensemble_path(output: Path) -> Path:
    """Where the ensemble time series goes beside the per-run table: NAME.ensemble.parquet."""
    output = Path(output)
    return output.with_name(output.stem + ".ensemble.parquet")


def print_campaign(res: CampaignResult) -> None:
    """Per filter and axis: pooled steady-state RMS error vs sigma, 1-sigma fraction, transient."""
    from rich.console import Console
    from rich.table import Table

    tab = Table(
        title=f"Monte Carlo '{res.scenario}': {res.runs} runs, base seed {res.base_seed}, "
        f"{res.wall_s:.1f} s wall"
    )
    from toolkit.estimators.filters import label

    for c in (
        "filter",
        "axis",
        "RMS error (deg)",
        "RMS σ (deg)",
        "ratio",
        "within 1σ",
        "transient (s)",
    ):
        tab.add_column(c, justify="right")
    names = list(dict.fromkeys(res.metrics["filter"].to_list()))
    for f in names:
        for ax, v in res.pooled(f).items():
            tab.add_row(
                label(f),
                ax,
                f"{v['rms_error_deg']:.5f}",
                f"{v['sigma_deg']:.5f}",
                f"{v['ratio']:.3f}",
                f"{100 * v['within_1sigma']:.1f} %",
                f"{v['transient_mean_s']:.0f}",
            )
    con = Console()
    con.print(tab)
    for f in names:
        m = res.metrics.filter(pl.col("filter") == f)
        parts = []
        for col, what, dof in (
            ("nees_mean", "mean NEES", 6),
            ("nees_att_mean", "attitude NEES", 3),
            ("bias_z2_mean", "bias (e_b/σ_b)²", 1),
        ):
            if col in m.columns and m[col].is_not_null().any():
                parts.append(f"{what} {float(np.nanmean(m[col].to_numpy())):.3f} (expect {dof})")
        zc = [c for c in m.columns if c.startswith("cal_z_") and m[c].is_not_null().all()]
        if zc:
            z = np.abs(m.select(zc).to_numpy().astype(float))
            parts.append(f"calibration within 3σ: {100 * np.mean(z < 3):.1f} % of {z.size}")
        if parts:
            con.print(f"{label(f)}: " + ", ".join(parts))


def run_montecarlo_cli(
    scenario: Scenario,
    *,
    runs: int,
    workers: int | None,
    scheduler: str | None,
    output: Path,
    rrd_path: Path | None,
    progress: bool,
    filters: tuple[str, ...] = FILTERS,
) -> int:
    """``toolkit montecarlo``: campaign -> Parquet (per run) + NAME.ensemble.parquet [+ .rrd]."""
    output = Path(output)
    if not output.parent.exists():
        raise ToolkitError(
            f"{output}: directory {output.parent} does not exist; create it or choose another -o"
        )
    res = run_campaign(
        scenario, runs, workers=workers, scheduler=scheduler, progress=progress, filters=filters
    )
    _atomic_parquet(res.metrics, output)
    _atomic_parquet(res.ensemble, ensemble_path(output))
    if rrd_path is not None:
        from toolkit.estimators.filters import label
        from toolkit.viz.montecarlo_rrd import write_montecarlo_rrd

        names = list(dict.fromkeys(res.ensemble["filter"].to_list()))
        write_montecarlo_rrd(
            res.ensemble,
            Path(rrd_path),
            title=f"Monte Carlo '{res.scenario}': {res.runs} runs, base seed {res.base_seed}",
            labels={f: label(f) for f in names},
            metrics=res.metrics,
            pooled={label(f): res.pooled(f) for f in names},
        )
    print_campaign(res)
    return 0
