"""Closed-loop simulation: determinism, conservation, settling, sensors, eclipse, protocol."""

from __future__ import annotations

import math

import numpy as np
import pytest

from toolkit import DEG, NS_PER_S
from toolkit.config import load_scenario
from toolkit.errors import ConfigError, ToolkitError
from toolkit.rotations import dcm_to_euler321, quat_to_dcm
from toolkit.sim.closed_loop import NOISE_STREAMS, grid_times_ns, simulate
from toolkit.sim.onboard import IdealEstimator, OnboardEstimate, OnboardEstimator
from toolkit.sim.orbit import orbit_state
from toolkit.telemetry.schema import ACTUATORS, GYRO, HORIZON, NAVIGATION, ONBOARD, SUN, TRUTH

EULER = ("roll_rad", "pitch_rad", "yaw_rad")
H_I = ("h_total_I_x_Nms", "h_total_I_y_Nms", "h_total_I_z_Nms")


def _scn(duration_s: float, **tables):
    tables.setdefault("scenario", {})
    tables["scenario"] = {"duration_s": duration_s, **tables["scenario"]}
    return load_scenario("paper", **tables)


@pytest.fixture(scope="module")
def orbit_run():
    s = _scn(5700.0)
    return s, simulate(s)


def _all_bytes(out) -> dict[str, bytes]:
    return {k: c.t_ns.tobytes() + c.values.tobytes() for k, c in out.channels.items()} | {
        "pose": out.pose_q_BL.tobytes()
    }


def test_same_seed_same_bytes_other_seed_differs():
    s = _scn(120.0)
    a, b = simulate(s), simulate(s)
    assert _all_bytes(a) == _all_bytes(b)
    c = simulate(s.replace(scenario={"seed": 2}))
    for topic in (GYRO.topic, HORIZON.topic, SUN.topic):
        assert not np.array_equal(a.channels[topic].values, c.channels[topic].values)
    # an explicit generator seeded alike gives the same run
    d = simulate(s, rng=np.random.default_rng(s.scenario.seed))
    assert _all_bytes(a) == _all_bytes(d)


def test_noise_streams_are_independent():
    # changing the gyro noise must not change the attitude-sensor noise (separate streams)
    s = _scn(60.0)
    a = simulate(s)
    b = simulate(s.replace(gyro={"arw_rad_per_sqrt_s": 1e-4, "readout_rad": 0.0}))
    assert a.channels[HORIZON.topic].values.tobytes() == b.channels[HORIZON.topic].values.tobytes()
    assert not np.array_equal(a.channels[GYRO.topic].values, b.channels[GYRO.topic].values)
    assert NOISE_STREAMS[:3] == ("gyro_random_walk", "gyro_readout", "attitude_sensors")


