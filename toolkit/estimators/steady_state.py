"""Closed-form steady state of the per-axis Kalman filter (docs/model.md eqs. 10-19, 51-53, 55).

The single-axis model the closed forms solve (one body axis, sampled every
correction interval ``T = t_update``; the convention of the paper):

    theta_{k+1} = theta_k + T b_k - e_k + e_{k+1} + w_theta     (attitude error)
    b_{k+1}     = b_k + w_b                                     (bias error)
    z_k         = theta_k + n_k                                 (residual)

with ``Var w_theta = sigma_v^2 T + sigma_u^2 T^3/3``, ``Var w_b = sigma_u^2 T``,
``Cov(w_theta, w_b) = sigma_u^2 T^2/2`` (eq. 51: eqs. 1-5 integrated over ``T`` with eq. 49),
``e_k`` the white readout error of the rate-integrating gyro on its
accumulated angle (``sigma_e``) and ``n_k`` the attitude-sensor noise
(``sigma_n``). Here the bias error enters the angle with a plus sign (``b`` is
true minus estimated bias); in the filters' error state ``[eps, b_hat - b]``
the cross-covariance therefore changes sign (see :mod:`toolkit.estimators.sskf`).

Because the readout error is white and telescopes, the state
``y = theta - e`` (the error without the current readout) propagates without
readout noise and is measured with noise ``n + e``; that is how the EKF carries
it (``R = sigma_n^2 + sigma_e^2``) and why ``p_theta_fwd`` below is the
variance that propagates from one correction to the next.

Every function broadcasts over numpy arrays (e.g. the three axes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from toolkit.errors import ConfigError

F64 = NDArray[np.float64]


@dataclass(frozen=True, slots=True, kw_only=True)
class SteadyState:
    """Steady-state quantities per axis, SI units (rad, rad/s, s), arrays of the broadcast shape.

    s_e, s_u, s_v       non-dimensional readout, rate-random-walk and angle-random-walk
                        parameters (eqs. 10-12): sigma_e/sigma_n, T^1.5 sigma_u/sigma_n,
                        T^0.5 sigma_v/sigma_n
    gamma, zeta         eqs. 14-15; zeta^2 sigma_n^2 is the innovation variance
    p_theta_prior       P_tt(-) = (zeta^2 - 1) sigma_n^2            (rad^2, eq. 16)
    p_theta_post        P_tt(+) = (1 - zeta^-2) sigma_n^2           (rad^2, eq. 17)
    p_bias_prior/post   P_bb(-/+) = [zeta - (1+S_e^2)/zeta] sigma_u sigma_n T^-0.5
                                    -/+ sigma_u^2 T / 2             (rad^2/s^2, eqs. 18-19)
    p_theta_bias_prior  P_tb(-) = zeta sigma_u sigma_n T^0.5        (rad^2/s, eq. 52)
    p_theta_bias_post   P_tb(+) = sigma_u sigma_n T^0.5 / zeta      (rad^2/s, eq. 52)
    p_theta_fwd         variance carried forward from a correction to the next gyro
                        readout: the readout error of the correction sample removed,
                        a fresh one added: P_yy(+) + sigma_e^2       (rad^2, eq. 53)
    p_theta_bias_fwd    its cross-covariance with the bias error    (rad^2/s, eq. 53)
    gain_theta          1 - zeta^-2, attitude gain (eq. 13; applied in eq. 26)
    gain_bias           S_u / (zeta T), bias gain (1/s, eq. 13; applied in eq. 28)
    gain_readout        (S_e / zeta)^2, the readout gain of the paper's gain vector (eq. 13; taken back by eq. 54)
    innovation_var      zeta^2 sigma_n^2 (rad^2)

    Derivation of the cross terms: in steady state the bias variance must come
    back to itself, ``P_bb(-) = P_bb(-) - P_tb(-)^2 / S + sigma_u^2 T``, so
    ``P_tb(-) = sqrt(sigma_u^2 T S)`` with ``S = zeta^2 sigma_n^2``;
    ``P_tb(+) = P_tb(-) sigma_n^2 / S`` and, for the readout-free state,
    ``P_yb(+) = P_tb(-) (sigma_n^2 + sigma_e^2) / S``.
    """

    t_update: F64
    sigma_n: F64
    s_e: F64
    s_u: F64
    s_v: F64
    gamma: F64
    zeta: F64
    p_theta_prior: F64
    p_theta_post: F64
    p_bias_prior: F64
    p_bias_post: F64
    p_theta_bias_prior: F64
    p_theta_bias_post: F64
    p_theta_fwd: F64
    p_theta_bias_fwd: F64
    gain_theta: F64
    gain_bias: F64
    gain_readout: F64
    innovation_var: F64


def steady_state(
    sigma_v: ArrayLike,
    sigma_u: ArrayLike,
    sigma_e: ArrayLike,
    sigma_n: ArrayLike,
    t_update: ArrayLike,
) -> SteadyState:
    """Closed-form steady state of the per-axis filter (eqs. 10-19, 52-53), broadcasting.

    sigma_v   angle random walk (rad/s^0.5)
    sigma_u   rate random walk (rad/s^1.5)
    sigma_e   gyro readout noise on the accumulated angle (rad)
    sigma_n   attitude-sensor noise of the axis (rad), > 0
    t_update  correction interval T_up (s), > 0
    """
    sv, su, se, sn, t = np.broadcast_arrays(
        *(np.asarray(a, dtype=float) for a in (sigma_v, sigma_u, sigma_e, sigma_n, t_update))
    )
    if np.any(~(sn > 0)) or np.any(~(t > 0)):
        raise ConfigError("steady_state: sigma_n and t_update must be > 0; check the filter config")
    s_e = se / sn
    s_u = t**1.5 * su / sn
    s_v = np.sqrt(t) * sv / sn
    gamma = np.sqrt(1.0 + s_e**2 + s_v**2 / 4.0 + s_u**2 / 48.0)
    zeta = gamma + s_u / 4.0 + 0.5 * np.sqrt(2.0 * gamma * s_u + s_v**2 + s_u**2 / 3.0)
    z2 = zeta**2
    sn2 = sn**2
    # (zeta^2 - 1) loses digits when zeta ~ 1; expand it through gamma^2 - 1 instead
    zm1 = _zeta_sq_minus_one(gamma, zeta, s_e, s_v, s_u)
    p_tt_prior = zm1 * sn2
    p_tt_post = zm1 / z2 * sn2
    p_bb_mid = (zeta - (1.0 + s_e**2) / zeta) * su * sn / np.sqrt(t)
    p_bb_half = 0.5 * su**2 * t
    innov = z2 * sn2
    p_tb_prior = zeta * su * sn * np.sqrt(t)
    p_tb_post = su * sn * np.sqrt(t) / zeta
    # readout-free state y = theta - e: P_yy(-) = P_tt(-) - sigma_e^2, measured with n + e
    p_yy_post = (p_tt_prior - se**2) * (sn2 + se**2) / innov
    p_yb_post = p_tb_prior * (sn2 + se**2) / innov
    return SteadyState(
        t_update=t,
        sigma_n=sn,
        s_e=s_e,
        s_u=s_u,
        s_v=s_v,
        gamma=gamma,
        zeta=zeta,
        p_theta_prior=p_tt_prior,
        p_theta_post=p_tt_post,
        p_bias_prior=p_bb_mid + p_bb_half,
        p_bias_post=p_bb_mid - p_bb_half,
        p_theta_bias_prior=p_tb_prior,
        p_theta_bias_post=p_tb_post,
        p_theta_fwd=p_yy_post + se**2,
        p_theta_bias_fwd=p_yb_post,
        gain_theta=zm1 / z2,
        gain_bias=s_u / (zeta * t),
        gain_readout=(s_e / zeta) ** 2,
        innovation_var=innov,
    )


def _zeta_sq_minus_one(gamma: F64, zeta: F64, s_e: F64, s_v: F64, s_u: F64) -> F64:
    """zeta^2 - 1 without cancellation: zeta = gamma + d, zeta^2 - 1 = (gamma^2 - 1) + d (2 gamma + d)."""
    d = zeta - gamma  # = s_u/4 + sqrt(...)/2 >= 0, computed from the sum so no cancellation worry
    g2m1 = s_e**2 + s_v**2 / 4.0 + s_u**2 / 48.0
    return g2m1 + d * (2.0 * gamma + d)


def dropout_variance(
    ss: SteadyState,
    sigma_v: ArrayLike,
    sigma_u: ArrayLike,
    sigma_e: ArrayLike,
    tau_s: ArrayLike,
) -> F64:
    """Attitude-error variance (rad^2) tau seconds after an axis's last correction, open loop (eq. 55).

    For tau > 0 (at any later gyro readout)::

        P(tau) = P_fwd + 2 tau P_tb,fwd + tau^2 P_bb(+) + sigma_v^2 tau + sigma_u^2 tau^3 / 3

    where ``P_fwd`` already contains the fresh readout error sigma_e^2 of the
    later sample (the readout error of the correction sample itself was part of
    the residual and drops out of the propagated error). At ``tau = T_up`` this
    is exactly ``P_tt(-)`` (the steady-state Riccati recursion), so between
    corrections it draws the saw-tooth from P(+) up to P(-), and across a
    sensor dropout it keeps growing. At ``tau == 0`` it returns ``P_tt(+)``.
    ``sigma_e`` is accepted for symmetry with :func:`steady_state`; its effect
    is already in ``ss``. Broadcasts ``tau_s`` against the axes of ``ss``.
    """
    del sigma_e  # contained in ss.p_theta_fwd
    sv = np.asarray(sigma_v, dtype=float)
    su = np.asarray(sigma_u, dtype=float)
    tau = np.asarray(tau_s, dtype=float)
    grow = (
        ss.p_theta_fwd
        + 2.0 * tau * ss.p_theta_bias_fwd
        + tau**2 * ss.p_bias_post
        + sv**2 * tau
        + su**2 * tau**3 / 3.0
    )
    return np.where(tau > 0, grow, ss.p_theta_post + 0.0 * tau)


def bias_dropout_variance(ss: SteadyState, sigma_u: ArrayLike, tau_s: ArrayLike) -> F64:
    """Bias-error variance (rad^2/s^2) tau seconds after the last correction: P_bb(+) + sigma_u^2 tau (eq. 55)."""
    return ss.p_bias_post + np.asarray(sigma_u, dtype=float) ** 2 * np.asarray(tau_s, dtype=float)


__all__ = ["SteadyState", "bias_dropout_variance", "dropout_variance", "steady_state"]
