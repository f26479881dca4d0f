"""Replay: recording -> both filters on the same sensors -> errors, consistency -> .rrd, Parquet, summary.

The filters see only the sensor and navigation channels; truth, when the
recording has it, is used only to score them.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import polars as pl
from numpy.typing import NDArray

from toolkit import DEG, NS_PER_S, __version__, atomic
from toolkit import rotations as rot
from toolkit.analysis.evaluation import FilterEvaluation, evaluate_filter, sample_index
from toolkit.config import FilterConfig, filter_config, scenario_from_toml
from toolkit.errors import EXIT_DAMAGED, EXIT_OK, ConfigError, InputError
from toolkit.estimators.types import FilterInputs, FilterOutput
from toolkit.inputs import filter_inputs_from_channels
from toolkit.report import print_summary, summary_markdown
from toolkit.telemetry import schema
from toolkit.telemetry.schema import ChannelData

if TYPE_CHECKING:  # viz is an edge: imported lazily where the .rrd is written
    from toolkit.viz.products import ReplayProducts

AXES = ("roll", "pitch", "yaw")
FILTER_LABELS = {"sskf": "Steady-state KF", "ekf": "EKF"}
REQUIRED = (schema.GYRO.topic, schema.HORIZON.topic, schema.NAVIGATION.topic)


# --- replay -------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True, kw_only=True)
class ReplayOptions:
    filters: tuple[str, ...] = ("sskf", "ekf")
    t_update_s: float | None = None
    rrd_path: Path | None = None
    parquet_path: Path | None = None
    summary_json_path: Path | None = None
    progress: bool = False
    filter_overrides: Mapping[str, Any] = field(default_factory=dict)


@dataclass(slots=True, kw_only=True)
class ReplayResult:
    path: Path
    summary: dict[str, Any]
    outputs: dict[str, FilterOutput]
    evaluations: dict[str, FilterEvaluation]
    inputs: FilterInputs
    filter_config: FilterConfig
    tables: dict[str, pl.DataFrame]
    exit_code: int
    rrd_path: Path | None = None


def _resolve_filter_config(
    data: Any, opts: ReplayOptions, path: Path, inputs: FilterInputs, notes: list[str]
) -> FilterConfig:
    """The filter settings: the recording's, with the user's overrides, checked against the data."""
    cfg = getattr(data, "filter_config", None)
    if cfg is None and data.scenario_toml:
        cfg = filter_config(scenario_from_toml(data.scenario_toml, f"{path} (scenario metadata)"))
    if cfg is None:
        raise InputError(
            f"{path}: no filter settings (metadata record 'toolkit.filter' or a scenario); "
            "import the data with `toolkit import --mapping ...` so the recording carries them"
        )
    over = dict(opts.filter_overrides)
    if opts.t_update_s is not None:
        t_up = float(opts.t_update_s)
        if not (math.isfinite(t_up) and t_up > 0):
            raise ConfigError(
                f"--t-update must be a positive number of seconds, got {opts.t_update_s}"
            )
        if len(inputs.meas_t_ns) > 1:
            # the constant gains assume a correction every T_up: it must fall on sensor epochs
            t_att = float(np.median(np.diff(inputs.meas_t_ns))) * 1e-9
            k = t_up / t_att
            if abs(k - round(k)) > 1e-6 or round(k) < 1:
                raise ConfigError(
                    f"--t-update {t_up:g}: the attitude sensors in {path} sample every "
                    f"{t_att:g} s, so T_up must be a whole multiple of it (e.g. "
                    f"{max(1, math.floor(k)) * t_att:g} or {max(1, math.ceil(k)) * t_att:g})"
                )
        span_s = (
            float(inputs.meas_t_ns[-1] - inputs.meas_t_ns[0]) * 1e-9
            if len(inputs.meas_t_ns)
            else 0.0
        )
        if t_up > span_s:
            raise ConfigError(
                f"--t-update {t_up:g}: longer than the attitude-sensor record in {path} "
                f"({span_s:g} s), so no correction would ever be made"
            )
        over["t_update_s"] = t_up
    if len(inputs.gyro_t_ns) > 1:
        dt = float(np.median(np.diff(inputs.gyro_t_ns))) * 1e-9
        if abs(dt - cfg.t_gyro_s) > 1e-6 * cfg.t_gyro_s + 1e-9:
            notes.append(
                f"gyro period in the data is {dt:g} s, the recorded filter settings say "
                f"{cfg.t_gyro_s:g} s: the data's period is used"
            )
            over.setdefault("t_gyro_s", dt)
    if over:
        import dataclasses

        try:
            cfg = dataclasses.replace(cfg, **over)
        except TypeError as exc:
            raise ConfigError(f"filter settings: {exc}") from None
    return cfg


def _check_outputs(path: Path, opts: ReplayOptions) -> None:
    """Refuse unusable output paths before any work: never the input, never a directory.

    Missing parent directories are created when the outputs are written.
    """
    if not opts.filters:
        raise ConfigError(
            "--filters: no filter named; choose from sskf, ekf (e.g. --filters sskf,ekf)"
        )
    src = path.resolve()
    for flag, out in (
        ("-o", opts.rrd_path),
        ("--parquet", opts.parquet_path),
        ("--summary-json", opts.summary_json_path),
    ):
        if out is None:
            continue
        out = Path(out)
        if out.resolve() == src:
            raise ConfigError(
                f"{flag} {out}: that is the input recording; choose another output name"
            )
        if out.is_dir():
            raise ConfigError(f"{flag} {out}: is a directory; give a file name")
        parent = next((p for p in out.resolve().parents if p.exists()), None)
        if parent is not None and not parent.is_dir():
            raise ConfigError(
                f"{flag} {out}: {parent} is a file, not a directory; choose another path"
            )


def run_filters(
    inputs: FilterInputs, cfg: FilterConfig, names: tuple[str, ...]
) -> dict[str, FilterOutput]:
    """Run the requested filters on the same inputs."""
    from toolkit.estimators.ekf import run_ekf
    from toolkit.estimators.sskf import run_sskf

    runners = {"sskf": run_sskf, "ekf": run_ekf}
    out = {}
    for n in names:
        if n not in runners:
            raise ConfigError(f"--filters: unknown filter '{n}'; choose from sskf, ekf")
        out[n] = runners[n](inputs, cfg)[0]
    return out


def _eclipse_mask(
    channels: Mapping[str, ChannelData], t_ns: NDArray[np.int64]
) -> NDArray[np.bool_]:
    truth = channels.get(schema.TRUTH.topic)
    if truth is not None and len(truth):
        i = np.clip(sample_index(truth.t_ns, t_ns), 0, len(truth) - 1)
        return truth.col("in_eclipse")[i] > 0.5
    sun = channels.get(schema.SUN.topic)
    hor = channels[schema.HORIZON.topic]
    # without truth: epochs with a horizon sample but no sun sample are "no sun"
    has_sun = np.isin(t_ns, sun.t_ns) if sun is not None else np.zeros(len(t_ns), bool)
    return np.isin(t_ns, hor.t_ns) & ~has_sun


def replay_recording(path: Path, opts: ReplayOptions | None = None) -> ReplayResult:
    """Replay ``path`` through the requested filters; write the .rrd/Parquet/JSON asked for."""
    from toolkit.analysis import metrics
    from toolkit.telemetry.reader import read_recording, require_channels

    opts = opts or ReplayOptions()
    path = Path(path)
    _check_outputs(path, opts)
    data = read_recording(path)
    require_channels(data, REQUIRED)
    ch = data.channels
    notes: list[str] = []
    inputs = filter_inputs_from_channels(ch, notes=notes)
    cfg = _resolve_filter_config(data, opts, path, inputs, notes)
    outputs = run_filters(inputs, cfg, opts.filters)
    evals = {n: evaluate_filter(o, ch, inputs) for n, o in outputs.items()}
    has_truth = schema.TRUTH.topic in ch and len(ch[schema.TRUTH.topic]) > 0

    # the steady-state window and the samples its statistics use, both from the data
    first = next(iter(evals.values()))
    t_eval_s = first.t_ns * 1e-9
    t0_s = float(inputs.gyro_t_ns[0]) * 1e-9 if len(inputs.gyro_t_ns) else 0.0
    eclipse = _eclipse_mask(ch, first.t_ns)
    window, stats_mask, recovery = _steady_state_selection(evals, t_eval_s, eclipse, has_truth)

    summary_filters: dict[str, Any] = {}
    # NEES over [attitude, bias] needs a measured bias truth; imported bench data often fills it
    user_md = data.metadata.get("toolkit.user", {}) if isinstance(data.metadata, dict) else {}
    real = user_md.get("import.truth_real_fields")
    bias_truth_real = real is None or "gyro_bias" in real
    if has_truth and not bias_truth_real:
        notes.append(
            "NEES uses the attitude states only (3 dof): the recording's gyro-bias truth is filled, "
            "not measured (metadata import.truth_real_fields)"
        )
    for n, e in evals.items():
        o = outputs[n]
        in_win = stats_mask
        nees_all = e.nees if bias_truth_real else e.nees_att
        meas_in_win = (inputs.meas_t_ns * 1e-9 >= window[0]) & (
            inputs.meas_t_ns * 1e-9 <= window[1]
        )
        nees_mask = None
        if e.nees_t_ns is not None:
            nees_mask = (e.nees_t_ns * 1e-9 >= window[0]) & (e.nees_t_ns * 1e-9 <= window[1])
        summary_filters[n] = metrics.filter_summary(
            err_att_rad=None if e.err_att_rad is None else e.err_att_rad[in_win],
            sigma_att_rad=e.sigma_att_rad[in_win],
            nees=None if nees_all is None else nees_all[nees_mask],
            nees_dof=(6 if bias_truth_real else 3) if nees_all is not None else None,
            nis=o.nis[meas_in_win],
            nis_dof=o.nis_dof[meas_in_win],
            rejected=o.rejected,
        )
        summary_filters[n]["label"] = FILTER_LABELS[n]
        if e.err_att_rad is not None:
            tr = metrics.transient_times(e.t_ns * 1e-9 - t0_s, e.err_att_rad, e.sigma_att_rad)
            summary_filters[n]["transient_s"] = {ax: _maybe(v) for ax, v in tr.items()}
            summary_filters[n]["rms_bias_error_deg_s"] = {
                ax: float(np.sqrt(np.mean(e.err_bias_rad_s[in_win, i] ** 2)) / DEG)
                for i, ax in enumerate(AXES)
            }
        if n in recovery:
            summary_filters[n]["eclipse_recovery_s"] = recovery[n]
        if n == "sskf":
            from toolkit.estimators.steady_state import steady_state

            ss = steady_state(
                cfg.sigma_v, cfg.sigma_u, cfg.sigma_e, np.asarray(cfg.sigma_n), cfg.t_update_s
            )
            summary_filters[n]["analytic_sigma_post_deg"] = {
                ax: float(np.sqrt(ss.p_theta_post[i]) / DEG) for i, ax in enumerate(AXES)
            }
            summary_filters[n]["analytic_sigma_prior_deg"] = {
                ax: float(np.sqrt(ss.p_theta_prior[i]) / DEG) for i, ax in enumerate(AXES)
            }
    report = data.report
    lost = int(sum(sum(v.values()) for v in report.dropped_per_topic.values()))
    summary = {
        "recording": str(path),
        "toolkit_version": __version__,
        "duration_s": float((inputs.gyro_t_ns[-1] - inputs.gyro_t_ns[0]) / NS_PER_S)
        if len(inputs.gyro_t_ns)
        else 0.0,
        "truth": bool(has_truth),
        "steady_state_window_s": [float(window[0]), float(window[1])] if window else None,
        "steady_state_window_rule": "start found from the data before the first eclipse "
        "(toolkit.analysis.consistency.steady_state_window); statistics exclude eclipse epochs and "
        "each filter's measured recovery after them",
        "statistics_samples": int(stats_mask.sum()),
        "t_update_s": cfg.t_update_s,
        "eclipse_time_s": float(
            np.sum(eclipse) * (np.median(np.diff(t_eval_s)) if len(t_eval_s) > 1 else 0.0)
        ),
        "filters": summary_filters,
        "input": {
            "messages": int(data.total_messages),
            "messages_per_topic": dict(report.messages_per_topic),
            "lost_messages": lost,
            "lost_messages_exact": bool(report.counts_exact),
            "lost_bytes": int(report.lost_bytes),
            "lost_time_span_s": [t * 1e-9 for t in report.lost_time_span_ns]
            if report.lost_time_span_ns
            else None,
            "dropped_per_topic": {k: dict(v) for k, v in report.dropped_per_topic.items()},
            "damaged": bool(report.damaged),
            "damage": list(report.damage),
            "issues": list(report.issues) + notes,
            "unknown_topics": dict(report.unknown_topics),
        },
    }
    tables = {n: _table(n, evals[n], outputs[n], inputs) for n in outputs}
    result = ReplayResult(
        path=path,
        summary=summary,
        outputs=outputs,
        evaluations=evals,
        inputs=inputs,
        filter_config=cfg,
        tables=tables,
        exit_code=EXIT_DAMAGED if report.damaged else EXIT_OK,
    )
    if opts.parquet_path is not None:
        _atomic_parquet(pl.concat(list(tables.values()), how="diagonal"), Path(opts.parquet_path))
    if opts.summary_json_path is not None:
        _atomic_text(
            json.dumps(_finite(summary), indent=2, allow_nan=False, default=_json_default),
            Path(opts.summary_json_path),
        )
    if opts.rrd_path is not None:
        from toolkit.viz.rerun_log import write_replay_rrd

        write_replay_rrd(Path(opts.rrd_path), build_products(result, data))
        result.rrd_path = Path(opts.rrd_path)
    return result


def _intervals(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """[start, stop) index runs where ``mask`` is True."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def _steady_state_selection(
    evals: Mapping[str, FilterEvaluation],
    t_s: NDArray[np.float64],
    eclipse: NDArray[np.bool_],
    has_truth: bool,
) -> tuple[tuple[float, float], NDArray[np.bool_], dict[str, dict[str, float | None]]]:
    """Window, statistics mask and per-filter eclipse recovery times (s).

    The window starts where every filter's error has settled (found from the
    data before the first eclipse, so a dropout does not push it back) and ends
    with the run. Its statistics leave out eclipse epochs and, after each
    eclipse, the time each axis of each filter takes to re-enter its 1-sigma
    band (``transient_time`` on the post-eclipse segment; the longest is used).
    """
    from toolkit.analysis import consistency

    n = len(t_s)
    if n == 0:
        return (0.0, 0.0), np.zeros(0, bool), {}
    t_end = float(t_s[-1])
    runs = _intervals(eclipse)
    pre = runs[0][0] if runs else n
    window = None
    if has_truth:
        starts = []
        for e in evals.values():
            w = None
            if pre >= 20:
                w = consistency.steady_state_window(
                    t_s[:pre], e.err_att_rad[:pre], e.sigma_att_rad[:pre]
                )
            if w is None:
                w = consistency.steady_state_window(t_s, e.err_att_rad, e.sigma_att_rad)
            if w is not None:
                starts.append(w[0])
        if len(starts) == len(evals):
            window = (max(starts), t_end)
    if window is None:
        # no truth, or no settling found: the second half of the run
        window = (float(t_s[0] + 0.5 * (t_end - t_s[0])), t_end)
    mask = (t_s >= window[0]) & (t_s <= window[1]) & ~eclipse
    recovery: dict[str, dict[str, float | None]] = {}
    if has_truth:
        for k, (_, b) in enumerate(runs):
            if b >= n:
                continue
            nxt = runs[k + 1][0] if k + 1 < len(runs) else n
            seg = slice(b, nxt)
            worst = 0.0
            for name, e in evals.items():
                rec = recovery.setdefault(name, {})
                for i, ax in enumerate(AXES):
                    r = consistency.transient_time(
                        t_s[seg], e.err_att_rad[seg, i], e.sigma_att_rad[seg, i]
                    )
                    key = f"{ax}_after_{t_s[b]:.0f}s"
                    rec[key] = None if r is None else float(r)
                    worst = max(worst, r if r is not None else t_s[nxt - 1] - t_s[b])
            mask &= ~((t_s >= t_s[b]) & (t_s < t_s[b] + worst))
    return window, mask, recovery


