"""Steady-state Kalman filter of the paper (docs/model.md eqs. 6-28): constant per-axis gains.

Prediction at every gyro step (eqs. 6-9, in :mod:`toolkit.estimators.engine`)::

    theta_hat_k = phi_k - T_gyro b_hat,   C_{k,k-1} = I - [t x] + (t t^T - |t|^2 I)/2,
    C_{k,I} = C_{k,k-1} C_{k-1,I}

Correction every T_up, per measured body axis i (eqs. 22-28)::

    r = 1/2 vex(E^T - E)   (the measurement model, :mod:`toolkit.estimators.measurements`)
    C(+) = (I - [delta x]) C(-),  delta_i = (1 - zeta_i^-2) r_i       (eqs. 26-27)
    b(+)_i = b(-)_i - S_u,i / (zeta_i T_up) r_i                         (eq. 28)

and the paper's third gain (S_e,i / zeta_i)^2 (eq. 13), taken back as eq. 54: that part of the correction
estimates the readout error e_k of the corrected gyro sample, which sits on the
accumulated angle and leaves the estimate by itself with the next increment (it
carries e_{k+1} - e_k). The next gyro step therefore rotates it back,
``C <- (I + [rho x]) C``, ``rho_i = (S_e,i / zeta_i)^2 r_i``, so the correction carried
forward is ``(1 - (1 + S_e,i^2) zeta_i^-2) r_i``: the split ``p_theta_fwd`` and
``dropout_variance`` assume. If gyro samples are lost after the correction (the gap
is bridged) the removing increment is lost with them, and the readout part stays.

Reported 1 sigma (eq. 55)
    The analytic periodic steady state (:mod:`toolkit.estimators.steady_state`):
    ``sqrt(P_tt(+))`` at a correction, then ``sqrt(dropout_variance(tau))`` with tau
    the time since that axis's last correction, so it draws the saw-tooth up to
    ``sqrt(P_tt(-))`` and keeps growing while an axis has no measurement; bridged gyro
    gaps add the bridging variance until the axis's next correction. ``cov_post``
    holds the same per-axis 2x2 blocks in the error state ``[eps, b_hat - b]`` (cross
    term ``-P_tb``). No innovation gate.
Yaw missing (eclipse)
    The nadir tilt's yaw component is corrected with the yaw gains (it is the part of
    the tilt the body z axis carries at large attitudes, ~0 when Earth pointing), but
    the yaw sigma keeps growing (conservative).

The rules the filters share (initialisation, update epochs, measurements between
gyro samples, gyro gaps, resumability) are the engine's.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from toolkit._jit import njit
from toolkit.config import FilterConfig
from toolkit.estimators import engine as E
from toolkit.estimators.measurements import KIND_NADIR, Observation
from toolkit.estimators.runner import FilterSpec, FilterState, run_filter
from toolkit.estimators.state import (
    F_RD_PENDING,
    I_T_CORR,
    Common,
    GyroRows,
    Hooks,
    KState,
    MeasRows,
)
from toolkit.estimators.steady_state import SteadyState, steady_state
from toolkit.estimators.types import FilterInputs, FilterOutput
from toolkit.rotations import load9, orthonormalize9, small_rotation9, store9

Axes3 = tuple[float, float, float]


class SskfParams(NamedTuple):
    """Per-axis constants of the SSKF from the closed forms (steady_state.SteadyState)."""

    gain_theta: Axes3
    gain_bias: Axes3
    gain_readout: Axes3
    p_post: Axes3
    p_fwd: Axes3
    p_tb_fwd: Axes3
    p_bb: Axes3
    p_tb_post: Axes3


def sskf_params(cfg: FilterConfig) -> SskfParams:
    return sskf_params_and_steady_state(cfg)[0]


def sskf_params_and_steady_state(cfg: FilterConfig) -> tuple[SskfParams, SteadyState]:
    """The kernel's constants and the closed-form steady state of the three axes."""
    ss = steady_state(
        cfg.sigma_v, cfg.sigma_u, cfg.sigma_e, np.asarray(cfg.sigma_n), cfg.t_update_s
    )

    def a(x: np.ndarray) -> Axes3:
        return tuple(float(v) for v in np.broadcast_to(x, (3,)))  # type: ignore[return-value]

    fp = SskfParams(
        gain_theta=a(ss.gain_theta),
        gain_bias=a(ss.gain_bias),
        gain_readout=a(ss.gain_readout),
        p_post=a(ss.p_theta_post),
        p_fwd=a(ss.p_theta_fwd),
        p_tb_fwd=a(ss.p_theta_bias_fwd),
        p_bb=a(ss.p_bias_post),
        p_tb_post=a(ss.p_theta_bias_post),
    )
    return fp, ss


