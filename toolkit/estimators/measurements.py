"""Measurement models of the attitude filters (docs/model.md, sec. 4.3).

Each model turns one attitude sample into an :class:`Observation` of the attitude
error, against the estimate carried to the sample time:

Euler angles (horizon and sun sensors, eq. 62; residual eqs. 22-25)
    Roll, pitch, yaw (3-2-1) of B relative to LVLH, NaN where an axis has no sample.
    ``C_att,I = C_BL(meas) C_LI(nav)``, ``E = C_att,I C_hat^T ~ I - [r x]``,
    ``r = 1/2 vex(E^T - E) ~ nu - eps``: each measured body axis observes its component.
    A missing roll or pitch takes the estimate's own Euler angle, so it contributes (to
    first order) nothing, and is not corrected.
Nadir tilt (yaw missing, roll and pitch present: eclipse, eq. 63)
    The horizon angles measure the nadir direction in body axes,
    ``n_B = C_BL e_3 = (-s_theta, s_phi c_theta, c_phi c_theta)``, whatever the yaw;
    with ``n_meas = (I - [r x]) n_hat`` the observable part of the residual is exactly
    ``r_perp = n_meas x n_hat`` (perpendicular to ``n_hat``). It needs no Euler
    decomposition of the estimate, so it holds at any attitude, also near pitch +-90 deg
    where the estimate's roll/yaw split is arbitrary.
Inertial quaternion (star tracker, eq. 64)
    ``q_BI`` measured relative to ECI: ``E = C(q_meas) C_hat^T``, the same residual with
    all three body axes observed. No navigation is needed and no small-angle shortcut is
    taken on the attitude itself: only the error between measurement and estimate is small.

The noise of every model is white per body axis, ``C_att = (I - [nu x]) C_true`` with
``nu ~ N(0, diag(sigma_n^2))``.

A sample is a quaternion sample when its quaternion is finite, else an Euler sample.
Adding a model means: its residual here (:func:`observe`), its initial attitude
(:func:`initial_attitude`) and its axis count (:func:`observed_axes`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from toolkit._jit import njit
from toolkit.estimators.state import I_T_STATE, Common, KState
from toolkit.rotations import (
    dcm9_to_euler321,
    euler321_to_dcm9,
    incremental_dcm9,
    load9,
    load33,
    mul9,
    mul9_nt,
    quat_to_dcm9,
    residual9,
)

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

#: every measured body axis observes its own component of the residual
KIND_AXES = 0
#: yaw missing: the two components of the attitude error perpendicular to the nadir
KIND_NADIR = 1


class Observation(NamedTuple):
    """What one sample observes, filled by :func:`observe` (named scratch, reused).

    r       (3,) residual r (rad, body axes), eq. 25 (KIND_NADIR: r_perp, eq. 63)
    nadir   (3,) estimated nadir direction n_hat in body axes (Euler samples)
    axis    (3,) 1 where that body axis was measured, else 0
    kind    (1,) KIND_AXES or KIND_NADIR
    """

    r: F64
    nadir: F64
    axis: I64
    kind: I64


@njit(cache=True)
def new_observation() -> Observation:
    return Observation(np.zeros(3), np.zeros(3), np.zeros(3, np.int64), np.zeros(1, np.int64))


@njit(cache=True, inline="always")
def is_quaternion(quat: F64, m: int) -> bool:
    return math.isfinite(quat[m, 3])


@njit(cache=True, inline="always")
def observed_axes(eul: F64, quat: F64, m: int) -> int:
    """How many body axes sample ``m`` measures (0 when it carries nothing)."""
    if is_quaternion(quat, m):
        return 3
    return (
        (0 if math.isnan(eul[m, 0]) else 1)
        + (0 if math.isnan(eul[m, 1]) else 1)
        + (0 if math.isnan(eul[m, 2]) else 1)
    )


@njit(cache=True, inline="always")
def quat_sample_dcm9(quat: F64, m: int) -> tuple:
    """C_BI of quaternion sample ``m`` (normalised: a logged quaternion need not be unit)."""
    x, y, z, w = quat[m, 0], quat[m, 1], quat[m, 2], quat[m, 3]
    nq = math.sqrt(x * x + y * y + z * z + w * w)
    return quat_to_dcm9(x / nq, y / nq, z / nq, w / nq)


@njit(cache=True)
def initial_attitude(eul: F64, quat: F64, cli: F64, m: int) -> tuple:
    """C_att,I of sample ``m`` for initialisation (missing Euler axes: 0 relative to LVLH)."""
    if is_quaternion(quat, m):
        return quat_sample_dcm9(quat, m)
    e0 = eul[m, 0]
    e1 = eul[m, 1]
    e2 = eul[m, 2]
    s = euler321_to_dcm9(
        0.0 if math.isnan(e0) else e0, 0.0 if math.isnan(e1) else e1, 0.0 if math.isnan(e2) else e2
    )
    return mul9(s, load33(cli[m]))  # C_att,I = C_BL(meas) C_LI(nav)


@njit(cache=True)
def observe(
    st: KState, cp: Common, tm: int, eul: F64, quat: F64, cli: F64, m: int, obs: Observation
) -> None:
    """Fill ``obs`` for sample ``m`` at ``tm`` against the estimate carried to ``tm``.

    The estimate is extrapolated from the last gyro time with the smoothed rate (exact
    when sensor and gyro clocks coincide, as in the toolkit's recordings).
    """
    f = (tm - st.i[I_T_STATE]) * 1e-9 / cp.t_gyro_s
    s = incremental_dcm9(st.ema[0] * f, st.ema[1] * f, st.ema[2] * f)
    c_hat = mul9(s, load9(st.C, 0))  # C_hat at tm
    if is_quaternion(quat, m):
        r0, r1, r2 = residual9(mul9_nt(quat_sample_dcm9(quat, m), c_hat))
        obs.r[0] = r0
        obs.r[1] = r1
        obs.r[2] = r2
        for i in range(3):
            obs.axis[i] = 1
            obs.nadir[i] = np.nan
        obs.kind[0] = KIND_AXES
        return
    e0 = eul[m, 0]
    e1 = eul[m, 1]
    e2 = eul[m, 2]
    u = load33(cli[m])
    for i in range(3):
        # estimated nadir (L z axis) in body axes: C_hat_BI (C_LI^T e_3)
        obs.nadir[i] = c_hat[3 * i] * u[6] + c_hat[3 * i + 1] * u[7] + c_hat[3 * i + 2] * u[8]
    obs.axis[0] = 0 if math.isnan(e0) else 1
    obs.axis[1] = 0 if math.isnan(e1) else 1
    obs.axis[2] = 0 if math.isnan(e2) else 1
    if math.isnan(e2) and not (math.isnan(e0) or math.isnan(e1)):
        ct = math.cos(e1)
        m0 = -math.sin(e1)
        m1 = math.sin(e0) * ct
        m2 = math.cos(e0) * ct
        nh = obs.nadir
        obs.r[0] = m1 * nh[2] - m2 * nh[1]
        obs.r[1] = m2 * nh[0] - m0 * nh[2]
        obs.r[2] = m0 * nh[1] - m1 * nh[0]
        obs.kind[0] = KIND_NADIR
        return
    if math.isnan(e0) or math.isnan(e1) or math.isnan(e2):
        x0, x1, x2 = dcm9_to_euler321(mul9_nt(c_hat, u))  # the estimate's own C_BL angles
        if math.isnan(e0):
            e0 = x0
        if math.isnan(e1):
            e1 = x1
        if math.isnan(e2):
            e2 = x2
    c_att = mul9(euler321_to_dcm9(e0, e1, e2), u)  # C_att,I
    r0, r1, r2 = residual9(mul9_nt(c_att, c_hat))  # E = C_att,I C_hat_I,n
    obs.r[0] = r0
    obs.r[1] = r1
    obs.r[2] = r2
    obs.kind[0] = KIND_AXES
