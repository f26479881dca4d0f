"""Synthetic, seeded :class:`~toolkit.viz.products.ReplayProducts` for the writer, viewer and
browser tests (a test fixture, not a simulation)."""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter

from toolkit import DEG, NS_PER_S
from toolkit.analysis.consistency import chi2_bounds
from toolkit.estimators.filters import label
from toolkit.viz.products import FilterProducts, ReplayProducts

#: the calibration state names of a calibrating filter (toolkit.estimators.ekf_cal order)
CAL_NAMES = (
    "scale_factor_x",
    "scale_factor_y",
    "scale_factor_z",
    "misalignment_xy_rad",
    "misalignment_xz_rad",
    "misalignment_yx_rad",
    "misalignment_yz_rad",
    "misalignment_zx_rad",
    "misalignment_zy_rad",
)


def ar1(rng: np.random.Generator, shape: tuple[int, int], tau_samples: float) -> np.ndarray:
    """Unit-variance stationary AR(1) noise along axis 0 (correlation time tau_samples)."""
    a = float(np.exp(-1.0 / tau_samples))
    w = rng.standard_normal(shape)
    w[0] /= np.sqrt(1.0 - a * a)  # start in the stationary distribution
    return lfilter([np.sqrt(1.0 - a * a)], [1.0, -a], w, axis=0)