def test_time_grid_contract(orbit_run):
    s, out = orbit_run
    ch = out.channels
    assert set(ch) == {c.topic for c in (GYRO, HORIZON, SUN, NAVIGATION, TRUTH, ONBOARD, ACTUATORS)}
    for c in ch.values():
        assert c.t_ns.dtype == np.int64
        assert c.values.shape == (len(c.t_ns), len(c.spec.fields))
    np.testing.assert_array_equal(ch[GYRO.topic].t_ns, np.arange(1, 57001) * 100_000_000)
    np.testing.assert_array_equal(ch[HORIZON.topic].t_ns, np.arange(5701) * NS_PER_S)
    np.testing.assert_array_equal(ch[TRUTH.topic].t_ns, np.arange(5701) * NS_PER_S)
    np.testing.assert_array_equal(ch[NAVIGATION.topic].t_ns, np.arange(5701) * NS_PER_S)
    np.testing.assert_array_equal(ch[ONBOARD.topic].t_ns, np.arange(11401) * 500_000_000)
    np.testing.assert_array_equal(ch[ACTUATORS.topic].t_ns, ch[ONBOARD.topic].t_ns)
    np.testing.assert_array_equal(out.pose_t_ns, ch[TRUTH.topic].t_ns)
    # exact integer times for a rate whose period is not a whole number of ns
    np.testing.assert_array_equal(
        grid_times_ns(3.0, np.array([0, 1, 2, 3, 10**9])),
        [0, 333_333_333, 666_666_667, NS_PER_S, 10**9 * NS_PER_S // 3],
    )
    # a rate with a large denominator over a day of 100 Hz steps: no int64 overflow
    k = np.array([0, 1, 8_640_000])
    np.testing.assert_array_equal(
        grid_times_ns(0.7071, k), [(int(v) * 10**9 * 10000 * 2 + 7071) // (2 * 7071) for v in k]
    )
    # navigation is the orbit; pose is the truth relative to LVLH
    nav = ch[NAVIGATION.topic]
    st = orbit_state(s.orbit, nav.t_s)
    np.testing.assert_allclose(nav.values[:, :3], st.r_I, atol=1e-6)
    np.testing.assert_allclose(
        dcm_to_euler321(quat_to_dcm(out.pose_q_BL)), ch[TRUTH.topic].cols(*EULER), atol=1e-12
    )


def test_momentum_conserved_over_one_orbit(orbit_run):
    _, out = orbit_run
    H = out.channels[TRUTH.topic].cols(*H_I)
    rel = np.abs(H - H[0]).max() / np.linalg.norm(H[0])
    assert rel < 1e-6, rel
    # the wheels did exchange momentum with the body
    hw = out.channels[ACTUATORS.topic].values[:, 3:6]
    assert np.abs(hw).max() > 0.01


def test_ideal_controller_settles_paper_initial_errors(orbit_run):
    s, out = orbit_run
    tr = out.channels[TRUTH.topic]
    e = tr.cols(*EULER)
    e_deg = np.abs(e) / DEG
    assert e_deg[0] == pytest.approx([5.0, 5.0, 5.0])
    n = s.orbit.mean_motion_rad_s
    np.testing.assert_allclose(
        tr.cols("omega_BI_B_x_rad_s", "omega_BI_B_y_rad_s")[0], [3 * n, -2 * n]
    )
    outside = np.flatnonzero(e_deg.max(axis=1) > 0.01)
    t_settle = tr.t_s[outside[-1] + 1]
    late = tr.t_s >= 400.0
    residual = e_deg[late].max(axis=0)
    print(
        f"settling time (0.01 deg, stays): {t_settle:.0f} s; residual after 400 s (deg): {residual}"
    )
    assert t_settle < 300.0
    assert residual.max() < 2e-4
    # The residual is not numerical: the wheels hold the momentum the body shed (h_w ~ 0.07 N m s),
    # which turns in body axes at the orbital rate; the gyroscopic torque n h_w on roll (from h_z)
    # and yaw (from h_x) is a forcing at frequency n that the PID (no feed-forward, eq. 38) leaves
    # at |G(jn)| n h / J with G(s) = s / (s^3 + a_d s^2 + a_p s + a_i).
    a_p, a_i, a_d = s.control.gains
    sj = 1j * n
    gain = abs(sj / (sj**3 + a_d * sj**2 + a_p * sj + a_i))
    hw = np.abs(
        out.channels[ACTUATORS.topic].values[out.channels[ACTUATORS.topic].t_s >= 400.0, 3:6]
    ).max(axis=0)
    J = np.diag(np.asarray(s.spacecraft.inertia_kg_m2))
    predicted = gain * n * np.array([hw[2] / J[0], hw[0] / J[2]]) / DEG
    np.testing.assert_allclose(residual[[0, 2]], predicted, rtol=0.01)
    assert residual[1] < 1e-8  # pitch: no forcing about the orbit normal
    # the ideal estimate is the truth at the tick
    ob = out.channels[ONBOARD.topic]
    np.testing.assert_array_equal(ob.cols(*EULER)[::2], e)


def test_attitude_sensor_statistics_and_truth_bias():
    s = _scn(
        4000.0, initial={"euler_deg": [0.0, 0.0, 0.0], "omega_BI_B_orbit_rates": [0.0, -1.0, 0.0]}
    )
    out = simulate(s)
    tr = out.channels[TRUTH.topic]
    hz = out.channels[HORIZON.topic]
    sun = out.channels[SUN.topic]
    np.testing.assert_array_equal(hz.t_ns, tr.t_ns)
    err = np.column_stack(
        [hz.values - tr.cols("roll_rad", "pitch_rad"), sun.values[:, 0] - tr.col("yaw_rad")]
    )
    sigma = np.array(s.attitude_sensors.sigma_rad)
    np.testing.assert_allclose(err.std(axis=0) / sigma, 1.0, atol=0.05)
    assert np.all(np.abs(err.mean(axis=0)) < 4 * sigma / math.sqrt(len(err)))
    # the truth bias starts at the configured value and random-walks from there
    b = tr.cols("gyro_bias_x_rad_s", "gyro_bias_y_rad_s", "gyro_bias_z_rad_s")
    np.testing.assert_allclose(b[0], np.array(s.gyro.bias_initial_deg_s) * DEG, rtol=1e-15)


def test_gyro_increments_integrate_the_true_rate():
    s = _scn(
        30.0,
        rates={"truth_hz": 10.0},
        gyro={"arw_rad_per_sqrt_s": 0.0, "rrw_rad_per_s_sqrt_s": 0.0, "readout_rad": 0.0},
    )
    out = simulate(s)
    w = out.channels[TRUTH.topic].cols(
        "omega_BI_B_x_rad_s", "omega_BI_B_y_rad_s", "omega_BI_B_z_rad_s"
    )
    phi = out.channels[GYRO.topic].values
    b0 = np.array(s.gyro.bias_initial_deg_s) * DEG
    trapz = 0.5 * (w[1:] + w[:-1]) * 0.1  # truth at 10 Hz: samples at both ends of each period
    np.testing.assert_allclose(phi - 0.1 * b0, trapz, rtol=0, atol=1e-8)
    assert np.abs(phi).max() > 1e-4


def test_eclipse_fraction_and_no_sun_samples_in_shadow():
    s = load_scenario("paper")
    s = s.replace(
        scenario={"duration_s": math.floor(s.orbit.period_s)}, sun={"direction_I": [0.0, 1.0, 0.0]}
    )
    out = simulate(s)
    tr = out.channels[TRUTH.topic]
    t_end = out.channels[ONBOARD.topic].t_s[-1]
    frac = out.eclipse_time_s / t_end
    assert abs(frac - math.asin(6378137.0 / 6878137.0) / math.pi) < 0.005
    ecl = tr.col("in_eclipse") > 0.5
    sun_t = set(out.channels[SUN.topic].t_ns.tolist())
    assert not any(t in sun_t for t in tr.t_ns[ecl].tolist())
    assert len(sun_t) == np.count_nonzero(~ecl)
    kinds = [(e.level, e.text.split(":")[0]) for e in out.events]
    assert kinds[0] == ("INFO", "simulation start") and kinds[-1] == ("INFO", "simulation end")
    assert ("WARNING", "eclipse entry") in kinds and ("INFO", "eclipse exit") in kinds
    entry = next(e for e in out.events if e.text.startswith("eclipse entry"))
    assert entry.t_ns == tr.t_ns[np.flatnonzero(ecl)[0]]


def test_forced_outage():
    s = _scn(300.0, sun={"sun_sensor_outages_s": [[100.0, 200.0]]})
    out = simulate(s)
    t = out.channels[SUN.topic].t_s
    assert not np.any((t >= 100.0) & (t < 200.0)) and len(t) == 301 - 100
    tr = out.channels[TRUTH.topic]
    np.testing.assert_array_equal(tr.col("in_eclipse") > 0.5, (tr.t_s >= 100.0) & (tr.t_s < 200.0))
    texts = [(e.t_ns, e.level, e.text) for e in out.events]
    assert (100 * NS_PER_S, "WARNING", "sun-sensor outage start (forced)") in texts
    assert (200 * NS_PER_S, "INFO", "sun-sensor outage end") in texts
    assert out.eclipse_time_s == 100.0


class Recorder:
    """A protocol estimator (not IdealEstimator, so the per-tick Python path runs) that
    delegates to the truth and records what it was given."""

    def __init__(self) -> None:
        self._ideal = IdealEstimator()
        self.calls: list[dict] = []

    def set_truth(self, estimate: OnboardEstimate) -> None:
        self._ideal.set_truth(estimate)

    def step(self, **kw) -> OnboardEstimate:
        self.calls.append(
            {k: np.array(v, copy=True) if not isinstance(v, int) else v for k, v in kw.items()}
        )
        return self._ideal.step(**kw)


def test_protocol_windows_and_python_path_equals_kernel_path():
    s = _scn(40.0, sun={"sun_sensor_outages_s": [[10.0, 15.0]]})
    ref = simulate(s)
    rec = Recorder()
    assert isinstance(rec, OnboardEstimator)
    out = simulate(s, onboard=rec)
    assert _all_bytes(out) == _all_bytes(ref)
    tick_t = ref.channels[ONBOARD.topic].t_ns
    assert [c["t_now_ns"] for c in rec.calls] == tick_t.tolist()
    first = rec.calls[0]
    assert first["gyro_t_ns"].size == 0 and first["meas_t_ns"].tolist() == [0]
    for j, c in enumerate(rec.calls[1:], start=1):
        lo, hi = tick_t[j - 1], tick_t[j]
        assert np.all((c["gyro_t_ns"] > lo) & (c["gyro_t_ns"] <= hi))
        assert np.all((c["meas_t_ns"] > lo) & (c["meas_t_ns"] <= hi))
    gyro = ref.channels[GYRO.topic]
    np.testing.assert_array_equal(np.concatenate([c["gyro_t_ns"] for c in rec.calls]), gyro.t_ns)
    np.testing.assert_array_equal(
        np.concatenate([c["gyro_dtheta_B_rad"] for c in rec.calls]), gyro.values
    )
    meas = np.concatenate([c["meas_euler_BL_rad"] for c in rec.calls])
    np.testing.assert_array_equal(meas[:, :2], ref.channels[HORIZON.topic].values)
    yaw_ok = ~np.isnan(meas[:, 2])
    np.testing.assert_array_equal(meas[yaw_ok, 2], ref.channels[SUN.topic].values[:, 0])
    t_meas = np.concatenate([c["meas_t_ns"] for c in rec.calls])
    np.testing.assert_array_equal(t_meas[~yaw_ok], np.arange(10, 15) * NS_PER_S)
    C = np.concatenate([c["meas_C_LI"] for c in rec.calls])
    np.testing.assert_allclose(C, orbit_state(s.orbit, t_meas * 1e-9).C_LI, atol=1e-15)
    np.testing.assert_allclose(
        rec.calls[3]["C_LI_now"], orbit_state(s.orbit, [1.5]).C_LI[0], atol=1e-15
    )


def test_estimate_drives_the_controller():
    class Frozen:
        """Always reports the initial attitude: the controller pushes on and the truth drifts."""

        def __init__(self, est):
            self.est = est

        def step(self, **_):
            return self.est

    s = _scn(60.0)
    ref = simulate(s)
    ob0 = ref.channels[ONBOARD.topic].values[0]
    est = OnboardEstimate(ob0[0:4], ob0[4:7], ob0[7:10], ob0[10:13])
    out = simulate(s, onboard=Frozen(est))
    tq = out.channels[ACTUATORS.topic].values[:, :3]
    assert np.all(np.abs(tq[-1]) > np.abs(ref.channels[ACTUATORS.topic].values[-1, :3]))
    np.testing.assert_array_equal(out.channels[ONBOARD.topic].values, np.tile(ob0, (121, 1)))


def test_bad_estimates_and_configs_raise_toolkit_errors():
    s = _scn(5.0)

    class Nan:
        def step(self, **_):
            return OnboardEstimate(np.full(4, np.nan), np.zeros(3), np.zeros(3), np.zeros(3))

    class Wrong:
        def step(self, **_):
            return None

    for bad in (Nan(), Wrong()):
        with pytest.raises(ToolkitError, match="on-board estimator"):
            simulate(s, onboard=bad)
    with pytest.raises(ConfigError, match=r"\[estimator\].onboard"):
        simulate(s.replace(estimator={"onboard": "sskf"}))
    with pytest.raises(ConfigError, match=r"duration_s"):
        simulate(_scn(0.2))


def test_saturation_bounds_torque_and_still_settles():
    lim = 3e-3
    out = simulate(_scn(400.0, control={"max_torque_Nm": lim}))
    tq = out.channels[ACTUATORS.topic].values[:, :3]
    assert np.abs(tq).max() == lim  # it does saturate, and never exceeds the limit
    e_deg = np.abs(out.channels[TRUTH.topic].cols(*EULER)) / DEG
    assert e_deg[300:].max() < 0.01


def test_gravity_gradient_is_a_disturbance_and_off_by_default():
    s = _scn(600.0)
    assert not s.spacecraft.gravity_gradient
    ref = simulate(s)
    out = simulate(s.replace(spacecraft={"gravity_gradient": True}))
    H = out.channels[TRUTH.topic].cols(*H_I)
    assert np.abs(H - H[0]).max() / np.linalg.norm(H[0]) > 1e-5
    # 20/20/10 inertia near LVLH: the torque is small and the loop still holds the attitude
    e_deg = np.abs(out.channels[TRUTH.topic].cols(*EULER)) / DEG
    assert e_deg[300:].max() < 0.01
    assert not np.array_equal(out.channels[TRUTH.topic].values, ref.channels[TRUTH.topic].values)


def test_sim_never_imports_the_estimators():
    import subprocess
    import sys

    code = (
        "import sys, toolkit.sim, toolkit.sim.closed_loop, toolkit.sim.sensors, toolkit.sim.control;"
        "bad = [m for m in sys.modules if m.startswith('toolkit.estimators')];"
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
