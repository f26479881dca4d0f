"""The real BROAD trial 02 through the built-in ``broad`` mapping.

Data: D. Laidig, M. Caruso, A. Cereatti, T. Seel, "BROAD - A Benchmark for Robust Inertial
Orientation Estimation", Data 6(7), 2021, doi:10.3390/data6070072, CC BY 4.0 (tests/data/README.md).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from toolkit import DEG
from toolkit.rotations import dcm_to_rotation_vector, quat_to_dcm
from toolkit.telemetry.importer import import_file
from toolkit.telemetry.schema import GYRO, HORIZON, SUN, TRUTH

REPO = Path(__file__).resolve().parents[1]
SLICE = REPO / "tests" / "data" / "broad_02_slice.parquet"
FULL = REPO.parent / "shared" / "data" / "broad" / "02_undisturbed_slow_rotation_B.parquet"
REST_BIAS_DEG_S = np.array([0.197, 0.117, -0.224])  # BROAD README, measured at rest

needs_full = pytest.mark.skipif(
    not FULL.is_file(), reason=f"the whole BROAD trial is not at {FULL} (only the slice is shipped)"
)


@pytest.fixture(scope="module")
def slice_result():
    res, fmt = import_file(SLICE, mapping="broad", seed=0)
    assert fmt == "parquet"
    return res


def test_slice_channels(slice_result):
    ch = slice_result.channels
    assert len(ch[GYRO.topic]) == 8570
    assert len(ch[TRUTH.topic]) == 8571
    assert len(ch[HORIZON.topic]) == len(ch[SUN.topic]) == 30
    assert slice_result.filter_config.t_gyro_s == pytest.approx(0.0035)
    assert "doi:10.3390/data6070072" in slice_result.metadata["import.credit"]
    assert slice_result.exit_code == 0


def _window_errors(res, q_sign: float) -> np.ndarray:
    """Integrated gyro (rest bias removed) against the optical rotation over 1 s windows (rad)."""
    gyro, truth = res.channels[GYRO.topic], res.channels[TRUTH.topic]
    q = truth.cols("q_BI_x", "q_BI_y", "q_BI_z", "q_BI_w").copy()
    q[:, :3] *= q_sign  # -1: read the quaternion with the opposite meaning
    c = quat_to_dcm(q)
    step = 286  # about 1 s of rows
    errs = []
    for k in range(0, len(gyro) - step, step):
        i0, i1 = k, k + step  # truth row i is gyro row i - 1 (gyro starts at the second row)
        phi = np.sum(gyro.values[i0:i1] - REST_BIAS_DEG_S * DEG * 0.0035, axis=0)
        rel = dcm_to_rotation_vector(c[i1] @ c[i0].T)  # body rotation from t_i0 to t_i1
        errs.append(phi - rel)
    return np.asarray(errs)


def test_real_gyro_agrees_with_the_optical_reference_under_the_mapped_convention(slice_result):
    """body_rel_reference is right for BROAD: the integrated gyro and the optical reference
    agree to a small fraction of the motion; the opposite reading does not."""
    right = np.sqrt(np.mean(_window_errors(slice_result, 1.0) ** 2))
    wrong = np.sqrt(np.mean(_window_errors(slice_result, -1.0) ** 2))
    assert right < 0.5 * DEG
    assert wrong > 5 * right


def test_rest_phase_gyro_mean_is_the_published_rest_bias(slice_result):
    gyro = slice_result.channels[GYRO.topic]
    rest = gyro.t_s < 19.0  # the slice's first 20 s are the rest phase (movement starts at 40.07 s)
    mean_deg_s = gyro.values[rest].mean(axis=0) / 0.0035 / DEG
    np.testing.assert_allclose(mean_deg_s, REST_BIAS_DEG_S, atol=0.015)


@needs_full
def test_full_trial_import():
    res, _ = import_file(FULL, mapping="broad", seed=0)
    ch = res.channels
    assert len(ch[GYRO.topic]) == 53239
    assert len(ch[TRUTH.topic]) == 53240 - 1706  # rows with an optical reference
    assert len(ch[HORIZON.topic]) == 187 - 7  # 1 Hz over 186.3 s; 7 fall where the cameras lost it
    assert any("1706 of 53240 rows have no reference" in line for line in res.report)


def _replay(res, tmp_path):
    from toolkit.replay import ReplayOptions, replay_recording
    from toolkit.telemetry.importer import write_result

    out = tmp_path / "broad.mcap"
    write_result(res, out)
    return replay_recording(out, ReplayOptions(filters=("sskf", "ekf")))


def test_slice_replay_bias_converges_to_the_rest_bias_during_the_rest_phase(slice_result, tmp_path):
    """20 s at rest from a zero bias estimate: both filters reach the rest bias within 0.1 deg/s
    (the mapping's sigma_u = 1e-4 rad/s^1.5 and 0.5 deg/s initial bias sigma allow it)."""
    r = _replay(slice_result, tmp_path)
    for name, o in r.outputs.items():
        t = o.t_ns * 1e-9
        b = o.bias_B_rad_s[(t > 17.0) & (t < 19.5)] / DEG
        assert np.all(np.abs(b - REST_BIAS_DEG_S) < 0.1), name


@needs_full
@pytest.mark.slow
def test_full_trial_replay_bias_and_attitude(tmp_path):
    """Issue 10 on the whole trial: every filter's bias estimate over the last 10 s (at rest)
    is within 0.02 deg/s of the published rest bias per axis (measured: at most 0.016), and
    each follows the optical reference to better than 0.5 deg RMS per axis (measured: at
    most 0.23)."""
    from toolkit.replay import ReplayOptions, replay_recording
    from toolkit.telemetry.importer import run_import

    out = tmp_path / "b.mcap"
    assert run_import(FULL, out, mapping="broad", seed=0) == 0
    r = replay_recording(out, ReplayOptions(filters=("sskf", "ekf", "ekf-cal")))
    assert set(r.outputs) == {"sskf", "ekf", "ekf-cal"}
    for name, o in r.outputs.items():
        t = o.t_ns * 1e-9
        b = o.bias_B_rad_s[t > t[-1] - 10.0] / DEG
        assert np.all(np.abs(b - REST_BIAS_DEG_S) < 0.02), (
            name,
            np.abs(b - REST_BIAS_DEG_S).max(0),
        )
        rms = r.summary.filters[name].stats.rms_error_deg
        assert max(rms.roll, rms.pitch, rms.yaw) < 0.5, (name, rms)


def _least_squares_input_axes(df_path: Path, lag_s: float) -> np.ndarray:
    """The gyro's input-axis matrix A (phi = A theta) fitted by least squares against the body
    rates the optical reference's consecutive attitudes imply, the gyro moved by ``lag_s``: an
    estimate made without any filter, to hold the calibrating filter's against."""
    import polars as pl
    from scipy.spatial.transform import Rotation

    df = pl.read_parquet(df_path)
    t = df["time_s"].to_numpy()
    g = df.select("imu_gyr_x", "imu_gyr_y", "imu_gyr_z").to_numpy()
    q = df.select("opt_quat_x", "opt_quat_y", "opt_quat_z", "opt_quat_w").to_numpy()
    ok = np.all(np.isfinite(q), axis=1)
    r = Rotation.from_quat(q[ok])
    tt = t[ok]
    w_ref = (r[:-1].inv() * r[1:]).as_rotvec() / np.diff(tt)[:, None]
    t_mid = 0.5 * (tt[1:] + tt[:-1])
    gl = np.column_stack([np.interp(t_mid + lag_s, t, g[:, i]) for i in range(3)])
    use = (np.linalg.norm(gl, axis=1) > 0.5) & (np.diff(tt) < 0.01)
    bias = REST_BIAS_DEG_S * DEG
    # w_ref = M (w_gyro - b), A = M^-1: the regressor is the gyro, whose noise is far below that
    # of the reference's finite differences (the other way round, that noise would shrink A)
    m_t, *_ = np.linalg.lstsq(gl[use] - bias, w_ref[use], rcond=None)
    return np.linalg.inv(m_t.T)


@pytest.mark.slow
@needs_full
def test_full_trial_calibrating_filter_is_consistent_and_agrees_with_a_fit(tmp_path):
    """Issue 11 on the real trial: the calibrating filter's RMS/sigma lies in [0.6, 1.5] on
    every axis and its mean NIS within 30 % of its dof, while the SSKF and the EKF are flagged
    overconfident; its calibration agrees, within 3 sigma, with a least-squares fit of the
    gyro to the optical reference (no filter involved)."""
    from toolkit.estimators.ekf_cal import CALIBRATION_NAMES, MISALIGNMENT_INDEX
    from toolkit.replay import ReplayOptions, replay_recording
    from toolkit.telemetry.importer import run_import

    out = tmp_path / "b.mcap"
    assert run_import(FULL, out, mapping="broad", seed=0) == 0
    r = replay_recording(out, ReplayOptions(filters=("sskf", "ekf", "ekf-cal")))
    cal = r.summary.filters["ekf-cal"]
    ratio = {
        a: cal.stats.rms_error_deg[a] / cal.stats.sigma_deg[a] for a in ("roll", "pitch", "yaw")
    }
    assert all(0.6 <= v <= 1.5 for v in ratio.values()), ratio
    assert abs(cal.stats.nis_mean / cal.stats.nis_dof_mean - 1.0) < 0.3
    # the stricter chi-square check may still flag an axis, but never by RMS/sigma 1.5
    assert all(v["rms_over_sigma"] <= 1.5 for k, v in cal.overconfident.items() if k != "nis")
    assert "nis" not in cal.overconfident
    for name in ("sskf", "ekf"):
        assert {"roll", "pitch", "yaw", "nis"} <= set(r.summary.filters[name].overconfident)
    a = _least_squares_input_axes(FULL, 0.0041)
    fit = [a[i, i] - 1.0 for i in range(3)] + [a[rr, cc] for rr, cc in MISALIGNMENT_INDEX]
    o = r.outputs["ekf-cal"]
    z = (o.calibration[-1] - np.asarray(fit)) / o.calibration_sigma[-1]
    assert np.all(np.abs(z) < 3.0), dict(zip(CALIBRATION_NAMES, np.round(z, 2), strict=True))
