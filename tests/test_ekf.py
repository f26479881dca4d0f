"""Multiplicative EKF: convergence to the closed-form steady state, gating, gaps, resumability."""

from __future__ import annotations

import dataclasses

import numpy as np
from synthetic import (
    DEG,
    OUTPUT_FIELDS,
    attitude_errors,
    make_data,
    paper_config,
    pure_python_kernels,
    split_run,
)

from toolkit.estimators import ekf
from toolkit.estimators.ekf import run_ekf
from toolkit.estimators.sskf import run_sskf, sskf_params_and_steady_state
from toolkit.estimators.types import FilterInputs

NOISE_FREE = dict(sigma_v=0.0, sigma_u=0.0, sigma_e=0.0, sigma_n=(0.0, 0.0, 0.0))


def _single_axis_inputs(duration_s: float) -> FilterInputs:
    """Inertially fixed body, LVLH = ECI: C_inc = I, so the three axes are three single-axis problems."""
    n = int(round(duration_s * 10))
    gt = np.arange(1, n + 1, dtype=np.int64) * 100_000_000
    mt = np.arange(1, int(duration_s) + 1, dtype=np.int64) * 1_000_000_000
    return FilterInputs(
        gyro_t_ns=gt,
        gyro_dtheta_B_rad=np.zeros((n, 3)),
        meas_t_ns=mt,
        meas_euler_BL_rad=np.zeros((len(mt), 3)),
        meas_C_LI=np.broadcast_to(np.eye(3), (len(mt), 3, 3)).copy(),
        init_C_LI=np.eye(3),
    )


def test_long_run_converges_to_the_closed_form_steady_state() -> None:
    """From the scenario's initial sigmas (0.1 deg, 1e-4 deg/s) the Riccati recursion of the EKF,
    after 40,000 s, lands on the closed forms: P(+), P(-), and the SSKF's gains, within 1 %."""
    cfg = paper_config(initial_sigma_bias_rad_s=1e-4 * DEG)
    _, ss = sskf_params_and_steady_state(cfg)
    out, st = run_ekf(_single_axis_inputs(40_000.0), cfg)
    last = np.flatnonzero(out.meas_used)[-1]
    assert last == len(out.meas_used) - 1  # the run ends on a correction: st holds P(+)
    p_post = st.covariance
    r = np.asarray(cfg.sigma_n) ** 2 + cfg.sigma_e**2
    # reported attitude covariance adds the readout back (see ekf.py)
    np.testing.assert_allclose(np.diag(out.cov_post[last])[:3], ss.p_theta_post, rtol=0.01)
    np.testing.assert_allclose(np.diag(p_post)[:3] + cfg.sigma_e**2, ss.p_theta_post, rtol=0.01)
    # P(-) + sigma_e^2 = S - sigma_n^2 is exactly the closed-form P_tt(-) in steady state
    s = out.innovation_sigma_rad[last] ** 2
    np.testing.assert_allclose(s - np.asarray(cfg.sigma_n) ** 2, ss.p_theta_prior, rtol=0.01)
    # gains from the posterior: K = P(+) h^T / R (since P(+) = P(-) R / S)
    k_theta = np.diag(p_post)[:3] / r
    k_bias = -np.diag(p_post[3:, :3]) / r  # error state b_hat - b: cross term is negative
    np.testing.assert_allclose(k_theta, ss.gain_theta, rtol=0.01)
    np.testing.assert_allclose(k_bias, ss.gain_bias, rtol=0.01)
    np.testing.assert_allclose(np.diag(p_post)[3:], ss.p_bias_post, rtol=0.02)
    # no coupling between axes for C_inc = I
    assert np.abs(p_post[0, 1]) < 1e-30 and np.abs(p_post[0, 4]) < 1e-30


def test_noise_free_data_is_tracked_exactly() -> None:
    cfg = paper_config()
    d = make_data(np.random.default_rng(21), duration_s=600.0, cfg=cfg, truth_noise=NOISE_FREE)
    out, _ = run_ekf(d.inputs, cfg)
    err = attitude_errors(out.q_BI, d.C_BI_true)
    assert np.abs(err[out.t_ns >= 1_000_000_000]).max() < 1e-8
    assert np.abs(out.bias_B_rad_s).max() < 1e-11


def test_initial_covariance_after_first_measurement() -> None:
    cfg = paper_config()
    d = make_data(np.random.default_rng(22), duration_s=5.0, cfg=cfg)
    out, _ = run_ekf(d.inputs, cfg)
    c0 = out.cov_post[0]
    expect = np.diag(
        [cfg.initial_sigma_attitude_rad**2 + cfg.sigma_e**2] * 3
        + [cfg.initial_sigma_bias_rad_s**2] * 3
    )
    np.testing.assert_allclose(c0, expect, rtol=1e-15, atol=0)
    assert not out.meas_used[0]


