"""The replay's per-sample table (``--parquet``): one long-format polars frame per filter.

Columns (SI units; radians unless a name says otherwise), one row per evaluation time
(truth times, or sensor epochs without truth):

    filter, t_ns, t_s                                ns and s since the recording's epoch
    utc                                              the same instant, UTC (Datetime, ns)
    est_{axis}_rad, sigma_{axis}_rad                 estimated Euler angles B rel. L, 1 sigma
    bias_{x,y,z}_rad_s, sigma_bias_{x,y,z}_rad_s     gyro-bias estimate and its 1 sigma
    err_{axis}_rad, err_bias_{x,y,z}_rad_s           errors against truth (with truth)
    q_BI_{x,y,z,w}                                   attitude estimate, scalar-last
    err_angle_rad                                    total error angle (with truth)
    nis, nis_dof, correction, innovation_{axis}_rad, rejected_{axis}
                                                     at sensor epochs (null elsewhere)
    nees, nees_att                                   6-dof and 3-dof NEES (with truth)
    cal_{name}, cal_sigma_{name}                     calibration estimate and 1 sigma
                                                     (calibrating filters; names of
                                                     estimators.ekf_cal.CALIBRATION_NAMES)
"""

from __future__ import annotations

from typing import Any

import numpy as np
import polars as pl

from toolkit import AXES
from toolkit.analysis.evaluation import FilterEvaluation
from toolkit.estimators.types import FilterInputs, FilterOutput


def filter_table(
    name: str,
    e: FilterEvaluation,
    o: FilterOutput,
    inputs: FilterInputs,
    epoch_ns: int = 0,
    calibration_before: tuple[np.ndarray, np.ndarray] | None = None,
) -> pl.DataFrame:
    """Long-format table of one filter on the evaluation grid (module docstring)."""
    cols: dict[str, Any] = {
        "filter": [name] * len(e.t_ns),
        "t_ns": e.t_ns,
        "t_s": e.t_ns * 1e-9,
        "utc": pl.Series("utc", e.t_ns + np.int64(epoch_ns)).cast(pl.Datetime("ns", "UTC")),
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
    if o.calibration is not None:
        # the calibration after each sensor epoch, held on the evaluation grid; before this
        # call's first epoch, the one held from before (block by block), else NaN
        from toolkit.estimators.ekf_cal import CALIBRATION_NAMES

        n_cal = len(CALIBRATION_NAMES)
        before = (
            (np.full(n_cal, np.nan), np.full(n_cal, np.nan))
            if calibration_before is None
            else calibration_before
        )
        est = np.vstack([before[0], o.calibration])
        sig = np.vstack([before[1], o.calibration_sigma])
        j = np.searchsorted(inputs.meas_t_ns, e.t_ns, side="right")  # 0: before the first
        for k, cname in enumerate(CALIBRATION_NAMES):
            cols[f"cal_{cname}"] = est[j, k]
            cols[f"cal_sigma_{cname}"] = sig[j, k]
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


__all__ = ["filter_table"]
