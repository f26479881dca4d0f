"""Rigid spacecraft with three orthogonal reaction wheels (docs/model.md eqs. 33-34, 102-104).

    J w_dot = -w x (J w + h_w) + g_con + g_dist,    h_w_dot = -g_con
    dq_BI/dt = 1/2 [[-[w x], w], [-w^T, 0]] q_BI    (passive, scalar-last)

integrated with classical RK4 at ``[rates].dynamics_hz`` and the quaternion
renormalized after every step. ``g_dist`` is the gravity-gradient torque
``3 mu / |r|^5 r_B x (J r_B)`` when ``[spacecraft].gravity_gradient`` (off in
the paper's runs). The state also carries the integral of ``omega_BI_B`` that
the gyro model reads (:mod:`toolkit.sim.kernels`, state layout).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from toolkit.rotations import quat_to_dcm
from toolkit.sim import kernels as K

F64 = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class Trajectory:
    """States at ``t = m h``, m = 0..n: q_BI (n+1, 4), omega_BI_B (n+1, 3) rad/s,
    h_wheels_B (n+1, 3) N m s, theta_B (n+1, 3) rad (integral of omega since t = 0)."""

    t_s: F64
    q_BI: F64
    omega_BI_B: F64
    h_wheels_B: F64
    theta_B: F64


def propagate(
    q_BI: ArrayLike,
    omega_BI_B: ArrayLike,
    inertia_kg_m2: ArrayLike,
    *,
    h_s: float,
    n_steps: int,
    h_wheels_B: ArrayLike = (0.0, 0.0, 0.0),
    torque_B_Nm: ArrayLike = (0.0, 0.0, 0.0),
    gravity_gradient_orbit: NDArray[np.float64] | None = None,
) -> Trajectory:
    """RK4-propagate the rigid body with wheels under a constant control torque.

    ``gravity_gradient_orbit``: the orbit parameter vector of
    :func:`toolkit.sim.orbit.orbit_params` to add the gravity-gradient torque
    (``None``: no disturbance).
    """
    x0 = np.zeros(K.NX)
    q = np.asarray(q_BI, dtype=float)
    x0[0:4] = q / np.linalg.norm(q)
    x0[4:7] = omega_BI_B
    x0[7:10] = h_wheels_B
    J = np.ascontiguousarray(np.asarray(inertia_kg_m2, dtype=float))
    gg = gravity_gradient_orbit is not None
    orb = (
        np.zeros(K.ORB_SIZE)
        if gravity_gradient_orbit is None
        else np.asarray(gravity_gradient_orbit, dtype=float)
    )
    out = np.empty((n_steps + 1, K.NX))
    K.propagate(x0, np.asarray(torque_B_Nm, dtype=float), J, float(h_s), int(n_steps), gg, orb, out)
    return Trajectory(
        t_s=np.arange(n_steps + 1) * h_s,
        q_BI=out[:, 0:4],
        omega_BI_B=out[:, 4:7],
        h_wheels_B=out[:, 7:10],
        theta_B=out[:, 10:13],
    )


def total_momentum_I(
    q_BI: ArrayLike, omega_BI_B: ArrayLike, h_wheels_B: ArrayLike, inertia_kg_m2: ArrayLike
) -> F64:
    """Total angular momentum in ECI, ``C_IB (J w + h_w)`` (N m s), shape (..., 3)."""
    J = np.asarray(inertia_kg_m2, dtype=float)
    h_B = np.asarray(omega_BI_B, dtype=float) @ J.T + np.asarray(h_wheels_B, dtype=float)
    C_BI = quat_to_dcm(q_BI)
    return np.einsum("...ji,...j->...i", C_BI, h_B)


def gravity_gradient_torque(
    q_BI: ArrayLike, r_I: ArrayLike, inertia_kg_m2: ArrayLike, mu_m3_s2: float
) -> F64:
    """Gravity-gradient torque (3,) N m in body axes at attitude ``q_BI`` and ECI position ``r_I``."""
    q = np.asarray(q_BI, dtype=float)
    out = np.empty(3)
    K.gravity_gradient_torque(
        q / np.linalg.norm(q),
        np.asarray(r_I, dtype=float),
        np.asarray(inertia_kg_m2, dtype=float),
        float(mu_m3_s2),
        out,
    )
    return out
