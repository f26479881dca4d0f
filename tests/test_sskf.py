"""Steady-state Kalman filter: kernels, frames, epochs, sigma, gaps, resumability, errors."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from synthetic import (
    DEG,
    OUTPUT_FIELDS,
    attitude_errors,
    concat_outputs,
    make_data,
    paper_config,
    pure_python_kernels,
    slice_inputs,
    split_run,
)

from toolkit import rotations
from toolkit.errors import ConfigError, InputError
from toolkit.estimators import ekf, ekf_cal, sskf
from toolkit.estimators.runner import common_params
from toolkit.estimators.sskf import run_sskf, sskf_params_and_steady_state
from toolkit.estimators.steady_state import dropout_variance
from toolkit.estimators.types import FilterInputs

NOISE_FREE = dict(sigma_v=0.0, sigma_u=0.0, sigma_e=0.0, sigma_n=(0.0, 0.0, 0.0))


def test_noise_free_data_is_tracked_exactly() -> None:
    """Frames, signs and the second-order increment: without noise the estimate stays on the truth."""
    cfg = paper_config()
    d = make_data(np.random.default_rng(1), duration_s=1200.0, cfg=cfg, truth_noise=NOISE_FREE)
    out, _ = run_sskf(d.inputs, cfg)
    err = attitude_errors(out.q_BI, d.C_BI_true)
    t = out.t_ns * 1e-9
    assert t[np.abs(err).max(axis=1) > 1e-3][-1] < 1.0  # LVLH start until the first sample at 1 s
    assert np.abs(err[t >= 1.0]).max() < 1e-8
    assert np.abs(out.bias_B_rad_s).max() < 1e-11
    # rate estimate theta_hat / T_gyro (eq. 30) against the exact body rotation
    theta = rotations.dcm_to_rotation_vector(d.C_BI_true[1:] @ np.swapaxes(d.C_BI_true[:-1], 1, 2))
    np.testing.assert_allclose(out.rate_BI_B_rad_s[1:], theta / cfg.t_gyro_s, atol=1e-12)


def test_constant_bias_is_learned_with_the_right_sign() -> None:
    """Noise-free data with a constant gyro bias: the bias estimate converges to it."""
    cfg = paper_config(sigma_u=1e-7, sigma_v=1e-6)  # faster bias loop than the paper's
    b0 = np.array([2e-5, -1e-5, 1.5e-5])
    d = make_data(
        np.random.default_rng(2), duration_s=3000.0, cfg=cfg, bias0_rad_s=b0, truth_noise=NOISE_FREE
    )
    out, _ = run_sskf(d.inputs, cfg)
    np.testing.assert_allclose(out.bias_B_rad_s[-1], b0, rtol=1e-4)
    err = attitude_errors(out.q_BI, d.C_BI_true)
    assert np.abs(err[-100:]).max() < 0.02 * np.abs(err[1000:2000]).max()


def test_reported_sigma_is_the_saw_tooth_of_the_closed_form() -> None:
    cfg = paper_config()
    d = make_data(np.random.default_rng(4), duration_s=300.0, cfg=cfg)
    out, _ = run_sskf(d.inputs, cfg)
    _, ss = sskf_params_and_steady_state(cfg)
    used = np.flatnonzero(out.meas_used)
    t_init = d.inputs.meas_t_ns[0]
    np.testing.assert_array_equal(
        d.inputs.meas_t_ns[used], t_init + 3_000_000_000 * np.arange(1, len(used) + 1)
    )
    k_corr = np.searchsorted(out.t_ns, d.inputs.meas_t_ns[used])
    np.testing.assert_allclose(
        out.sigma_att_rad[k_corr], np.sqrt(ss.p_theta_post)[None].repeat(len(used), 0), rtol=1e-14
    )
    # just before the next correction: P(tau = T_up - T_gyro); at tau = T_up it would be P(-)
    before = k_corr[1:] - 1
    p_before = dropout_variance(
        ss, cfg.sigma_v, cfg.sigma_u, cfg.sigma_e, cfg.t_update_s - cfg.t_gyro_s
    )
    np.testing.assert_allclose(
        out.sigma_att_rad[before] ** 2, p_before[None].repeat(len(before), 0), rtol=1e-12
    )
    assert np.all(out.sigma_att_rad[k_corr[0] :] <= np.sqrt(ss.p_theta_prior) * (1 + 1e-12))
    # innovation sigma at a correction is zeta sigma_n (eqs. 13, 56)
    np.testing.assert_allclose(
        out.innovation_sigma_rad[used],
        np.sqrt(ss.innovation_var)[None].repeat(len(used), 0),
        rtol=1e-12,
    )
    np.testing.assert_array_equal(out.nis_dof[used], 3)
    assert not out.rejected.any()
    # cov_post: per-axis blocks of the error state [eps, b_hat - b]
    c = out.cov_post[used[-1]]
    np.testing.assert_allclose(np.diag(c)[:3], ss.p_theta_post, rtol=1e-14)
    np.testing.assert_allclose(np.diag(c)[3:], ss.p_bias_post, rtol=1e-14)
    np.testing.assert_allclose(np.diag(c[:3, 3:]), -ss.p_theta_bias_post, rtol=1e-14)
    assert c[0, 1] == 0.0 and c[0, 4] == 0.0


def test_readout_part_of_the_correction_is_taken_back_by_the_next_gyro_step() -> None:
    """The paper's gain vector [1 - zeta^-2, S_u/(zeta T), (S_e/zeta)^2] (docs/model.md eqs. 13, 54): the
    correction is (1 - zeta^-2) r at the corrected sample, and (1 - (1 + S_e^2) zeta^-2) r
    of it (plus the bias step's T S_u/(zeta T) r) is carried to the next gyro sample."""
    sn = 0.05 * DEG
    cfg = paper_config(sigma_e=sn, sigma_n=(sn, sn, sn))  # S_e = 1: the parts differ by ~40 %
    fp, ss = sskf_params_and_steady_state(cfg)
    x = 1e-6  # roll residual (rad): second-order terms ~ x^2, far below the tolerance
    n = 50
    eul = np.zeros((2, 3))
    eul[1, 0] = x
    inp = FilterInputs(
        gyro_t_ns=np.arange(1, n + 1, dtype=np.int64) * 100_000_000,
        gyro_dtheta_B_rad=np.zeros((n, 3)),
        meas_t_ns=np.array([1_000_000_000, 4_000_000_000], dtype=np.int64),  # init, epoch
        meas_euler_BL_rad=eul,
        meas_C_LI=np.repeat(np.eye(3)[None], 2, 0),
        init_C_LI=np.eye(3),
    )
    out, _ = run_sskf(inp, cfg)
    assert out.meas_used.tolist() == [False, True]
    roll = rotations.dcm_to_euler321(rotations.quat_to_dcm(out.q_BI))[:, 0]
    k = 39  # t = 4.0 s
    np.testing.assert_allclose(roll[k], ss.gain_theta[0] * x, rtol=1e-5)
    carried = 1.0 - (1.0 + ss.s_e[0] ** 2) / ss.zeta[0] ** 2
    np.testing.assert_allclose(carried, ss.gain_theta[0] - ss.gain_readout[0], rtol=1e-12)
    expect = (carried + cfg.t_gyro_s * ss.gain_bias[0]) * x
    np.testing.assert_allclose(roll[k + 1], expect, rtol=1e-5)
    assert abs(roll[k + 1] - roll[k]) > 0.3 * x  # the readout part is not small here
    # later steps only integrate the bias estimate
    np.testing.assert_allclose(
        np.diff(roll[k + 1 :]), cfg.t_gyro_s * ss.gain_bias[0] * x, rtol=1e-5
    )
    assert fp.gain_readout[0] == ss.gain_readout[0]


def test_update_epochs_with_jittered_sensor_times() -> None:
    """Every T_up = 3 s on the grid of the first measurement, with +-0.1 s sensor jitter."""
    cfg = paper_config()
    d = make_data(np.random.default_rng(5), duration_s=600.0, cfg=cfg)
    jitter = np.random.default_rng(6).integers(
        -100_000_000, 100_000_000, size=len(d.inputs.meas_t_ns)
    )
    inp = dataclasses.replace(d.inputs, meas_t_ns=d.inputs.meas_t_ns + jitter)
    out, _ = run_sskf(inp, cfg)
    used = np.flatnonzero(out.meas_used)
    np.testing.assert_array_equal(used, np.arange(3, len(inp.meas_t_ns), 3))
    assert not out.meas_used[0] and np.isnan(out.innovation_rad[0]).all()  # initialisation sample


def test_missing_yaw_is_not_corrected_and_its_sigma_grows_by_the_dropout_formula() -> None:
    cfg = paper_config()
    d = make_data(np.random.default_rng(7), duration_s=400.0, cfg=cfg, yaw_gap_s=(100.0, 1e9))
    out, _ = run_sskf(d.inputs, cfg)
    _, ss = sskf_params_and_steady_state(cfg)
    t_m = d.inputs.meas_t_ns * 1e-9
    late = out.meas_used & (t_m > 100.0)
    assert np.isnan(out.innovation_rad[late, 2]).all()
    assert np.isfinite(out.innovation_rad[late, :2]).all()
    np.testing.assert_array_equal(out.nis_dof[late], 2)
    t_last_yaw = t_m[out.meas_used & (t_m < 100.0)].max()
    t = out.t_ns * 1e-9
    sel = t > t_last_yaw
    p = dropout_variance(ss, cfg.sigma_v, cfg.sigma_u, cfg.sigma_e, (t[sel] - t_last_yaw)[:, None])
    np.testing.assert_allclose(out.sigma_att_rad[sel, 2] ** 2, p[:, 2], rtol=1e-9)
    # the formula itself, written out (paper sign convention, P_tb > 0)
    tau = 300.0
    explicit = (
        ss.p_theta_fwd[2]
        + 2 * tau * ss.p_theta_bias_fwd[2]
        + tau**2 * ss.p_bias_post[2]
        + cfg.sigma_v**2 * tau
        + cfg.sigma_u**2 * tau**3 / 3
    )
    assert float(
        dropout_variance(ss, cfg.sigma_v, cfg.sigma_u, cfg.sigma_e, tau)[2]
    ) == pytest.approx(explicit, rel=1e-14)


def test_gyro_samples_before_the_first_measurement_start_at_lvlh() -> None:
    cfg = paper_config()
    d = make_data(np.random.default_rng(8), duration_s=200.0, cfg=cfg)
    keep = d.inputs.meas_t_ns > 20_000_000_000
    inp = dataclasses.replace(
        d.inputs,
        meas_t_ns=d.inputs.meas_t_ns[keep],
        meas_euler_BL_rad=d.inputs.meas_euler_BL_rad[keep],
        meas_C_LI=d.inputs.meas_C_LI[keep],
    )
    out, _ = run_sskf(inp, cfg)
    c0 = rotations.incremental_dcm(inp.gyro_dtheta_B_rad[0]) @ inp.init_C_LI
    np.testing.assert_allclose(rotations.quat_to_dcm(out.q_BI[0]), c0, atol=1e-14)
    err = attitude_errors(out.q_BI, d.C_BI_true)
    t = out.t_ns * 1e-9
    assert np.abs(err[t < 20.0]).max() > 0.1 * DEG  # body wobbles ~0.5 deg about LVLH
    assert np.all(
        np.abs(err[t > 21.0]) < 5 * np.asarray(cfg.sigma_n)
    )  # re-initialised from the sensor


def test_gyro_gap_is_bridged_and_widens_sigma() -> None:
    cfg = paper_config()
    # pure orbit-rate Earth pointing: the rate is constant, so bridging is exact up to rounding
    d = make_data(
        np.random.default_rng(9), duration_s=300.0, cfg=cfg, truth_noise=NOISE_FREE, wobble_deg=0.0
    )
    t = d.inputs.gyro_t_ns * 1e-9
    drop = (t > 100.05) & (t < 106.0)  # 5.9 s of gyro samples lost
    inp = dataclasses.replace(
        d.inputs,
        gyro_t_ns=d.inputs.gyro_t_ns[~drop],
        gyro_dtheta_B_rad=d.inputs.gyro_dtheta_B_rad[~drop],
    )
    out, _ = run_sskf(inp, cfg)
    err = attitude_errors(out.q_BI, d.C_BI_true[~drop])
    tt = out.t_ns * 1e-9
    k = np.flatnonzero(tt > 106.0)[0]
    assert np.abs(err[k]).max() < 1e-9
    fp, ss = sskf_params_and_steady_state(cfg)
    gap = tt[k] - tt[k - 1] - cfg.t_gyro_s
    t_used = inp.meas_t_ns[out.meas_used] * 1e-9
    t_corr = t_used[t_used < tt[k]].max()  # the last correction (made before the gap)
    assert t_corr <= tt[k - 1]
    p = dropout_variance(ss, cfg.sigma_v, cfg.sigma_u, cfg.sigma_e, tt[k] - t_corr)
    np.testing.assert_allclose(
        out.sigma_att_rad[k] ** 2, p + common_params(cfg).bridge_var * gap**2, rtol=1e-12
    )
    assert np.all(out.sigma_att_rad[k] > out.sigma_att_rad[k - 1])


def test_measurements_between_gyro_samples() -> None:
    """Sensor clock 50 ms after the gyro clock: the estimate carried to t_m keeps the accuracy."""
    cfg = paper_config()
    errs = []
    for off in (0.0, 0.05):
        d = make_data(np.random.default_rng(10), duration_s=1500.0, cfg=cfg, meas_offset_s=off)
        out, _ = run_sskf(d.inputs, cfg)
        errs.append(attitude_errors(out.q_BI, d.C_BI_true)[3000:])
    sig = np.asarray(cfg.sigma_n)
    # same noise draws: the two runs differ only by the timing, far below sigma(+)
    assert np.sqrt(np.mean((errs[0] - errs[1]) ** 2, axis=0)).max() < 0.02 * sig.min()


@pytest.mark.parametrize("cuts", ["half_second", "random"])
def test_blockwise_equals_whole_run_bitwise(cuts: str) -> None:
    cfg = paper_config()
    d = make_data(np.random.default_rng(11), duration_s=120.0, cfg=cfg, yaw_gap_s=(40.0, 70.0))
    t = d.inputs.gyro_t_ns
    # a gyro gap too, so bridging is split across blocks as well
    keep = (t < 50_000_000_000) | (t > 52_000_000_000)
    inp = dataclasses.replace(
        d.inputs, gyro_t_ns=t[keep], gyro_dtheta_B_rad=d.inputs.gyro_dtheta_B_rad[keep]
    )
    whole, s_whole = run_sskf(inp, cfg)
    if cuts == "half_second":  # the closed loop at 2 Hz: 5 gyro samples and <= 1 measurement
        edges = list(range(500_000_000, 120_000_000_000, 500_000_000))
    else:
        edges = sorted(np.random.default_rng(12).integers(0, 120_000_000_000, size=60).tolist())
    parts, s_parts = split_run(run_sskf, inp, cfg, edges)
    for f in OUTPUT_FIELDS:
        np.testing.assert_array_equal(parts[f], getattr(whole, f), err_msg=f)
    for a, b in zip(s_parts.k, s_whole.k, strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("run", [sskf.run_sskf, ekf.run_ekf, ekf_cal.run_ekf_cal])
def test_consumed_state_gives_the_same_run_and_a_kept_state_is_untouched(run) -> None:
    """consume=True (the closed loop's in-place state) changes nothing in the outputs; without
    it the state passed in is left exactly as it was, so a caller may branch from it."""
    cfg = paper_config()
    d = make_data(np.random.default_rng(13), duration_s=30.0, cfg=cfg)
    edges = list(range(500_000_000, 30_000_000_000, 500_000_000))
    kept, s_kept = split_run(run, d.inputs, cfg, edges)
    st, outs = None, []
    for lo, hi in zip([-(2**62), *edges], [*edges, 2**62], strict=True):
        o, st = run(slice_inputs(d.inputs, lo, hi), cfg, st, consume=True)
        outs.append(o)
    consumed = concat_outputs(outs)
    for f in OUTPUT_FIELDS:
        np.testing.assert_array_equal(consumed[f], kept[f], err_msg=f)
    before = [a.copy() for a in s_kept.k]
    run(slice_inputs(d.inputs, 2**61, 2**62), cfg, s_kept)  # nothing after the end: still a call
    late = slice_inputs(d.inputs, 29_000_000_000, 2**62)
    with pytest.raises(InputError):  # samples not after the state's: refused, state untouched
        run(late, cfg, s_kept, consume=True)
    for a, b in zip(s_kept.k, before, strict=True):
        np.testing.assert_array_equal(a, b)


def test_inputs_of_the_wrong_dimensions_are_refused_with_the_field_named() -> None:
    """The compiled entry points skip numba's type dispatch, so prepare() checks dimensions."""
    cfg = paper_config()
    d = make_data(np.random.default_rng(14), duration_s=5.0, cfg=cfg)
    run_sskf(d.inputs, cfg)  # the entry points are cached from here on
    # FilterInputs checks the shapes against the time columns, not the time columns' own
    bad = dataclasses.replace(d.inputs, gyro_t_ns=d.inputs.gyro_t_ns[:, None])
    with pytest.raises(InputError, match="gyro_t_ns has 2 dimensions, not 1"):
        run_sskf(bad, cfg)


def test_compiled_kernel_agrees_with_py_func() -> None:
    cfg = paper_config()
    d = make_data(np.random.default_rng(13), duration_s=60.0, cfg=cfg, yaw_gap_s=(20.0, 30.0))
    t = d.inputs.gyro_t_ns
    keep = (t < 40_000_000_000) | (t > 42_000_000_000)
    inp = dataclasses.replace(
        d.inputs, gyro_t_ns=t[keep], gyro_dtheta_B_rad=d.inputs.gyro_dtheta_B_rad[keep]
    )
    fast, _ = run_sskf(inp, cfg)
    with pure_python_kernels():
        assert not hasattr(sskf.sskf_kernel, "py_func")
        assert not hasattr(sskf.SSKF.kernel, "py_func")  # the spec runs the reference too
        assert not hasattr(rotations.incremental_dcm9, "py_func")
        slow, _ = run_sskf(inp, cfg)
    assert hasattr(sskf.sskf_kernel, "py_func")
    for f in OUTPUT_FIELDS:
        a, b = getattr(fast, f), getattr(slow, f)
        if a.dtype.kind == "f":
            np.testing.assert_allclose(
                a, b, rtol=1e-12, atol=1e-12 * max(np.nanmax(np.abs(b)), 1e-300), err_msg=f
            )
        else:
            np.testing.assert_array_equal(a, b, err_msg=f)


def _tiny(**over) -> FilterInputs:
    kw = dict(
        gyro_t_ns=np.array([100_000_000, 200_000_000], dtype=np.int64),
        gyro_dtheta_B_rad=np.zeros((2, 3)),
        meas_t_ns=np.array([200_000_000], dtype=np.int64),
        meas_euler_BL_rad=np.zeros((1, 3)),
        meas_C_LI=np.eye(3)[None],
        init_C_LI=np.eye(3),
    )
    kw.update(over)
    return FilterInputs(**kw)


def test_bad_inputs_give_one_line_errors() -> None:
    cfg = paper_config()
    with pytest.raises(InputError, match="gyro channel.*ascending"):
        run_sskf(_tiny(gyro_t_ns=np.array([200_000_000, 100_000_000])), cfg)
    with pytest.raises(InputError, match="gyro channel.*non-finite.*sample 1"):
        run_sskf(_tiny(gyro_dtheta_B_rad=np.array([[0, 0, 0], [np.nan, 0, 0.0]])), cfg)
    with pytest.raises(InputError, match="attitude-sensor channel.*NaN"):
        run_sskf(_tiny(meas_euler_BL_rad=np.array([[np.inf, 0, 0.0]])), cfg)
    with pytest.raises(InputError, match="navigation channel"):
        run_sskf(_tiny(meas_C_LI=np.full((1, 3, 3), np.nan)), cfg)
    _, st = run_sskf(_tiny(), cfg)
    with pytest.raises(InputError, match="time order"):
        run_sskf(_tiny(), cfg, st)
    with pytest.raises(ConfigError, match="another filter config"):
        run_sskf(_tiny(gyro_t_ns=np.array([300_000_000, 400_000_000]), meas_t_ns=np.zeros(0, dtype=np.int64),
                       meas_euler_BL_rad=np.zeros((0, 3)), meas_C_LI=np.zeros((0, 3, 3))),
                 paper_config(t_update_s=6.0), st)  # fmt: skip
    with pytest.raises(ConfigError, match="sigma_n"):
        run_sskf(_tiny(), paper_config(sigma_n=(1e-3, 0.0, 1e-3)))
    for err in (InputError, ConfigError):
        assert "\n" not in str(err("a\nb"))


def test_empty_blocks_and_measurement_only_blocks() -> None:
    cfg = paper_config()
    empty = _tiny(
        gyro_t_ns=np.zeros(0, dtype=np.int64),
        gyro_dtheta_B_rad=np.zeros((0, 3)),
        meas_t_ns=np.zeros(0, dtype=np.int64),
        meas_euler_BL_rad=np.zeros((0, 3)),
        meas_C_LI=np.zeros((0, 3, 3)),
    )
    out, st = run_sskf(empty, cfg)
    assert out.q_BI.shape == (0, 4) and not st.initialized
    only_meas = dataclasses.replace(
        empty,
        meas_t_ns=np.array([5], dtype=np.int64),
        meas_euler_BL_rad=np.zeros((1, 3)),
        meas_C_LI=np.eye(3)[None],
    )
    out, st = run_sskf(only_meas, cfg, st)
    assert st.initialized and out.cov_post.shape == (1, 6, 6)


def test_yaw_missing_near_gimbal_lock_does_not_diverge() -> None:
    """Pitch 89.5 deg, yaw missing: the old fill-in residual diverged (RMS error / sigma 1.5e4 on
    roll); with r_perp = n_meas x n_hat the SSKF stays within a few degrees' hundredths. Its
    per-axis sigma is an Earth-pointing design, so only boundedness is asserted here."""
    cfg = paper_config()
    d = make_data(
        np.random.default_rng(0), duration_s=1500.0, cfg=cfg,
        euler_offset_deg=(10.0, 89.5, 30.0), yaw_gap_s=(100.0, 1e9),
    )  # fmt: skip
    out, _ = run_sskf(d.inputs, cfg)
    err = attitude_errors(out.q_BI, d.C_BI_true)[out.t_ns > 1_000_000_000_000]
    assert np.abs(err).max() < 0.05 * DEG


def test_non_finite_timing_is_a_config_error() -> None:
    for key in ("t_gyro_s", "t_update_s"):
        with pytest.raises(ConfigError, match=key):
            run_sskf(_tiny(), paper_config(**{key: float("inf")}))
