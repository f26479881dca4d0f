"""Calibrating EKF (ekf-cal): gyro scale factors and misalignments with the attitude and bias.

Checked against the data's truth (the input-axis matrix the synthetic gyro applies), against
the plain EKF where there is nothing to calibrate, and for the engine's contracts
(resumable bitwise, the compiled kernel equals its pure-Python reference).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from synthetic import (
    OUTPUT_FIELDS,
    attitude_errors,
    make_data,
    paper_config,
    pure_python_kernels,
    split_run,
)

from toolkit.estimators import ekf_cal
from toolkit.estimators.ekf import run_ekf
from toolkit.estimators.ekf_cal import CALIBRATION_NAMES, MISALIGNMENT_INDEX, run_ekf_cal


def input_axes(scale_ppm, mis_mrad) -> np.ndarray:
    a = np.eye(3) + np.diag(np.asarray(scale_ppm) * 1e-6)
    for (r, c), m in zip(MISALIGNMENT_INDEX, mis_mrad, strict=True):
        a[r, c] = m * 1e-3
    return a


def calibration_truth(a: np.ndarray) -> np.ndarray:
    return np.array(
        [a[0, 0] - 1, a[1, 1] - 1, a[2, 2] - 1] + [a[r, c] for r, c in MISALIGNMENT_INDEX]
    )


def rms_over_sigma(out, c_true, t0_s: float) -> np.ndarray:
    sel = out.t_ns * 1e-9 > t0_s
    err = attitude_errors(out.q_BI, c_true)[sel]
    return np.sqrt(np.mean(err**2, 0) / np.mean(out.sigma_att_rad[sel] ** 2, 0))


def test_calibration_is_found_and_the_attitude_sigma_is_honest() -> None:
    """500 ppm and 1 mrad errors on a body wobbling by 20 deg: the plain EKF's attitude RMS is
    2-3 times its sigma; the calibrating filter's is within 25 % of it and its calibration
    estimates lie within 3 sigma of the truth."""
    cfg = paper_config()
    a = input_axes([500, -400, 300], [1.0, -0.8, 0.6, 1.0, -1.0, 0.5])
    d = make_data(
        np.random.default_rng(3), duration_s=6000.0, cfg=cfg, wobble_deg=20.0, input_axes=a
    )
    plain, _ = run_ekf(d.inputs, cfg)
    cal, st = run_ekf_cal(d.inputs, cfg)
    assert np.all(rms_over_sigma(plain, d.C_BI_true, 2000.0) > 1.8)
    r = rms_over_sigma(cal, d.C_BI_true, 2000.0)
    assert np.all((r > 0.7) & (r < 1.25)), r
    z = (cal.calibration[-1] - calibration_truth(a)) / cal.calibration_sigma[-1]
    assert np.all(np.abs(z) < 3.0), dict(zip(CALIBRATION_NAMES, np.round(z, 2), strict=True))
    # the sigma shrank from the prior: the data observed every state
    assert np.all(cal.calibration_sigma[-1] < 0.25 * cal.calibration_sigma[0])
    p = st.covariance
    assert p.shape == (15, 15) and np.abs(p - p.T).max() == 0.0
    assert np.linalg.eigvalsh(p).min() > 0.0


def test_without_calibration_errors_it_stays_consistent() -> None:
    """Identity input axes: the calibration stays within 3 sigma of zero and the attitude is
    consistent (the extra states cost their own uncertainty, which the sigma carries: the
    attitude error is larger than the plain EKF's while the calibration is still unsure)."""
    cfg = paper_config()
    d = make_data(np.random.default_rng(5), duration_s=3000.0, cfg=cfg, wobble_deg=20.0)
    plain, _ = run_ekf(d.inputs, cfg)
    cal, _ = run_ekf_cal(d.inputs, cfg)
    assert np.all(np.abs(cal.calibration[-1] / cal.calibration_sigma[-1]) < 3.0)
    rp = rms_over_sigma(plain, d.C_BI_true, 1000.0)
    rc = rms_over_sigma(cal, d.C_BI_true, 1000.0)
    # one run holds few independent samples (correlation times of minutes): loose bounds
    assert np.all((rc > 0.5) & (rc < 1.6)) and np.all((rp > 0.5) & (rp < 1.6)), (rp, rc)


def test_blockwise_equals_whole_run_bitwise() -> None:
    cfg = paper_config()
    a = input_axes([500, 0, -300], [0.5, 0, 0, 0, 0, -0.5])
    d = make_data(np.random.default_rng(7), duration_s=120.0, cfg=cfg, wobble_deg=5.0,
                  yaw_gap_s=(40.0, 70.0), input_axes=a)  # fmt: skip
    t = d.inputs.gyro_t_ns
    keep = (t < 50_000_000_000) | (t > 52_000_000_000)
    inp = dataclasses.replace(
        d.inputs, gyro_t_ns=t[keep], gyro_dtheta_B_rad=d.inputs.gyro_dtheta_B_rad[keep]
    )
    whole, s_whole = run_ekf_cal(inp, cfg)
    edges = sorted(np.random.default_rng(8).integers(0, 120_000_000_000, size=60).tolist())
    parts, s_parts = split_run(run_ekf_cal, inp, cfg, edges)
    for f in OUTPUT_FIELDS:
        np.testing.assert_array_equal(parts[f], getattr(whole, f), err_msg=f)
    for x, y in zip(s_parts.k, s_whole.k, strict=True):
        np.testing.assert_array_equal(x, y)


@pytest.mark.slow
def test_compiled_kernel_agrees_with_py_func() -> None:
    cfg = paper_config()
    a = input_axes([500, -400, 300], [1.0, -0.8, 0.6, 1.0, -1.0, 0.5])
    d = make_data(np.random.default_rng(9), duration_s=40.0, cfg=cfg, wobble_deg=10.0,
                  yaw_gap_s=(20.0, 30.0), input_axes=a)  # fmt: skip
    fast, _ = run_ekf_cal(d.inputs, cfg)
    with pure_python_kernels():
        assert not hasattr(ekf_cal.ekf_cal_kernel, "py_func")
        assert not hasattr(ekf_cal.EKF_CAL.kernel, "py_func")  # the spec runs the reference too
        slow, _ = run_ekf_cal(d.inputs, cfg)
    for f in (*OUTPUT_FIELDS, "calibration", "calibration_sigma"):
        x, y = getattr(fast, f), getattr(slow, f)
        if x.dtype.kind == "f":
            scale = np.nanmax(np.abs(y))
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12 * scale, err_msg=f)
        else:
            np.testing.assert_array_equal(x, y, err_msg=f)
