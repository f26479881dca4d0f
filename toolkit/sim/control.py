"""PID attitude controller (docs/model.md eqs. 38-40, 111-113), zero-order hold at ``[rates].control_hz``.

    g_con = J (a_p e + a_i int(e) dt + a_d w_err)
    e     = theta_com - theta_hat           3-2-1 Euler angles of B rel. L (wrapped to [-pi, pi))
    w_err = w_com - w_hat,   w_com = C_BL_hat (0, -n, 0)

Choice of ``w_com``: the commanded rate is the LVLH rate ``omega_LI`` expressed
in body axes through the ESTIMATED attitude, so ``w_err = -omega_BL_hat`` (rate
of B relative to LVLH, with omega_BL = omega_BI - C_BL omega_LI); at the
command (zero Euler angles) it is the paper's (0, -n, 0). The integral is a
rectangle sum ``sum_{i <= j} e_i T_ctrl`` including the current tick. The command is
constant (``[control].command_euler_deg``) or follows a slew schedule
(``[control].slews_deg``: rows of time and roll, pitch, yaw, repeated every
``slew_repeat_s`` when that is > 0), which makes gyro scale factors and misalignments
observable (the ``calibration`` scenario). Gains
from :attr:`toolkit.config.Control.gains`; optional per-axis saturation
``[control].max_torque_Nm`` (0 = none) with conditional-integration
anti-windup (a saturated axis's integral is frozen while it saturates). The compiled law is
:func:`toolkit.sim.kernels.pid_torque`; :class:`PID` wraps it for tests and
other callers.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from toolkit import DEG
from toolkit.config import Scenario
from toolkit.sim import kernels as K

F64 = NDArray[np.float64]


def command_schedule(s: Scenario) -> tuple[F64, F64]:
    """The slew schedule as arrays: times (K,) s and commanded roll, pitch, yaw (K, 3) rad."""
    rows = np.asarray(s.control.slews_deg, dtype=float).reshape(-1, 4)
    return np.ascontiguousarray(rows[:, 0]), np.ascontiguousarray(rows[:, 1:] * DEG)


def control_params(s: Scenario, pf: F64 | None = None) -> F64:
    """Fill the controller entries of the kernels' float parameter vector (``kernels.PF_*``)."""
    pf = np.zeros(K.PF_SIZE) if pf is None else pf
    pf[K.PF_J : K.PF_J + 9] = np.asarray(s.spacecraft.inertia_kg_m2, dtype=float).ravel()
    pf[K.PF_GAINS : K.PF_GAINS + 3] = s.control.gains
    pf[K.PF_CMD : K.PF_CMD + 3] = np.asarray(s.control.command_euler_deg) * DEG
    pf[K.PF_CMD_REPEAT] = s.control.slew_repeat_s
    pf[K.PF_MAXTQ] = s.control.max_torque_Nm
    pf[K.PF_TCTRL] = 1.0 / s.rates.control_hz
    pf[K.PF_ORBIT + K.ORB_N] = s.orbit.mean_motion_rad_s
    return pf


class PID:
    """The controller with its integral state: ``PID(s).torque(euler_hat, omega_hat)`` per tick."""

    def __init__(self, scenario: Scenario) -> None:
        self._pf = control_params(scenario)
        self._cmd = np.ascontiguousarray(self._pf[K.PF_CMD : K.PF_CMD + 3])
        self.integral_rad_s = np.zeros(3)

    def torque(self, euler_BL_hat_rad: ArrayLike, omega_BI_B_hat_rad_s: ArrayLike) -> F64:
        """Control torque (3,) N m, body axes, held until the next tick."""
        out = np.empty(3)
        K.pid_torque(
            np.asarray(euler_BL_hat_rad, dtype=float),
            np.asarray(omega_BI_B_hat_rad_s, dtype=float),
            self._cmd,
            self.integral_rad_s,
            self._pf,
            out,
        )
        return out
