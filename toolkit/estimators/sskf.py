"""Steady-state Kalman filter of the paper (MODEL.md eqs. 6-28): constant per-axis gains.

Prediction at every gyro step (eqs. 6-9)::

    theta_hat_k = phi_k - T_gyro b_hat,   C_{k,k-1} = I - [t x] + (t t^T - |t|^2 I)/2,
    C_{k,I} = C_{k,k-1} C_{k-1,I}

Correction every T_up, per axis i with a measurement (eqs. 22-28)::

    E = C_att,I C_hat_I,n,   r = 1/2 vex(E^T - E),   C_att,I = C_BL(meas) C_LI(nav)
    C(+) = (I - [delta x]) C(-),  delta_i = (1 - zeta_i^-2) r_i
    b(+)_i = b(-)_i - S_u,i / (zeta_i T_up) r_i

and the paper's third gain (S_e,i / zeta_i)^2 (MODEL.md): that part of the
correction estimates the readout error e_k of the corrected gyro sample, which
sits on the accumulated angle and leaves the estimate by itself with the next
increment (it carries e_{k+1} - e_k). The next gyro step therefore rotates it back,
``C <- (I + [rho x]) C``, ``rho_i = (S_e,i / zeta_i)^2 r_i``, so the correction carried
forward is ``(1 - (1 + S_e,i^2) zeta_i^-2) r_i``: the split ``p_theta_fwd`` and
``dropout_variance`` assume. If gyro samples are lost after the correction (the gap
is bridged) the removing increment is lost with them, and the readout part stays.

Decisions (shared with :mod:`toolkit.estimators.ekf`, implemented in
:mod:`toolkit.estimators._kernels`):

Initialisation
    From the first attitude measurement with any axis (missing axes: 0
    relative to LVLH), bias 0. Gyro samples before it propagate from
    ``C_BI = init_C_LI`` at the start of the first increment; the first
    measurement then re-initialises.
Update epochs
    The first correction is made at the first measurement at or after
    ``t_init + T_up``, then on the grid ``t_init + j T_up``: a measurement is
    due when ``t_m >= next_epoch - (t_m - t_previous_measurement) / 2`` (half a
    sensor period of jitter tolerated), and the next epoch is the first grid
    point at least ``T_up / 2`` after it. A measurement without any axis does
    not use up the epoch; a missing axis at an epoch is simply not corrected.
Measurements between gyro samples
    Processed before the next gyro sample, against the estimate carried from
    the last gyro time to ``t_m`` with the smoothed rate (exact when the
    sensor and gyro clocks coincide, as in the toolkit's recordings).
Gyro gaps
    ``t_k - t_{k-1} > 1.5 T_gyro``: the uncovered time is bridged with the
    smoothed (EMA, factor 0.1) bias-corrected rate; the reported variance of
    each axis grows by the bridging error ``Var(rate_ema) g^2`` until its next
    correction (the dropout formula already grows over the gap's duration).
Reported 1 sigma
    The analytic periodic steady state (:mod:`toolkit.estimators.steady_state`):
    ``sqrt(P_tt(+))`` at a correction, then ``sqrt(dropout_variance(tau))``
    with tau the time since that axis's last correction, so it draws the
    saw-tooth up to ``sqrt(P_tt(-))`` and keeps growing while an axis has no
    measurement. ``cov_post`` holds the same per-axis 2x2 blocks in the error
    state ``[eps, b_hat - b]`` (cross term ``-P_tb``). No innovation gate.
Resumable
    ``run_sskf(whole)`` equals ``run_sskf`` over consecutive blocks, bitwise,
    when the input is split at times (all samples at or before the split time
    in the earlier block), e.g. 5 gyro samples and <= 1 measurement per block.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from toolkit.config import FilterConfig
from toolkit.estimators import _kernels as K
from toolkit.estimators import _runner as R
from toolkit.estimators.steady_state import SteadyState, steady_state
from toolkit.estimators.types import FilterInputs, FilterOutput


@dataclass(frozen=True, slots=True)
class SskfState(R.KernelState):
    """The SSKF's state between calls (floats (59,), ints (11,); see ``_runner.KernelState``)."""


def sskf_params(cfg: FilterConfig) -> tuple[np.ndarray, np.ndarray, SteadyState]:
    """Parameter vectors of the kernel and the closed-form steady state of the three axes."""
    R.check_config(cfg)
    ss = steady_state(
        cfg.sigma_v, cfg.sigma_u, cfg.sigma_e, np.asarray(cfg.sigma_n), cfg.t_update_s
    )
    par = R.base_params(cfg)
    par[K.P_GT : K.P_GT + 3] = ss.gain_theta
    par[K.P_GB : K.P_GB + 3] = ss.gain_bias
    par[K.P_PPOST : K.P_PPOST + 3] = ss.p_theta_post
    par[K.P_PFWD : K.P_PFWD + 3] = ss.p_theta_fwd
    par[K.P_PTBF : K.P_PTBF + 3] = ss.p_theta_bias_fwd
    par[K.P_PBB : K.P_PBB + 3] = ss.p_bias_post
    par[K.P_PTBP : K.P_PTBP + 3] = ss.p_theta_bias_post
    par[K.P_GR : K.P_GR + 3] = ss.gain_readout
    return par, R.int_params(cfg), ss


def initial_sskf_state(cfg: FilterConfig) -> SskfState:
    """The state before any sample."""
    par, ipar, _ = sskf_params(cfg)
    fs, ist = R.new_state()
    return SskfState(cfg, fs, ist, par, ipar)


def run_sskf(
    inputs: FilterInputs, cfg: FilterConfig, state: SskfState | None = None
) -> tuple[FilterOutput, SskfState]:
    """Run the SSKF over ``inputs`` (continuing from ``state``); returns the output and the new state.

    See the module docstring for the rules; shapes and units are those of
    :class:`~toolkit.estimators.types.FilterOutput`. Raises
    :class:`~toolkit.errors.InputError` for unusable inputs and
    :class:`~toolkit.errors.ConfigError` for an unusable ``cfg`` or a state
    made with another configuration.
    """
    if state is None:
        state = initial_sskf_state(cfg)
    else:
        R.check_state_config(state, cfg, "run_sskf")
    fs = state.floats.copy()
    ist = state.ints.copy()
    gt, dth, mt, eul, cli, icli = R.prepare(inputs, ist)
    o = R.alloc_outputs(len(gt), len(mt))
    K.sskf_kernel(
        gt, dth, mt, eul, cli, icli, state.par, state.ipar, fs, ist,
        o["q_BI"], o["bias_B_rad_s"], o["sigma_att_rad"], o["sigma_bias_rad_s"], o["rate_BI_B_rad_s"],
        o["meas_used"], o["innovation_rad"], o["innovation_sigma_rad"], o["nis"], o["nis_dof"],
        o["cov_post"],
    )  # fmt: skip
    out = FilterOutput(name="sskf", t_ns=gt, **o)
    return out, SskfState(state.cfg, fs, ist, state.par, state.ipar)


__all__ = ["SskfState", "initial_sskf_state", "run_sskf", "sskf_params"]
