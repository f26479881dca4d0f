"""Score a filter's output against truth: attitude and bias errors, NEES.

The output is sampled at the truth times (or at the sensor epochs when the
recording has no truth). Attitude error is the body-frame small-angle vector
``e`` with ``C_est = exp(-[e x]) C_true``: its components are the roll, pitch
and yaw errors for an Earth-pointing body, the quantities whose 1 sigma the
filters report.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from toolkit import rotations as rot
from toolkit.estimators.types import FilterInputs, FilterOutput
from toolkit.inputs import lvlh_at
from toolkit.telemetry import schema
from toolkit.telemetry.schema import ChannelData


@dataclass(frozen=True, slots=True, kw_only=True)
class FilterEvaluation:
    """A filter's output sampled on the evaluation grid (truth times, or sensor times without truth).

    t_ns (T,); sigma_att_rad, sigma_bias_rad_s, bias_B_rad_s, est_euler_BL_rad (T,3);
    err_att_rad (T,3) body-frame small-angle error (roll, pitch, yaw axes),
    err_angle_rad (T,), err_bias_rad_s (T,3) - None without truth;
    nees_t_ns (K,), nees (K,) 6-dof [attitude, bias] and nees_att (K,) 3-dof at sensor epochs
    with truth.
    score_sigma_att_rad (T,3): the sigma errors against the truth are scored with: the
    reported one combined with the reference's own (sqrt(sigma^2 + sigma_ref^2)); the
    reported sigma itself when the reference is taken as perfect.
    """

    name: str
    t_ns: NDArray[np.int64]
    sigma_att_rad: NDArray[np.float64]
    sigma_bias_rad_s: NDArray[np.float64]
    bias_B_rad_s: NDArray[np.float64]
    q_BI: NDArray[np.float64]
    est_euler_BL_rad: NDArray[np.float64]
    err_att_rad: NDArray[np.float64] | None
    err_angle_rad: NDArray[np.float64] | None
    err_bias_rad_s: NDArray[np.float64] | None
    nees_t_ns: NDArray[np.int64] | None
    nees: NDArray[np.float64] | None
    nees_att: NDArray[np.float64] | None
    score_sigma_att_rad: NDArray[np.float64] | None = None

    @property
    def scoring_sigma_rad(self) -> NDArray[np.float64]:
        """The sigma the errors are scored with (see the class docstring)."""
        return self.sigma_att_rad if self.score_sigma_att_rad is None else self.score_sigma_att_rad


def sample_index(t_out: NDArray[np.int64], t_at: NDArray[np.int64]) -> NDArray[np.int64]:
    """Index of the latest output at or before each time (-1 where none)."""
    return np.searchsorted(t_out, t_at, side="right") - 1


def evaluate_filter(
    out: FilterOutput,
    channels: Mapping[str, ChannelData],
    inputs: FilterInputs,
    reference_sigma_rad: NDArray[np.float64] | None = None,
    *,
    truth_grid: bool | None = None,
) -> FilterEvaluation:
    """Sample a filter's output at the truth times (or sensor epochs) and score it against truth.

    ``reference_sigma_rad`` (3,): the truth's own 1 sigma per body axis; every error measured
    against the truth holds it, so it is added (in quadrature) to the filter's attitude
    covariance wherever the error is scored (NEES, ``score_sigma_att_rad``).

    ``truth_grid``: whether the recording has truth at all (block by block a block may hold
    none: it then scores no sample, instead of moving to the sensor epochs); default: this
    call's channels decide.
    """
    truth = channels.get(schema.TRUTH.topic)
    has_truth = truth is not None and len(truth) > 0
    if truth_grid is not None:
        if truth_grid and not has_truth:
            truth = ChannelData(
                schema.TRUTH, np.zeros(0, np.int64), np.zeros((0, len(schema.TRUTH.fields)))
            )
        has_truth = bool(truth_grid)
    t_eval = truth.t_ns if has_truth else inputs.meas_t_ns
    idx = sample_index(out.t_ns, t_eval)
    keep = idx >= 0
    t_eval, idx = t_eval[keep], idx[keep]
    q_est = out.q_BI[idx]
    c_est = rot.quat_to_dcm(q_est)
    nav = channels.get(schema.NAVIGATION.topic)
    if nav is not None and len(nav):
        c_li, ok_nav = lvlh_at(nav, t_eval)
    else:  # a star tracker without an orbit: Euler angles relative to ECI
        c_li, ok_nav = np.broadcast_to(np.eye(3), (len(t_eval), 3, 3)), np.ones(len(t_eval), bool)
    est_euler = np.full((len(t_eval), 3), np.nan)
    if ok_nav.any():
        est_euler[ok_nav] = rot.dcm_to_euler321(c_est[ok_nav] @ np.swapaxes(c_li[ok_nav], -1, -2))
    err_att = err_angle = err_bias = nees_t = nees6 = nees3 = None
    if has_truth:
        tq = truth.cols("q_BI_x", "q_BI_y", "q_BI_z", "q_BI_w")[keep]
        c_true = rot.quat_to_dcm(tq)
        err_att = rot.attitude_error_B(c_est, c_true)
        err_angle = np.linalg.norm(err_att, axis=1)
        err_bias = (
            out.bias_B_rad_s[idx]
            - truth.cols("gyro_bias_x_rad_s", "gyro_bias_y_rad_s", "gyro_bias_z_rad_s")[keep]
        )
        # NEES at sensor epochs that have truth, against the filter's covariance after the epoch
        common, i_meas, i_truth = np.intersect1d(inputs.meas_t_ns, t_eval, return_indices=True)
        # also when no epoch is common (a block without one keeps the same columns)
        x = np.concatenate([err_att[i_truth], err_bias[i_truth]], axis=1)
        cov = out.cov_post[i_meas]
        if reference_sigma_rad is not None:
            cov = cov.copy()
            cov[:, [0, 1, 2], [0, 1, 2]] += np.asarray(reference_sigma_rad) ** 2
        good = np.all(np.isfinite(cov.reshape(len(cov), 36)), axis=1)
        nees6 = np.full(len(common), np.nan)
        nees3 = np.full(len(common), np.nan)
        if good.any():
            nees6[good] = np.einsum(
                "ni,ni->n", x[good], np.linalg.solve(cov[good], x[good][..., None])[..., 0]
            )
            xa = x[good, :3]
            nees3[good] = np.einsum(
                "ni,ni->n", xa, np.linalg.solve(cov[good][:, :3, :3], xa[..., None])[..., 0]
            )
        nees_t = common
    score = None
    if has_truth and reference_sigma_rad is not None:
        score = np.sqrt(out.sigma_att_rad[idx] ** 2 + np.asarray(reference_sigma_rad) ** 2)
    return FilterEvaluation(
        score_sigma_att_rad=score,
        name=out.name,
        t_ns=t_eval,
        sigma_att_rad=out.sigma_att_rad[idx],
        sigma_bias_rad_s=out.sigma_bias_rad_s[idx],
        bias_B_rad_s=out.bias_B_rad_s[idx],
        q_BI=q_est,
        est_euler_BL_rad=est_euler,
        err_att_rad=err_att,
        err_angle_rad=err_angle,
        err_bias_rad_s=err_bias,
        nees_t_ns=nees_t,
        nees=nees6,
        nees_att=nees3,
    )