def example_products(
    rng: np.random.Generator,
    *,
    duration_s: float = 600.0,
    gyro_hz: float = 10.0,
    meas_hz: float = 1.0,
    t_update_s: float = 3.0,
    truth: bool = True,
    filters: tuple[str, ...] = ("sskf", "ekf"),
    nees_dof: int = 6,
) -> ReplayProducts:
    """Products with the shapes and magnitudes of a paper replay.

    The 1 sigma decays from 0.5 deg to a steady-state sawtooth (growing between
    corrections every ``t_update_s``); the errors are Gaussian with that sigma and a 20 s
    correlation time (like a filter's error, not white noise); NEES/NIS are chi-square
    samples. Yaw has no measurement during a synthetic eclipse (middle fifth of the run).
    A filter named ``ekf-cal`` also carries a converging gyro calibration.
    """
    n = int(round(duration_s * gyro_hz)) + 1
    t_s = np.arange(n) / gyro_hz
    t_ns = np.round(t_s * NS_PER_S).astype(np.int64)
    m = int(round(duration_s * meas_hz)) + 1
    tm_s = np.arange(m) / meas_hz
    tm_ns = np.round(tm_s * NS_PER_S).astype(np.int64)
    eclipse_m = (tm_s > 0.4 * duration_s) & (tm_s < 0.6 * duration_s)
    since_update = np.mod(t_s, t_update_s)
    true_cal = np.array([500e-6, -300e-6, 200e-6, 1e-3, -1e-3, 0.5e-3, 0.0, -0.5e-3, 1e-3])
    true_bias = np.full((n, 3), 2e-6) + 1e-8 * np.sin(t_s / 50.0)[:, None]
    out: list[FilterProducts] = []
    for i, name in enumerate(filters):
        post = np.array([0.006, 0.005, 0.008]) * DEG * (1.0 + 0.1 * i)
        growth = 0.0004 * DEG * since_update[:, None] / t_update_s
        decay = np.exp(-t_s / 60.0)[:, None]
        sigma = post + growth + 0.5 * DEG * decay
        sigma_b = (1e-3 * DEG / 3600.0) * (1.0 + 20.0 * decay) * np.ones((1, 3))
        err = ar1(rng, (n, 3), 20.0 * gyro_hz) * sigma if truth else None
        err_b = ar1(rng, (n, 3), 200.0 * gyro_hz) * sigma_b if truth else None
        est = 0.01 * DEG * np.sin(t_s[:, None] / 100.0 + np.array([0.0, 2.0, 4.0]))
        innov_sigma = np.full((m, 3), 0.02 * DEG)
        innov = rng.standard_normal((m, 3)) * innov_sigma
        innov[eclipse_m, 2] = np.nan
        innov_sigma[eclipse_m, 2] = np.nan
        dof = np.where(eclipse_m, 2, 3).astype(np.int64)
        nis = np.nansum((innov / innov_sigma) ** 2, axis=1)
        rejected = np.zeros((m, 3), bool)
        rejected[m // 3, 0] = True
        cal = cal_sigma = cal_t = None
        if name == "ekf-cal":
            cal_sigma = np.outer(1e-4 + 2e-3 * np.exp(-tm_s / 100.0), np.ones(9))
            cal = true_cal + cal_sigma * rng.standard_normal((m, 9)) * 0.5
            cal_t = tm_ns
        out.append(
            FilterProducts(
                name=name,
                label=label(name),
                t_ns=t_ns,
                sigma_att_rad=sigma,
                sigma_bias_rad_s=sigma_b,
                est_euler_BL_rad=est,
                bias_B_rad_s=true_bias + (err_b if err_b is not None else 0.0),
                err_att_rad=err,
                err_angle_rad=None if err is None else np.linalg.norm(err, axis=1),
                err_bias_rad_s=err_b,
                analytic_sigma_post_rad=post if name == "sskf" else None,
                analytic_sigma_prior_rad=post + 0.0004 * DEG if name == "sskf" else None,
                nees_t_ns=tm_ns if truth else None,
                nees=rng.chisquare(nees_dof, m) if truth else None,
                nees_dof=nees_dof,
                nees_bounds=chi2_bounds(nees_dof, 1, 0.95),
                nis_t_ns=tm_ns,
                nis=nis,
                nis_dof=dof,
                nis_bounds={2: chi2_bounds(2, 1, 0.95), 3: chi2_bounds(3, 1, 0.95)},
                innovation_rad=innov,
                innovation_sigma_rad=innov_sigma,
                rejected=rejected,
                calibration_t_ns=cal_t,
                calibration=cal,
                calibration_sigma=cal_sigma,
                calibration_names=CAL_NAMES if cal is not None else (),
            )
        )
    angle = 0.02 * DEG * np.sin(2 * np.pi * t_s / 300.0)
    q = np.stack([np.sin(angle / 2), np.zeros(n), np.zeros(n), np.cos(angle / 2)], axis=1)
    meas_err = rng.standard_normal((m, 3)) * 0.02 * DEG
    meas_err[eclipse_m, 2] = np.nan
    h = np.array([0.0, -0.5, 0.0]) + 1e-9 * rng.standard_normal((n, 3)).cumsum(axis=0)
    # the sun turns once per "orbit" (the run) in the x-z plane of L, behind the Earth mid-run
    phase = 2 * np.pi * t_s / duration_s
    sun = np.stack([np.cos(phase), np.zeros(n), np.sin(phase)], axis=1)
    eclipse = np.interp(t_s, tm_s, eclipse_m.astype(float)) > 0.5
    return ReplayProducts(
        recording="synthetic.mcap",
        properties={"scenario": "synthetic", "t_update_s": f"{t_update_s:g}", "seeded": "yes"},
        scenario_toml='[scenario]\nname = "synthetic"\n' if truth else None,
        filters=out,
        steady_state_window_s=(0.5 * duration_s, duration_s),
        window_found=truth,
        window_rule="synthetic: the second half",
        meas_t_ns=tm_ns if truth else None,
        meas_error_rad=meas_err if truth else None,
        truth_t_ns=t_ns if truth else None,
        eclipse=eclipse if truth else None,
        pointing_error_rad=np.stack([angle, 0.5 * angle, -angle], axis=1) if truth else None,
        true_bias_B_rad_s=true_bias if truth else None,
        h_total_I=h if truth else None,
        h_total_rel_change=np.linalg.norm(h - h[0], axis=1) / np.linalg.norm(h[0])
        if truth
        else None,
        truth_q_BL=q if truth else None,
        sun_L=sun if truth else None,
        control_t_ns=t_ns,
        torque_B_Nm=1e-5 * np.stack([np.sin(t_s / 50), np.cos(t_s / 70), np.sin(t_s / 30)], axis=1),
        wheel_momentum_B_Nms=1e-3
        * np.stack([np.cos(t_s / 50), np.sin(t_s / 70), np.cos(t_s / 30)], axis=1),
        true_calibration=true_cal if truth and "ekf-cal" in filters else None,
        summary_table="| filter | roll 1σ (deg) |\n|---|---|\n| SSKF | 0.006 |\n| EKF | 0.0066 |\n",
    )
