"""The .rrd's contents from a replay's typed results: recording channels + filter results ->
:class:`~toolkit.viz.products.ReplayProducts` (arrays only; :mod:`toolkit.viz` draws them).

This module sits between the replay and the viewer edge: it may read the recording's
channels (telemetry) and the results (analysis), so that :mod:`toolkit.viz` imports
neither.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from toolkit import DEG, __version__
from toolkit import rotations as rot
from toolkit.analysis import consistency
from toolkit.analysis.evaluation import sample_index
from toolkit.estimators.filters import label
from toolkit.report import summary_markdown
from toolkit.telemetry import schema
from toolkit.telemetry.schema import ChannelData
from toolkit.viz.products import FilterProducts, ReplayProducts

if TYPE_CHECKING:
    from toolkit.replay import ReplayResult


def build_products(result: ReplayResult, data: Any) -> ReplayProducts:
    """Everything the .rrd shows, as arrays (see toolkit.viz.products)."""
    ch = data.channels
    inputs = result.inputs
    cfg = result.filter_config
    fps = []
    for n, e in result.evaluations.items():
        o = result.outputs[n]
        analytic_post = analytic_prior = None
        f_sum = result.summary.filters[n]
        if f_sum.analytic_sigma_post_deg is not None:
            # the closed form computed once, for the summary
            analytic_post = np.array(f_sum.analytic_sigma_post_deg.values()) * DEG
            analytic_prior = np.array(f_sum.analytic_sigma_prior_deg.values()) * DEG
        dofs = sorted({int(d) for d in np.unique(o.nis_dof) if d > 0})
        fps.append(
            FilterProducts(
                name=n,
                label=label(n),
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
        "truth": str(s.truth),
        "filters": ",".join(result.outputs),
        "t_update_s": repr(cfg.t_update_s),
        "t_gyro_s": repr(cfg.t_gyro_s),
        "sigma_v_rad_sqrt_s": repr(cfg.sigma_v),
        "sigma_u_rad_s_sqrt_s": repr(cfg.sigma_u),
        "sigma_e_rad": repr(cfg.sigma_e),
        "sigma_n_deg": ",".join(f"{x / DEG:.6g}" for x in cfg.sigma_n),
        "steady_state_window_s": str(s.to_dict()["steady_state_window_s"]),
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
        steady_state_window_s=s.steady_state_window_s,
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
        summary_table=summary_markdown(s),
    )


def _truth_q_BL(truth: ChannelData, ch: Mapping[str, ChannelData]) -> NDArray[np.float64]:
    return rot.dcm_to_quat(rot.euler321_to_dcm(truth.cols("roll_rad", "pitch_rad", "yaw_rad")))


def _wrap(a: NDArray[np.float64]) -> NDArray[np.float64]:
    return (a + np.pi) % (2 * np.pi) - np.pi


__all__ = ["build_products"]