# --- hooks ---------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def axis_cov(st: KState, cp: Common, fp: SskfParams, t: int, i: int) -> tuple[float, float, float]:
    """Analytic (P_tt, P_tb, P_bb) of axis ``i`` at ``t`` (paper sign: P_tb > 0): the
    saw-tooth between corrections and the growth across a dropout (dropout_variance)."""
    dt_ns = t - st.i[I_T_CORR + i]
    if dt_ns == 0:
        return fp.p_post[i], fp.p_tb_post[i], fp.p_bb[i]
    tau = dt_ns * 1e-9
    sv2 = cp.sigma_v * cp.sigma_v
    su2 = cp.sigma_u * cp.sigma_u
    ptt = (
        fp.p_fwd[i]
        + tau * (2.0 * fp.p_tb_fwd[i] + tau * fp.p_bb[i])
        + sv2 * tau
        + su2 / 3.0 * tau * tau * tau
        + st.extra[i]
    )
    ptb = fp.p_tb_fwd[i] + tau * fp.p_bb[i] + 0.5 * su2 * tau * tau
    return ptt, ptb, fp.p_bb[i] + su2 * tau


@njit(cache=True, inline="always")
def init_cov(st: KState, fp: SskfParams) -> None:
    """Analytic covariance: nothing to initialise (the bridged variance is reset with the state)."""


@njit(cache=True, inline="always")
def pre_step(st: KState, c: tuple) -> tuple:
    """Take back the readout part of the last correction (eq. 54; see the module docstring).

    This increment carries e_k+1 - e_k, removing the corrected sample's readout error
    e_k itself, so the part of the correction that estimated it comes out again; net
    carried forward: 1 - (1 + S_e^2) zeta^-2 of r (what P_fwd / dropout_variance assume).
    """
    if st.f[F_RD_PENDING] != 0.0:
        c = orthonormalize9(small_rotation9(-st.rd[0], -st.rd[1], -st.rd[2], c))
        for i in range(3):
            st.rd[i] = 0.0
        st.f[F_RD_PENDING] = 0.0
    return c


@njit(cache=True, inline="always")
def propagate_cov(
    st: KState, cp: Common, fp: SskfParams, a: tuple, t0: float, t1: float, t2: float
) -> None:
    """Analytic covariance: nothing to propagate."""


@njit(cache=True, inline="always")
def gap_cov(st: KState, cp: Common, fp: SskfParams, cg: tuple, g: float, dvar: float) -> None:
    """A bridged gap adds its bridging variance to every axis until that axis's next correction."""
    for i in range(3):
        st.extra[i] += dvar


@njit(cache=True)
def correct(
    st: KState, cp: Common, fp: SskfParams, obs: Observation, m: int, mo: MeasRows, tm: int
) -> None:
    """Per-axis constant-gain correction (eqs. 26-28, 54; NIS eq. 56)."""
    nadir = obs.kind[0] == KIND_NADIR
    r = obs.r
    nis = 0.0
    nvalid = 0
    d0 = 0.0
    d1 = 0.0
    d2 = 0.0
    for i in range(3):
        d = 0.0
        if obs.axis[i] == 0:
            if nadir:
                # the observed yaw component of r_perp (module docstring); sigma keeps growing
                d = fp.gain_theta[i] * r[i]
                st.b[i] -= fp.gain_bias[i] * r[i]
                st.rd[i] += fp.gain_readout[i] * r[i]
                st.f[F_RD_PENDING] = 1.0
        else:
            nvalid += 1
            ptt, ptb, pbb = axis_cov(st, cp, fp, tm, i)
            sn = cp.sigma_n[i]
            s = ptt + sn * sn
            mo.innov[m, i] = r[i]
            mo.isig[m, i] = math.sqrt(s)
            nis += r[i] * r[i] / s
            d = fp.gain_theta[i] * r[i]  # delta_i = (1 - zeta^-2) r_i (eq. 26)
            st.b[i] -= fp.gain_bias[i] * r[i]  # eq. 28
            # readout part (S_e/zeta)^2 r_i (eq. 54): the next gyro step takes it back
            st.rd[i] += fp.gain_readout[i] * r[i]
            st.f[F_RD_PENDING] = 1.0
            st.i[I_T_CORR + i] = tm
            st.extra[i] = 0.0
        if i == 0:
            d0 = d
        elif i == 1:
            d1 = d
        else:
            d2 = d
    store9(st.C, 0, orthonormalize9(small_rotation9(d0, d1, d2, load9(st.C, 0))))
    mo.used[m] = True
    mo.nis[m] = nis
    mo.dof[m] = nvalid