def test_outlier_is_rejected_and_reported() -> None:
    cfg = paper_config()
    d = make_data(np.random.default_rng(23), duration_s=900.0, cfg=cfg)
    ref, _ = run_ekf(d.inputs, cfg)
    m = np.flatnonzero(ref.meas_used)[100]  # a correction epoch at ~300 s
    eul = d.inputs.meas_euler_BL_rad.copy()
    eul[m, 0] += 20.0 * cfg.sigma_n[0]
    bad = dataclasses.replace(d.inputs, meas_euler_BL_rad=eul)
    out, _ = run_ekf(bad, cfg)
    np.testing.assert_array_equal(out.rejected[m], [True, False, False])
    assert out.rejected.sum() == 1
    assert out.meas_used[m] and out.nis_dof[m] == 2
    assert abs(out.innovation_rad[m, 0] / out.innovation_sigma_rad[m, 0]) > 15.0
    # the roll estimate behaves as if the axis had no measurement at that sample
    eul_nan = d.inputs.meas_euler_BL_rad.copy()
    eul_nan[m, 0] = np.nan
    skip, _ = run_ekf(dataclasses.replace(d.inputs, meas_euler_BL_rad=eul_nan), cfg)
    e_out = attitude_errors(out.q_BI, d.C_BI_true)
    e_skip = attitude_errors(skip.q_BI, d.C_BI_true)
    assert np.abs(e_out - e_skip).max() < 0.05 * np.sqrt(np.min(skip.sigma_att_rad[-1] ** 2))
    np.testing.assert_allclose(out.sigma_att_rad, skip.sigma_att_rad, rtol=1e-9)
    # the SSKF has no gate: the same outlier pulls it by (1 - zeta^-2) * 20 sigma
    sskf, _ = run_sskf(bad, cfg)
    assert not sskf.rejected.any()


def test_gyro_gap_propagates_the_covariance() -> None:
    cfg = paper_config()
    d = make_data(
        np.random.default_rng(24), duration_s=300.0, cfg=cfg, truth_noise=NOISE_FREE, wobble_deg=0.0
    )
    t = d.inputs.gyro_t_ns * 1e-9
    drop = (t > 100.05) & (t < 106.0)
    inp = dataclasses.replace(
        d.inputs,
        gyro_t_ns=d.inputs.gyro_t_ns[~drop],
        gyro_dtheta_B_rad=d.inputs.gyro_dtheta_B_rad[~drop],
    )
    out, _ = run_ekf(inp, cfg)
    k = np.flatnonzero(out.t_ns * 1e-9 > 106.0)[0]
    err = attitude_errors(out.q_BI, d.C_BI_true[~drop])
    assert np.abs(err[k]).max() < 1e-9
    ref, _ = run_ekf(d.inputs, cfg)
    k_ref = np.flatnonzero(ref.t_ns == out.t_ns[k])[0]
    # without the gap the same sample's sigma is smaller: the gap adds the open-loop growth
    assert np.all(out.sigma_att_rad[k] > ref.sigma_att_rad[k_ref])


def test_blockwise_equals_whole_run_bitwise() -> None:
    cfg = paper_config()
    d = make_data(np.random.default_rng(25), duration_s=120.0, cfg=cfg, yaw_gap_s=(40.0, 70.0))
    t = d.inputs.gyro_t_ns
    keep = (t < 50_000_000_000) | (t > 52_000_000_000)
    inp = dataclasses.replace(
        d.inputs, gyro_t_ns=t[keep], gyro_dtheta_B_rad=d.inputs.gyro_dtheta_B_rad[keep]
    )
    whole, s_whole = run_ekf(inp, cfg)
    for edges in (
        list(range(500_000_000, 120_000_000_000, 500_000_000)),
        sorted(np.random.default_rng(26).integers(0, 120_000_000_000, size=60).tolist()),
    ):
        parts, s_parts = split_run(run_ekf, inp, cfg, edges)
        for f in OUTPUT_FIELDS:
            np.testing.assert_array_equal(parts[f], getattr(whole, f), err_msg=f)
        for a, b in zip(s_parts.k, s_whole.k, strict=True):
            np.testing.assert_array_equal(a, b)