def _maybe(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def _finite(o: Any) -> Any:
    """NaN/inf -> None so the JSON is standard (a missing statistic, e.g. no truth)."""
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    if isinstance(o, (float, np.floating)) and not math.isfinite(float(o)):
        return None
    return o


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    raise TypeError(type(o))


def _table(name: str, e: FilterEvaluation, o: FilterOutput, inputs: FilterInputs) -> pl.DataFrame:
    """Long-format table of one filter on the evaluation grid (SI units, degrees where named)."""
    cols: dict[str, Any] = {
        "filter": [name] * len(e.t_ns),
        "t_ns": e.t_ns,
        "t_s": e.t_ns * 1e-9,
    }
    for i, ax in enumerate(AXES):
        cols[f"est_{ax}_rad"] = e.est_euler_BL_rad[:, i]
        cols[f"sigma_{ax}_rad"] = e.sigma_att_rad[:, i]
        cols[f"bias_{'xyz'[i]}_rad_s"] = e.bias_B_rad_s[:, i]
        cols[f"sigma_bias_{'xyz'[i]}_rad_s"] = e.sigma_bias_rad_s[:, i]
        if e.err_att_rad is not None:
            cols[f"err_{ax}_rad"] = e.err_att_rad[:, i]
            cols[f"err_bias_{'xyz'[i]}_rad_s"] = e.err_bias_rad_s[:, i]
    for c, k in zip("xyzw", range(4), strict=True):
        cols[f"q_BI_{c}"] = e.q_BI[:, k]
    if e.err_angle_rad is not None:
        cols["err_angle_rad"] = e.err_angle_rad
    df = pl.DataFrame(cols)
    # NIS per sensor epoch, joined on time (null where the epoch is not on the grid)
    nis = pl.DataFrame(
        {
            "t_ns": inputs.meas_t_ns,
            "nis": o.nis,
            "nis_dof": o.nis_dof.astype(np.int64),
            "correction": o.meas_used,
            **{f"innovation_{ax}_rad": o.innovation_rad[:, i] for i, ax in enumerate(AXES)},
            **{f"rejected_{ax}": o.rejected[:, i] for i, ax in enumerate(AXES)},
        }
    )
    df = df.join(nis, on="t_ns", how="left")
    if e.nees_t_ns is not None:
        df = df.join(
            pl.DataFrame({"t_ns": e.nees_t_ns, "nees": e.nees, "nees_att": e.nees_att}),
            on="t_ns",
            how="left",
        )
    return df


def _atomic_parquet(df: pl.DataFrame, path: Path) -> None:
    with atomic.atomic_path(path) as tmp:
        df.write_parquet(tmp)


def _atomic_text(text: str, path: Path) -> None:
    atomic.write_text(path, text + "\n")


# --- products for the Rerun recording ---------------------------------------------------------


def build_products(result: ReplayResult, data: Any) -> ReplayProducts:
    """Everything the .rrd shows, as arrays (see toolkit.viz.products)."""
    from toolkit.analysis import consistency
    from toolkit.viz.products import FilterProducts, ReplayProducts

    ch = data.channels
    inputs = result.inputs
    cfg = result.filter_config
    fps = []
    for n, e in result.evaluations.items():
        o = result.outputs[n]
        analytic_post = analytic_prior = None
        if n == "sskf":
            # the closed form computed once, for the summary
            f_sum = result.summary["filters"][n]
            analytic_post = np.array([f_sum["analytic_sigma_post_deg"][a] for a in AXES]) * DEG
            analytic_prior = np.array([f_sum["analytic_sigma_prior_deg"][a] for a in AXES]) * DEG
        dofs = sorted({int(d) for d in np.unique(o.nis_dof) if d > 0})
        fps.append(
            FilterProducts(
                name=n,
                label=FILTER_LABELS[n],
                t_ns=e.t_ns,
                sigma_att_rad=e.sigma_att_rad,
                sigma_bias_rad_s=e.sigma_bias_rad_s,
                est_euler_BL_rad=e.est_euler_BL_rad,
                bias_B_rad_s=e.bias_B_rad_s,
                err_att_rad=e.err_att_rad,
                err_angle_rad=e.err_angle_rad,
                err_bias_rad_s=e.err_bias_rad_s,
                analytic_sigma_post_rad=analytic_post,
                analytic_sigma_prior_rad=analytic_prior,
                nees_t_ns=e.nees_t_ns,
                nees=e.nees,
                nees_dof=6,
                nees_bounds=consistency.chi2_bounds(6, 1, 0.95),
                nis_t_ns=inputs.meas_t_ns,
                nis=o.nis,
                nis_dof=o.nis_dof,
                nis_bounds={d: consistency.chi2_bounds(d, 1, 0.95) for d in dofs},
                innovation_rad=o.innovation_rad,
                innovation_sigma_rad=o.innovation_sigma_rad,
                rejected=o.rejected,
            )
        )
    truth = ch.get(schema.TRUTH.topic)
    has_truth = truth is not None and len(truth) > 0
    meas_err = None
    if has_truth:
        i = sample_index(truth.t_ns, inputs.meas_t_ns)
        exact = (i >= 0) & (truth.t_ns[np.maximum(i, 0)] == inputs.meas_t_ns)
        true_euler = truth.cols("roll_rad", "pitch_rad", "yaw_rad")[np.maximum(i, 0)]
        meas_err = np.where(exact[:, None], _wrap(inputs.meas_euler_BL_rad - true_euler), np.nan)
    act = ch.get(schema.ACTUATORS.topic)
    h_rel = None
    if has_truth:
        h = truth.cols("h_total_I_x_Nms", "h_total_I_y_Nms", "h_total_I_z_Nms")
        h0 = np.linalg.norm(h[0])
        h_rel = np.linalg.norm(h - h[0], axis=1) / h0 if h0 > 0 else np.zeros(len(h))
    s = result.summary
    props = {
        "recording": str(result.path.name),
        "toolkit_version": __version__,
        "truth": str(s["truth"]),
        "filters": ",".join(result.outputs),
        "t_update_s": repr(cfg.t_update_s),
        "t_gyro_s": repr(cfg.t_gyro_s),
        "sigma_v_rad_sqrt_s": repr(cfg.sigma_v),
        "sigma_u_rad_s_sqrt_s": repr(cfg.sigma_u),
        "sigma_e_rad": repr(cfg.sigma_e),
        "sigma_n_deg": ",".join(f"{x / DEG:.6g}" for x in cfg.sigma_n),
        "steady_state_window_s": str(s["steady_state_window_s"]),
    }
    # imported bench data: its L is the input's fixed reference frame, and the fields the
    # importer had to fill (momentum, eclipse) carry no information: leave them out
    user_md = data.metadata.get("toolkit.user", {}) if isinstance(data.metadata, dict) else {}
    imported = any(k.startswith("import.") for k in user_md)
    frame = "LVLH"
    if imported and user_md.get("import.reference_frame", "").startswith("fixed"):
        frame = user_md.get("import.frame_name", "reference")
    h_I = truth.cols("h_total_I_x_Nms", "h_total_I_y_Nms", "h_total_I_z_Nms") if has_truth else None
    if h_I is not None and not np.any(h_I):
        h_I, h_rel = None, None
    eclipse = (truth.col("in_eclipse") > 0.5) if has_truth else None
    if imported and eclipse is not None and not eclipse.any():
        eclipse = None
    return ReplayProducts(
        reference_frame=frame,
        recording=str(result.path.name),
        properties=props,
        scenario_toml=data.scenario_toml,
        filters=fps,
        steady_state_window_s=tuple(s["steady_state_window_s"])
        if s["steady_state_window_s"]
        else None,
        meas_t_ns=inputs.meas_t_ns,
        meas_error_rad=meas_err,
        truth_t_ns=truth.t_ns if has_truth else None,
        eclipse=eclipse,
        pointing_error_rad=truth.cols("roll_rad", "pitch_rad", "yaw_rad") if has_truth else None,
        h_total_I=h_I,
        h_total_rel_change=h_rel,
        truth_q_BL=_truth_q_BL(truth, ch) if has_truth else None,
        control_t_ns=act.t_ns if act is not None and len(act) else None,
        torque_B_Nm=act.cols("torque_x_Nm", "torque_y_Nm", "torque_z_Nm")
        if act is not None and len(act)
        else None,
        wheel_momentum_B_Nms=act.cols(
            "wheel_momentum_x_Nms", "wheel_momentum_y_Nms", "wheel_momentum_z_Nms"
        )
        if act is not None and len(act)
        else None,
        summary_table=summary_markdown(result.summary),
    )


def _truth_q_BL(truth: ChannelData, ch: Mapping[str, ChannelData]) -> NDArray[np.float64]:
    return rot.dcm_to_quat(rot.euler321_to_dcm(truth.cols("roll_rad", "pitch_rad", "yaw_rad")))


def _wrap(a: NDArray[np.float64]) -> NDArray[np.float64]:
    return (a + np.pi) % (2 * np.pi) - np.pi


def run_demo(*args: Any, **kwargs: Any) -> int:
    """See :func:`toolkit.demo.run_demo` (kept here for callers of the earlier layout)."""
    from toolkit.demo import run_demo as _run_demo

    return _run_demo(*args, **kwargs)


__all__ = [
    "FilterEvaluation",
    "ReplayOptions",
    "ReplayResult",
    "build_products",
    "evaluate_filter",
    "filter_inputs_from_channels",
    "print_summary",
    "replay_recording",
    "run_filters",
]
