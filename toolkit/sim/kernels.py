"""Compiled scalar kernels of the closed-loop simulator (numba ``@njit(cache=True)``).

Why one file: numba's on-disk cache of a function is invalidated only when the
file that defines it changes, not when a compiled callee in another file does.
The closed-loop kernel calls the orbit, dynamics, sensor and control kernels,
so all of them live here; the concept modules (:mod:`toolkit.sim.orbit`,
:mod:`~toolkit.sim.dynamics`, :mod:`~toolkit.sim.sensors`,
:mod:`~toolkit.sim.control`) wrap them with documented, vectorized,
scenario-aware functions. Every kernel is a plain scalar loop; its
``.py_func`` is the pure-Python reference the tests compare with.

Conventions (:mod:`toolkit`): passive DCMs, ``q_BI`` scalar-last with
``C_BI = (w^2 - |v|^2) I + 2 v v^T - 2 w [v x]``, SI units.

State vector ``x`` (13,) of the dynamics::

    x[0:4]   q_BI            scalar-last, unit
    x[4:7]   omega_BI_B      rad/s
    x[7:10]  h_wheels_B      N m s (reaction-wheel momentum, body axes)
    x[10:13] theta_B         rad, integral of omega_BI_B since the last gyro sample
                             (the true angle increment of eq. 2, before A_misalign)
"""

from __future__ import annotations

import math

import numpy as np

from toolkit._jit import njit
from toolkit.rotations import (
    dcm9_to_euler321,
    euler321_to_dcm9,
    load33,
    mul9_nt,
    mul9_vec,
    quat_to_dcm9,
    small_rotation9,
)

NX = 13  # length of the dynamics state vector

# --- float parameter vector `pf` of the loop kernel (indices) --------------------------------
PF_J = 0  # 9: inertia, row-major (kg m^2)
PF_JINV = 9  # 9: inverse inertia
PF_A = 18  # 9: gyro input-axis matrix A_misalign (eq. 3)
PF_GAINS = 27  # 3: a_p, a_i, a_d (eq. 111)
PF_CMD = 30  # 3: commanded roll, pitch, yaw (rad)
PF_MAXTQ = 33  # 1: torque limit per axis (N m); 0 = none
PF_H = 34  # 1: dynamics step (s)
PF_TCTRL = 35  # 1: control period (s)
PF_ORBIT = 36  # 7: orbit parameters, see ORB_* below
PF_CMD_REPEAT = 43  # 1: period of the slew schedule (s); 0 = the schedule is not repeated
PF_SIZE = 44

# orbit parameter vector (7,): circular orbit, RAAN drifting linearly (J2)
ORB_A = 0  # semi-major axis (m)
ORB_N = 1  # mean motion (rad/s)
ORB_INC = 2  # inclination (rad)
ORB_RAAN0 = 3  # RAAN at t = 0 (rad)
ORB_RAAN_RATE = 4  # RAAN rate (rad/s), 0 without J2
ORB_U0 = 5  # argument of latitude at t = 0 (rad)
ORB_MU = 6  # gravitational parameter (m^3/s^2)
ORB_SIZE = 7

# --- int parameter vector `pi` of the loop kernel ---------------------------------------------
PI_RG = 0  # dynamics steps per gyro period
PI_RA = 1  # dynamics steps per attitude-sensor period
PI_RT = 2  # dynamics steps per truth period
PI_RC = 3  # dynamics steps per control period
PI_NCTRL = 4  # number of control periods simulated (ticks 0..n_ctrl)
PI_GG = 5  # 1: gravity-gradient torque on
PI_SIZE = 6

# column layout of the ONBOARD channel (schema order): q_BI, roll/pitch/yaw, bias, omega
OB_Q = 0
OB_EULER = 4
OB_BIAS = 7
OB_OMEGA = 10
OB_SIZE = 13

# column layout of the TRUTH channel (schema order)
TR_Q = 0
TR_OMEGA = 4
TR_BIAS = 7
TR_EULER = 10
TR_H = 13
TR_ECL = 16
TR_SIZE = 17


# ============================================================================================
# orbit
# ============================================================================================