def test_compiled_kernel_agrees_with_py_func() -> None:
    cfg = paper_config()
    d = make_data(np.random.default_rng(27), duration_s=60.0, cfg=cfg, yaw_gap_s=(20.0, 30.0))
    t = d.inputs.gyro_t_ns
    keep = (t < 40_000_000_000) | (t > 42_000_000_000)
    eul = d.inputs.meas_euler_BL_rad.copy()
    eul[30, 1] += 30 * cfg.sigma_n[1]  # exercise the gate
    inp = dataclasses.replace(
        d.inputs,
        gyro_t_ns=t[keep],
        gyro_dtheta_B_rad=d.inputs.gyro_dtheta_B_rad[keep],
        meas_euler_BL_rad=eul,
    )
    fast, _ = run_ekf(inp, cfg)
    assert fast.rejected.any()
    with pure_python_kernels():
        assert not hasattr(ekf.ekf_kernel, "py_func")
        assert not hasattr(ekf.EKF.kernel, "py_func")  # the spec runs the reference too
        slow, _ = run_ekf(inp, cfg)
    for f in OUTPUT_FIELDS:
        a, b = getattr(fast, f), getattr(slow, f)
        if a.dtype.kind == "f":
            scale = np.nanmax(np.abs(b))
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * scale, err_msg=f)
        else:
            np.testing.assert_array_equal(a, b, err_msg=f)


def test_yaw_missing_at_large_attitude_and_near_gimbal_lock_stays_consistent() -> None:
    """Yaw missing far from Earth pointing (pitch 89.5 deg): the horizon angles observe only the
    tilt of nadir, so the update must use r_perp = n_meas x n_hat. The old per-axis fill-in
    (estimate's yaw, correct body x and y) took the arbitrary roll/yaw split near gimbal lock
    as a residual: RMS error / sigma was 1.8 (roll), 2.7 at pitch -85 deg."""
    cfg = paper_config()
    for off in ((10.0, 89.5, 30.0), (-150.0, -85.0, 10.0), (60.0, 40.0, 120.0)):
        ratios = []
        for seed in range(4):
            d = make_data(
                np.random.default_rng(seed), duration_s=1500.0, cfg=cfg,
                euler_offset_deg=off, yaw_gap_s=(100.0, 1e9),
            )  # fmt: skip
            out, st = run_ekf(d.inputs, cfg)
            sel = out.t_ns > 1_000_000_000_000
            err = attitude_errors(out.q_BI, d.C_BI_true)[sel]
            ratios.append(np.sqrt(np.mean(err**2, 0) / np.mean(out.sigma_att_rad[sel] ** 2, 0)))
            late = out.meas_used & (d.inputs.meas_t_ns > 100_000_000_000)
            np.testing.assert_array_equal(out.nis_dof[late], 2)
            p = st.covariance
            assert np.abs(p - p.T).max() == 0.0 and np.linalg.eigvalsh(p).min() > 0
        assert np.all(np.mean(ratios, axis=0) < 1.2), (off, np.mean(ratios, axis=0))


def test_one_day_gyro_only_keeps_the_dcm_orthonormal_and_covariance_positive() -> None:
    """864,000 steps at bench rates (~0.2 rad/s) without any measurement: the second-order
    increment of eq. 8 alone grew C C^T - I to 0.038; periodic re-orthonormalisation bounds it
    by ~1e-6. The EKF covariance stays symmetric and positive definite."""
    n = 864_000 + 17  # not a multiple of the re-orthonormalisation period
    t = np.arange(1, n + 1, dtype=np.int64) * 100_000_000
    ts = t * 1e-9
    dth = np.column_stack([0.015 * np.cos(ts / 37.0), np.full(n, -0.01), 0.02 * np.sin(ts / 53.0)])
    inp = FilterInputs(
        gyro_t_ns=t, gyro_dtheta_B_rad=dth, meas_t_ns=np.zeros(0, dtype=np.int64),
        meas_euler_BL_rad=np.zeros((0, 3)), meas_C_LI=np.zeros((0, 3, 3)), init_C_LI=np.eye(3),
    )  # fmt: skip
    cfg = paper_config()
    for run in (run_sskf, run_ekf):
        out, st = run(inp, cfg)
        c = st.C_BI
        # between re-orthonormalisations (every 64 steps) it grows by ~1e-8 per step
        assert np.abs(c @ c.T - np.eye(3)).max() < 1e-5, run.__name__
        assert np.abs(np.linalg.norm(out.q_BI, axis=1) - 1.0).max() < 1e-14
    p = st.covariance
    assert np.abs(p - p.T).max() == 0.0
    assert np.linalg.eigvalsh(p).min() > 0.0
