"""The simulator writes its channels by column index (toolkit/sim/kernels.py TR_*, OB_*, and the
actuator rows); those indices must follow the field order of toolkit/telemetry/schema.py.

Two checks: the names at each index (the contract), and the physics each column must
obey in a short simulation (so a swapped block fails even if the names were edited to fit).
"""

from __future__ import annotations

import numpy as np
import pytest

from toolkit import rotations as rot
from toolkit.config import load_scenario
from toolkit.sim import kernels as K
from toolkit.telemetry import schema as S


def _names(spec: S.ChannelSpec, start: int, n: int) -> tuple[str, ...]:
    return spec.field_names[start : start + n]


def test_truth_columns_follow_the_schema() -> None:
    t = S.TRUTH
    assert K.TR_SIZE == len(t.fields)
    assert _names(t, K.TR_Q, 4) == ("q_BI_x", "q_BI_y", "q_BI_z", "q_BI_w")
    assert _names(t, K.TR_OMEGA, 3) == tuple(f"omega_BI_B_{a}_rad_s" for a in "xyz")
    assert _names(t, K.TR_BIAS, 3) == tuple(f"gyro_bias_{a}_rad_s" for a in "xyz")
    assert _names(t, K.TR_EULER, 3) == ("roll_rad", "pitch_rad", "yaw_rad")
    assert _names(t, K.TR_H, 3) == tuple(f"h_total_I_{a}_Nms" for a in "xyz")
    assert _names(t, K.TR_ECL, 1) == ("in_eclipse",)


def test_onboard_columns_follow_the_schema() -> None:
    o = S.ONBOARD
    assert K.OB_SIZE == len(o.fields)
    assert _names(o, K.OB_Q, 4) == ("q_BI_x", "q_BI_y", "q_BI_z", "q_BI_w")
    assert _names(o, K.OB_EULER, 3) == ("roll_rad", "pitch_rad", "yaw_rad")
    assert _names(o, K.OB_BIAS, 3) == tuple(f"gyro_bias_{a}_rad_s" for a in "xyz")
    assert _names(o, K.OB_OMEGA, 3) == tuple(f"omega_BI_B_{a}_rad_s" for a in "xyz")


def test_actuator_columns_follow_the_schema() -> None:
    # run_ticks writes act[j, 0:3] = torque and act[j, 3:6] = wheel momentum
    a = S.ACTUATORS
    assert a.field_names == tuple(f"torque_{x}_Nm" for x in "xyz") + tuple(
        f"wheel_momentum_{x}_Nms" for x in "xyz"
    )


@pytest.fixture(scope="module")
def sim():
    from toolkit.sim.closed_loop import simulate

    return simulate(load_scenario("paper", scenario={"duration_s": 60.0, "seed": 3}))


def test_columns_obey_the_physics(sim) -> None:
    ch = sim.channels
    sc = load_scenario("paper")
    # actuators: the wheels absorb the held torque, h_w(t_j+1) - h_w(t_j) = -g_con(t_j) dt
    act = ch[S.ACTUATORS.topic]
    g = act.cols("torque_x_Nm", "torque_y_Nm", "torque_z_Nm")
    h = act.cols("wheel_momentum_x_Nms", "wheel_momentum_y_Nms", "wheel_momentum_z_Nms")
    dt = 1.0 / sc.rates.control_hz
    assert np.abs(g).max() > 0
    np.testing.assert_allclose(np.diff(h, axis=0), -g[:-1] * dt, rtol=1e-9, atol=1e-15)
    # truth: unit quaternion; Euler angles of C_BL = C_BI C_LI^T from the navigation frame
    tr = ch[S.TRUTH.topic]
    q = tr.cols("q_BI_x", "q_BI_y", "q_BI_z", "q_BI_w")
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    nav = ch[S.NAVIGATION.topic]
    i = np.searchsorted(nav.t_ns, tr.t_ns)
    r = nav.values[i, :3]
    v = nav.values[i, 3:]
    z = -r / np.linalg.norm(r, axis=1, keepdims=True)
    y = -np.cross(r, v)
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    x = np.cross(y, z)
    C_LI = np.stack([x, y, z], axis=1)
    C_BL = rot.quat_to_dcm(q) @ np.swapaxes(C_LI, -1, -2)
    np.testing.assert_allclose(
        rot.dcm_to_euler321(C_BL), tr.cols("roll_rad", "pitch_rad", "yaw_rad"), atol=1e-9
    )
    # the body rate column is the rate the gyro integrates: increment / period is its mean
    # over the last 0.1 s (the rate moves by ~2 % of its peak in that time during the transient)
    gy = ch[S.GYRO.topic]
    rate = gy.values / (1.0 / sc.rates.gyro_hz)
    k = np.searchsorted(gy.t_ns, tr.t_ns[1:])
    w = tr.cols(*(f"omega_BI_B_{a}_rad_s" for a in "xyz"))[1:]
    assert np.abs(rate[k] - w).max() < 0.05 * np.abs(w).max()
    # on-board = truth under the ideal estimator: its quaternion block is the truth's
    ob = ch[S.ONBOARD.topic]
    j = np.searchsorted(ob.t_ns, tr.t_ns)
    np.testing.assert_allclose(ob.cols("q_BI_x", "q_BI_y", "q_BI_z", "q_BI_w")[j], q, atol=1e-12)
    np.testing.assert_allclose(
        ob.cols("roll_rad", "pitch_rad", "yaw_rad")[j],
        tr.cols("roll_rad", "pitch_rad", "yaw_rad"),
        atol=1e-12,
    )
