"""Rigid body + wheels (RK4) against scipy, gravity gradient, PID law, attitude-sensor model."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from toolkit import DEG
from toolkit.config import load_scenario
from toolkit.rotations import dcm_to_euler321, euler321_to_dcm, quat_to_dcm, skew
from toolkit.sim import kernels as K
from toolkit.sim.control import PID
from toolkit.sim.dynamics import gravity_gradient_torque, propagate, total_momentum_I
from toolkit.sim.orbit import orbit_params
from toolkit.sim.sensors import attitude_sensor_euler

J_ASYM = np.array([[10.0, 0.5, 0.2], [0.5, 20.0, 0.3], [0.2, 0.3, 30.0]])


def _reference(J, w0, C0, h_w, t_end, t_eval):
    """Euler's equations with DCM kinematics dC_BI/dt = -[w x] C_BI (no quaternions)."""
    Jinv = np.linalg.inv(J)

    def f(_t, y):
        w, C = y[:3], y[3:].reshape(3, 3)
        return np.concatenate([Jinv @ (-np.cross(w, J @ w + h_w)), (-skew(w) @ C).ravel()])

    sol = solve_ivp(
        f,
        (0, t_end),
        np.concatenate([w0, C0.ravel()]),
        method="DOP853",
        rtol=1e-12,
        atol=1e-14,
        t_eval=t_eval,
    )
    return sol.y[:3].T, sol.y[3:].T.reshape(-1, 3, 3)


@pytest.mark.parametrize("h_w", [np.zeros(3), np.array([0.3, -0.1, 0.2])])
def test_torque_free_body_matches_solve_ivp(h_w):
    q0 = Rotation.random(random_state=5).as_quat()
    w0 = np.array([0.1, -0.05, 0.2])
    h, n = 0.01, 6000
    tr = propagate(q0, w0, J_ASYM, h_s=h, n_steps=n, h_wheels_B=h_w)
    idx = np.arange(0, n + 1, 500)
    w_ref, C_ref = _reference(J_ASYM, w0, quat_to_dcm(q0), h_w, n * h, idx * h)
    np.testing.assert_allclose(tr.omega_BI_B[idx], w_ref, rtol=0, atol=1e-10)
    np.testing.assert_allclose(quat_to_dcm(tr.q_BI[idx]), C_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(tr.q_BI, axis=1), 1.0, rtol=0, atol=1e-14)
    # wheels untouched without torque; body + wheel momentum conserved in ECI
    np.testing.assert_array_equal(tr.h_wheels_B, np.broadcast_to(h_w, tr.h_wheels_B.shape))
    H = total_momentum_I(tr.q_BI, tr.omega_BI_B, tr.h_wheels_B, J_ASYM)
    assert np.abs(H - H[0]).max() / np.linalg.norm(H[0]) < 1e-10
    # the gyro angle state is the integral of omega
    dt_int = np.sum(0.5 * (tr.omega_BI_B[1:] + tr.omega_BI_B[:-1]) * h, axis=0)
    np.testing.assert_allclose(tr.theta_B[-1], dt_int, rtol=1e-6)


def test_control_torque_moves_momentum_into_wheels():
    q0 = np.array([0.0, 0.0, 0.0, 1.0])
    tq = np.array([1e-3, -2e-3, 5e-4])
    tr = propagate(q0, np.zeros(3), J_ASYM, h_s=0.01, n_steps=1000, torque_B_Nm=tq)
    np.testing.assert_allclose(tr.h_wheels_B[-1], -tq * 10.0, rtol=1e-12)
    H = total_momentum_I(tr.q_BI, tr.omega_BI_B, tr.h_wheels_B, J_ASYM)
    np.testing.assert_allclose(H, 0.0, atol=1e-15)


def test_gravity_gradient_torque_closed_form():
    s = load_scenario("paper")
    J = np.diag([20.0, 25.0, 10.0])
    q = Rotation.from_euler("xyz", [0.3, -0.2, 0.5]).as_quat()
    r_I = np.array([1e6, -6.5e6, 2e6])
    mu = s.orbit.mu_m3_s2
    r_B = quat_to_dcm(q) @ r_I
    ref = 3 * mu / np.linalg.norm(r_I) ** 5 * np.cross(r_B, J @ r_B)
    np.testing.assert_allclose(gravity_gradient_torque(q, r_I, J, mu), ref, rtol=1e-12)
    # nadir-pointing principal axes: no torque
    assert np.allclose(gravity_gradient_torque([0, 0, 0, 1.0], [7e6, 0, 0], J, mu), 0.0, atol=1e-20)
    # with it on, the ECI momentum is no longer conserved (and with it off it is)
    p = orbit_params(s.orbit)
    for gg, changes in ((p, True), (None, False)):
        tr = propagate(
            q,
            [0.0, -s.orbit.mean_motion_rad_s, 0.0],
            J,
            h_s=0.1,
            n_steps=2000,
            gravity_gradient_orbit=gg,
        )
        H = total_momentum_I(tr.q_BI, tr.omega_BI_B, tr.h_wheels_B, J)
        assert (np.abs(H - H[0]).max() > 1e-6) == changes


def test_pid_law_against_independent_formula():
    s = load_scenario("paper", control={"command_euler_deg": [1.0, -2.0, 179.0]})
    a_p, a_i, a_d = s.control.gains
    assert (a_d, a_p, a_i) == pytest.approx(
        (0.3998, 0.0746, 0.0045), abs=6e-5
    )  # docs/model.md eq. 111
    pid = PID(s)
    n = s.orbit.mean_motion_rad_s
    J = np.asarray(s.spacecraft.inertia_kg_m2)
    cmd = np.array([1.0, -2.0, 179.0]) * DEG
    integ = np.zeros(3)
    rng = np.random.default_rng(2)
    for _ in range(3):
        eul = rng.normal(size=3) * 0.1 + np.array([0, 0, -179.5 * DEG])
        w = rng.normal(size=3) * 1e-3
        e = (cmd - eul + np.pi) % (2 * np.pi) - np.pi  # yaw error wraps: 179 - (-179.5) = -1.5 deg
        integ += e * 0.5
        w_com = euler321_to_dcm(eul) @ [0.0, -n, 0.0]
        ref = J @ (a_p * e + a_i * integ + a_d * (w_com - w))
        np.testing.assert_allclose(pid.torque(eul, w), ref, rtol=1e-12, atol=1e-18)
    sat = PID(s.replace(control={"max_torque_Nm": 1e-4}))
    assert np.all(np.abs(sat.torque([0.5, -0.5, 0.2], [0.0, 0.0, 0.0])) == 1e-4)


def test_attitude_sensor_model():
    rng = np.random.default_rng(9)
    eul = rng.normal(size=(200, 3)) * 0.3
    C = euler321_to_dcm(eul)
    nu = rng.normal(size=(200, 3)) * 1e-3
    ref = dcm_to_euler321((np.eye(3) - skew(nu)) @ C)
    np.testing.assert_allclose(attitude_sensor_euler(C, nu), ref, rtol=0, atol=1e-14)
    out = np.empty(3)
    K.attitude_sensor.py_func(C[0], nu[0], out)
    np.testing.assert_allclose(out, ref[0], atol=1e-14)
    np.testing.assert_allclose(attitude_sensor_euler(C, np.zeros_like(nu)), eul, atol=1e-12)
