"""Calibrating EKF (``ekf-cal``): the multiplicative EKF with gyro scale factors and misalignments.

Gyro model (eqs. 1-5 and 79, docs/model.md secs. 2.2 and 5.2): ``phi = A theta + T b + noise`` with the
input-axis matrix ``A = I + K``, ``K = diag(s) + offdiag(m)``: three scale factors
``s`` and six misalignments ``m`` (the off-diagonal terms xy, xz, yx, yz, zx, zy of A,
rad). All nine are observable with an attitude sensor that defines the body frame and
rotations about every axis: the symmetric part of ``K`` scales and shears the rates,
the antisymmetric part is a rotation of the gyro triad relative to the sensor, seen
as an attitude drift proportional to the rotation angle. Why not fewer: a triad
mounted without alignment to the sensor needs the antisymmetric part; a filter
without it takes that rotation into its bias and attitude, the overconfidence this
filter exists to remove. (docs/model.md, sec. 5.2, states this choice.)

Error state (15): ``x = [eps (3), db (3), ds (3), dm (6)]`` with ``eps`` and ``db`` as in
the EKF and ``dk = k_hat - k`` for the calibration. Gyro compensation (the engine's
increment hook): ``theta_hat = A_hat^-1 (phi - T b_hat)`` with the exact inverse of
``A_hat = I + K_hat``. To first order in the errors,

    theta_hat - theta = -(T db + J(theta_hat) dk) + noise,   J(theta) dk = dK theta,

    J = [[tx, 0, 0,  ty, tz, 0, 0, 0, 0],
         [0, ty, 0,  0, 0, tx, tz, 0, 0],
         [0, 0, tz,  0, 0, 0, 0, tx, ty]]

so ``Phi = [[C_inc, -T I, -J], [0, I, 0], [0, 0, I]]`` and ``P = Phi P Phi^T + Q`` (eq. 82; J of eq. 81):
the EKF's gyro noise on ``[eps, db]`` plus an optional random walk of the calibration.
Corrections are the EKF's sequential gated scalar updates on the 15 states (eqs. 72-76);
``k_hat -= dk_hat`` and ``A_hat^-1`` is recomputed. The reported attitude and bias sigma
and ``cov_post`` are the [eps, db] block, as the EKF's; ``calibration`` and
``calibration_sigma`` give ``k_hat`` and the square root of its covariance diagonal.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from toolkit._jit import njit
from toolkit.config import FilterConfig
from toolkit.estimators import ekf as EKF_
from toolkit.estimators import engine as E
from toolkit.estimators.measurements import Observation
from toolkit.estimators.runner import FilterSpec, FilterState, initial_state, run_filter
from toolkit.estimators.state import Common, Hooks, KState, MeasRows
from toolkit.estimators.types import FilterInputs, FilterOutput

N = 15  # error-state size
N_CAL = 9  # calibration states
#: names of the calibration states, in state order (``FilterOutput.calibration`` columns)
CALIBRATION_NAMES = (
    "scale_factor_x",
    "scale_factor_y",
    "scale_factor_z",
    "misalignment_xy_rad",
    "misalignment_xz_rad",
    "misalignment_yx_rad",
    "misalignment_yz_rad",
    "misalignment_zx_rad",
    "misalignment_zy_rad",
)
#: (row, column) of A for each misalignment, in state order
MISALIGNMENT_INDEX = ((0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1))


class EkfCalParams(NamedTuple):
    """Initial variances, gate and per-step process noise of the calibrating EKF."""

    p0_att: float  # rad^2
    p0_bias: float  # rad^2/s^2
    p0_scale: float  # scale factor variance (1)
    p0_mis: float  # misalignment variance (rad^2)
    gate: float
    qa: float  # per-step Var beta
    qab: float  # per-step Cov(beta, alpha)
    qb: float  # per-step Var alpha
    q_scale: float  # per-step random-walk variance of each scale factor
    q_mis: float  # per-step random-walk variance of each misalignment


def ekf_cal_params(cfg: FilterConfig) -> EkfCalParams:
    t = cfg.t_gyro_s
    return EkfCalParams(
        p0_att=cfg.initial_sigma_attitude_rad**2,
        p0_bias=cfg.initial_sigma_bias_rad_s**2,
        p0_scale=cfg.initial_sigma_scale_factor**2,
        p0_mis=cfg.initial_sigma_misalignment_rad**2,
        gate=cfg.nis_gate,
        qa=cfg.sigma_v**2 * t + cfg.sigma_u**2 * t**3 / 3.0,
        qab=0.5 * cfg.sigma_u**2 * t**2,
        qb=cfg.sigma_u**2 * t,
        q_scale=cfg.scale_factor_rw_per_sqrt_s**2 * t,
        q_mis=cfg.misalignment_rw_rad_per_sqrt_s**2 * t,
    )


@njit(cache=True)
def update_ainv(st: KState) -> None:
    """``ainv = (I + K_hat)^-1`` from the calibration estimate (adjugate over determinant)."""
    k = st.cal
    a00, a11, a22 = 1.0 + k[0], 1.0 + k[1], 1.0 + k[2]
    a01, a02, a10, a12, a20, a21 = k[3], k[4], k[5], k[6], k[7], k[8]
    c00 = a11 * a22 - a12 * a21
    c01 = a02 * a21 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    c10 = a12 * a20 - a10 * a22
    c11 = a00 * a22 - a02 * a20
    c12 = a02 * a10 - a00 * a12
    c20 = a10 * a21 - a11 * a20
    c21 = a01 * a20 - a00 * a21
    c22 = a00 * a11 - a01 * a10
    det = a00 * c00 + a01 * c10 + a02 * c20
    inv = 1.0 / det
    v = st.ainv
    v[0], v[1], v[2] = c00 * inv, c01 * inv, c02 * inv
    v[3], v[4], v[5] = c10 * inv, c11 * inv, c12 * inv
    v[6], v[7], v[8] = c20 * inv, c21 * inv, c22 * inv


@njit(cache=True, inline="always")
def j_row(r: int, c: int, t0: float, t1: float, t2: float) -> float:
    """J[r, c] of the module docstring (c over the nine calibration states)."""
    if c < 3:
        return (t0 if r == 0 else (t1 if r == 1 else t2)) if c == r else 0.0
    if r == 0:
        return t1 if c == 3 else (t2 if c == 4 else 0.0)
    if r == 1:
        return t0 if c == 5 else (t2 if c == 6 else 0.0)
    return t0 if c == 7 else (t1 if c == 8 else 0.0)


@njit(cache=True)
def propagate(
    p: object,
    c: tuple,
    t: float,
    t0: float,
    t1: float,
    t2: float,
    qa: float,
    qab: float,
    qb: float,
    qs: float,
    qm: float,
    w: object,
) -> None:
    """``P = Phi P Phi^T + Q`` on the 15-state ``p`` with ``Phi = [[C, F], [0, I]]``,
    ``F = -[t I, J(theta)]`` (3 x 12; eq. 82). ``w`` (81,) scratch: F, then C B + F D,
    then the new attitude block.

    With ``P = [[A, B], [B^T, D]]``: ``B' = C B + F D``, ``A' = (C A + F B^T) C^T + B' F^T
    - ...`` written as ``A' = C A C^T + C B F^T + F B^T C^T + F D F^T``.
    """
    # F (3 x 12): -t on the bias block, -J on the calibration block
    f = w  # f[12 r + c] = F[r, c]
    for r in range(3):
        for cc in range(12):
            if cc < 3:
                f[12 * r + cc] = -t if cc == r else 0.0
            else:
                f[12 * r + cc] = -j_row(r, cc - 3, t0, t1, t2)
    # G = C B + F D (3 x 12): the new cross-covariance B'
    g = 36  # w[g + 12 r + c] = G[r, c]
    for r in range(3):
        for cc in range(12):
            s = (
                c[3 * r] * p[N * 0 + 3 + cc]
                + c[3 * r + 1] * p[N * 1 + 3 + cc]
                + c[3 * r + 2] * p[N * 2 + 3 + cc]
            )
            for k in range(12):
                fk = f[12 * r + k]
                if fk != 0.0:
                    s += fk * p[N * (3 + k) + 3 + cc]
            w[g + 12 * r + cc] = s
    # A' = C A C^T + C B F^T + F (B^T C^T + D F^T) = (C A + F B^T) C^T + G F^T
    for r in range(3):
        # h_r = row r of (C A + F B^T) (3 values)
        h0 = 0.0
        h1 = 0.0
        h2 = 0.0
        for k in range(3):
            ck = c[3 * r + k]
            h0 += ck * p[N * k + 0]
            h1 += ck * p[N * k + 1]
            h2 += ck * p[N * k + 2]
        for k in range(12):
            fk = f[12 * r + k]
            if fk != 0.0:
                h0 += fk * p[N * 0 + 3 + k]
                h1 += fk * p[N * 1 + 3 + k]
                h2 += fk * p[N * 2 + 3 + k]
        for q in range(r, 3):
            a = h0 * c[3 * q] + h1 * c[3 * q + 1] + h2 * c[3 * q + 2]
            for k in range(12):
                a += w[g + 12 * r + k] * f[12 * q + k]
            if q == r:
                a += qa
            w[72 + 3 * r + q] = a
    for r in range(3):
        for q in range(r, 3):
            a = w[72 + 3 * r + q]
            p[N * r + q] = a
            p[N * q + r] = a
    for r in range(3):
        for cc in range(12):
            x = w[g + 12 * r + cc]
            if cc == r:
                x -= qab  # the bias error is b_hat - b
            p[N * r + 3 + cc] = x
            p[N * (3 + cc) + r] = x
    for i in range(3):
        p[(N + 1) * (3 + i)] += qb
        p[(N + 1) * (6 + i)] += qs
    for i in range(6):
        p[(N + 1) * (9 + i)] += qm


# --- hooks ---------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def init_cov(st: KState, fp: EkfCalParams) -> None:
    EKF_.reset_cov(st, N, fp.p0_att, fp.p0_bias)
    for i in range(3):
        st.P[(N + 1) * (6 + i)] = fp.p0_scale
    for i in range(6):
        st.P[(N + 1) * (9 + i)] = fp.p0_mis


@njit(cache=True, inline="always")
def increment(st: KState, d0: float, d1: float, d2: float, tg: float) -> tuple:
    """``theta_hat = A_hat^-1 (phi - T b_hat)``: bias and input axes compensated (eq. 80, the generalisation of eq. 6)."""
    u0 = d0 - tg * st.b[0]
    u1 = d1 - tg * st.b[1]
    u2 = d2 - tg * st.b[2]
    v = st.ainv
    return (
        v[0] * u0 + v[1] * u1 + v[2] * u2,
        v[3] * u0 + v[4] * u1 + v[5] * u2,
        v[6] * u0 + v[7] * u1 + v[8] * u2,
    )


@njit(cache=True, inline="always")
def propagate_cov(
    st: KState, cp: Common, fp: EkfCalParams, a: tuple, t0: float, t1: float, t2: float
) -> None:
    propagate(st.P, a, cp.t_gyro_s, t0, t1, t2, fp.qa, fp.qab, fp.qb, fp.q_scale, fp.q_mis, st.work)


@njit(cache=True)
def gap_cov(st: KState, cp: Common, fp: EkfCalParams, cg: tuple, g: float, dvar: float) -> None:
    """Over ``g`` bridged seconds: the gyro noise over g, the bridging error ``dvar``, and the
    calibration error acting on the bridged rotation (the smoothed rate times g)."""
    sv2 = cp.sigma_v * cp.sigma_v
    su2 = cp.sigma_u * cp.sigma_u
    f = g / cp.t_gyro_s
    propagate(
        st.P, cg, g, st.ema[0] * f, st.ema[1] * f, st.ema[2] * f,
        sv2 * g + su2 * g * g * g / 3.0 + dvar, 0.5 * su2 * g * g, su2 * g,
        fp.q_scale * f, fp.q_mis * f, st.work,
    )  # fmt: skip


@njit(cache=True)
def correct(
    st: KState, cp: Common, fp: EkfCalParams, obs: Observation, m: int, mo: MeasRows, tm: int
) -> None:
    xh, dof = EKF_.update(st.P, N, cp, fp.gate, obs, m, mo)
    if dof > 0:
        EKF_.apply_att_bias(st, xh)
        for j in range(N_CAL):
            st.cal[j] -= xh[6 + j]
        update_ainv(st)
    EKF_.gate_watch(st, N, fp.p0_att, obs, dof, m, mo)


@njit(cache=True, inline="always")
def sigma_row(st: KState, cp: Common, fp: EkfCalParams, tk: int) -> tuple:
    return EKF_.att_bias_sigma_row(st, cp, N)


@njit(cache=True, inline="always")
def meas_row(st: KState, cp: Common, fp: EkfCalParams, tm: int, mo: MeasRows, m: int) -> None:
    EKF_.att_bias_cov_row(st, cp, N, mo, m)
    for j in range(N_CAL):
        mo.cal[m, j] = st.cal[j]
        mo.cal_sigma[m, j] = math.sqrt(st.P[(N + 1) * (6 + j)])


EKF_CAL_HOOKS = Hooks(
    init_cov=init_cov,
    increment=increment,
    pre_step=E.no_pre_step,
    propagate_cov=propagate_cov,
    gap_cov=gap_cov,
    correct=correct,
    sigma_row=sigma_row,
    meas_row=meas_row,
)


@njit(cache=True)
def ekf_cal_kernel(
    cp: Common,
    fp: EkfCalParams,
    gyro_t: np.ndarray,
    dth: np.ndarray,
    meas_t: np.ndarray,
    eul: np.ndarray,
    quat: np.ndarray,
    cli: np.ndarray,
    init_cli: np.ndarray,
    st: KState,
    go: object,
    mo: MeasRows,
) -> None:
    """The engine's event loop with the calibrating EKF's hooks."""
    E.run_events(EKF_CAL_HOOKS, cp, fp, gyro_t, dth, meas_t, eul, quat, cli, init_cli, st, go, mo)


EKF_CAL = FilterSpec(
    name="ekf-cal",
    label="EKF-cal",
    n_cov=N,
    n_cal=N_CAL,
    params=ekf_cal_params,
    kernel=ekf_cal_kernel,
    n_work=81,
)


def initial_ekf_cal_state(cfg: FilterConfig) -> FilterState:
    """The state before any sample (calibration estimate zero: A_hat = I)."""
    return initial_state(EKF_CAL, cfg)


def run_ekf_cal(
    inputs: FilterInputs,
    cfg: FilterConfig,
    state: FilterState | None = None,
    *,
    consume: bool = False,
) -> tuple[FilterOutput, FilterState]:
    """Run the calibrating EKF over ``inputs`` (continuing from ``state``)."""
    return run_filter(EKF_CAL, inputs, cfg, state, consume=consume)


__all__ = [
    "CALIBRATION_NAMES",
    "EKF_CAL",
    "MISALIGNMENT_INDEX",
    "EkfCalParams",
    "ekf_cal_params",
    "initial_ekf_cal_state",
    "run_ekf_cal",
]