@njit(cache=True)
def orbit_position(t_s: float, orb: np.ndarray) -> tuple[float, float, float]:
    """ECI position (m) at ``t_s`` as a tuple (no allocation: used inside RK4 stages)."""
    raan = orb[ORB_RAAN0] + orb[ORB_RAAN_RATE] * t_s
    u = orb[ORB_U0] + orb[ORB_N] * t_s
    cw, sw = math.cos(raan), math.sin(raan)
    ci, si = math.cos(orb[ORB_INC]), math.sin(orb[ORB_INC])
    cu, su = math.cos(u), math.sin(u)
    a = orb[ORB_A]
    return (a * (cu * cw - su * ci * sw), a * (cu * sw + su * ci * cw), a * su * si)


@njit(cache=True)
def orbit_rv(t_s: float, orb: np.ndarray, r_I: np.ndarray, v_I: np.ndarray) -> None:
    """ECI position (m) and velocity (m/s) at ``t_s`` of a circular orbit, written in place.

    ``r = a (cos u p + sin u q)`` with the node vector ``p = (cos W, sin W, 0)`` and
    ``q = (-cos i sin W, cos i cos W, sin i)`` (so ``r = a C_OI^T e1`` with
    ``C_OI = R3(u) R1(i) R3(W)``, docs/model.md eqs. 37, 105); ``u = u0 + n t``,
    ``W = W0 + W_dot t``. ``v = a n (-sin u p + cos u q)``: the circular velocity in
    the current (precessing) plane, without the ``W_dot z x r`` term of ``dr/dt``
    (see :mod:`toolkit.sim.orbit`).
    """
    a = orb[ORB_A]
    n = orb[ORB_N]
    inc = orb[ORB_INC]
    raan = orb[ORB_RAAN0] + orb[ORB_RAAN_RATE] * t_s
    u = orb[ORB_U0] + n * t_s
    cw, sw = math.cos(raan), math.sin(raan)
    ci, si = math.cos(inc), math.sin(inc)
    cu, su = math.cos(u), math.sin(u)
    px, py = cw, sw
    qx, qy, qz = -ci * sw, ci * cw, si
    r_I[0] = a * (cu * px + su * qx)
    r_I[1] = a * (cu * py + su * qy)
    r_I[2] = a * (su * qz)
    an = a * n
    v_I[0] = an * (-su * px + cu * qx)
    v_I[1] = an * (-su * py + cu * qy)
    v_I[2] = an * (cu * qz)


# ============================================================================================
# attitude math: the compiled kernels of toolkit.rotations (the one home of the geometry)
# ============================================================================================