@njit(cache=True, inline="always")
def axis_sigma(st: KState, cp: Common, fp: SskfParams, tk: int, i: int) -> tuple[float, float]:
    """Reported (attitude, bias) 1 sigma of axis i at tk: sqrt(P_tt(+)) at a correction, the
    saw-tooth / dropout growth since the axis's last correction otherwise (dropout_variance)."""
    if tk == st.i[I_T_CORR + i]:
        return math.sqrt(fp.p_post[i]), math.sqrt(fp.p_bb[i])
    sv2 = cp.sigma_v * cp.sigma_v
    su2 = cp.sigma_u * cp.sigma_u
    su2_3 = su2 / 3.0
    tau = (tk - st.i[I_T_CORR + i]) * 1e-9
    v = (
        fp.p_fwd[i]
        + tau * (2.0 * fp.p_tb_fwd[i] + tau * fp.p_bb[i])
        + sv2 * tau
        + su2_3 * tau * tau * tau
        + st.extra[i]
    )
    return math.sqrt(v), math.sqrt(fp.p_bb[i] + su2 * tau)


@njit(cache=True, inline="always")
def sigma_row(st: KState, cp: Common, fp: SskfParams, tk: int) -> tuple:
    a0, b0 = axis_sigma(st, cp, fp, tk, 0)
    a1, b1 = axis_sigma(st, cp, fp, tk, 1)
    a2, b2 = axis_sigma(st, cp, fp, tk, 2)
    return a0, a1, a2, b0, b1, b2


@njit(cache=True, inline="always")
def meas_row(st: KState, cp: Common, fp: SskfParams, tm: int, mo: MeasRows, m: int) -> None:
    """cov_post of sample m: the analytic per-axis blocks in the error state [eps, b_hat - b]."""
    for i in range(3):
        ptt, ptb, pbb = axis_cov(st, cp, fp, tm, i)
        mo.cov[m, i, i] = ptt
        # filter error state [eps, b_hat - b]: the cross term has the opposite sign
        mo.cov[m, i, 3 + i] = -ptb
        mo.cov[m, 3 + i, i] = -ptb
        mo.cov[m, 3 + i, 3 + i] = pbb


SSKF_HOOKS = Hooks(
    init_cov=init_cov,
    increment=E.bias_increment,
    pre_step=pre_step,
    propagate_cov=propagate_cov,
    gap_cov=gap_cov,
    correct=correct,
    sigma_row=sigma_row,
    meas_row=meas_row,
)


@njit(cache=True)
def sskf_kernel(
    cp: Common,
    fp: SskfParams,
    gyro_t: np.ndarray,
    dth: np.ndarray,
    meas_t: np.ndarray,
    eul: np.ndarray,
    quat: np.ndarray,
    cli: np.ndarray,
    init_cli: np.ndarray,
    st: KState,
    go: GyroRows,
    mo: MeasRows,
) -> None:
    """The engine's event loop with the SSKF's hooks."""
    E.run_events(SSKF_HOOKS, cp, fp, gyro_t, dth, meas_t, eul, quat, cli, init_cli, st, go, mo)


SSKF = FilterSpec(
    name="sskf", label="SSKF", n_cov=0, n_cal=0, params=sskf_params, kernel=sskf_kernel
)


def initial_sskf_state(cfg: FilterConfig) -> FilterState:
    """The state before any sample."""
    from toolkit.estimators.runner import initial_state

    return initial_state(SSKF, cfg)


def run_sskf(
    inputs: FilterInputs,
    cfg: FilterConfig,
    state: FilterState | None = None,
    *,
    consume: bool = False,
) -> tuple[FilterOutput, FilterState]:
    """Run the SSKF over ``inputs`` (continuing from ``state``); returns the output and the new state."""
    return run_filter(SSKF, inputs, cfg, state, consume=consume)


__all__ = ["SSKF", "SskfParams", "initial_sskf_state", "run_sskf", "sskf_params"]
