"""Shared Python side of the two filters: input checks, parameter vectors, output allocation."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from toolkit import NS_PER_S
from toolkit.config import FilterConfig
from toolkit.errors import ConfigError, InputError
from toolkit.estimators import _kernels as K
from toolkit.estimators.types import F64, I64, FilterInputs


@dataclass(frozen=True, slots=True)
class KernelState:
    """What a filter carries between calls (opaque; never mutated after return).

    floats, ints: the kernel's state (layout ``_kernels.F_*`` / ``_kernels.I_*``);
    par, ipar: the gains and noise terms computed once from ``cfg``.
    """

    cfg: FilterConfig
    floats: F64
    ints: I64
    par: F64
    ipar: I64

    @property
    def initialized(self) -> bool:
        """True once an attitude measurement initialised the estimate."""
        return int(self.ints[K.I_FLAG]) == 2

    @property
    def C_BI(self) -> F64:
        """Current attitude estimate ``C_BI`` (3, 3), a copy."""
        return self.floats[K.F_C : K.F_C + 9].reshape(3, 3).copy()

    @property
    def bias_B_rad_s(self) -> F64:
        """Current gyro-bias estimate (3,) rad/s, a copy."""
        return self.floats[K.F_B : K.F_B + 3].copy()


def check_state_config(state: KernelState, cfg: FilterConfig, name: str) -> None:
    """A state continues only the run of the config that made it."""
    if state.cfg is not cfg and state.cfg != cfg:
        raise ConfigError(
            f"{name}: the state was made with another filter config; start a new state"
        )


#: smoothing factor of the bias-corrected rate used to bridge gyro gaps and to
#: carry a measurement between gyro samples (about a 1 s window at 10 Hz)
RATE_EMA_ALPHA = 0.1

_MESSAGES = {
    K.E_GYRO_ORDER: "gyro channel: gyro_t_ns must be strictly ascending (sample {i}); sort or deduplicate the gyro samples",
    K.E_GYRO_BEFORE_STATE: "gyro channel: the first sample of this block is not later than the samples already "
    "processed; pass blocks in time order, each sample after every sample of the previous block",
    K.E_GYRO_NONFINITE: "gyro channel: gyro_dtheta_B_rad has a non-finite value at sample {i}; drop or repair it",
    K.E_MEAS_ORDER: "attitude-sensor channel: meas_t_ns must be strictly ascending (sample {i})",
    K.E_MEAS_BEFORE_STATE: "attitude-sensor channel: the first measurement of this block is not later than the "
    "samples already processed; split the input at times (every sample at or before the split in one block)",
    K.E_MEAS_NONFINITE: "attitude-sensor channel: meas_euler_BL_rad is infinite at sample {i}; use NaN for a missing axis",
    K.E_CLI_NONFINITE: "navigation channel: meas_C_LI has a non-finite value at measurement {i}; repair the navigation data",
    K.E_INIT_NONFINITE: "navigation channel: init_C_LI has a non-finite value",
}


def check_config(cfg: FilterConfig) -> None:
    """Noise parameters and timing the filters can use; one line naming the key otherwise."""
    # FilterConfig checks > 0 only: inf passes it and would overflow the ns conversion
    for name in ("t_gyro_s", "t_update_s"):
        v = getattr(cfg, name)
        if not (math.isfinite(v) and v > 0):
            raise ConfigError(f"filter config: {name} must be finite and > 0 (s), got {v}")
    for name in ("sigma_v", "sigma_u", "sigma_e"):
        v = getattr(cfg, name)
        if not (math.isfinite(v) and v >= 0):
            raise ConfigError(f"filter config: {name} must be finite and >= 0, got {v}")
    if len(cfg.sigma_n) != 3 or not all(math.isfinite(s) and s > 0 for s in cfg.sigma_n):
        raise ConfigError(
            f"filter config: sigma_n must be three values > 0 (rad), got {cfg.sigma_n}"
        )
    for name in ("initial_sigma_attitude_rad", "initial_sigma_bias_rad_s", "nis_gate"):
        v = getattr(cfg, name)
        if not (math.isfinite(v) and v > 0):
            raise ConfigError(f"filter config: {name} must be finite and > 0, got {v}")


def int_params(cfg: FilterConfig) -> np.ndarray:
    ipar = np.zeros(2, dtype=np.int64)
    ipar[K.Q_TG_NS] = round(cfg.t_gyro_s * NS_PER_S)
    ipar[K.Q_TUP_NS] = round(cfg.t_update_s * NS_PER_S)
    return ipar


def base_params(cfg: FilterConfig) -> np.ndarray:
    """The parameter entries both filters share (see ``_kernels.P_*``)."""
    par = np.zeros(K.N_P)
    tg = cfg.t_gyro_s
    par[K.P_TG] = tg
    par[K.P_TUP] = cfg.t_update_s
    par[K.P_SV] = cfg.sigma_v
    par[K.P_SU] = cfg.sigma_u
    par[K.P_SE] = cfg.sigma_e
    par[K.P_SN : K.P_SN + 3] = cfg.sigma_n
    # variance of the smoothed rate: white rate noise (ARW and the telescoped readout of
    # one increment) through an EMA of factor a has variance a / (2 - a) of the input's
    a = RATE_EMA_ALPHA
    par[K.P_BRIDGE] = a / (2.0 - a) * (cfg.sigma_v**2 / tg + 2.0 * cfg.sigma_e**2 / tg**2)
    par[K.P_ALPHA] = a
    return par


def new_state() -> tuple[np.ndarray, np.ndarray]:
    fs = np.zeros(K.N_F)
    ist = np.full(K.N_I, K.T_NONE, dtype=np.int64)
    ist[K.I_FLAG] = 0
    ist[K.I_HAS_RATE] = 0
    ist[K.I_NSTEP] = 0
    return fs, ist


def prepare(inputs: FilterInputs, ist: np.ndarray) -> tuple[np.ndarray, ...]:
    """Contiguous typed arrays of the inputs, checked against each other and the state."""
    gt = np.ascontiguousarray(inputs.gyro_t_ns, dtype=np.int64)
    dth = np.ascontiguousarray(inputs.gyro_dtheta_B_rad, dtype=np.float64)
    mt = np.ascontiguousarray(inputs.meas_t_ns, dtype=np.int64)
    eul = np.ascontiguousarray(inputs.meas_euler_BL_rad, dtype=np.float64)
    cli = np.ascontiguousarray(inputs.meas_C_LI, dtype=np.float64)
    icli = np.ascontiguousarray(inputs.init_C_LI, dtype=np.float64)
    code, idx = K.check_inputs(gt, dth, mt, eul, cli, icli, ist)
    if code != K.E_OK:
        raise InputError(_MESSAGES[code].format(i=idx))
    return gt, dth, mt, eul, cli, icli


def alloc_outputs(n: int, m: int) -> dict[str, np.ndarray]:
    return {
        "q_BI": np.empty((n, 4)),
        "bias_B_rad_s": np.empty((n, 3)),
        "sigma_att_rad": np.empty((n, 3)),
        "sigma_bias_rad_s": np.empty((n, 3)),
        "rate_BI_B_rad_s": np.empty((n, 3)),
        "meas_used": np.zeros(m, dtype=np.bool_),
        "innovation_rad": np.empty((m, 3)),
        "innovation_sigma_rad": np.empty((m, 3)),
        "nis": np.empty(m),
        "nis_dof": np.zeros(m, dtype=np.int64),
        "rejected": np.zeros((m, 3), dtype=np.bool_),
        "cov_post": np.zeros((m, 6, 6)),
    }