@njit(cache=True)
def wrap_pi(a: float) -> float:
    """Angle wrapped to [-pi, pi) (rad)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


# ============================================================================================
# rigid body with three reaction wheels (eqs. 33-34, 102-104; quaternions for eqs. 35-36)
# ============================================================================================


@njit(cache=True)
def gg_torque_scalar(
    qx: float,
    qy: float,
    qz: float,
    qw: float,
    r0: float,
    r1: float,
    r2: float,
    J: np.ndarray,
    mu: float,
) -> tuple[float, float, float]:
    """Gravity-gradient torque (N m, body) ``3 mu / |r|^5 r_B x (J r_B)`` as a tuple.

    ``q_BI`` need not be unit (normalized here); ``r_B = C_BI r_I`` with the dcm9
    kernels of :mod:`toolkit.rotations` (no allocation: runs in every RK4 stage).
    """
    nq = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    rb0, rb1, rb2 = mul9_vec(quat_to_dcm9(qx / nq, qy / nq, qz / nq, qw / nq), r0, r1, r2)
    jr0 = J[0, 0] * rb0 + J[0, 1] * rb1 + J[0, 2] * rb2
    jr1 = J[1, 0] * rb0 + J[1, 1] * rb1 + J[1, 2] * rb2
    jr2 = J[2, 0] * rb0 + J[2, 1] * rb1 + J[2, 2] * rb2
    rn2 = rb0 * rb0 + rb1 * rb1 + rb2 * rb2
    k = 3.0 * mu / (rn2 * rn2 * math.sqrt(rn2))
    return (k * (rb1 * jr2 - rb2 * jr1), k * (rb2 * jr0 - rb0 * jr2), k * (rb0 * jr1 - rb1 * jr0))


@njit(cache=True)
def gravity_gradient_torque(
    q: np.ndarray, r_I: np.ndarray, J: np.ndarray, mu: float, out: np.ndarray
) -> None:
    """Gravity-gradient torque (N m, body) at ``q_BI`` and ECI position ``r_I``, in place."""
    t = gg_torque_scalar(q[0], q[1], q[2], q[3], r_I[0], r_I[1], r_I[2], J, mu)
    out[0], out[1], out[2] = t[0], t[1], t[2]


@njit(cache=True, inline="always")
def state_derivative(
    x: np.ndarray,
    g0: float,
    g1: float,
    g2: float,
    c0: float,
    c1: float,
    c2: float,
    J: np.ndarray,
    Jinv: np.ndarray,
    dx: np.ndarray,
) -> None:
    """Time derivative of the state ``x`` (13,), in place.

    ``J w_dot = -w x (J w + h_w) + g_total`` with ``g_total = (g0, g1, g2) =
    g_con + g_dist``, ``h_w_dot = -g_con`` with ``g_con = (c0, c1, c2)`` (the
    wheels absorb the control torque), quaternion kinematics
    ``dq/dt = 1/2 [[-[w x], w], [-w^T, 0]] q`` (the passive, scalar-last form
    that gives ``dC_BI/dt = -[w x] C_BI``), and ``theta_dot = omega_BI_B`` (the
    gyro's true angle, eq. 2). Scalars in, no views: this runs 400 times per
    simulated second.
    """
    qx, qy, qz, qw = x[0], x[1], x[2], x[3]
    w0, w1, w2 = x[4], x[5], x[6]
    dx[0] = 0.5 * (qw * w0 - (w1 * qz - w2 * qy))
    dx[1] = 0.5 * (qw * w1 - (w2 * qx - w0 * qz))
    dx[2] = 0.5 * (qw * w2 - (w0 * qy - w1 * qx))
    dx[3] = -0.5 * (w0 * qx + w1 * qy + w2 * qz)
    H0 = J[0, 0] * w0 + J[0, 1] * w1 + J[0, 2] * w2 + x[7]
    H1 = J[1, 0] * w0 + J[1, 1] * w1 + J[1, 2] * w2 + x[8]
    H2 = J[2, 0] * w0 + J[2, 1] * w1 + J[2, 2] * w2 + x[9]
    m0 = -(w1 * H2 - w2 * H1) + g0
    m1 = -(w2 * H0 - w0 * H2) + g1
    m2 = -(w0 * H1 - w1 * H0) + g2
    dx[4] = Jinv[0, 0] * m0 + Jinv[0, 1] * m1 + Jinv[0, 2] * m2
    dx[5] = Jinv[1, 0] * m0 + Jinv[1, 1] * m1 + Jinv[1, 2] * m2
    dx[6] = Jinv[2, 0] * m0 + Jinv[2, 1] * m1 + Jinv[2, 2] * m2
    dx[7] = -c0
    dx[8] = -c1
    dx[9] = -c2
    dx[10] = w0
    dx[11] = w1
    dx[12] = w2


@njit(cache=True, inline="always")
def _deriv_gg(
    x: np.ndarray,
    t_s: float,
    g_con: np.ndarray,
    J: np.ndarray,
    Jinv: np.ndarray,
    orb: np.ndarray,
    dx: np.ndarray,
) -> None:
    """:func:`state_derivative` with the gravity-gradient torque at time ``t_s`` added."""
    r = orbit_position(t_s, orb)
    tg = gg_torque_scalar(x[0], x[1], x[2], x[3], r[0], r[1], r[2], J, orb[ORB_MU])
    c0, c1, c2 = g_con[0], g_con[1], g_con[2]
    state_derivative(x, c0 + tg[0], c1 + tg[1], c2 + tg[2], c0, c1, c2, J, Jinv, dx)


@njit(cache=True)
def rk4_step(
    x: np.ndarray,
    t_s: float,
    h: float,
    g_con: np.ndarray,
    J: np.ndarray,
    Jinv: np.ndarray,
    k1: np.ndarray,
    k2: np.ndarray,
    k3: np.ndarray,
    k4: np.ndarray,
    xt: np.ndarray,
) -> None:
    """One classical RK4 step of length ``h`` (s), control torque held, no disturbance.

    ``k1..k4, xt`` (NX,) scratch owned by the caller (this runs 100 times per
    simulated second; allocating or slicing here costs more than the arithmetic).
    Renormalizes q: RK4 does not preserve |q| = 1 (the drift is O(h^5) per step).
    A separate compiled twin (:func:`rk4_step_gg`) carries the gravity gradient:
    a runtime switch inside the stages made this step 3.5x slower even when off.
    """
    c0, c1, c2 = g_con[0], g_con[1], g_con[2]
    state_derivative(x, c0, c1, c2, c0, c1, c2, J, Jinv, k1)
    for i in range(NX):
        xt[i] = x[i] + 0.5 * h * k1[i]
    state_derivative(xt, c0, c1, c2, c0, c1, c2, J, Jinv, k2)
    for i in range(NX):
        xt[i] = x[i] + 0.5 * h * k2[i]
    state_derivative(xt, c0, c1, c2, c0, c1, c2, J, Jinv, k3)
    for i in range(NX):
        xt[i] = x[i] + h * k3[i]
    state_derivative(xt, c0, c1, c2, c0, c1, c2, J, Jinv, k4)
    for i in range(NX):
        x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    nq = math.sqrt(x[0] ** 2 + x[1] ** 2 + x[2] ** 2 + x[3] ** 2)
    for i in range(4):
        x[i] /= nq


@njit(cache=True)
def rk4_step_gg(
    x: np.ndarray,
    t_s: float,
    h: float,
    g_con: np.ndarray,
    J: np.ndarray,
    Jinv: np.ndarray,
    orb: np.ndarray,
    k1: np.ndarray,
    k2: np.ndarray,
    k3: np.ndarray,
    k4: np.ndarray,
    xt: np.ndarray,
) -> None:
    """:func:`rk4_step` with the gravity-gradient torque (orbit ``orb``) in every stage."""
    _deriv_gg(x, t_s, g_con, J, Jinv, orb, k1)
    for i in range(NX):
        xt[i] = x[i] + 0.5 * h * k1[i]
    _deriv_gg(xt, t_s + 0.5 * h, g_con, J, Jinv, orb, k2)
    for i in range(NX):
        xt[i] = x[i] + 0.5 * h * k2[i]
    _deriv_gg(xt, t_s + 0.5 * h, g_con, J, Jinv, orb, k3)
    for i in range(NX):
        xt[i] = x[i] + h * k3[i]
    _deriv_gg(xt, t_s + h, g_con, J, Jinv, orb, k4)
    for i in range(NX):
        x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    nq = math.sqrt(x[0] ** 2 + x[1] ** 2 + x[2] ** 2 + x[3] ** 2)
    for i in range(4):
        x[i] /= nq


@njit(cache=True)
def propagate(
    x0: np.ndarray,
    g_con: np.ndarray,
    J: np.ndarray,
    h: float,
    n_steps: int,
    gg: bool,
    orb: np.ndarray,
    out: np.ndarray,
) -> None:
    """``n_steps`` RK4 steps from ``x0`` under a constant torque; ``out`` (n_steps+1, 13)."""
    Jinv = np.linalg.inv(J)
    x = x0.copy()
    k1, k2, k3, k4, xt = np.empty(NX), np.empty(NX), np.empty(NX), np.empty(NX), np.empty(NX)
    out[0] = x
    for m in range(n_steps):
        if gg:
            rk4_step_gg(x, m * h, h, g_con, J, Jinv, orb, k1, k2, k3, k4, xt)
        else:
            rk4_step(x, m * h, h, g_con, J, Jinv, k1, k2, k3, k4, xt)
        out[m + 1] = x


# ============================================================================================
# sensors
# ============================================================================================


@njit(cache=True)
def attitude_sensor(C_BL: np.ndarray, nu: np.ndarray, out: np.ndarray) -> None:
    """Euler angles (rad) of ``C_att = (I - [nu x]) C_BL`` (docs/model.md, eq. 20), in place."""
    e0, e1, e2 = dcm9_to_euler321(small_rotation9(nu[0], nu[1], nu[2], load33(C_BL)))
    out[0] = e0
    out[1] = e1
    out[2] = e2


@njit(cache=True)
def attitude_sensor_array(C_BL: np.ndarray, nu: np.ndarray, out: np.ndarray) -> None:
    """Vectorized :func:`attitude_sensor`: C_BL (N,3,3), nu (N,3) -> out (N,3)."""
    for k in range(C_BL.shape[0]):
        attitude_sensor(C_BL[k], nu[k], out[k])


# ============================================================================================
# control (eqs. 38-40, 112-113)
# ============================================================================================


@njit(cache=True)
def pid_torque(
    euler_hat: np.ndarray,
    omega_hat: np.ndarray,
    cmd: np.ndarray,
    integ: np.ndarray,
    pf: np.ndarray,
    out: np.ndarray,
) -> None:
    """PID torque ``g = J (a_p e + a_i int(e) + a_d w_err)`` (N m, body), in place.

    ``e = wrap(theta_com - theta_hat)`` (3-2-1 Euler angles of B rel. L, ``cmd`` = theta_com);
    ``w_err = w_com - w_hat`` with ``w_com = C_BL_hat (0, -n, 0)``: the LVLH
    rate in body axes, so ``w_err = -omega_BL_hat`` and the derivative term
    damps the rate relative to LVLH (docs/model.md eqs. 35, 112: omega_BL = omega_BI - C_BL omega_LI).
    ``integ`` (3,) accumulates ``e * T_ctrl`` including the current sample
    (rectangle rule at the controller rate). Saturation per axis when
    ``pf[PF_MAXTQ] > 0``, with conditional integration: the integral of an axis
    whose torque saturates is frozen for that tick (anti-windup).
    """
    a_p = pf[PF_GAINS]
    a_i = pf[PF_GAINS + 1]
    a_d = pf[PF_GAINS + 2]
    n = pf[PF_ORBIT + ORB_N]
    t_ctrl = pf[PF_TCTRL]
    C = euler321_to_dcm9(euler_hat[0], euler_hat[1], euler_hat[2])
    u = np.empty(3)
    e = np.empty(3)
    for i in range(3):
        e[i] = wrap_pi(cmd[i] - euler_hat[i])
        w_com = -n * C[3 * i + 1]
        u[i] = a_p * e[i] + a_i * (integ[i] + e[i] * t_ctrl) + a_d * (w_com - omega_hat[i])
    lim = pf[PF_MAXTQ]
    for i in range(3):
        g = pf[PF_J + 3 * i] * u[0] + pf[PF_J + 3 * i + 1] * u[1] + pf[PF_J + 3 * i + 2] * u[2]
        saturated = False
        if lim > 0.0:
            if g > lim:
                g = lim
                saturated = True
            elif g < -lim:
                g = -lim
                saturated = True
        if not saturated:
            # conditional integration (anti-windup): a saturated axis does not accumulate
            integ[i] += e[i] * t_ctrl
        out[i] = g


# ============================================================================================
# closed loop
# ============================================================================================


@njit(cache=True)
def _truth_row(x: np.ndarray, C_LI: np.ndarray, J: np.ndarray, row: np.ndarray) -> None:
    """Fill q, omega, Euler B rel. L and total momentum in ECI of a TRUTH row."""
    C_BI = quat_to_dcm9(x[0], x[1], x[2], x[3])
    e = dcm9_to_euler321(mul9_nt(C_BI, load33(C_LI)))  # C_BL = C_BI C_LI^T
    for i in range(4):
        row[TR_Q + i] = x[i]
    for i in range(3):
        row[TR_OMEGA + i] = x[4 + i]
        row[TR_EULER + i] = e[i]
    hb = np.empty(3)
    for i in range(3):
        hb[i] = J[i, 0] * x[4] + J[i, 1] * x[5] + J[i, 2] * x[6] + x[7 + i]
    for i in range(3):
        # H_I = C_IB H_B = C_BI^T H_B
        row[TR_H + i] = C_BI[i] * hb[0] + C_BI[3 + i] * hb[1] + C_BI[6 + i] * hb[2]


@njit(cache=True)
def _ctrl_truth_row(x: np.ndarray, C_LI: np.ndarray, bias: np.ndarray, row: np.ndarray) -> None:
    """The truth in the ONBOARD layout (what the ideal estimator returns)."""
    e = dcm9_to_euler321(mul9_nt(quat_to_dcm9(x[0], x[1], x[2], x[3]), load33(C_LI)))
    for i in range(4):
        row[OB_Q + i] = x[i]
    for i in range(3):
        row[OB_EULER + i] = e[i]
        row[OB_BIAS + i] = bias[i]
        row[OB_OMEGA + i] = x[4 + i]


@njit(cache=True)
def _att_sample(
    k: int,
    x: np.ndarray,
    C_LI_att: np.ndarray,
    att_nu: np.ndarray,
    att_sun: np.ndarray,
    att_meas: np.ndarray,
) -> None:
    C_BL = mul9_nt(quat_to_dcm9(x[0], x[1], x[2], x[3]), load33(C_LI_att[k]))
    nu = att_nu[k]
    e0, e1, e2 = dcm9_to_euler321(small_rotation9(nu[0], nu[1], nu[2], C_BL))
    att_meas[k, 0] = e0
    att_meas[k, 1] = e1
    att_meas[k, 2] = e2
    if not att_sun[k]:
        att_meas[k, 2] = np.nan  # no sun: the sun sensor gives no yaw


@njit(cache=True)
def initial_samples(
    x: np.ndarray,
    pf: np.ndarray,
    C_LI_att: np.ndarray,
    att_nu: np.ndarray,
    att_sun: np.ndarray,
    att_meas: np.ndarray,
    C_LI_truth: np.ndarray,
    truth_out: np.ndarray,
    C_LI_ctrl: np.ndarray,
    bias_ctrl: np.ndarray,
    ctrl_truth: np.ndarray,
) -> None:
    """Samples at t = 0: attitude measurement 0, truth row 0, tick-0 truth."""
    J = pf[PF_J : PF_J + 9].copy().reshape(3, 3)
    _att_sample(0, x, C_LI_att, att_nu, att_sun, att_meas)
    _truth_row(x, C_LI_truth[0], J, truth_out[0])
    _ctrl_truth_row(x, C_LI_ctrl[0], bias_ctrl[0], ctrl_truth[0])


@njit(cache=True)
def command_at(
    t_s: float, pf: np.ndarray, cmd_t: np.ndarray, cmd_e: np.ndarray, out: np.ndarray
) -> None:
    """The commanded Euler angles (rad) at ``t_s``: the slew schedule's last entry at or before
    ``t_s`` (modulo its period when repeated), the constant command before the first entry."""
    for i in range(3):
        out[i] = pf[PF_CMD + i]
    n = cmd_t.shape[0]
    if n == 0:
        return
    rep = pf[PF_CMD_REPEAT]
    tt = t_s % rep if rep > 0.0 else t_s
    k = -1
    for i in range(n):
        if cmd_t[i] <= tt:
            k = i
    if k >= 0:
        for i in range(3):
            out[i] = cmd_e[k, i]


@njit(cache=True)
def run_ticks(
    j0: int,
    j1: int,
    ideal: bool,
    x: np.ndarray,
    integ: np.ndarray,
    pf: np.ndarray,
    pi: np.ndarray,
    gyro_err: np.ndarray,
    gyro_meas: np.ndarray,
    gyro_true: np.ndarray,
    att_nu: np.ndarray,
    att_sun: np.ndarray,
    C_LI_att: np.ndarray,
    att_meas: np.ndarray,
    C_LI_truth: np.ndarray,
    truth_out: np.ndarray,
    C_LI_ctrl: np.ndarray,
    bias_ctrl: np.ndarray,
    ctrl_truth: np.ndarray,
    onboard: np.ndarray,
    act: np.ndarray,
    cmd_t: np.ndarray,
    cmd_e: np.ndarray,
) -> None:
    """Control ticks ``j0 <= j < j1``: torque from ``onboard[j]``, then dynamics to ``t_{j+1}``.

    The command at tick j is the slew schedule's (``cmd_t`` (K,) s, ``cmd_e`` (K, 3) rad;
    :func:`command_at`), or the constant command when the schedule is empty.

    With ``ideal`` the estimate is the truth at the tick (``ctrl_truth[j]``),
    copied into ``onboard[j]``; otherwise the caller wrote ``onboard[j]``.
    For each tick: PID torque (written to ``act[j]`` with the wheel momentum
    at ``t_j``), then, if ``j < n_ctrl``, the ``r_c`` RK4 steps over
    ``[t_j, t_{j+1})`` with the torque held (zero-order hold), recording on the
    way every gyro increment, attitude measurement and truth row whose time
    falls in ``(t_j, t_{j+1}]``, and the truth at ``t_{j+1}`` in ``ctrl_truth``.

    Gyro output (eq. 1): ``phi_k = A theta_k + gyro_err[k]`` where ``theta_k``
    is the RK4-integrated body angle over the period and ``gyro_err`` holds the
    pre-drawn bias, random-walk and readout terms (:mod:`toolkit.sim.sensors`).
    """
    rg = pi[PI_RG]
    ra = pi[PI_RA]
    rt = pi[PI_RT]
    rc = pi[PI_RC]
    n_ctrl = pi[PI_NCTRL]
    gg = pi[PI_GG] != 0
    h = pf[PF_H]
    J = pf[PF_J : PF_J + 9].copy().reshape(3, 3)
    Jinv = pf[PF_JINV : PF_JINV + 9].copy().reshape(3, 3)
    A = pf[PF_A : PF_A + 9].copy().reshape(3, 3)
    orb = pf[PF_ORBIT : PF_ORBIT + ORB_SIZE].copy()
    tq = np.empty(3)
    cmd = np.empty(3)
    t_ctrl = pf[PF_TCTRL]
    k1, k2, k3, k4, xt = np.empty(NX), np.empty(NX), np.empty(NX), np.empty(NX), np.empty(NX)
    for j in range(j0, j1):
        if ideal:
            for c in range(OB_SIZE):
                onboard[j, c] = ctrl_truth[j, c]
        command_at(j * t_ctrl, pf, cmd_t, cmd_e, cmd)
        pid_torque(
            onboard[j, OB_EULER : OB_EULER + 3],
            onboard[j, OB_OMEGA : OB_OMEGA + 3],
            cmd,
            integ,
            pf,
            tq,
        )
        for i in range(3):
            act[j, i] = tq[i]
            act[j, 3 + i] = x[7 + i]
        if j >= n_ctrl:
            continue
        m0 = j * rc
        for s in range(rc):
            m = m0 + s
            if gg:
                rk4_step_gg(x, m * h, h, tq, J, Jinv, orb, k1, k2, k3, k4, xt)
            else:
                rk4_step(x, m * h, h, tq, J, Jinv, k1, k2, k3, k4, xt)
            m1 = m + 1
            if m1 % rg == 0:
                k = m1 // rg - 1
                for i in range(3):
                    gyro_true[k, i] = x[10 + i]
                for i in range(3):
                    gyro_meas[k, i] = (
                        A[i, 0] * x[10] + A[i, 1] * x[11] + A[i, 2] * x[12] + gyro_err[k, i]
                    )
                x[10] = 0.0
                x[11] = 0.0
                x[12] = 0.0
            if m1 % ra == 0:
                _att_sample(m1 // ra, x, C_LI_att, att_nu, att_sun, att_meas)
            if m1 % rt == 0:
                _truth_row(x, C_LI_truth[m1 // rt], J, truth_out[m1 // rt])
        _ctrl_truth_row(x, C_LI_ctrl[j + 1], bias_ctrl[j + 1], ctrl_truth[j + 1])
