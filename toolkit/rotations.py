"""Rotations under the conventions of :mod:`toolkit`: the one home of the geometry.

Two forms of the same definitions live here:

* vectorized functions for Python callers, broadcasting over leading dimensions: a
  vector has shape ``(..., 3)``, a DCM ``(..., 3, 3)``, a quaternion ``(..., 4)``
  scalar-last ``[x, y, z, w]``;
* compiled scalar kernels (``*9`` names, a 3x3 matrix as a row-major 9-tuple) for the
  simulator's and the estimators' loops, at the end of the file.

DCMs are passive (``v_B = C_BI @ v_I``); ``q_BI`` is the quaternion of ``C_BI``.
Equation numbers refer to ``docs/model.md``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from toolkit._jit import njit

Array = NDArray[np.float64]


def skew(v: ArrayLike) -> Array:
    """Cross-product matrix ``[v x]`` so that ``skew(a) @ b == cross(a, b)``; (..., 3) -> (..., 3, 3)."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    out[..., 0, 1], out[..., 0, 2] = -z, y
    out[..., 1, 0], out[..., 1, 2] = z, -x
    out[..., 2, 0], out[..., 2, 1] = -y, x
    return out


def vex(m: ArrayLike) -> Array:
    """Inverse of :func:`skew` for the antisymmetric part: (..., 3, 3) -> (..., 3)."""
    m = np.asarray(m, dtype=float)
    return 0.5 * np.stack(
        [m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]],
        axis=-1,
    )


def r1(angle_rad: ArrayLike) -> Array:
    """Passive elementary rotation about axis 1 (x) by ``angle_rad``."""
    a = np.asarray(angle_rad, dtype=float)
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(a.shape + (3, 3))
    out[..., 0, 0] = 1.0
    out[..., 1, 1], out[..., 1, 2] = c, s
    out[..., 2, 1], out[..., 2, 2] = -s, c
    return out


def r2(angle_rad: ArrayLike) -> Array:
    """Passive elementary rotation about axis 2 (y) by ``angle_rad``."""
    a = np.asarray(angle_rad, dtype=float)
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(a.shape + (3, 3))
    out[..., 1, 1] = 1.0
    out[..., 0, 0], out[..., 0, 2] = c, -s
    out[..., 2, 0], out[..., 2, 2] = s, c
    return out


def r3(angle_rad: ArrayLike) -> Array:
    """Passive elementary rotation about axis 3 (z) by ``angle_rad``."""
    a = np.asarray(angle_rad, dtype=float)
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(a.shape + (3, 3))
    out[..., 2, 2] = 1.0
    out[..., 0, 0], out[..., 0, 1] = c, s
    out[..., 1, 0], out[..., 1, 1] = -s, c
    return out


def euler321_to_dcm(euler_rad: ArrayLike) -> Array:
    """``C_BL = R1(roll) R2(pitch) R3(yaw)`` from ``[roll, pitch, yaw]`` (rad), shape (..., 3)."""
    e = np.asarray(euler_rad, dtype=float)
    return r1(e[..., 0]) @ r2(e[..., 1]) @ r3(e[..., 2])


def dcm_to_euler321(c: ArrayLike) -> Array:
    """Roll, pitch, yaw (rad) of a 3-2-1 DCM ``C_BL``; pitch in [-pi/2, pi/2]."""
    c = np.asarray(c, dtype=float)
    roll = np.arctan2(c[..., 1, 2], c[..., 2, 2])
    pitch = -np.arcsin(np.clip(c[..., 0, 2], -1.0, 1.0))
    yaw = np.arctan2(c[..., 0, 1], c[..., 0, 0])
    return np.stack([roll, pitch, yaw], axis=-1)


