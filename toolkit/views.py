"""The .rrd's contents from a replay's typed results: recording channels + filter results ->
:class:`~toolkit.viz.products.ReplayProducts` (arrays only; :mod:`toolkit.viz` draws them).

This module sits between the replay and the viewer edge: it may read the recording's
channels and metadata (telemetry), the scenario (sim, for the sun direction) and the
results (analysis, estimators), so that :mod:`toolkit.viz` imports none of them. Names
and labels of the filters come from :mod:`toolkit.estimators.filters`; the NEES degrees
of freedom and the statistics window (found or a fallback) from the summary.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from toolkit import DEG, NS_PER_S, __version__
from toolkit import rotations as rot
from toolkit.analysis import consistency, windows
from toolkit.analysis.evaluation import sample_index
from toolkit.estimators.filters import label
from toolkit.report import summary_markdown
from toolkit.telemetry import schema
from toolkit.telemetry.schema import ChannelData
from toolkit.viz.products import FilterProducts, ReplayProducts

if TYPE_CHECKING:
    from toolkit.replay import ReplayResult

#: the import metadata shown under its own heading, not as a key: value line
_MAPPING_KEY = "import.mapping_toml"


def build_products(result: ReplayResult, data: Any) -> ReplayProducts:
    """Everything the .rrd shows, as arrays (see toolkit.viz.products)."""
    ch = data.channels
    inputs = result.inputs
    cfg = result.filter_config
    s = result.summary
    fps = []
    for n, e in result.evaluations.items():
        o = result.outputs[n]
        f_sum = s.filters[n]
        analytic_post = analytic_prior = None
        if f_sum.analytic_sigma_post_deg is not None:
            # the closed form computed once, for the summary
            analytic_post = np.array(f_sum.analytic_sigma_post_deg.values()) * DEG
            analytic_prior = np.array(f_sum.analytic_sigma_prior_deg.values()) * DEG
        dofs = sorted({int(d) for d in np.unique(o.nis_dof) if d > 0})
        # the NEES the summary scores: 3 dof (attitude) when the bias truth is filled
        nees_dof = int(f_sum.stats.nees_dof or 6)
        nees = e.nees_att if nees_dof == 3 else e.nees
        cal_names: tuple[str, ...] = ()
        if o.calibration is not None:
            from toolkit.estimators.ekf_cal import CALIBRATION_NAMES

            cal_names = tuple(CALIBRATION_NAMES)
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
                nees_t_ns=e.nees_t_ns if nees is not None else None,
                nees=nees,
                nees_dof=nees_dof,
                nees_bounds=consistency.chi2_bounds(nees_dof, 1, 0.95),
                nis_t_ns=inputs.meas_t_ns,
                nis=o.nis,
                nis_dof=o.nis_dof,
                nis_bounds={d: consistency.chi2_bounds(d, 1, 0.95) for d in dofs},
                innovation_rad=o.innovation_rad,
                innovation_sigma_rad=o.innovation_sigma_rad,
                rejected=o.rejected,
                calibration_t_ns=inputs.meas_t_ns if o.calibration is not None else None,
                calibration=o.calibration,
                calibration_sigma=o.calibration_sigma,
                calibration_names=cal_names,
            )
        )
    truth = ch.get(schema.TRUTH.topic)
    has_truth = truth is not None and len(truth) > 0
    nav = ch.get(schema.NAVIGATION.topic)
    has_nav = nav is not None and len(nav) > 0
    act = ch.get(schema.ACTUATORS.topic)
    has_act = act is not None and len(act) > 0
    h_rel = None
    if has_truth:
        h = truth.cols("h_total_I_x_Nms", "h_total_I_y_Nms", "h_total_I_z_Nms")
        h0 = np.linalg.norm(h[0])
        h_rel = np.linalg.norm(h - h[0], axis=1) / h0 if h0 > 0 else np.zeros(len(h))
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
    user_md = data.metadata.get("toolkit.user", {}) if isinstance(data.metadata, dict) else {}
    imported = any(k.startswith("import.") for k in user_md)
    # imported bench data: its L is the input's fixed reference frame; a star tracker
    # without navigation measures relative to ECI
    frame = "LVLH"
    if imported and str(user_md.get("import.reference_frame", "")).startswith("fixed"):
        frame = user_md.get("import.frame_name", "reference")
    elif not has_nav:
        frame = "ECI"
    h_I = truth.cols("h_total_I_x_Nms", "h_total_I_y_Nms", "h_total_I_z_Nms") if has_truth else None
    # the fields an importer had to fill (momentum, eclipse) carry no information: leave them out
    if h_I is not None and not np.any(h_I):
        h_I, h_rel = None, None
    eclipse = (truth.col("in_eclipse") > 0.5) if has_truth else None
    if imported and eclipse is not None and not eclipse.any():
        eclipse = None
    sun_L, sun_note = _sun_L(data.scenario_toml, truth, nav, frame) if has_truth else (None, "")
    if not has_truth:
        sun_note = "no truth time base in the recording"
    notes = list(s.input.issues)
    import_info = {
        k: str(v) for k, v in user_md.items() if k.startswith("import.") and k != _MAPPING_KEY
    }
    true_bias = (
        truth.cols("gyro_bias_x_rad_s", "gyro_bias_y_rad_s", "gyro_bias_z_rad_s")
        if has_truth
        else None
    )
    real = user_md.get("import.truth_real_fields")
    if true_bias is not None and real is not None and "gyro_bias" not in real:
        notes.append(
            "the true gyro bias drawn in the Bias tab is filled by the import, not measured "
            f"(import.truth_filled_fields: {user_md.get('import.truth_filled_fields', '?')})"
        )
    return ReplayProducts(
        reference_frame=frame,
        recording=str(result.path.name),
        properties=props,
        scenario_toml=data.scenario_toml,
        filters=fps,
        steady_state_window_s=s.steady_state_window_s,
        window_found=s.steady_state_window_rule == windows.RULE_FOUND,
        window_rule=s.steady_state_window_rule,
        meas_t_ns=inputs.meas_t_ns,
        meas_error_rad=_meas_error(inputs, truth) if has_truth else None,
        truth_t_ns=truth.t_ns if has_truth else None,
        eclipse=eclipse,
        pointing_error_rad=truth.cols("roll_rad", "pitch_rad", "yaw_rad") if has_truth else None,
        true_bias_B_rad_s=true_bias,
        h_total_I=h_I,
        h_total_rel_change=h_rel,
        truth_q_BL=_truth_q_BL(truth) if has_truth else None,
        sun_L=sun_L,
        sun_note=sun_note,
        control_t_ns=act.t_ns if has_act else None,
        torque_B_Nm=act.cols("torque_x_Nm", "torque_y_Nm", "torque_z_Nm") if has_act else None,
        wheel_momentum_B_Nms=act.cols(
            "wheel_momentum_x_Nms", "wheel_momentum_y_Nms", "wheel_momentum_z_Nms"
        )
        if has_act
        else None,
        true_calibration=None if imported else _true_calibration(data.scenario_toml, fps),
        summary_table=summary_markdown(s),
        notes=tuple(notes),
        import_info=import_info,
        mapping_toml=user_md.get(_MAPPING_KEY) if imported else None,
    )


def _truth_q_BL(truth: ChannelData) -> NDArray[np.float64]:
    return rot.dcm_to_quat(rot.euler321_to_dcm(truth.cols("roll_rad", "pitch_rad", "yaw_rad")))


def _wrap(a: NDArray[np.float64]) -> NDArray[np.float64]:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _meas_error(inputs: Any, truth: ChannelData) -> NDArray[np.float64]:
    """Sensor - truth per axis at the sensor epochs (rad; NaN without a sample or truth there).

    Euler samples: the angle differences (wrapped); star-tracker samples: the body-frame
    small-angle error of the measured attitude, ``C_meas = exp(-[e x]) C_true``.
    """
    t = inputs.meas_t_ns
    i = np.maximum(sample_index(truth.t_ns, t), 0)
    exact = truth.t_ns[i] == t
    true_euler = truth.cols("roll_rad", "pitch_rad", "yaw_rad")[i]
    err = np.where(exact[:, None], _wrap(inputs.meas_euler_BL_rad - true_euler), np.nan)
    q = getattr(inputs, "meas_q_BI", None)
    if q is not None:
        star = np.all(np.isfinite(q), axis=1) & exact
        if star.any():
            c_true = rot.quat_to_dcm(truth.cols("q_BI_x", "q_BI_y", "q_BI_z", "q_BI_w")[i[star]])
            err[star] = rot.attitude_error_B(rot.quat_to_dcm(q[star]), c_true)
    return err


def _sun_L(
    scenario_toml: str | None,
    truth: ChannelData,
    nav: ChannelData | None,
    frame: str,
) -> tuple[NDArray[np.float64] | None, str]:
    """Unit sun direction in L at the truth times from the recording's scenario, and why not."""
    if not scenario_toml:
        return None, "the recording has no scenario (imported data): the sun is unknown"
    if frame != "LVLH" or nav is None or len(nav) == 0:
        return None, f"the reference frame is {frame}, not an orbit frame"
    from toolkit.config import scenario_from_toml
    from toolkit.errors import ToolkitError
    from toolkit.inputs import lvlh_at
    from toolkit.sim.sun import sun_direction

    try:
        sc = scenario_from_toml(scenario_toml)
    except ToolkitError as exc:
        return None, f"the recording's scenario does not load ({exc})"
    t = truth.t_ns
    s_I = sun_direction(sc.sun, t / NS_PER_S)
    c_li, ok = lvlh_at(nav, t)
    s_L = np.full((len(t), 3), np.nan)
    s_L[ok] = np.einsum("nij,nj->ni", c_li[ok], s_I[ok])
    return s_L, ""


def _true_calibration(
    scenario_toml: str | None, fps: list[FilterProducts]
) -> NDArray[np.float64] | None:
    """The simulated gyro calibration in the calibrating filter's state order, from the scenario."""
    cal = next((f for f in fps if f.calibration is not None), None)
    if cal is None or not scenario_toml:
        return None
    from toolkit.config import scenario_from_toml
    from toolkit.errors import ToolkitError

    try:
        g = scenario_from_toml(scenario_toml).gyro
    except ToolkitError:
        return None
    m = np.asarray(g.misalignment_rad, np.float64)
    sf = np.asarray(g.scale_factor_ppm, np.float64) * 1e-6
    ij = {"x": 0, "y": 1, "z": 2}
    out = []
    for name in cal.calibration_names:
        if name.startswith("scale_factor_"):
            out.append(sf[ij[name[-1]]])
        else:  # misalignment_ab_rad: the off-diagonal term A[a, b] of the input-axis matrix
            a, b = name.removeprefix("misalignment_")[:2]
            out.append(m[ij[a], ij[b]])
    return np.array(out)


__all__ = ["build_products"]
