"""A replay's typed summary from its results: statistics over the samples found from the data.

:func:`summarize` selects the samples (:mod:`toolkit.analysis.windows`), scores each
filter over them (:mod:`toolkit.analysis.metrics`) and returns the
:class:`~toolkit.analysis.summary.ReplaySummary` that the report, the JSON and the views
read.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from toolkit import AXES, DEG, MILLIRAD, NS_PER_S, PPM, __version__
from toolkit.analysis import health, metrics, windows
from toolkit.analysis.evaluation import FilterEvaluation
from toolkit.analysis.summary import Axes3, FilterSummary, InputSummary, ReplaySummary
from toolkit.config import FilterConfig
from toolkit.estimators.filters import label
from toolkit.estimators.types import FilterInputs, FilterOutput
from toolkit.telemetry import schema


def summarize(
    path: Path,
    data: Any,
    inputs: FilterInputs,
    cfg: FilterConfig,
    outputs: Mapping[str, FilterOutput],
    evals: Mapping[str, FilterEvaluation],
    notes: list[str],
) -> ReplaySummary:
    """The typed summary: statistics over the samples found from the data (analysis.windows)."""
    ch = data.channels
    has_truth = schema.TRUTH.topic in ch and len(ch[schema.TRUTH.topic]) > 0
    first = next(iter(evals.values()))
    t_eval_s = first.t_ns * 1e-9
    t0_s = float(inputs.gyro_t_ns[0]) * 1e-9 if len(inputs.gyro_t_ns) else 0.0
    eclipse = windows.eclipse_mask(ch, first.t_ns)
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
    w0, w1 = sel.window_s
    meas_in_win = (inputs.meas_t_ns * 1e-9 >= w0) & (inputs.meas_t_ns * 1e-9 <= w1)
    filters: dict[str, FilterSummary] = {}
    for n, e in evals.items():
        o = outputs[n]
        m = sel.mask
        nees_all = e.nees if bias_truth_real else e.nees_att
        nees_mask = None
        if e.nees_t_ns is not None:
            nees_mask = (e.nees_t_ns * 1e-9 >= w0) & (e.nees_t_ns * 1e-9 <= w1)
        stats = metrics.filter_summary(
            err_att_rad=None if e.err_att_rad is None else e.err_att_rad[m],
            sigma_att_rad=e.sigma_att_rad[m],
            nees=None if nees_all is None else nees_all[nees_mask],
            nees_dof=(6 if bias_truth_real else 3) if nees_all is not None else None,
            nis=o.nis[meas_in_win],
            nis_dof=o.nis_dof[meas_in_win],
            rejected=o.rejected,
        )
        transient = rms_bias = None
        if e.err_att_rad is not None:
            tr = metrics.transient_times(e.t_ns * 1e-9 - t0_s, e.err_att_rad, e.sigma_att_rad)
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
            e.sigma_att_rad[m],
            o.nis[meas_in_win],
            o.nis_dof[meas_in_win],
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
            calibration=calibration_summary(o),
            resets=0 if o.reset is None else int(np.count_nonzero(o.reset)),
        )
    verdict = health.gross_check(outputs, inputs)
    epoch_ns = int(getattr(data, "epoch_ns", 0) or 0)
    start_ns = int(inputs.gyro_t_ns[0]) if len(inputs.gyro_t_ns) else 0
    dt_eval = np.median(np.diff(t_eval_s)) if len(t_eval_s) > 1 else 0.0
    return ReplaySummary(
        recording=str(path),
        toolkit_version=__version__,
        duration_s=float((inputs.gyro_t_ns[-1] - inputs.gyro_t_ns[0]) / NS_PER_S)
        if len(inputs.gyro_t_ns)
        else 0.0,
        truth=bool(has_truth),
        steady_state_window_s=sel.window_s,
        steady_state_window_rule=sel.rule,
        statistics_samples=int(sel.mask.sum()),
        t_update_s=cfg.t_update_s,
        eclipse_time_s=float(np.sum(eclipse) * dt_eval),
        filters=filters,
        input=input_summary(data, notes),
        consistency=verdict.to_dict(),
        epoch_utc=utc_text(epoch_ns),
        start_utc=utc_text(epoch_ns + start_ns),
        start_s=start_ns * 1e-9,
    )


def utc_text(t_ns: int) -> str:
    """ISO 8601 UTC text of ns since the Unix epoch (to the microsecond)."""
    import datetime as dt

    t = dt.datetime(1970, 1, 1, tzinfo=dt.UTC) + dt.timedelta(microseconds=t_ns // 1000)
    return t.strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def calibration_summary(o: FilterOutput) -> dict[str, dict[str, float]] | None:
    """The calibration at the end of the run, scale factors in ppm and misalignments in mrad."""
    if o.calibration is None or len(o.calibration) == 0:
        return None
    from toolkit.estimators.ekf_cal import CALIBRATION_NAMES

    out = {}
    for j, name in enumerate(CALIBRATION_NAMES):
        unit, key = (
            (PPM, name + "_ppm")
            if name.startswith("scale")
            else (MILLIRAD, name.removesuffix("_rad") + "_mrad")
        )
        out[key] = {
            "estimate": float(o.calibration[-1, j] / unit),
            "sigma": float(o.calibration_sigma[-1, j] / unit),
        }
    return out


def input_summary(data: Any, notes: list[str]) -> InputSummary:
    """What the reader found, and the notes the replay added."""
    report = data.report
    lost = int(sum(sum(v.values()) for v in report.dropped_per_topic.values()))
    return InputSummary(
        messages=int(data.total_messages),
        messages_per_topic=dict(report.messages_per_topic),
        lost_messages=lost,
        lost_messages_exact=bool(report.counts_exact),
        lost_bytes=int(report.lost_bytes),
        lost_time_span_s=[t * 1e-9 for t in report.lost_time_span_ns]
        if report.lost_time_span_ns
        else None,
        dropped_per_topic={k: dict(v) for k, v in report.dropped_per_topic.items()},
        damaged=bool(report.damaged),
        damage=list(report.damage),
        issues=list(report.issues) + notes,
        unknown_topics=dict(report.unknown_topics),
    )


__all__ = ["input_summary", "summarize"]
