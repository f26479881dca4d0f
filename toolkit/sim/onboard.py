"""The on-board estimator protocol that closes the simulated loop.

At each control tick ``t_j = j T_ctrl`` (j >= 0) the loop calls
``estimator.step(...)`` with every gyro increment and attitude measurement
whose time lies in ``(t_{j-1}, t_j]`` (for j = 0: the t = 0 measurement and no
gyro) and holds the torque computed from the returned estimate over
``[t_j, t_{j+1})``. The simulator never imports :mod:`toolkit.estimators`; the
steady-state filter reaches the loop through an adapter that satisfies this
protocol (``simulate(..., onboard=adapter)``).

Truth hook: if the estimator has a ``set_truth(estimate: OnboardEstimate)``
method, the loop calls it with the true state at ``t_j`` just before ``step``
(used by :class:`IdealEstimator`; a filter must not define it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


@dataclass(frozen=True, slots=True)
class OnboardEstimate:
    """What the controller uses at a tick.

    q_BI             (4,) attitude estimate, scalar-last
    euler_BL_rad     (3,) roll, pitch, yaw of B rel. L (3-2-1), rad
    bias_B_rad_s     (3,) gyro-bias estimate, rad/s
    omega_BI_B_rad_s (3,) body-rate estimate fed to the controller (rad/s)
    """

    q_BI: F64
    euler_BL_rad: F64
    bias_B_rad_s: F64
    omega_BI_B_rad_s: F64


@runtime_checkable
class OnboardEstimator(Protocol):
    def step(
        self,
        *,
        t_now_ns: int,
        C_LI_now: F64,
        gyro_t_ns: I64,
        gyro_dtheta_B_rad: F64,
        meas_t_ns: I64,
        meas_euler_BL_rad: F64,
        meas_C_LI: F64,
    ) -> OnboardEstimate:
        """Consume the samples of ``(t_{j-1}, t_j]`` and return the estimate at ``t_now_ns``.

        C_LI_now (3,3) LVLH at t_now; gyro_t_ns (k,) int64 end times of the
        increments gyro_dtheta_B_rad (k,3) rad; meas_t_ns (m,) int64;
        meas_euler_BL_rad (m,3) rad, NaN where an axis is missing (yaw without
        sun); meas_C_LI (m,3,3) LVLH at the measurement times. The arrays are
        views into the simulator's buffers: copy what you keep.
        """
        ...


class IdealEstimator:
    """Perfect knowledge: returns the true state the loop hands over through :meth:`set_truth`.

    ``simulate`` recognises this class and runs the whole loop in one compiled
    kernel (same arithmetic, bitwise-identical output); any other object goes
    through the per-tick Python protocol.
    """

    def __init__(self) -> None:
        self._truth: OnboardEstimate | None = None

    def set_truth(self, estimate: OnboardEstimate) -> None:
        """The loop's hook: the true state at the coming tick."""
        self._truth = estimate

    def step(self, **_: object) -> OnboardEstimate:
        if self._truth is None:
            raise RuntimeError("IdealEstimator.step called before the loop set the truth")
        return self._truth
