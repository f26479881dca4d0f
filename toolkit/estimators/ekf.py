"""Recursive multiplicative EKF: attitude error (3, body) and gyro bias (3), 6x6 covariance.

Error state ``x = [eps, db]`` with ``C_hat = exp(-[eps x]) C_true`` and ``db = b_hat - b``.
At every gyro step the attitude is propagated by the engine exactly as in the SSKF
(eqs. 6-9) and the covariance with (eqs. 68-70 of docs/model.md)

    Phi = [[C_inc, -T I], [0, I]],   P = Phi P Phi^T + Q,
    Q = [[qa I, -qab I], [-qab I, qb I]],
    qa = sigma_v^2 T + sigma_u^2 T^3/3,  qab = sigma_u^2 T^2/2,  qb = sigma_u^2 T

(the discrete gyro noise of eq. 69; the block structure is exploited, no 6x6 products).

Readout noise (eq. 71)
    The rate-integrating gyro's readout error e (sigma_e) sits on the accumulated
    angle, so the increments carry ``e_k - e_{k-1}`` and the estimate's error is
    ``eps_k = y_k + e_k`` with ``y`` free of readout noise. The filter's state is ``y``:
    its propagation has no readout term and the residual ``r = nu - y - e`` has the
    white noise ``R = sigma_n^2 + sigma_e^2``. This is exact for the model (no
    augmentation needed) and reproduces the closed-form steady state: ``P_yy(-) +
    sigma_e^2 = P_tt(-)`` exactly and ``P(+)`` to O(S_e^2). The reported attitude
    covariance (``sigma_att_rad``, ``cov_post``) adds the readout variance back.
Corrections (eqs. 72-75; yaw missing: eq. 74; lost lock: eq. 76)
    At the engine's epochs, per observed direction in order: sequential scalar updates
    in Joseph form ``P = (I-KH)P(I-KH)' + KRK'`` with ``H = [-v^T, 0]`` (the residual is
    ``~ nu - eps`` along the body direction v: a body axis, or one of the two directions
    perpendicular to the nadir when yaw is missing), each gated: rejected when
    ``innovation^2 / S > cfg.nis_gate`` (flagged in ``rejected``, its innovation still
    reported, no update, excluded from ``nis``). The accumulated error estimate is applied
    once: ``C(+) = (I + [eps_hat x]) C(-)``, ``b_hat -= db_hat``.
Initialisation
    The engine's; then ``P = diag(initial_sigma_attitude^2 I, initial_sigma_bias^2 I)``.
Recovery from a lost lock
    When the gate rejects every observed axis at :data:`RESET_AFTER_GATED_EPOCHS`
    consecutive correction epochs, the estimate has left its own covariance (e.g. a gyro
    dropout hid a fast turn): the attitude is reset to the measurement (the whole residual
    applied as an exact rotation), the attitude covariance to its initial value, the bias
    kept. The sample is flagged in ``FilterOutput.reset`` and the summary counts it; the
    filter never goes on rejecting everything silently.
Gyro gaps
    The bridged time propagates the covariance with ``Phi(g)``, ``Q(g)`` plus the
    variance of the bridging rate times ``g^2`` on the attitude.

The update functions work on any state size n whose first six components are
``[eps, db]``; the calibrating filter (:mod:`toolkit.estimators.ekf_cal`) reuses them.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from toolkit._jit import njit
from toolkit.config import FilterConfig
from toolkit.estimators import engine as E
from toolkit.estimators.measurements import KIND_NADIR, Observation
from toolkit.estimators.runner import FilterSpec, FilterState, initial_state, run_filter
from toolkit.estimators.state import I_GATED_RUN, Common, GyroRows, Hooks, KState, MeasRows
from toolkit.estimators.types import F64, FilterInputs, FilterOutput
from toolkit.rotations import load9, mul9, orthonormalize9, rotvec_to_dcm9, small_rotation9, store9

#: consecutive correction epochs with every observed axis gated before the attitude is reset
RESET_AFTER_GATED_EPOCHS = 5


class EkfParams(NamedTuple):
    """Initial variances, gate and the per-step discrete gyro noise of the EKF."""

    p0_att: float  # initial attitude variance (rad^2)
    p0_bias: float  # initial bias variance (rad^2/s^2)
    gate: float  # NIS gate per scalar update
    qa: float  # per-step Var beta
    qab: float  # per-step Cov(beta, alpha)
    qb: float  # per-step Var alpha


def ekf_params(cfg: FilterConfig) -> EkfParams:
    t = cfg.t_gyro_s
    return EkfParams(
        p0_att=cfg.initial_sigma_attitude_rad**2,
        p0_bias=cfg.initial_sigma_bias_rad_s**2,
        gate=cfg.nis_gate,
        qa=cfg.sigma_v**2 * t + cfg.sigma_u**2 * t**3 / 3.0,
        qab=0.5 * cfg.sigma_u**2 * t**2,
        qb=cfg.sigma_u**2 * t,
    )


# --- covariance pieces (any n >= 6 with [eps, db] first) ------------------------------------


@njit(cache=True, inline="always")
def block9(p: F64, n: int, r0: int, c0: int) -> tuple:
    """The 3x3 block ``P[r0:r0+3, c0:c0+3]`` of the flat n x n ``p`` as a dcm9-like 9-tuple."""
    o = n * r0 + c0
    return (
        p[o], p[o + 1], p[o + 2], p[o + n], p[o + n + 1], p[o + n + 2],
        p[o + 2 * n], p[o + 2 * n + 1], p[o + 2 * n + 2],
    )  # fmt: skip


@njit(cache=True, inline="always")
def propagate_att_bias(p: F64, c: tuple, t: float, qa: float, qab: float, qb: float) -> None:
    """``P = Phi P Phi^T + Q`` with ``Phi = [[C, -t I], [0, I]]`` on the 6x6 ``p`` (blocks, eq. 70).

    With ``P = [[A, X], [X^T, D]]``: ``A' = C A C^T - t (C X + (C X)^T) + t^2 D + qa I``,
    ``X' = C X - t D - qab I``, ``D' = D + qb I``; ``Q`` is the discrete gyro noise of
    eq. 69 (the bias error is b_hat - b, hence -qab). ``c`` is a 9-tuple, the blocks
    live in registers.
    """
    ca = mul9(c, block9(p, 6, 0, 0))
    w = mul9(c, block9(p, 6, 0, 3))
    d = block9(p, 6, 3, 3)
    t2 = t * t
    for i in range(3):
        for j in range(i, 3):
            a = (
                ca[3 * i] * c[3 * j]
                + ca[3 * i + 1] * c[3 * j + 1]
                + ca[3 * i + 2] * c[3 * j + 2]
                - t * (w[3 * i + j] + w[3 * j + i])
                + t2 * d[3 * i + j]
            )
            if i == j:
                a += qa
            p[6 * i + j] = a
            p[6 * j + i] = a
    for i in range(3):
        for j in range(3):
            x = w[3 * i + j] - t * d[3 * i + j]
            if i == j:
                x -= qab
            p[6 * i + 3 + j] = x
            p[6 * (3 + j) + i] = x
    for i in range(3):
        p[6 * (3 + i) + 3 + i] += qb


@njit(cache=True)
def scalar_update(
    p: F64, xh: F64, i: int, r: float, rvar: float, gate: float, gain: F64, mm: F64
) -> tuple[bool, float, float]:
    """Scalar update of body axis i, ``h = -e_i`` (r ~ nu - eps), Joseph form; returns
    (accepted, innovation, S). ``P = (I - K h) P (I - K h)^T + K R K^T``: more robust to
    rounding than ``P - K h P`` and valid for any K. ``gain`` (n,), ``mm`` (n*n) scratch."""
    n = xh.shape[0]
    innov = r + xh[i]  # r - h x_hat with h x_hat = -x_hat_i
    s = p[(n + 1) * i] + rvar
    if innov * innov > gate * s:
        return False, innov, s
    for j in range(n):
        gain[j] = -p[n * j + i] / s
    for j in range(n):
        xh[j] += gain[j] * innov
    # M = (I - K h) P = P + K P[i, :]
    for j in range(n):
        for l in range(n):
            mm[n * j + l] = p[n * j + l] + gain[j] * p[n * i + l]
    # P = M (I - K h)^T + R K K^T = M + M[:, i] K^T + R K K^T, symmetrised
    for j in range(n):
        for l in range(j, n):
            a = 0.5 * (
                mm[n * j + l] + mm[n * l + j] + mm[n * j + i] * gain[l] + mm[n * l + i] * gain[j]
            )
            a += rvar * gain[j] * gain[l]
            p[n * j + l] = a
            p[n * l + j] = a
    return True, innov, s


@njit(cache=True)
def direction_update(
    p: F64,
    xh: F64,
    v0: float,
    v1: float,
    v2: float,
    r: float,
    rvar: float,
    gate: float,
    gain: F64,
    mm: F64,
) -> tuple[bool, float, float]:
    """Scalar update of the attitude error along the unit body direction ``v``: the residual
    ``r = v . r_vec ~ v . (nu - eps)``, ``h = [-v^T, 0]``, Joseph form as
    :func:`scalar_update`; returns (accepted, innovation, S)."""
    n = xh.shape[0]
    innov = r + v0 * xh[0] + v1 * xh[1] + v2 * xh[2]
    for j in range(n):
        gain[j] = p[n * j] * v0 + p[n * j + 1] * v1 + p[n * j + 2] * v2  # P h^T = -this
    s = v0 * gain[0] + v1 * gain[1] + v2 * gain[2] + rvar
    if innov * innov > gate * s:
        return False, innov, s
    for j in range(n):
        gain[j] = -gain[j] / s
    for j in range(n):
        xh[j] += gain[j] * innov
    # M = (I - K h) P = P + K (v^T P[0:3, :])
    for j in range(n):
        for l in range(n):
            hp = v0 * p[l] + v1 * p[n + l] + v2 * p[2 * n + l]
            mm[n * j + l] = p[n * j + l] + gain[j] * hp
    # P = M (I - K h)^T + R K K^T = M + (M[:, 0:3] v) K^T + R K K^T, symmetrised
    for j in range(n):
        mj = v0 * mm[n * j] + v1 * mm[n * j + 1] + v2 * mm[n * j + 2]
        for l in range(j, n):
            ml = v0 * mm[n * l] + v1 * mm[n * l + 1] + v2 * mm[n * l + 2]
            a = 0.5 * (mm[n * j + l] + mm[n * l + j] + mj * gain[l] + ml * gain[j])
            a += rvar * gain[j] * gain[l]
            p[n * j + l] = a
            p[n * l + j] = a
    return True, innov, s


@njit(cache=True)
def nadir_update(
    p: F64,
    xh: F64,
    r: F64,
    nh: F64,
    cp: Common,
    gate: float,
    m: int,
    mo: MeasRows,
    gain: F64,
    mm: F64,
) -> tuple[float, int]:
    """Yaw missing: the horizon angles observe the attitude error perpendicular to the nadir
    ``n_hat`` (2 dof, ``r`` = r_perp of the measurement model), at any attitude.

    Two scalar updates along the directions ``v_1, v_2`` perpendicular to ``n_hat`` in
    which the body-axis sensor noise ``diag(sigma_n^2)`` is uncorrelated, each with
    ``R = v^T diag(sigma_n^2) v + sigma_e^2``. Reported per axis (roll, pitch): the body
    components of ``r_perp`` and their prior sigma; a gated direction flags the measured
    axis it is closest to. Returns (NIS, dof).
    """
    n = xh.shape[0]
    n0 = nh[0]
    n1 = nh[1]
    n2 = nh[2]
    nn = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    n0 /= nn
    n1 /= nn
    n2 /= nn
    # u1 = unit(n x e_j), j the axis least aligned with n; u2 = n x u1
    if abs(n0) <= abs(n1) and abs(n0) <= abs(n2):
        a0, a1, a2 = 0.0, n2, -n1
    elif abs(n1) <= abs(n2):
        a0, a1, a2 = -n2, 0.0, n0
    else:
        a0, a1, a2 = n1, -n0, 0.0
    an = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    a0 /= an
    a1 /= an
    a2 /= an
    c0 = n1 * a2 - n2 * a1
    c1 = n2 * a0 - n0 * a2
    c2 = n0 * a1 - n1 * a0
    q0 = cp.sigma_n[0] * cp.sigma_n[0]
    q1 = cp.sigma_n[1] * cp.sigma_n[1]
    q2 = cp.sigma_n[2] * cp.sigma_n[2]
    se2 = cp.sigma_e * cp.sigma_e
    # rotate (u1, u2) so the sensor noise is diagonal (2x2 symmetric eigenvectors)
    naa = q0 * a0 * a0 + q1 * a1 * a1 + q2 * a2 * a2
    ncc = q0 * c0 * c0 + q1 * c1 * c1 + q2 * c2 * c2
    nac = q0 * a0 * c0 + q1 * a1 * c1 + q2 * a2 * c2
    ang = 0.5 * math.atan2(2.0 * nac, naa - ncc)
    ca = math.cos(ang)
    sa = math.sin(ang)
    # reported prior sigma of the body components of r_perp: P_perp (P_att + R) P_perp
    for i in range(2):
        mo.innov[m, i] = r[i]
    for i in range(2):
        ei0 = (1.0 if i == 0 else 0.0) - n0 * (n0 if i == 0 else n1)
        ei1 = (1.0 if i == 1 else 0.0) - n1 * (n0 if i == 0 else n1)
        ei2 = -n2 * (n0 if i == 0 else n1)
        v = q0 * ei0 * ei0 + q1 * ei1 * ei1 + q2 * ei2 * ei2 + se2
        for x in range(3):
            ex = ei0 if x == 0 else (ei1 if x == 1 else ei2)
            for y in range(3):
                ey = ei0 if y == 0 else (ei1 if y == 1 else ei2)
                v += ex * p[n * x + y] * ey
        mo.isig[m, i] = math.sqrt(v)
    nis = 0.0
    dof = 0
    for d in range(2):
        if d == 0:
            v0, v1, v2 = ca * a0 + sa * c0, ca * a1 + sa * c1, ca * a2 + sa * c2
        else:
            v0, v1, v2 = -sa * a0 + ca * c0, -sa * a1 + ca * c1, -sa * a2 + ca * c2
        rv = q0 * v0 * v0 + q1 * v1 * v1 + q2 * v2 * v2 + se2
        rd = v0 * r[0] + v1 * r[1] + v2 * r[2]
        ok, innov, s = direction_update(p, xh, v0, v1, v2, rd, rv, gate, gain, mm)
        if ok:
            nis += innov * innov / s
            dof += 1
        else:
            mo.rejected[m, 0 if abs(v0) >= abs(v1) else 1] = True
    return nis, dof


@njit(cache=True)
def update(
    p: F64, n: int, cp: Common, gate: float, obs: Observation, m: int, mo: MeasRows
) -> tuple[F64, int]:
    """Sequential gated scalar updates of the observation (eqs. 72-73); returns (x_hat (n,), dof).

    The caller applies x_hat: ``C(+) = (I + [eps_hat x]) C(-)``, ``b -= db_hat``, ...
    """
    xh = np.zeros(n)  # the accumulated error estimate
    gain = np.empty(n)  # Kalman gain of one scalar update
    mm = np.empty(n * n)  # (I - K h) P
    se2 = cp.sigma_e * cp.sigma_e
    nis = 0.0
    dof = 0
    nadir = obs.kind[0] == KIND_NADIR
    if nadir:
        nis, dof = nadir_update(p, xh, obs.r, obs.nadir, cp, gate, m, mo, gain, mm)
    else:
        for i in range(3):
            if obs.axis[i] == 0:
                continue
            sn = cp.sigma_n[i]
            # readout error on the accumulated angle is white at each measurement: R = sn^2 + se^2
            ok, innov, s = scalar_update(p, xh, i, obs.r[i], sn * sn + se2, gate, gain, mm)
            mo.innov[m, i] = innov
            mo.isig[m, i] = math.sqrt(s)
            if ok:
                nis += innov * innov / s
                dof += 1
            else:
                mo.rejected[m, i] = True
    if dof > 0:
        mo.used[m] = True
        mo.nis[m] = nis
        mo.dof[m] = dof
    return xh, dof


@njit(cache=True)
def gate_watch(
    st: KState, n: int, p0_att: float, obs: Observation, dof: int, m: int, mo: MeasRows
) -> None:
    """Count epochs where the gate rejected every observed axis; after
    :data:`RESET_AFTER_GATED_EPOCHS` of them reset the attitude to the measurement and its
    covariance to the initial value (module docstring), keeping the bias."""
    if dof > 0:
        st.i[I_GATED_RUN] = 0
        return
    st.i[I_GATED_RUN] += 1
    if st.i[I_GATED_RUN] < RESET_AFTER_GATED_EPOCHS:
        return
    st.i[I_GATED_RUN] = 0
    r = obs.r
    # r ~ nu - eps: rotate the estimate by the whole residual, exactly (it may be large)
    store9(st.C, 0, orthonormalize9(mul9(rotvec_to_dcm9(r[0], r[1], r[2]), load9(st.C, 0))))
    p = st.P
    for a in range(3):
        for b in range(n):
            p[n * a + b] = 0.0
            p[n * b + a] = 0.0
        p[(n + 1) * a] = p0_att
    mo.reset[m] = True


@njit(cache=True, inline="always")
def apply_att_bias(st: KState, xh: F64) -> None:
    """C_true = exp([eps x]) C_hat: remove the estimated error; b_hat -= estimated bias error."""
    store9(st.C, 0, orthonormalize9(small_rotation9(-xh[0], -xh[1], -xh[2], load9(st.C, 0))))
    for i in range(3):
        st.b[i] -= xh[3 + i]


@njit(cache=True, inline="always")
def reset_cov(st: KState, n: int, p0_att: float, p0_bias: float) -> None:
    """P = diag(sigma_att0^2 I, sigma_bias0^2 I, 0...) of the n-state covariance."""
    p = st.P
    for i in range(n * n):
        p[i] = 0.0
    for i in range(3):
        p[(n + 1) * i] = p0_att
        p[(n + 1) * (3 + i)] = p0_bias


@njit(cache=True, inline="always")
def att_bias_sigma_row(st: KState, cp: Common, n: int) -> tuple:
    """Reported 1 sigma: the readout-free state's attitude variance plus the readout's."""
    p = st.P
    se2 = cp.sigma_e * cp.sigma_e
    return (
        math.sqrt(p[0] + se2),
        math.sqrt(p[n + 1] + se2),
        math.sqrt(p[2 * (n + 1)] + se2),
        math.sqrt(p[3 * (n + 1)]),
        math.sqrt(p[4 * (n + 1)]),
        math.sqrt(p[5 * (n + 1)]),
    )


@njit(cache=True, inline="always")
def att_bias_cov_row(st: KState, cp: Common, n: int, mo: MeasRows, m: int) -> None:
    """cov_post of sample m: the [eps, db] block of P, the readout variance added to eps."""
    p = st.P
    se2 = cp.sigma_e * cp.sigma_e
    for a in range(6):
        for b in range(6):
            mo.cov[m, a, b] = p[n * a + b]
    for i in range(3):
        mo.cov[m, i, i] += se2


# --- hooks ---------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def init_cov(st: KState, fp: EkfParams) -> None:
    reset_cov(st, 6, fp.p0_att, fp.p0_bias)


@njit(cache=True, inline="always")
def propagate_cov(
    st: KState, cp: Common, fp: EkfParams, a: tuple, t0: float, t1: float, t2: float
) -> None:
    """P = Phi P Phi^T + Q, Phi = [[C_inc, -T I], [0, I]] (eqs. 68-70)."""
    propagate_att_bias(st.P, a, cp.t_gyro_s, fp.qa, fp.qab, fp.qb)


@njit(cache=True)
def gap_cov(st: KState, cp: Common, fp: EkfParams, cg: tuple, g: float, dvar: float) -> None:
    """Covariance over ``g`` bridged seconds (DCM ``cg``): the gyro noise model over g plus the
    bridging error ``dvar``."""
    sv2 = cp.sigma_v * cp.sigma_v
    su2 = cp.sigma_u * cp.sigma_u
    propagate_att_bias(
        st.P, cg, g, sv2 * g + su2 * g * g * g / 3.0 + dvar, 0.5 * su2 * g * g, su2 * g
    )


@njit(cache=True)
def correct(
    st: KState, cp: Common, fp: EkfParams, obs: Observation, m: int, mo: MeasRows, tm: int
) -> None:
    xh, dof = update(st.P, 6, cp, fp.gate, obs, m, mo)
    if dof > 0:
        apply_att_bias(st, xh)
    gate_watch(st, 6, fp.p0_att, obs, dof, m, mo)


@njit(cache=True, inline="always")
def sigma_row(st: KState, cp: Common, fp: EkfParams, tk: int) -> tuple:
    return att_bias_sigma_row(st, cp, 6)


@njit(cache=True, inline="always")
def meas_row(st: KState, cp: Common, fp: EkfParams, tm: int, mo: MeasRows, m: int) -> None:
    att_bias_cov_row(st, cp, 6, mo, m)


EKF_HOOKS = Hooks(
    init_cov=init_cov,
    increment=E.bias_increment,
    pre_step=E.no_pre_step,
    propagate_cov=propagate_cov,
    gap_cov=gap_cov,
    correct=correct,
    sigma_row=sigma_row,
    meas_row=meas_row,
)


@njit(cache=True)
def ekf_kernel(
    cp: Common,
    fp: EkfParams,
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
    """The engine's event loop with the EKF's hooks."""
    E.run_events(EKF_HOOKS, cp, fp, gyro_t, dth, meas_t, eul, quat, cli, init_cli, st, go, mo)


EKF = FilterSpec(name="ekf", label="EKF", n_cov=6, n_cal=0, params=ekf_params, kernel=ekf_kernel)


def initial_ekf_state(cfg: FilterConfig) -> FilterState:
    """The state before any sample."""
    return initial_state(EKF, cfg)


def run_ekf(
    inputs: FilterInputs,
    cfg: FilterConfig,
    state: FilterState | None = None,
    *,
    consume: bool = False,
) -> tuple[FilterOutput, FilterState]:
    """Run the EKF over ``inputs`` (continuing from ``state``); returns the output and the new state."""
    return run_filter(EKF, inputs, cfg, state, consume=consume)


__all__ = ["EKF", "EkfParams", "ekf_params", "initial_ekf_state", "run_ekf"]
