"""Circular Keplerian orbit: ECI position/velocity, LVLH frame, optional J2 nodal drift.

docs/model.md eqs. 37, 105-107 (Table IV values: sec. 9.1): ``C_OI = R3(u) R1(i) R3(W)``, ``u = w_per + u_0 + n t``, node
fixed unless ``[orbit].j2_nodal_drift`` (then ``W = W_0 + W_dot t`` with
``W_dot = -1.5 n J2 (R/a)^2 cos i``). LVLH from position and velocity with
:func:`toolkit.rotations.lvlh_dcm`. The compiled scalar twin used inside the
dynamics (gravity gradient) is :func:`toolkit.sim.kernels.orbit_rv`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from toolkit import DEG
from toolkit.config import Orbit
from toolkit.rotations import lvlh_dcm
from toolkit.sim import kernels as K

F64 = NDArray[np.float64]


def nodal_drift_rate(orbit: Orbit) -> float:
    """RAAN rate (rad/s): ``-1.5 n J2 (R/a)^2 cos i`` when J2 drift is on, else 0."""
    if not orbit.j2_nodal_drift:
        return 0.0
    ratio = orbit.earth_radius_m / orbit.semi_major_axis_m
    return (
        -1.5 * orbit.mean_motion_rad_s * orbit.j2 * ratio**2 * math.cos(orbit.inclination_deg * DEG)
    )


def orbit_params(orbit: Orbit) -> F64:
    """The orbit as the kernels' parameter vector (7,) (see ``kernels.ORB_*``)."""
    p = np.zeros(K.ORB_SIZE)
    p[K.ORB_A] = orbit.semi_major_axis_m
    p[K.ORB_N] = orbit.mean_motion_rad_s
    p[K.ORB_INC] = orbit.inclination_deg * DEG
    p[K.ORB_RAAN0] = orbit.raan_deg * DEG
    p[K.ORB_RAAN_RATE] = nodal_drift_rate(orbit)
    # circular orbit: the argument of latitude starts at perigee argument + initial offset
    p[K.ORB_U0] = (orbit.arg_perigee_deg + orbit.arg_latitude_initial_deg) * DEG
    p[K.ORB_MU] = orbit.mu_m3_s2
    return p


def position_velocity(orbit: Orbit, t_s: ArrayLike) -> tuple[F64, F64]:
    """ECI position (m) and velocity (m/s) at times ``t_s`` (N,) -> (N, 3), (N, 3).

    ``r = a (cos u p + sin u q)`` with the node vector ``p = (cos W, sin W, 0)``
    and ``q = (-cos i sin W, cos i cos W, sin i)``; ``v = a n (-sin u p + cos u q)``.

    With J2 drift, ``v`` is the circular velocity in the CURRENT plane: the
    ``W_dot z x r`` part of ``dr/dt`` (1e-4 of |v|) is left out on purpose, so
    ``r x v`` is the mean orbit normal and LVLH (formed from r, v as the
    navigation channel does) follows the precessing plane without a
    twice-per-orbit 0.007 deg wobble.
    """
    p = orbit_params(orbit)
    t = np.atleast_1d(np.asarray(t_s, dtype=float))
    raan_rate = p[K.ORB_RAAN_RATE]
    raan = p[K.ORB_RAAN0] + raan_rate * t
    u = p[K.ORB_U0] + p[K.ORB_N] * t
    inc = p[K.ORB_INC]
    cw, sw = np.cos(raan), np.sin(raan)
    node = np.stack([cw, sw, np.zeros_like(t)], axis=-1)
    perp = np.stack(
        [-math.cos(inc) * sw, math.cos(inc) * cw, np.full_like(t, math.sin(inc))], axis=-1
    )
    cu, su = np.cos(u)[:, None], np.sin(u)[:, None]
    a = p[K.ORB_A]
    r = a * (cu * node + su * perp)
    v = a * p[K.ORB_N] * (-su * node + cu * perp)
    return r, v


@dataclass(frozen=True, slots=True)
class OrbitState:
    """Orbit at N times: ``r_I`` (N,3) m, ``v_I`` (N,3) m/s, ``C_LI`` (N,3,3)."""

    r_I: F64
    v_I: F64
    C_LI: F64


def orbit_state(orbit: Orbit, t_s: ArrayLike) -> OrbitState:
    """Position, velocity and the LVLH frame ``C_LI`` at times ``t_s`` (N,)."""
    r, v = position_velocity(orbit, t_s)
    return OrbitState(r_I=r, v_I=v, C_LI=lvlh_dcm(r, v))


def orbit_normal(orbit: Orbit, t_s: ArrayLike) -> F64:
    """Unit orbit normal ``h_hat = r x v / |r x v|`` in ECI, (N, 3)."""
    r, v = position_velocity(orbit, t_s)
    h = np.cross(r, v)
    return h / np.linalg.norm(h, axis=-1, keepdims=True)