def quat_to_dcm(q: ArrayLike) -> Array:
    """Passive DCM of a scalar-last quaternion: ``C = (w^2 - |v|^2) I + 2 v v^T - 2 w [v x]``."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    v, w = q[..., :3], q[..., 3]
    eye = np.broadcast_to(np.eye(3), q.shape[:-1] + (3, 3))
    return (
        (w**2 - np.sum(v * v, axis=-1))[..., None, None] * eye
        + 2.0 * v[..., :, None] * v[..., None, :]
        - 2.0 * w[..., None, None] * skew(v)
    )


def dcm_to_quat(c: ArrayLike) -> Array:
    """Scalar-last quaternion of a passive DCM (Shepperd's method), sign chosen with w >= 0."""
    c = np.asarray(c, dtype=float)
    shape = c.shape[:-2]
    c = c.reshape(-1, 3, 3)
    tr = np.trace(c, axis1=1, axis2=2)
    # the largest of (w, x, y, z)^2 * 4 keeps the division well conditioned
    cand = np.stack(
        [1 + 2 * c[:, 0, 0] - tr, 1 + 2 * c[:, 1, 1] - tr, 1 + 2 * c[:, 2, 2] - tr, 1 + tr], axis=1
    )
    k = np.argmax(cand, axis=1)
    q = np.empty((c.shape[0], 4))
    # passive DCM: off-diagonal differences carry the opposite sign of the active matrix
    d_x = c[:, 1, 2] - c[:, 2, 1]
    d_y = c[:, 2, 0] - c[:, 0, 2]
    d_z = c[:, 0, 1] - c[:, 1, 0]
    s_xy = c[:, 0, 1] + c[:, 1, 0]
    s_xz = c[:, 0, 2] + c[:, 2, 0]
    s_yz = c[:, 1, 2] + c[:, 2, 1]
    for idx in range(4):
        m = k == idx
        if not np.any(m):
            continue
        r = np.sqrt(cand[m, idx])
        if idx == 3:
            q[m] = np.stack([d_x[m] / r, d_y[m] / r, d_z[m] / r, r], axis=1)
        elif idx == 0:
            q[m] = np.stack([r, s_xy[m] / r, s_xz[m] / r, d_x[m] / r], axis=1)
        elif idx == 1:
            q[m] = np.stack([s_xy[m] / r, r, s_yz[m] / r, d_y[m] / r], axis=1)
        else:
            q[m] = np.stack([s_xz[m] / r, s_yz[m] / r, r, d_z[m] / r], axis=1)
    q *= 0.5
    q *= np.where(q[:, 3:4] < 0, -1.0, 1.0)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q.reshape(shape + (4,))


def quat_multiply(p: ArrayLike, q: ArrayLike) -> Array:
    """Hamilton product ``p (x) q`` of scalar-last quaternions (scipy's ``Rotation(p) * Rotation(q)``)."""
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    pv, pw = p[..., :3], p[..., 3:4]
    qv, qw = q[..., :3], q[..., 3:4]
    v = pw * qv + qw * pv + np.cross(pv, qv)
    w = pw * qw - np.sum(pv * qv, axis=-1, keepdims=True)
    return np.concatenate([v, w], axis=-1)


def quat_conjugate(q: ArrayLike) -> Array:
    """Conjugate (inverse for a unit quaternion): ``q_IB`` from ``q_BI``."""
    q = np.array(q, dtype=float)
    q[..., :3] *= -1.0
    return q


def quat_chain(q_ab: ArrayLike, q_bc: ArrayLike) -> Array:
    """Quaternion of ``C_ac = C_ab @ C_bc`` (passive chain; inner letters cancel)."""
    # passive DCMs compose in the reverse order of the active (Hamilton) product
    return quat_multiply(q_bc, q_ab)


def incremental_dcm(theta_rad: ArrayLike) -> Array:
    """Second-order incremental DCM of eq. 8: ``I - [t x] + (t t^T - |t|^2 I) / 2``.

    ``theta_rad`` (..., 3) is the body rotation over one step; the result maps
    components at the start of the step to components at its end.
    """
    t = np.asarray(theta_rad, dtype=float)
    eye = np.broadcast_to(np.eye(3), t.shape[:-1] + (3, 3))
    return (
        eye
        - skew(t)
        + 0.5 * (t[..., :, None] * t[..., None, :] - np.sum(t * t, axis=-1)[..., None, None] * eye)
    )


def rotation_vector_to_dcm(phi_rad: ArrayLike) -> Array:
    """Exact passive DCM ``exp(-[phi x])`` of a rotation vector (rad)."""
    phi = np.asarray(phi_rad, dtype=float)
    ang = np.linalg.norm(phi, axis=-1)
    eye = np.broadcast_to(np.eye(3), phi.shape[:-1] + (3, 3))
    small = ang < 1e-8
    safe = np.where(small, 1.0, ang)
    a = np.where(small, 1.0 - ang**2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - ang**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    k = skew(phi)
    return eye - a[..., None, None] * k + b[..., None, None] * (k @ k)


def dcm_to_rotation_vector(c: ArrayLike) -> Array:
    """Rotation vector ``phi`` with ``C = exp(-[phi x])`` (inverse of :func:`rotation_vector_to_dcm`)."""
    q = dcm_to_quat(c)
    v, w = q[..., :3], q[..., 3]
    s = np.linalg.norm(v, axis=-1)
    ang = 2.0 * np.arctan2(s, w)
    scale = np.where(s < 1e-12, 2.0, ang / np.where(s < 1e-12, 1.0, s))
    return scale[..., None] * v


def attitude_error_B(c_est_BI: ArrayLike, c_true_BI: ArrayLike) -> Array:
    """Body-frame attitude error angle vector (rad) with ``C_est = exp(-[e x]) C_true``.

    For the Earth-pointing case (body close to LVLH) its components are the
    roll, pitch and yaw errors to first order.
    """
    c_est = np.asarray(c_est_BI, dtype=float)
    c_true = np.asarray(c_true_BI, dtype=float)
    return dcm_to_rotation_vector(c_est @ np.swapaxes(c_true, -1, -2))


def orthonormalize(c: ArrayLike) -> Array:
    """Nearest orthonormal matrix (SVD), for DCMs that accumulated rounding."""
    u, _, vt = np.linalg.svd(np.asarray(c, dtype=float))
    return u @ vt


def lvlh_dcm(r_I: ArrayLike, v_I: ArrayLike) -> Array:
    """``C_LI`` from ECI position and velocity: z = -r_hat, y = -h_hat, x = y x z."""
    r = np.asarray(r_I, dtype=float)
    v = np.asarray(v_I, dtype=float)
    z = -r / np.linalg.norm(r, axis=-1, keepdims=True)
    h = np.cross(r, v)
    y = -h / np.linalg.norm(h, axis=-1, keepdims=True)
    x = np.cross(y, z)
    # rows of C_LI are the L axes in I components
    return np.stack([x, y, z], axis=-2)


def mrp_to_quat(p: ArrayLike) -> Array:
    """Scalar-last quaternion of modified Rodrigues parameters ``p = e tan(theta/4)``; (..., 3) -> (..., 4).

    ``q = [2 p, 1 - |p|^2] / (1 + |p|^2)``, so the MRP of ``C_BI`` (Basilisk's ``sigma_BN``,
    Schaub & Junkins sec. 3.7) gives ``q_BI``; both the set and its shadow ``-p/|p|^2`` map to
    the same rotation.
    """
    p = np.asarray(p, dtype=float)
    s = np.sum(p * p, axis=-1, keepdims=True)
    return np.concatenate([2.0 * p, 1.0 - s], axis=-1) / (1.0 + s)


def quat_to_mrp(q: ArrayLike) -> Array:
    """MRPs ``v / (1 + w)`` of a scalar-last quaternion, the short set (``|p| <= 1``); (..., 4) -> (..., 3)."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    # q and -q are one rotation: w >= 0 picks the set with |p| <= 1 (no division by ~0)
    q = np.where(q[..., 3:4] < 0.0, -q, q)
    return q[..., :3] / (1.0 + q[..., 3:4])


# --- compiled scalar kernels -------------------------------------------------------------------
#
# The simulator's and the estimators' compiled loops use these. A 3x3 matrix is a row-major
# 9-tuple ("dcm9", ``c[3 * i + j] = C[i, j]``): numba keeps tuples in registers, where an array
# argument would cost a reference-count round trip per call (more than the arithmetic). The
# vectorized functions above are the same definitions for Python callers; tests hold both
# against each other and against scipy.spatial.transform.


@njit(cache=True, inline="always")
def euler321_to_dcm9(phi: float, theta: float, psi: float) -> tuple:
    """``C_BL = R1(phi) R2(theta) R3(psi)`` (3-2-1, passive) as a dcm9."""
    cf = math.cos(phi)
    sf = math.sin(phi)
    ct = math.cos(theta)
    st = math.sin(theta)
    cp = math.cos(psi)
    sp = math.sin(psi)
    return (
        ct * cp,
        ct * sp,
        -st,
        -cf * sp + sf * st * cp,
        cf * cp + sf * st * sp,
        sf * ct,
        sf * sp + cf * st * cp,
        -sf * cp + cf * st * sp,
        cf * ct,
    )


@njit(cache=True, inline="always")
def dcm9_to_euler321(c: tuple) -> tuple[float, float, float]:
    """Roll, pitch, yaw (rad) of a 3-2-1 dcm9 ``C_BL``; pitch in [-pi/2, pi/2]."""
    s = c[2]
    if s > 1.0:
        s = 1.0
    elif s < -1.0:
        s = -1.0
    return math.atan2(c[5], c[8]), -math.asin(s), math.atan2(c[1], c[0])


@njit(cache=True, inline="always")
def quat_to_dcm9(x: float, y: float, z: float, w: float) -> tuple:
    """Passive dcm9 of a unit scalar-last quaternion: ``(w^2 - |v|^2) I + 2 v v^T - 2 w [v x]``."""
    d = w * w - x * x - y * y - z * z
    return (
        d + 2.0 * x * x,
        2.0 * (x * y + w * z),
        2.0 * (x * z - w * y),
        2.0 * (x * y - w * z),
        d + 2.0 * y * y,
        2.0 * (y * z + w * x),
        2.0 * (x * z + w * y),
        2.0 * (y * z - w * x),
        d + 2.0 * z * z,
    )


@njit(cache=True, inline="always")
def dcm9_to_quat(c: tuple) -> tuple[float, float, float, float]:
    """Scalar-last unit quaternion (w >= 0) of a passive dcm9, Shepperd's method with the
    branch choice of :func:`dcm_to_quat` (the largest of 4x^2, 4y^2, 4z^2, 4w^2)."""
    tr = c[0] + c[4] + c[8]
    k0 = 1.0 + 2.0 * c[0] - tr
    k1 = 1.0 + 2.0 * c[4] - tr
    k2 = 1.0 + 2.0 * c[8] - tr
    k3 = 1.0 + tr
    idx = 0
    best = k0
    if k1 > best:
        idx = 1
        best = k1
    if k2 > best:
        idx = 2
        best = k2
    if k3 > best:
        idx = 3
        best = k3
    r = math.sqrt(best)
    ri = 1.0 / r
    if idx == 3:
        x, y, z, w = (c[5] - c[7]) * ri, (c[6] - c[2]) * ri, (c[1] - c[3]) * ri, r
    elif idx == 0:
        x, y, z, w = r, (c[1] + c[3]) * ri, (c[2] + c[6]) * ri, (c[5] - c[7]) * ri
    elif idx == 1:
        x, y, z, w = (c[1] + c[3]) * ri, r, (c[5] + c[7]) * ri, (c[6] - c[2]) * ri
    else:
        x, y, z, w = (c[2] + c[6]) * ri, (c[5] + c[7]) * ri, r, (c[1] - c[3]) * ri
    # 0.5 * sign(w), then renormalise (one division)
    f = (-0.5 if w < 0 else 0.5) / math.sqrt(0.25 * (x * x + y * y + z * z + w * w))
    return x * f, y * f, z * f, w * f


@njit(cache=True, inline="always")
def incremental_dcm9(t0: float, t1: float, t2: float) -> tuple:
    """Second-order incremental DCM of eq. 8 (docs/model.md), ``I - [t x] + (t t^T - |t|^2 I) / 2``.

    ``t`` (rad, body) is the rotation over one gyro step; the result maps components at
    the start of the step to components at its end.
    """
    tt = t0 * t0 + t1 * t1 + t2 * t2
    return (
        1.0 + 0.5 * (t0 * t0 - tt),
        t2 + 0.5 * t0 * t1,
        -t1 + 0.5 * t0 * t2,
        -t2 + 0.5 * t1 * t0,
        1.0 + 0.5 * (t1 * t1 - tt),
        t0 + 0.5 * t1 * t2,
        t1 + 0.5 * t2 * t0,
        -t0 + 0.5 * t2 * t1,
        1.0 + 0.5 * (t2 * t2 - tt),
    )


@njit(cache=True, inline="always")
def rotvec_to_dcm9(t0: float, t1: float, t2: float) -> tuple:
    """Exact ``exp(-[t x])`` (Rodrigues) of a rotation vector (rad) as a dcm9."""
    a2 = t0 * t0 + t1 * t1 + t2 * t2
    if a2 < 1e-12:
        return incremental_dcm9(t0, t1, t2)  # second order is exact to rounding here
    a = math.sqrt(a2)
    s = math.sin(a) / a
    c = (1.0 - math.cos(a)) / a2
    return (
        1.0 - c * (t1 * t1 + t2 * t2),
        s * t2 + c * t0 * t1,
        -s * t1 + c * t0 * t2,
        -s * t2 + c * t1 * t0,
        1.0 - c * (t0 * t0 + t2 * t2),
        s * t0 + c * t1 * t2,
        s * t1 + c * t2 * t0,
        -s * t0 + c * t2 * t1,
        1.0 - c * (t0 * t0 + t1 * t1),
    )


@njit(cache=True, inline="always")
def small_rotation9(d0: float, d1: float, d2: float, c: tuple) -> tuple:
    """``(I - [d x]) c`` for a small rotation ``d`` (rad): a correction (eq. 27) or sensor noise (eq. 20)."""
    return (
        c[0] + d2 * c[3] - d1 * c[6],
        c[1] + d2 * c[4] - d1 * c[7],
        c[2] + d2 * c[5] - d1 * c[8],
        -d2 * c[0] + c[3] + d0 * c[6],
        -d2 * c[1] + c[4] + d0 * c[7],
        -d2 * c[2] + c[5] + d0 * c[8],
        d1 * c[0] - d0 * c[3] + c[6],
        d1 * c[1] - d0 * c[4] + c[7],
        d1 * c[2] - d0 * c[5] + c[8],
    )


@njit(cache=True, inline="always")
def orthonormalize9(c: tuple) -> tuple:
    """One Newton step ``C + (I - C C^T) C / 2`` toward orthonormality (quadratically convergent)."""
    e00 = 1.0 - (c[0] * c[0] + c[1] * c[1] + c[2] * c[2])
    e11 = 1.0 - (c[3] * c[3] + c[4] * c[4] + c[5] * c[5])
    e22 = 1.0 - (c[6] * c[6] + c[7] * c[7] + c[8] * c[8])
    e01 = -(c[0] * c[3] + c[1] * c[4] + c[2] * c[5])
    e02 = -(c[0] * c[6] + c[1] * c[7] + c[2] * c[8])
    e12 = -(c[3] * c[6] + c[4] * c[7] + c[5] * c[8])
    return (
        c[0] + 0.5 * (e00 * c[0] + e01 * c[3] + e02 * c[6]),
        c[1] + 0.5 * (e00 * c[1] + e01 * c[4] + e02 * c[7]),
        c[2] + 0.5 * (e00 * c[2] + e01 * c[5] + e02 * c[8]),
        c[3] + 0.5 * (e01 * c[0] + e11 * c[3] + e12 * c[6]),
        c[4] + 0.5 * (e01 * c[1] + e11 * c[4] + e12 * c[7]),
        c[5] + 0.5 * (e01 * c[2] + e11 * c[5] + e12 * c[8]),
        c[6] + 0.5 * (e02 * c[0] + e12 * c[3] + e22 * c[6]),
        c[7] + 0.5 * (e02 * c[1] + e12 * c[4] + e22 * c[7]),
        c[8] + 0.5 * (e02 * c[2] + e12 * c[5] + e22 * c[8]),
    )


@njit(cache=True, inline="always")
def mul9(a: tuple, b: tuple) -> tuple:
    """``a @ b`` of two dcm9."""
    return (
        a[0] * b[0] + a[1] * b[3] + a[2] * b[6],
        a[0] * b[1] + a[1] * b[4] + a[2] * b[7],
        a[0] * b[2] + a[1] * b[5] + a[2] * b[8],
        a[3] * b[0] + a[4] * b[3] + a[5] * b[6],
        a[3] * b[1] + a[4] * b[4] + a[5] * b[7],
        a[3] * b[2] + a[4] * b[5] + a[5] * b[8],
        a[6] * b[0] + a[7] * b[3] + a[8] * b[6],
        a[6] * b[1] + a[7] * b[4] + a[8] * b[7],
        a[6] * b[2] + a[7] * b[5] + a[8] * b[8],
    )


@njit(cache=True, inline="always")
def mul9_nt(a: tuple, b: tuple) -> tuple:
    """``a @ b.T`` of two dcm9 (e.g. ``C_BL = C_BI C_LI^T``)."""
    return (
        a[0] * b[0] + a[1] * b[1] + a[2] * b[2],
        a[0] * b[3] + a[1] * b[4] + a[2] * b[5],
        a[0] * b[6] + a[1] * b[7] + a[2] * b[8],
        a[3] * b[0] + a[4] * b[1] + a[5] * b[2],
        a[3] * b[3] + a[4] * b[4] + a[5] * b[5],
        a[3] * b[6] + a[4] * b[7] + a[5] * b[8],
        a[6] * b[0] + a[7] * b[1] + a[8] * b[2],
        a[6] * b[3] + a[7] * b[4] + a[8] * b[5],
        a[6] * b[6] + a[7] * b[7] + a[8] * b[8],
    )


@njit(cache=True, inline="always")
def mul9_tn(a: tuple, b: tuple) -> tuple:
    """``a.T @ b`` of two dcm9."""
    return (
        a[0] * b[0] + a[3] * b[3] + a[6] * b[6],
        a[0] * b[1] + a[3] * b[4] + a[6] * b[7],
        a[0] * b[2] + a[3] * b[5] + a[6] * b[8],
        a[1] * b[0] + a[4] * b[3] + a[7] * b[6],
        a[1] * b[1] + a[4] * b[4] + a[7] * b[7],
        a[1] * b[2] + a[4] * b[5] + a[7] * b[8],
        a[2] * b[0] + a[5] * b[3] + a[8] * b[6],
        a[2] * b[1] + a[5] * b[4] + a[8] * b[7],
        a[2] * b[2] + a[5] * b[5] + a[8] * b[8],
    )


@njit(cache=True, inline="always")
def mul9_vec(c: tuple, x0: float, x1: float, x2: float) -> tuple[float, float, float]:
    """``c @ x`` for a dcm9 and a 3-vector."""
    return (
        c[0] * x0 + c[1] * x1 + c[2] * x2,
        c[3] * x0 + c[4] * x1 + c[5] * x2,
        c[6] * x0 + c[7] * x1 + c[8] * x2,
    )


@njit(cache=True, inline="always")
def residual9(e: tuple) -> tuple[float, float, float]:
    """``r = 1/2 vex(E^T - E)`` of ``E ~ I - [r x]`` (eq. 25; E of eq. 22): the small angle ``E`` rotates by."""
    return 0.5 * (e[5] - e[7]), 0.5 * (e[6] - e[2]), 0.5 * (e[1] - e[3])


@njit(cache=True, inline="always")
def load9(a: np.ndarray, off: int) -> tuple:
    """``a[off:off + 9]`` (a flat row-major 3x3) as a dcm9, without making a view."""
    return (
        a[off], a[off + 1], a[off + 2], a[off + 3], a[off + 4],
        a[off + 5], a[off + 6], a[off + 7], a[off + 8],
    )  # fmt: skip


@njit(cache=True, inline="always")
def store9(a: np.ndarray, off: int, c: tuple) -> None:
    """``a[off:off + 9] = c`` for a dcm9."""
    for i in range(9):
        a[off + i] = c[i]


@njit(cache=True, inline="always")
def load33(m: np.ndarray) -> tuple:
    """A (3, 3) array as a dcm9."""
    return (
        m[0, 0], m[0, 1], m[0, 2], m[1, 0], m[1, 1], m[1, 2], m[2, 0], m[2, 1], m[2, 2],
    )  # fmt: skip


@njit(cache=True, inline="always")
def store33(m: np.ndarray, c: tuple) -> None:
    """``m[:, :] = c`` for a (3, 3) array and a dcm9."""
    for i in range(3):
        for j in range(3):
            m[i, j] = c[3 * i + j]
