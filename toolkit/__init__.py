"""toolkit: telemetry replay and estimator analysis for spacecraft attitude determination.

Conventions contract (every module obeys it)
--------------------------------------------
Frames
    ``I``  ECI: x to the vernal equinox, z to the north pole.
    ``L``  LVLH (orbit frame): z to nadir (-r_hat), y opposite the orbit normal
           (-h_hat, h = r x v), x = y x z (along velocity on a circular orbit).
    ``B``  body.

Names
    A vector ``v`` expressed in frame ``a`` is ``v_a``.
    ``C_ab`` is the direction-cosine matrix that maps components in ``b`` to
    components in ``a``: ``v_B = C_BI @ v_I``; chains cancel inner letters,
    ``C_BI = C_BL @ C_LI``.
    ``omega_BI_B`` is the rate of ``B`` relative to ``I`` in ``B`` components.

Quaternions
    Scalar-last ``[x, y, z, w]`` everywhere (scipy and Rerun use it).
    ``q_BI`` is the quaternion of ``C_BI`` (passive: it maps I components to B
    components), i.e. ``scipy.spatial.transform.Rotation.from_quat(q_BI)`` is
    the active rotation taking I axes onto B axes, and
    ``Rotation.from_quat(q_BI).as_matrix().T == C_BI``.

Euler angles
    Roll phi, pitch theta, yaw psi of B relative to L in the 3-2-1 sequence
    (``C_BL = R1(phi) R2(theta) R3(psi)``), used for reporting and for the
    attitude sensors; truth is propagated with quaternions.

Units
    SI inside the math (m, s, rad, rad/s, N m, kg m^2). Non-SI values carry
    their unit in the name (``sigma_roll_deg``, ``t_update_s``,
    ``log_time_ns``) and are converted through the constants below, never
    through inline literals.

Time
    ``log_time_ns`` / ``t_ns``: int64 nanoseconds since the scenario epoch.
"""

from __future__ import annotations

import math

__version__ = "0.1.0"

#: one degree in radians
DEG: float = math.pi / 180.0
#: one arc-second in radians
ARCSEC: float = DEG / 3600.0
#: one micro-radian
MICRORAD: float = 1e-6
#: one milli-radian
MILLIRAD: float = 1e-3
#: one part per million
PPM: float = 1e-6
#: one hour in seconds
HOUR: float = 3600.0
#: nanoseconds per second
NS_PER_S: int = 1_000_000_000

#: the attitude axes, in the order of every per-axis array: roll, pitch, yaw of B
#: relative to L (for gyro quantities the same positions are the body x, y, z axes)
AXES: tuple[str, str, str] = ("roll", "pitch", "yaw")

__all__ = [
    "ARCSEC",
    "AXES",
    "DEG",
    "HOUR",
    "MICRORAD",
    "MILLIRAD",
    "NS_PER_S",
    "PPM",
    "__version__",
]
