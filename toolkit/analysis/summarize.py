"""A replay's typed summary from its results: statistics over the samples found from the data.

:func:`summarize` selects the samples (:mod:`toolkit.analysis.windows`), scores each
filter over them (:mod:`toolkit.analysis.metrics`) and returns the
:class:`~toolkit.analysis.summary.ReplaySummary` that the report, the JSON and the views
read.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from toolkit import AXES, DEG, MILLIRAD, NS_PER_S, PPM, __version__
from toolkit.analysis import health, metrics, windows
from toolkit.analysis.evaluation import FilterEvaluation
from toolkit.analysis.summary import Axes3, FilterSummary, InputSummary, ReplaySummary
from toolkit.config import FilterConfig
from toolkit.estimators.filters import label
from toolkit.estimators.types import FilterInputs


def summarize(
    path: Path,
    data: Any,
    cfg: FilterConfig,
    run: Any,
    notes: list[str],
    reference_sigma_rad: Any = None,
) -> ReplaySummary:
    """The typed summary of a block-by-block replay (:class:`toolkit.pipeline.BlockReplay`):
    statistics over the samples found from the data (analysis.windows).

    ``data`` is the recording's header side (metadata, epoch, the reader's report once the
    blocks are read). The statistics use the run's evaluation sample (every row of a
    recording that fits :data:`toolkit.pipeline.MAX_SAMPLES`, every k-th of a longer one)
    and its per-measurement tables (NIS over the window, whatever their length).
    """
    has_truth = bool(run.has_truth)
    evals: dict[str, FilterEvaluation] = run.sample_evaluations()
    first = next(iter(evals.values()))
    t_eval_s = first.t_ns * 1e-9
    t0_s = (run.gyro_t0 or 0) * 1e-9
    eclipse = run.sample_eclipse()
    sel = windows.select(evals, t_eval_s, eclipse, has_truth)
    # NEES over [attitude, bias] needs a measured bias truth; imported bench data often fills it
    user_md = data.metadata.get("toolkit.user", {}) if isinstance(data.metadata, dict) else {}
    real = user_md.get("import.truth_real_fields")
    bias_truth_real = real is None or "gyro_bias" in real
    if has_truth and not bias_truth_real:
        notes.append(
            "NEES uses the attitude states only (3 dof): the recording's gyro-bias truth is filled, "
            "not measured (metadata import.truth_real_fields)"
        )
    if run.stride > 1:
        notes.append(
            f"statistics and views use every {run.stride}th evaluation sample of this long "
            "record (the Parquet table holds every sample)"
        )
    w0, w1 = sel.window_s
    filters: dict[str, FilterSummary] = {}
    for n, e in evals.items():
        fr = run.runs[n]
        m = sel.mask
        nees_all = e.nees if bias_truth_real else e.nees_att
        nees_mask = None
        if e.nees_t_ns is not None:
            nees_mask = (e.nees_t_ns * 1e-9 >= w0) & (e.nees_t_ns * 1e-9 <= w1)
        nis = run.nis_stats(n, w0, w1)
        stats = metrics.filter_summary(
            err_att_rad=None if e.err_att_rad is None else e.err_att_rad[m],
            sigma_att_rad=e.scoring_sigma_rad[m],
            nees=None if nees_all is None else nees_all[nees_mask],
            nees_dof=(6 if bias_truth_real else 3) if nees_all is not None else None,
            nis_stats=nis,
            rejected=fr.rejected,
        )
        transient = rms_bias = None
        if e.err_att_rad is not None:
            tr = metrics.transient_times(e.t_ns * 1e-9 - t0_s, e.err_att_rad, e.scoring_sigma_rad)
            transient = Axes3.of(tr[ax] for ax in AXES)
            rms_bias = Axes3.of(
                float(np.sqrt(np.mean(e.err_bias_rad_s[m, i] ** 2)) / DEG) for i in range(3)
            )
        post = prior = None
        if n == "sskf":
            from toolkit.estimators.sskf import sskf_params_and_steady_state

            ss = sskf_params_and_steady_state(cfg)[1]
            post = Axes3.of(np.sqrt(ss.p_theta_post) / DEG)
            prior = Axes3.of(np.sqrt(ss.p_theta_prior) / DEG)
        over = health.overconfidence(
            e.t_ns[m] * 1e-9,
            None if e.err_att_rad is None else e.err_att_rad[m],
            e.scoring_sigma_rad[m],
            nis,
        )
        filters[n] = FilterSummary(
            name=n,
            label=label(n),
            stats=stats,
            transient_s=transient,
            rms_bias_error_deg_s=rms_bias,
            eclipse_recovery_s=sel.recovery.get(n),
            analytic_sigma_post_deg=post,
            analytic_sigma_prior_deg=prior,
            overconfident=over,
            reported_sigma_deg=None
            if e.score_sigma_att_rad is None
            else Axes3.of(np.sqrt(np.mean(e.sigma_att_rad[m] ** 2, axis=0)) / DEG),
            calibration=calibration_summary(fr.calibration_last),
            resets=fr.tally.resets,
        )
    verdict = health.gross_check_tallies(
        {n: r.tally for n, r in run.runs.items()}, run.first_inputs or _empty_inputs()
    )
    epoch_ns = int(getattr(data, "epoch_ns", 0) or 0)
    start_ns = int(run.gyro_t0 or 0)
    dt_eval = np.median(np.diff(t_eval_s)) if len(t_eval_s) > 1 else 0.0
    return ReplaySummary(
        recording=str(path),
        toolkit_version=__version__,
        duration_s=float((run.gyro_t1 - run.gyro_t0) / NS_PER_S)
        if run.gyro_t0 is not None
        else 0.0,
        truth=has_truth,
        steady_state_window_s=sel.window_s,
        steady_state_window_rule=sel.rule,
        statistics_samples=int(sel.mask.sum()),
        t_update_s=cfg.t_update_s,
        eclipse_time_s=float(np.sum(eclipse) * dt_eval),
        filters=filters,
        input=input_summary(data, notes),
        consistency=verdict.to_dict(),
        reference_sigma_deg=None
        if reference_sigma_rad is None
        else Axes3.of(np.asarray(reference_sigma_rad) / DEG),
        epoch_utc=utc_text(epoch_ns),
        start_utc=utc_text(epoch_ns + start_ns),
        start_s=start_ns * 1e-9,
        statistics_stride=int(run.stride),
    )


def _empty_inputs() -> FilterInputs:
    return FilterInputs(
        gyro_t_ns=np.zeros(0, np.int64),
        gyro_dtheta_B_rad=np.zeros((0, 3)),
        meas_t_ns=np.zeros(0, np.int64),
        meas_euler_BL_rad=np.zeros((0, 3)),
        meas_C_LI=np.zeros((0, 3, 3)),
        init_C_LI=np.eye(3),
    )


def utc_text(t_ns: int) -> str:
    """ISO 8601 UTC text of ns since the Unix epoch (to the microsecond)."""
    import datetime as dt

    t = dt.datetime(1970, 1, 1, tzinfo=dt.UTC) + dt.timedelta(microseconds=t_ns // 1000)
    return t.strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def calibration_summary(last: Any) -> dict[str, dict[str, float]] | None:
    """The calibration at the end of the run (``last``: (estimate (9,), sigma (9,)) or None),
    scale factors in ppm and misalignments in mrad."""
    if last is None:
        return None
    from toolkit.estimators.ekf_cal import CALIBRATION_NAMES

    est, sig = last
    out = {}
    for j, name in enumerate(CALIBRATION_NAMES):
        if name.startswith("scale"):
            unit, key = PPM, name + "_ppm"
        else:
            unit, key = MILLIRAD, name.removesuffix("_rad") + "_mrad"
        out[key] = {"estimate": float(est[j] / unit), "sigma": float(sig[j] / unit)}
    return out


def input_summary(data: Any, notes: list[str]) -> InputSummary:
    """What the reader found (its own ``input`` block), and the notes the replay added."""
    d = data.report.input_summary(data.total_messages)
    d["issues"] = list(d.get("issues", [])) + list(notes)
    return InputSummary(d)


__all__ = ["input_summary", "summarize"]
