"""Rotation utilities under the conventions of :mod:`toolkit`.

All functions broadcast over leading dimensions: a vector argument has shape
``(..., 3)``, a DCM ``(..., 3, 3)``, a quaternion ``(..., 4)`` scalar-last
``[x, y, z, w]``. DCMs are passive (``v_B = C_BI @ v_I``); ``q_BI`` is the
quaternion of ``C_BI``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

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
