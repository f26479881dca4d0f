"""Arrays in, arrays out: what every estimator consumes and returns.

The estimators see only what a flight computer sees: gyro angle increments,
attitude-sensor angles per axis as they arrive, and the navigation-derived
LVLH frame at the measurement times.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
B = NDArray[np.bool_]


@dataclass(frozen=True, slots=True, kw_only=True)
class FilterInputs:
    """Sensor streams for one run, times in int64 ns since the scenario epoch.

    gyro_t_ns          (N,)      end time of each gyro increment, strictly ascending
    gyro_dtheta_B_rad  (N, 3)    angle increment phi_k over the period ending at gyro_t_ns (eq. 1)
    meas_t_ns          (M,)      attitude-sensor sample times, strictly ascending
    meas_euler_BL_rad  (M, 3)    measured roll, pitch, yaw of B relative to L (3-2-1);
                                 NaN where that axis has no measurement (yaw in eclipse)
    meas_C_LI          (M, 3, 3) LVLH frame at each measurement time, from navigation
                                 (needed for Euler samples; NaN allowed at quaternion samples)
    init_C_LI          (3, 3)    LVLH at the start, used when no attitude measurement
                                 precedes the first gyro sample (attitude initialised to LVLH)
    meas_q_BI          (M, 4) | None  star-tracker attitude q_BI relative to ECI (scalar-last);
                                 a finite row makes that sample a quaternion sample (its
                                 Euler angles are then ignored), NaN rows elsewhere
    """

    gyro_t_ns: I64
    gyro_dtheta_B_rad: F64
    meas_t_ns: I64
    meas_euler_BL_rad: F64
    meas_C_LI: F64
    init_C_LI: F64
    meas_q_BI: F64 | None = None

    def __post_init__(self) -> None:
        n, m = len(self.gyro_t_ns), len(self.meas_t_ns)
        if self.gyro_dtheta_B_rad.shape != (n, 3):
            raise ValueError(
                f"gyro_dtheta_B_rad must be ({n}, 3), got {self.gyro_dtheta_B_rad.shape}"
            )
        if self.meas_euler_BL_rad.shape != (m, 3):
            raise ValueError(
                f"meas_euler_BL_rad must be ({m}, 3), got {self.meas_euler_BL_rad.shape}"
            )
        if self.meas_C_LI.shape != (m, 3, 3):
            raise ValueError(f"meas_C_LI must be ({m}, 3, 3), got {self.meas_C_LI.shape}")
        if self.init_C_LI.shape != (3, 3):
            raise ValueError("init_C_LI must be (3, 3)")
        if self.meas_q_BI is not None and self.meas_q_BI.shape != (m, 4):
            raise ValueError(f"meas_q_BI must be ({m}, 4), got {self.meas_q_BI.shape}")


@dataclass(frozen=True, slots=True, kw_only=True)
class FilterOutput:
    """One filter's run.

    Per gyro step (after the step's propagation and any correction at that time):
      t_ns               (N,)      = inputs.gyro_t_ns
      q_BI               (N, 4)    attitude estimate, scalar-last
      bias_B_rad_s       (N, 3)    gyro-bias estimate
      sigma_att_rad      (N, 3)    reported 1 sigma of the body-axis attitude error
      sigma_bias_rad_s   (N, 3)    reported 1 sigma of the bias error
      rate_BI_B_rad_s    (N, 3)    rate estimate theta_hat_k / T_gyro (eq. 30), before any LPF
    Per attitude-sensor sample (M, aligned with inputs.meas_t_ns):
      meas_used          (M,)      True where a correction was applied at this sample (every T_up)
      innovation_rad     (M, 3)    residual r per axis (eqs. 22-25; per model eqs. 62-64); NaN where the axis was not used
      innovation_sigma_rad (M, 3)  predicted 1 sigma of that residual
      nis                (M,)      sum over used axes of (r_i / sigma_i)^2 (NaN where no axis used)
      nis_dof            (M,)      number of axes used
      rejected           (M, 3)    the innovation gate rejected that axis
      reset              (M,)      the attitude was reset to this sample's measurement after
                                   the gate had rejected every axis for several epochs
      cov_post           (M, 6, 6) covariance of [attitude error (B), bias error] after the
                                   sample (SSKF: its analytic steady-state blocks)
      calibration        (M, 9) | None  gyro calibration estimate after the sample (the
                                   calibrating filter): scale factors x, y, z, then the
                                   misalignments xy, xz, yx, yz, zx, zy (rad)
      calibration_sigma  (M, 9) | None  its reported 1 sigma
    """

    name: str
    t_ns: I64
    q_BI: F64
    bias_B_rad_s: F64
    sigma_att_rad: F64
    sigma_bias_rad_s: F64
    rate_BI_B_rad_s: F64
    meas_used: B
    innovation_rad: F64
    innovation_sigma_rad: F64
    nis: F64
    nis_dof: NDArray[np.int64]
    rejected: B
    cov_post: F64
    reset: B | None = None
    calibration: F64 | None = None
    calibration_sigma: F64 | None = None
