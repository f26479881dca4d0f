"""Compiled per-step kernels of the SSKF and the multiplicative EKF (numba scalar loops).

Everything here works on flat float64/int64 arrays so a whole run and any
sequence of blocks execute exactly the same floating-point operations (the
resumability contract). Each ``@njit(cache=True)`` function's ``.py_func`` is
its pure-Python reference (tests swap every helper for its ``py_func``).

Conventions
    DCMs are row-major flat (9,) arrays, ``c[3*i + j] = C[i, j]``, passive
    (``C_BI`` maps ECI to body components).
    Attitude error ``eps`` (body, rad): ``C_hat = exp(-[eps x]) C_true``; bias
    error ``db = b_hat - b``. One gyro step then gives ``eps' = C_inc eps - T db
    + beta`` and ``db' = db - alpha`` (MODEL.md eqs. 1-5).
    Residual (eq. 22): ``E = C_att C_hat^T ~ I - [r x]``, ``r = 1/2 vex(E^T - E)
    ~ nu - eps``; the SSKF applies ``C(+) = (I - [delta x]) C(-)``.

Speed: the per-gyro-step path holds the DCM in registers (9-tuples) and calls no
function that takes arrays, and creates no array views: on this machine each such call
or view costs a reference-count round trip (tens of ns), more than the step's maths.
Rare events (correction epochs, initialisation, gaps) use the array helpers.

Event order inside one call (identical for any split of the input at times):
    for each gyro sample k: every measurement with t_m < t_k (estimate
    extrapolated from the last gyro time to t_m with the smoothed rate), then
    the propagation over increment k (bridging a gap first), then measurements
    with t_m == t_k, then the output row k; measurements after the last gyro
    sample are processed at the end.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# --- layout of the state arrays (shared by both filters) ------------------------------------
# float state
F_C = 0  # 9: C_hat_BI (row-major)
F_B = 9  # 3: bias estimate (rad/s)
F_EMA = 12  # 3: smoothed bias-corrected increment (rad per gyro period)
F_EXTRA = 15  # 3: variance added by bridged gyro gaps since the axis's last correction (SSKF)
F_P = 18  # 36: EKF covariance of [eps, db], row-major 6x6
F_GAP = 54  # 1: time bridged since the last gyro sample (s)
F_RD = 55  # 3: SSKF readout part of the last correction, removed again by the next gyro step (rad)
F_RDP = 58  # 1: 1.0 while F_RD is pending, else 0.0
N_F = 59
# int state
I_FLAG = 0  # 0 nothing yet, 1 provisional (from init_C_LI), 2 initialised from a measurement
I_HAS_RATE = 1  # EMA holds a rate
I_T_STATE = 2  # time the attitude estimate refers to (ns)
I_T_GYRO = 3  # last gyro sample processed (ns)
I_T_MEAS = 4  # last measurement processed (ns)
I_NEXT_DUE = 5  # next correction epoch (ns)
I_T_CORR = 6  # 3: last correction per axis (ns)
I_T_INIT = 9  # time of the initialising measurement (ns)
I_NSTEP = 10  # gyro steps since the last re-orthonormalisation of C_hat
N_I = 11
#: re-orthonormalise C_hat every this many gyro steps: the second-order increment of eq. 8
#: is orthonormal only to O(|theta|^4 / 4) (C C^T = I + [t x]^4 / 4), which at bench rates
#: (0.2 rad/s, 10 Hz) grows C C^T - I by ~1e-8 per step, 4 % over a day of gyro-only
#: propagation; corrections re-orthonormalise too, but a dropout may last hours
RENORM_STEPS = 64
T_NONE = -(2**62)

# --- parameter vectors -------------------------------------------------------------------
# shared
P_TG = 0  # gyro period (s)
P_TUP = 1  # correction interval (s)
P_SV = 2  # sigma_v
P_SU = 3  # sigma_u
P_SE = 4  # sigma_e
P_SN = 5  # 3: sigma_n per axis
P_BRIDGE = 8  # variance of the smoothed rate per (rad/s)^2 -> bridged angle variance = this * g^2
P_ALPHA = 9  # smoothing factor of the rate EMA
# SSKF
P_GT = 10  # 3: gain_theta
P_GB = 13  # 3: gain_bias
P_PPOST = 16  # 3: P_tt(+)
P_PFWD = 19  # 3: P_fwd
P_PTBF = 22  # 3: P_tb,fwd
P_PBB = 25  # 3: P_bb(+)
P_PTBP = 28  # 3: P_tb(+)
P_GR = 31  # 3: gain_readout (S_e / zeta)^2
# EKF
P_P0A = 10  # initial attitude variance
P_P0B = 11  # initial bias variance
P_GATE = 12  # NIS gate per axis
P_QA = 13  # per-step Var beta
P_QAB = 14  # per-step Cov(beta, alpha)
P_QB = 15  # per-step Var alpha
N_P = 34
# integer parameters
Q_TG_NS = 0
Q_TUP_NS = 1

# error codes of check_inputs
E_OK = 0
E_GYRO_ORDER = 1
E_GYRO_BEFORE_STATE = 2
E_GYRO_NONFINITE = 3
E_MEAS_ORDER = 4
E_MEAS_BEFORE_STATE = 5
E_MEAS_NONFINITE = 6
E_CLI_NONFINITE = 7
E_INIT_NONFINITE = 8


# --- small 3x3 helpers ----------------------------------------------------------------------


@njit(cache=True)
def inc_dcm(t0: float, t1: float, t2: float, out: np.ndarray) -> None:
    """Second-order incremental DCM of eq. 8, ``I - [t x] + (t t^T - |t|^2 I)/2``, into ``out`` (9,)."""
    tt = t0 * t0 + t1 * t1 + t2 * t2
    out[0] = 1.0 + 0.5 * (t0 * t0 - tt)
    out[1] = t2 + 0.5 * t0 * t1
    out[2] = -t1 + 0.5 * t0 * t2
    out[3] = -t2 + 0.5 * t1 * t0
    out[4] = 1.0 + 0.5 * (t1 * t1 - tt)
    out[5] = t0 + 0.5 * t1 * t2
    out[6] = t1 + 0.5 * t2 * t0
    out[7] = -t0 + 0.5 * t2 * t1
    out[8] = 1.0 + 0.5 * (t2 * t2 - tt)


@njit(cache=True)
def rotvec_dcm(t0: float, t1: float, t2: float, out: np.ndarray) -> None:
    """Exact ``exp(-[t x])`` (Rodrigues) into ``out`` (9,): for bridged gaps, where the angle is not small."""
    a2 = t0 * t0 + t1 * t1 + t2 * t2
    if a2 < 1e-12:
        inc_dcm(t0, t1, t2, out)  # second order is exact to rounding here
        return
    a = math.sqrt(a2)
    s = math.sin(a) / a
    c = (1.0 - math.cos(a)) / a2
    out[0] = 1.0 - c * (t1 * t1 + t2 * t2)
    out[1] = s * t2 + c * t0 * t1
    out[2] = -s * t1 + c * t0 * t2
    out[3] = -s * t2 + c * t1 * t0
    out[4] = 1.0 - c * (t0 * t0 + t2 * t2)
    out[5] = s * t0 + c * t1 * t2
    out[6] = s * t1 + c * t2 * t0
    out[7] = -s * t0 + c * t2 * t1
    out[8] = 1.0 - c * (t0 * t0 + t1 * t1)


@njit(cache=True)
def mul33(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """``out = a @ b`` for flat 3x3 (out must not alias a or b)."""
    for i in range(3):
        a0 = a[3 * i]
        a1 = a[3 * i + 1]
        a2 = a[3 * i + 2]
        for j in range(3):
            out[3 * i + j] = a0 * b[j] + a1 * b[3 + j] + a2 * b[6 + j]


@njit(cache=True)
def mul33_tn(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """``out = a.T @ b`` for flat 3x3."""
    for i in range(3):
        for j in range(3):
            out[3 * i + j] = a[i] * b[j] + a[3 + i] * b[3 + j] + a[6 + i] * b[6 + j]


@njit(cache=True)
def mul33_nt(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """``out = a @ b.T`` for flat 3x3."""
    for i in range(3):
        for j in range(3):
            out[3 * i + j] = (
                a[3 * i] * b[3 * j] + a[3 * i + 1] * b[3 * j + 1] + a[3 * i + 2] * b[3 * j + 2]
            )


@njit(cache=True)
def left_mul_c(a: np.ndarray, fs: np.ndarray, tmp: np.ndarray) -> None:
    """State DCM ``C = a @ C`` in place (``fs[F_C:F_C+9]``), without making a view: views cost
    a reference-count round trip each, which dominated the per-step time."""
    for i in range(3):
        a0 = a[3 * i]
        a1 = a[3 * i + 1]
        a2 = a[3 * i + 2]
        for j in range(3):
            tmp[3 * i + j] = a0 * fs[F_C + j] + a1 * fs[F_C + 3 + j] + a2 * fs[F_C + 6 + j]
    for i in range(9):
        fs[F_C + i] = tmp[i]


@njit(cache=True)
def small_rotation_inplace(d0: float, d1: float, d2: float, c: np.ndarray, tmp: np.ndarray) -> None:
    """``c = (I - [d x]) c`` (eq. 26) for a small correction angle ``d`` (rad)."""
    for j in range(3):
        x0 = c[j]
        x1 = c[3 + j]
        x2 = c[6 + j]
        tmp[j] = x0 + d2 * x1 - d1 * x2
        tmp[3 + j] = -d2 * x0 + x1 + d0 * x2
        tmp[6 + j] = d1 * x0 - d0 * x1 + x2
    for i in range(9):
        c[i] = tmp[i]


@njit(cache=True)
def orthonormalize_inplace(c: np.ndarray, tmp: np.ndarray) -> None:
    """One step ``C <- C + (I - C C^T) C / 2``: cheap, quadratically convergent re-orthonormalisation."""
    # tmp[0:9] = I - C C^T
    for i in range(3):
        for j in range(3):
            s = c[3 * i] * c[3 * j] + c[3 * i + 1] * c[3 * j + 1] + c[3 * i + 2] * c[3 * j + 2]
            tmp[3 * i + j] = (1.0 if i == j else 0.0) - s
    for i in range(3):
        for j in range(3):
            tmp[9 + 3 * i + j] = c[3 * i + j] + 0.5 * (
                tmp[3 * i] * c[j] + tmp[3 * i + 1] * c[3 + j] + tmp[3 * i + 2] * c[6 + j]
            )
    for i in range(9):
        c[i] = tmp[9 + i]


@njit(cache=True)
def euler321_to_dcm(phi: float, th: float, psi: float, out: np.ndarray) -> None:
    """``C_BL = R1(phi) R2(theta) R3(psi)`` (3-2-1, passive) into ``out`` (9,)."""
    cf = math.cos(phi)
    sf = math.sin(phi)
    ct = math.cos(th)
    st = math.sin(th)
    cp = math.cos(psi)
    sp = math.sin(psi)
    out[0] = ct * cp
    out[1] = ct * sp
    out[2] = -st
    out[3] = -cf * sp + sf * st * cp
    out[4] = cf * cp + sf * st * sp
    out[5] = sf * ct
    out[6] = sf * sp + cf * st * cp
    out[7] = -sf * cp + cf * st * sp
    out[8] = cf * ct


@njit(cache=True)
def dcm_to_euler321(c: np.ndarray) -> tuple[float, float, float]:
    """Roll, pitch, yaw (rad) of a flat 3-2-1 DCM ``C_BL``."""
    s = -c[2]
    if s > 1.0:
        s = 1.0
    elif s < -1.0:
        s = -1.0
    return math.atan2(c[5], c[8]), math.asin(s), math.atan2(c[1], c[0])


@njit(cache=True)
def shepperd(c: tuple) -> tuple[float, float, float, float]:
    """Scalar-last unit quaternion (w >= 0) of a passive DCM held as a row-major 9-tuple,
    as :func:`toolkit.rotations.dcm_to_quat` (Shepperd's method, same branch choice)."""
    tr = c[0] + c[4] + c[8]
    k0 = 1.0 + 2.0 * c[0] - tr
    k1 = 1.0 + 2.0 * c[4] - tr
    k2 = 1.0 + 2.0 * c[8] - tr
    k3 = 1.0 + tr
    # the largest of 4x^2, 4y^2, 4z^2, 4w^2 keeps the division well conditioned (first on ties)
    idx = 0
    best = k0
    if k1 > best:
        idx = 1
        best = k1
    if k2 > best:
        idx = 2
        best = k2
    if k3 > best:
        idx = 3
        best = k3
    r = math.sqrt(best)
    ri = 1.0 / r
    if idx == 3:
        x, y, z, w = (c[5] - c[7]) * ri, (c[6] - c[2]) * ri, (c[1] - c[3]) * ri, r
    elif idx == 0:
        x, y, z, w = r, (c[1] + c[3]) * ri, (c[2] + c[6]) * ri, (c[5] - c[7]) * ri
    elif idx == 1:
        x, y, z, w = (c[1] + c[3]) * ri, r, (c[5] + c[7]) * ri, (c[6] - c[2]) * ri
    else:
        x, y, z, w = (c[2] + c[6]) * ri, (c[5] + c[7]) * ri, r, (c[1] - c[3]) * ri
    # 0.5 * sign(w), then renormalise (one division)
    f = (-0.5 if w < 0 else 0.5) / math.sqrt(0.25 * (x * x + y * y + z * z + w * w))
    return x * f, y * f, z * f, w * f


@njit(cache=True)
def dcm_to_quat(c: np.ndarray, off: int, q: np.ndarray, k: int) -> None:
    """Row ``q[k]``: quaternion of the flat DCM ``c[off:off+9]`` (see :func:`shepperd`)."""
    quat_row(load9(c, off), q, k)


# --- input checks -----------------------------------------------------------------------


@njit(cache=True)
def check_inputs(
    gyro_t: np.ndarray,
    dth: np.ndarray,
    meas_t: np.ndarray,
    eul: np.ndarray,
    cli: np.ndarray,
    init_cli: np.ndarray,
    ist: np.ndarray,
) -> tuple[int, int]:
    """(error code, offending index) for the inputs against the state; (0, -1) when usable."""
    for i in range(9):
        if not math.isfinite(init_cli.flat[i]):
            return E_INIT_NONFINITE, -1
    last = ist[I_T_GYRO]
    if ist[I_T_MEAS] > last:
        last = ist[I_T_MEAS]
    n = gyro_t.shape[0]
    for k in range(n):
        if k == 0:
            if gyro_t[0] <= last:
                return E_GYRO_BEFORE_STATE, 0
        elif gyro_t[k] <= gyro_t[k - 1]:
            return E_GYRO_ORDER, k
        for j in range(3):
            if not math.isfinite(dth[k, j]):
                return E_GYRO_NONFINITE, k
    m = meas_t.shape[0]
    for k in range(m):
        if k == 0:
            if meas_t[0] <= last:
                return E_MEAS_BEFORE_STATE, 0
        elif meas_t[k] <= meas_t[k - 1]:
            return E_MEAS_ORDER, k
        for j in range(3):
            if math.isinf(eul[k, j]):
                return E_MEAS_NONFINITE, k
        for a in range(3):
            for b in range(3):
                if not math.isfinite(cli[k, a, b]):
                    return E_CLI_NONFINITE, k
    return E_OK, -1


# --- shared propagation and measurement preparation ---------------------------------------


@njit(cache=True)
def provisional_init(
    fs: np.ndarray, ist: np.ndarray, init_cli: np.ndarray, t0: int, tg_ns: int
) -> None:
    """No measurement yet: start at C_BI = init_C_LI at the start of the first increment, bias 0."""
    for a in range(3):
        for b in range(3):
            fs[F_C + 3 * a + b] = init_cli[a, b]
    for i in range(3):
        fs[F_B + i] = 0.0
        fs[F_EMA + i] = 0.0
        fs[F_EXTRA + i] = 0.0
        ist[I_T_CORR + i] = t0 - tg_ns
    ist[I_FLAG] = 1
    ist[I_HAS_RATE] = 0
    ist[I_T_STATE] = t0 - tg_ns


@njit(cache=True)
def bridge(fs: np.ndarray, g: float, par: np.ndarray, s9: np.ndarray, t9: np.ndarray) -> float:
    """Rotate the estimate over ``g`` seconds without gyro data, with the smoothed rate.

    Leaves the bridging DCM in ``s9``; returns the variance this adds to each
    attitude axis: the rate error is common to the whole gap, so after a total
    bridged time G the variance is ``Var(rate) G^2`` (increments of it here).
    Drops a pending SSKF readout correction (``F_RD``, see :func:`sskf_kernel`).
    """
    f = g / par[P_TG]
    rotvec_dcm(fs[F_EMA] * f, fs[F_EMA + 1] * f, fs[F_EMA + 2] * f, s9)
    left_mul_c(s9, fs, t9)
    # SSKF: the increment that would have removed the corrected sample's readout error from
    # the accumulated angle is among the lost samples, so that error stays in the estimate
    # and the readout part of the correction (F_RD) stays valid: nothing left to remove
    for i in range(3):
        fs[F_RD + i] = 0.0
    fs[F_RDP] = 0.0
    g0 = fs[F_GAP]
    fs[F_GAP] = g0 + g
    return par[P_BRIDGE] * ((g0 + g) * (g0 + g) - g0 * g0)


@njit(cache=True)
def bridge_to_measurement(
    fs: np.ndarray,
    ist: np.ndarray,
    tm: int,
    par: np.ndarray,
    ipar: np.ndarray,
    s9: np.ndarray,
    t9: np.ndarray,
) -> tuple[float, float]:
    """A measurement inside a gyro gap: bridge whole gyro periods up to within one period of ``tm``.

    Stopping a period short keeps the next increment (which covers the period
    before its own time stamp) from overlapping the bridged time. Returns
    (bridged seconds, added variance), (0, 0) when no gap is open.
    """
    tg_ns = ipar[Q_TG_NS]
    dt = tm - ist[I_T_STATE]
    if dt <= tg_ns:
        return 0.0, 0.0
    nb = (dt + tg_ns - 1) // tg_ns - 1
    if nb < 1:
        return 0.0, 0.0
    g = nb * tg_ns * 1e-9
    dvar = bridge(fs, g, par, s9, t9)
    ist[I_T_STATE] += nb * tg_ns
    return g, dvar


@njit(cache=True)
def inc_tuple(t0: float, t1: float, t2: float) -> tuple:
    """:func:`inc_dcm` as a 9-tuple: the per-step path keeps it in registers (arrays as
    temporaries force memory round trips because they might alias the state)."""
    tt = t0 * t0 + t1 * t1 + t2 * t2
    return (
        1.0 + 0.5 * (t0 * t0 - tt),
        t2 + 0.5 * t0 * t1,
        -t1 + 0.5 * t0 * t2,
        -t2 + 0.5 * t1 * t0,
        1.0 + 0.5 * (t1 * t1 - tt),
        t0 + 0.5 * t1 * t2,
        t1 + 0.5 * t2 * t0,
        -t0 + 0.5 * t2 * t1,
        1.0 + 0.5 * (t2 * t2 - tt),
    )


@njit(cache=True)
def load9(fs: np.ndarray, off: int) -> tuple:
    """``fs[off:off+9]`` as a tuple (the per-step path keeps the DCM in registers)."""
    return (
        fs[off], fs[off + 1], fs[off + 2], fs[off + 3], fs[off + 4],
        fs[off + 5], fs[off + 6], fs[off + 7], fs[off + 8],
    )  # fmt: skip


@njit(cache=True)
def store9(fs: np.ndarray, off: int, c: tuple) -> None:
    for i in range(9):
        fs[off + i] = c[i]


@njit(cache=True)
def mul_tuple(a: tuple, c: tuple) -> tuple:
    """``a @ c`` for 3x3 matrices held as row-major 9-tuples."""
    return (
        a[0] * c[0] + a[1] * c[3] + a[2] * c[6],
        a[0] * c[1] + a[1] * c[4] + a[2] * c[7],
        a[0] * c[2] + a[1] * c[5] + a[2] * c[8],
        a[3] * c[0] + a[4] * c[3] + a[5] * c[6],
        a[3] * c[1] + a[4] * c[4] + a[5] * c[7],
        a[3] * c[2] + a[4] * c[5] + a[5] * c[8],
        a[6] * c[0] + a[7] * c[3] + a[8] * c[6],
        a[6] * c[1] + a[7] * c[4] + a[8] * c[7],
        a[6] * c[2] + a[7] * c[5] + a[8] * c[8],
    )


@njit(cache=True)
def small_rotation_tuple(d0: float, d1: float, d2: float, c: tuple) -> tuple:
    """:func:`small_rotation_inplace` on a 9-tuple: ``(I - [d x]) c``."""
    return (
        c[0] + d2 * c[3] - d1 * c[6],
        c[1] + d2 * c[4] - d1 * c[7],
        c[2] + d2 * c[5] - d1 * c[8],
        -d2 * c[0] + c[3] + d0 * c[6],
        -d2 * c[1] + c[4] + d0 * c[7],
        -d2 * c[2] + c[5] + d0 * c[8],
        d1 * c[0] - d0 * c[3] + c[6],
        d1 * c[1] - d0 * c[4] + c[7],
        d1 * c[2] - d0 * c[5] + c[8],
    )


@njit(cache=True)
def orthonormalize_tuple(c: tuple) -> tuple:
    """:func:`orthonormalize_inplace` on a 9-tuple: ``C + (I - C C^T) C / 2`` (one Newton step)."""
    e00 = 1.0 - (c[0] * c[0] + c[1] * c[1] + c[2] * c[2])
    e11 = 1.0 - (c[3] * c[3] + c[4] * c[4] + c[5] * c[5])
    e22 = 1.0 - (c[6] * c[6] + c[7] * c[7] + c[8] * c[8])
    e01 = -(c[0] * c[3] + c[1] * c[4] + c[2] * c[5])
    e02 = -(c[0] * c[6] + c[1] * c[7] + c[2] * c[8])
    e12 = -(c[3] * c[6] + c[4] * c[7] + c[5] * c[8])
    return (
        c[0] + 0.5 * (e00 * c[0] + e01 * c[3] + e02 * c[6]),
        c[1] + 0.5 * (e00 * c[1] + e01 * c[4] + e02 * c[7]),
        c[2] + 0.5 * (e00 * c[2] + e01 * c[5] + e02 * c[8]),
        c[3] + 0.5 * (e01 * c[0] + e11 * c[3] + e12 * c[6]),
        c[4] + 0.5 * (e01 * c[1] + e11 * c[4] + e12 * c[7]),
        c[5] + 0.5 * (e01 * c[2] + e11 * c[5] + e12 * c[8]),
        c[6] + 0.5 * (e02 * c[0] + e12 * c[3] + e22 * c[6]),
        c[7] + 0.5 * (e02 * c[1] + e12 * c[4] + e22 * c[7]),
        c[8] + 0.5 * (e02 * c[2] + e12 * c[5] + e22 * c[8]),
    )


@njit(cache=True)
def quat_row(c: tuple, q: np.ndarray, k: int) -> None:
    """``q[k]`` = scalar-last quaternion of the 9-tuple DCM ``c``."""
    x, y, z, w = shepperd(c)
    q[k, 0] = x
    q[k, 1] = y
    q[k, 2] = z
    q[k, 3] = w


@njit(cache=True)
def gyro_step(
    c: tuple,
    e0: float,
    e1: float,
    e2: float,
    d0: float,
    d1: float,
    d2: float,
    b0: float,
    b1: float,
    b2: float,
    tg: float,
    alpha: float,
    has_rate: bool,
) -> tuple:
    """One propagation (eqs. 6-9) on registers: returns (C_k,I, C_inc, theta_hat (3), EMA (3)).

    ``theta_hat = phi - T b_hat``; ``C_k,I = C_{k,k-1} C_{k-1,I}`` with the second-order
    increment; the EMA smooths theta_hat (factor ``alpha``) for bridging and extrapolation.
    """
    t0 = d0 - tg * b0
    t1 = d1 - tg * b1
    t2 = d2 - tg * b2
    a = inc_tuple(t0, t1, t2)
    cn = mul_tuple(a, c)
    if has_rate:
        e0 = e0 + alpha * (t0 - e0)
        e1 = e1 + alpha * (t1 - e1)
        e2 = e2 + alpha * (t2 - e2)
    else:
        e0, e1, e2 = t0, t1, t2
    return cn, a, t0, t1, t2, e0, e1, e2  # fmt: skip


@njit(cache=True)
def bridge_gap(
    fs: np.ndarray,
    ist: np.ndarray,
    tk: int,
    par: np.ndarray,
    ipar: np.ndarray,
    cg: np.ndarray,
    t9: np.ndarray,
) -> tuple[float, float]:
    """Before the increment ending at ``tk``: if samples are missing (``t_k - t_state > 1.5 T``),
    rotate over the uncovered time with the smoothed rate. Returns (seconds, added variance)."""
    tg_ns = ipar[Q_TG_NS]
    dt_ns = tk - ist[I_T_STATE]
    if 2 * dt_ns > 3 * tg_ns:
        gap = (dt_ns - tg_ns) * 1e-9
        return gap, bridge(fs, gap, par, cg, t9)
    return 0.0, 0.0


@njit(cache=True)
def init_from_measurement(
    fs: np.ndarray,
    ist: np.ndarray,
    tm: int,
    e0: float,
    e1: float,
    e2: float,
    cli: np.ndarray,
    par: np.ndarray,
    s9: np.ndarray,
    t9: np.ndarray,
    u9: np.ndarray,
) -> None:
    """Initialise C_BI from the first measurement (missing axes: 0 relative to LVLH), bias 0."""
    euler321_to_dcm(
        0.0 if math.isnan(e0) else e0,
        0.0 if math.isnan(e1) else e1,
        0.0 if math.isnan(e2) else e2,
        s9,
    )
    for a in range(3):
        for b in range(3):
            u9[3 * a + b] = cli[a, b]
    mul33(s9, u9, t9)  # C_att,I = C_BL(meas) C_LI(nav)
    if ist[I_FLAG] == 1:
        # the state refers to the last gyro time: carry the measurement back to it
        f = (tm - ist[I_T_STATE]) * 1e-9 / par[P_TG]
        inc_dcm(fs[F_EMA] * f, fs[F_EMA + 1] * f, fs[F_EMA + 2] * f, s9)
        mul33_tn(s9, t9, u9)
        for i in range(9):
            fs[F_C + i] = u9[i]
    else:
        for i in range(9):
            fs[F_C + i] = t9[i]
        ist[I_T_STATE] = tm
    for i in range(3):
        fs[F_B + i] = 0.0
        fs[F_EXTRA + i] = 0.0
        ist[I_T_CORR + i] = tm
    ist[I_FLAG] = 2
    ist[I_T_INIT] = tm
    ist[I_T_MEAS] = tm  # the caller sets the first epoch I_NEXT_DUE = tm + T_up


@njit(cache=True)
def residual(
    fs: np.ndarray,
    ist: np.ndarray,
    tm: int,
    e0: float,
    e1: float,
    e2: float,
    cli: np.ndarray,
    par: np.ndarray,
    r: np.ndarray,
    s9: np.ndarray,
    t9: np.ndarray,
    u9: np.ndarray,
    v9: np.ndarray,
    nh: np.ndarray,
) -> None:
    """Residual r (eq. 22) of a measurement at ``tm`` against the estimate extrapolated to ``tm``.

    A missing roll or pitch (NaN) takes the estimate's own Euler angle, so it
    contributes (to first order) nothing; the caller does not correct it.

    Yaw missing (eclipse), roll and pitch present: the horizon angles measure the
    nadir direction in body axes, ``n_B = C_BL e_3 = (-s_theta, s_phi c_theta,
    c_phi c_theta)``, whatever the yaw; with ``n_meas = (I - [r x]) n_hat`` the
    observable part of the residual is exactly ``r_perp = n_meas x n_hat``
    (perpendicular to ``n_hat``). This needs no Euler decomposition of the
    estimate, so it holds at any attitude, also near pitch +-90 deg where the
    estimate's roll/yaw split (used by the fill-in above) is arbitrary and the
    residual would carry that arbitrary split. ``n_hat`` is written to ``nh``.
    """
    f = (tm - ist[I_T_STATE]) * 1e-9 / par[P_TG]
    inc_dcm(fs[F_EMA] * f, fs[F_EMA + 1] * f, fs[F_EMA + 2] * f, s9)
    mul33(s9, fs[F_C : F_C + 9], t9)  # C_hat at tm
    for a in range(3):
        for b in range(3):
            u9[3 * a + b] = cli[a, b]
    for i in range(3):
        # estimated nadir (L z axis) in body axes: C_hat_BI (C_LI^T e_3)
        nh[i] = t9[3 * i] * u9[6] + t9[3 * i + 1] * u9[7] + t9[3 * i + 2] * u9[8]
    if math.isnan(e2) and not (math.isnan(e0) or math.isnan(e1)):
        ct = math.cos(e1)
        m0 = -math.sin(e1)
        m1 = math.sin(e0) * ct
        m2 = math.cos(e0) * ct
        r[0] = m1 * nh[2] - m2 * nh[1]
        r[1] = m2 * nh[0] - m0 * nh[2]
        r[2] = m0 * nh[1] - m1 * nh[0]
        return
    if math.isnan(e0) or math.isnan(e1) or math.isnan(e2):
        mul33_nt(t9, u9, v9)  # estimated C_BL
        x0, x1, x2 = dcm_to_euler321(v9)
        if math.isnan(e0):
            e0 = x0
        if math.isnan(e1):
            e1 = x1
        if math.isnan(e2):
            e2 = x2
    euler321_to_dcm(e0, e1, e2, s9)
    mul33(s9, u9, v9)  # C_att,I
    mul33_nt(v9, t9, s9)  # E = C_att,I C_hat_I,n
    r[0] = 0.5 * (s9[5] - s9[7])
    r[1] = 0.5 * (s9[6] - s9[2])
    r[2] = 0.5 * (s9[1] - s9[3])


@njit(cache=True)
def advance_epoch(ist: np.ndarray, tm: int, tup_ns: int) -> None:
    """Next epoch on the grid t_init + j T_up, at least T_up/2 after this correction."""
    nd = ist[I_NEXT_DUE] + tup_ns
    while nd < tm + tup_ns // 2:
        nd += tup_ns
    ist[I_NEXT_DUE] = nd


# --- SSKF -------------------------------------------------------------------------------------


@njit(cache=True)
def sskf_axis_cov(
    dt_ns: int,
    p_post: float,
    p_tb_post: float,
    p_bb: float,
    p_fwd: float,
    p_tb_fwd: float,
    sv2: float,
    su2: float,
    extra: float,
) -> tuple[float, float, float]:
    """Analytic (P_tt, P_tb, P_bb) of one axis ``dt_ns`` after its last correction (paper sign:
    P_tb > 0): the saw-tooth between corrections and the growth across a dropout
    (:func:`toolkit.estimators.steady_state.dropout_variance`). Scalars only: array arguments
    cost a reference-count round trip per call."""
    if dt_ns == 0:
        return p_post, p_tb_post, p_bb
    tau = dt_ns * 1e-9
    ptt = (
        p_fwd
        + tau * (2.0 * p_tb_fwd + tau * p_bb)
        + sv2 * tau
        + su2 / 3.0 * tau * tau * tau
        + extra
    )
    ptb = p_tb_fwd + tau * p_bb + 0.5 * su2 * tau * tau
    return ptt, ptb, p_bb + su2 * tau


@njit(cache=True, inline="always")
def axis_cov_at(fs: np.ndarray, ist: np.ndarray, par: np.ndarray, t: int, i: int) -> tuple:
    su = par[P_SU]
    sv = par[P_SV]
    return sskf_axis_cov(
        t - ist[I_T_CORR + i], par[P_PPOST + i], par[P_PTBP + i], par[P_PBB + i], par[P_PFWD + i],
        par[P_PTBF + i], sv * sv, su * su, fs[F_EXTRA + i],
    )  # fmt: skip


@njit(cache=True, inline="always")
def clear_meas_row(
    m: int,
    e0: float,
    e1: float,
    e2: float,
    m_used: np.ndarray,
    m_innov: np.ndarray,
    m_isig: np.ndarray,
    m_nis: np.ndarray,
    m_dof: np.ndarray,
) -> int:
    """Reset sample ``m``'s output row (no correction yet); returns how many axes it measured."""
    for i in range(3):
        m_innov[m, i] = np.nan
        m_isig[m, i] = np.nan
    m_nis[m] = np.nan
    m_dof[m] = 0
    m_used[m] = False
    return (
        (0 if math.isnan(e0) else 1) + (0 if math.isnan(e1) else 1) + (0 if math.isnan(e2) else 1)
    )


@njit(cache=True, inline="always")
def correction_due(ist: np.ndarray, tm: int, nvalid: int) -> bool:
    """The epoch rule both filters share (so they correct at the same samples).

    Due at the first measurement at or after the next epoch, less half the last
    sensor interval (jitter), once initialised, never at the initialising sample.
    Inlined: the per-sample path makes no call.
    """
    return (
        nvalid > 0
        and ist[I_FLAG] == 2
        and ist[I_T_INIT] != tm
        and tm >= ist[I_NEXT_DUE] - (tm - ist[I_T_MEAS]) // 2
    )


@njit(cache=True)
def sskf_meas(
    m: int,
    meas_t: np.ndarray,
    eul: np.ndarray,
    cli: np.ndarray,
    fs: np.ndarray,
    ist: np.ndarray,
    par: np.ndarray,
    ipar: np.ndarray,
    m_used: np.ndarray,
    m_innov: np.ndarray,
    m_isig: np.ndarray,
    m_nis: np.ndarray,
    m_dof: np.ndarray,
    m_cov: np.ndarray,
    sc: np.ndarray,
) -> None:
    """One attitude-sensor sample through the SSKF: initialise, or correct per axis at an epoch (eqs. 22-28)."""
    tm = meas_t[m]
    e0 = eul[m, 0]
    e1 = eul[m, 1]
    e2 = eul[m, 2]
    nvalid = clear_meas_row(m, e0, e1, e2, m_used, m_innov, m_isig, m_nis, m_dof)
    r = sc[36:39]
    if ist[I_FLAG] < 2:
        if nvalid > 0:
            init_from_measurement(
                fs, ist, tm, e0, e1, e2, cli[m], par, sc[0:9], sc[9:18], sc[18:27]
            )
            ist[I_NEXT_DUE] = tm + ipar[Q_TUP_NS]
    elif tm - ist[I_T_STATE] > ipar[Q_TG_NS]:
        g, dvar = bridge_to_measurement(fs, ist, tm, par, ipar, sc[0:9], sc[9:18])
        if g > 0.0:
            for i in range(3):
                fs[F_EXTRA + i] += dvar
    if correction_due(ist, tm, nvalid):
        residual(
            fs, ist, tm, e0, e1, e2, cli[m], par, r, sc[0:9], sc[9:18], sc[18:27], sc[27:36],
            sc[42:45],
        )  # fmt: skip
        nis = 0.0
        d = sc[39:42]
        nadir = math.isnan(e2) and nvalid == 2
        for i in range(3):
            d[i] = 0.0
            if math.isnan(eul[m, i]):
                if nadir:
                    # r_perp's yaw component is observed (it is the part of the tilt that
                    # the body z axis carries at large attitudes, ~0 when Earth pointing):
                    # correct it, but the axis's sigma keeps growing (conservative)
                    d[i] = par[P_GT + i] * r[i]
                    fs[F_B + i] -= par[P_GB + i] * r[i]
                    fs[F_RD + i] += par[P_GR + i] * r[i]
                    fs[F_RDP] = 1.0
                continue
            ptt, ptb, pbb = axis_cov_at(fs, ist, par, tm, i)
            sn = par[P_SN + i]
            s = ptt + sn * sn
            m_innov[m, i] = r[i]
            m_isig[m, i] = math.sqrt(s)
            nis += r[i] * r[i] / s
            d[i] = par[P_GT + i] * r[i]  # delta_i = (1 - zeta^-2) r_i (eq. 24)
            fs[F_B + i] -= par[P_GB + i] * r[i]  # eq. 25
            # readout part (S_e/zeta)^2 r_i of the correction: it corrects the current
            # sample's readout error, which the next increment removes from the accumulated
            # angle by itself, so the next gyro step takes this part back (sskf_kernel)
            fs[F_RD + i] += par[P_GR + i] * r[i]
            fs[F_RDP] = 1.0
            ist[I_T_CORR + i] = tm
            fs[F_EXTRA + i] = 0.0
        small_rotation_inplace(d[0], d[1], d[2], fs[F_C : F_C + 9], sc[0:9])
        orthonormalize_inplace(fs[F_C : F_C + 9], sc[0:18])
        m_used[m] = True
        m_nis[m] = nis
        m_dof[m] = nvalid
        advance_epoch(ist, tm, ipar[Q_TUP_NS])
    ist[I_T_MEAS] = tm
    for i in range(3):
        ptt, ptb, pbb = axis_cov_at(fs, ist, par, tm, i)
        m_cov[m, i, i] = ptt
        # filter error state [eps, b_hat - b]: the cross term has the opposite sign
        m_cov[m, i, 3 + i] = -ptb
        m_cov[m, 3 + i, i] = -ptb
        m_cov[m, 3 + i, 3 + i] = pbb


@njit(cache=True)
def sskf_kernel(
    gyro_t: np.ndarray,
    dth: np.ndarray,
    meas_t: np.ndarray,
    eul: np.ndarray,
    cli: np.ndarray,
    init_cli: np.ndarray,
    par: np.ndarray,
    ipar: np.ndarray,
    fs: np.ndarray,
    ist: np.ndarray,
    o_q: np.ndarray,
    o_b: np.ndarray,
    o_sa: np.ndarray,
    o_sb: np.ndarray,
    o_rate: np.ndarray,
    m_used: np.ndarray,
    m_innov: np.ndarray,
    m_isig: np.ndarray,
    m_nis: np.ndarray,
    m_dof: np.ndarray,
    m_cov: np.ndarray,
) -> None:
    """Fold the SSKF over one block of inputs, mutating the state ``fs``/``ist`` (see module doc).

    One event loop, everything on the per-step path written out here: C_hat is held in
    registers (a 9-tuple) and the common measurement (not an epoch) is handled inline;
    only rare events (epochs, initialisation, gaps) call helpers, because a call or a
    view carrying arrays costs reference-count round trips that would dominate the step.
    """
    n = gyro_t.shape[0]
    nm = meas_t.shape[0]
    sc = np.zeros(64)
    t9 = np.zeros(9)
    cg = np.zeros(9)
    tg = par[P_TG]
    inv_tg = 1.0 / tg
    alpha = par[P_ALPHA]
    sv2 = par[P_SV] * par[P_SV]
    su2 = par[P_SU] * par[P_SU]
    su2_3 = su2 / 3.0
    tg_ns = ipar[Q_TG_NS]
    c = load9(fs, F_C)
    nstep = ist[I_NSTEP]  # held in a register, stored back at the end (resumable)
    th0 = 0.0
    th1 = 0.0
    th2 = 0.0
    k = 0
    m = 0
    pend = -1  # gyro row propagated, its output written after a measurement at the same time
    while True:
        if pend >= 0:
            do_meas = m < nm and meas_t[m] == gyro_t[pend]
        else:
            do_meas = m < nm and (k >= n or meas_t[m] < gyro_t[k])
        if do_meas:
            tm = meas_t[m]
            if (
                ist[I_FLAG] == 2
                and tm - ist[I_T_STATE] <= tg_ns
                and tm < ist[I_NEXT_DUE] - (tm - ist[I_T_MEAS]) // 2
            ):
                # initialised, no gap open, not an epoch: no correction, report the state
                for i in range(3):
                    m_innov[m, i] = np.nan
                    m_isig[m, i] = np.nan
                m_nis[m] = np.nan
                m_dof[m] = 0
                m_used[m] = False
                ist[I_T_MEAS] = tm
                for i in range(3):
                    ptt, ptb, pbb = sskf_axis_cov(
                        tm - ist[I_T_CORR + i], par[P_PPOST + i], par[P_PTBP + i], par[P_PBB + i],
                        par[P_PFWD + i], par[P_PTBF + i], sv2, su2, fs[F_EXTRA + i],
                    )  # fmt: skip
                    m_cov[m, i, i] = ptt
                    # filter error state [eps, b_hat - b]: the cross term has the opposite sign
                    m_cov[m, i, 3 + i] = -ptb
                    m_cov[m, 3 + i, i] = -ptb
                    m_cov[m, 3 + i, 3 + i] = pbb
            else:
                store9(fs, F_C, c)
                sskf_meas(
                    m,
                    meas_t,
                    eul,
                    cli,
                    fs,
                    ist,
                    par,
                    ipar,
                    m_used,
                    m_innov,
                    m_isig,
                    m_nis,
                    m_dof,
                    m_cov,
                    sc,
                )
                c = load9(fs, F_C)
            m += 1
            if pend < 0:
                continue
        if pend >= 0:
            # output row (after the step's propagation and any correction at its time)
            tk = gyro_t[pend]
            quat_row(c, o_q, pend)
            # rate estimate theta_hat / T_gyro (eq. 29)
            o_rate[pend, 0] = th0 * inv_tg
            o_rate[pend, 1] = th1 * inv_tg
            o_rate[pend, 2] = th2 * inv_tg
            for i in range(3):
                o_b[pend, i] = fs[F_B + i]
                if tk == ist[I_T_CORR + i]:
                    o_sa[pend, i] = math.sqrt(par[P_PPOST + i])
                    o_sb[pend, i] = math.sqrt(par[P_PBB + i])
                else:
                    # saw-tooth / dropout growth since the axis's last correction (dropout_variance)
                    tau = (tk - ist[I_T_CORR + i]) * 1e-9
                    v = (
                        par[P_PFWD + i]
                        + tau * (2.0 * par[P_PTBF + i] + tau * par[P_PBB + i])
                        + sv2 * tau
                        + su2_3 * tau * tau * tau
                        + fs[F_EXTRA + i]
                    )
                    o_sa[pend, i] = math.sqrt(v)
                    o_sb[pend, i] = math.sqrt(par[P_PBB + i] + su2 * tau)
            pend = -1
            continue
        if k >= n:
            break
        # gyro step k (eqs. 6-9)
        tk = gyro_t[k]
        if ist[I_FLAG] == 0:
            provisional_init(fs, ist, init_cli, tk, tg_ns)
            c = load9(fs, F_C)
        if 2 * (tk - ist[I_T_STATE]) > 3 * tg_ns:
            store9(fs, F_C, c)
            gap, dvar = bridge_gap(fs, ist, tk, par, ipar, cg, t9)
            for i in range(3):
                fs[F_EXTRA + i] += dvar
            c = load9(fs, F_C)
        fs[F_GAP] = 0.0
        if fs[F_RDP] != 0.0:
            # the paper's gain vector [1 - zeta^-2, S_u/(zeta T), (S_e/zeta)^2]: this increment
            # carries e_k+1 - e_k, removing the corrected sample's readout error e_k itself,
            # so the part of the last correction that estimated it is taken back; net carried
            # forward: 1 - (1 + S_e^2) zeta^-2 of r (what P_fwd / dropout_variance assume)
            c = orthonormalize_tuple(
                small_rotation_tuple(-fs[F_RD], -fs[F_RD + 1], -fs[F_RD + 2], c)
            )
            for i in range(3):
                fs[F_RD + i] = 0.0
            fs[F_RDP] = 0.0
        c, a, th0, th1, th2, e0, e1, e2 = gyro_step(
            c, fs[F_EMA], fs[F_EMA + 1], fs[F_EMA + 2], dth[k, 0], dth[k, 1], dth[k, 2],
            fs[F_B], fs[F_B + 1], fs[F_B + 2], tg, alpha, ist[I_HAS_RATE] == 1,
        )  # fmt: skip
        fs[F_EMA] = e0
        fs[F_EMA + 1] = e1
        fs[F_EMA + 2] = e2
        ist[I_HAS_RATE] = 1
        ist[I_T_STATE] = tk
        ist[I_T_GYRO] = tk
        nstep += 1
        if nstep >= RENORM_STEPS:
            c = orthonormalize_tuple(c)
            nstep = 0
        pend = k
        k += 1
    store9(fs, F_C, c)
    ist[I_NSTEP] = nstep


# --- EKF --------------------------------------------------------------------------------------


@njit(cache=True)
def ekf_reset_cov(fs: np.ndarray, par: np.ndarray) -> None:
    """P = diag(sigma_att0^2 I, sigma_bias0^2 I)."""
    for i in range(36):
        fs[F_P + i] = 0.0
    for i in range(3):
        fs[F_P + 7 * i] = par[P_P0A]
        fs[F_P + 7 * (3 + i)] = par[P_P0B]


@njit(cache=True)
def block9(p: np.ndarray, r0: int, c0: int) -> tuple:
    """The 3x3 block ``P[r0:r0+3, c0:c0+3]`` of the flat 6x6 ``p`` as a row-major 9-tuple."""
    o = 6 * r0 + c0
    return (
        p[o], p[o + 1], p[o + 2], p[o + 6], p[o + 7], p[o + 8], p[o + 12], p[o + 13], p[o + 14],
    )  # fmt: skip


@njit(cache=True)
def ekf_propagate_cov(p: np.ndarray, c: tuple, t: float, qa: float, qab: float, qb: float) -> None:
    """``P = Phi P Phi^T + Q`` with ``Phi = [[C, -t I], [0, I]]`` (blocks, no 6x6 products).

    With ``P = [[A, X], [X^T, D]]``: ``A' = C A C^T - t (C X + (C X)^T) + t^2 D + qa I``,
    ``X' = C X - t D - qab I``, ``D' = D + qb I``; ``Q`` is the discrete gyro noise
    of eqs. 1-5 (Var beta = qa, Var alpha = qb, Cov(beta, alpha) = qab; the bias
    error is b_hat - b, hence -qab). ``c`` is a 9-tuple, the blocks live in registers.
    """
    ca = mul_tuple(c, block9(p, 0, 0))
    w = mul_tuple(c, block9(p, 0, 3))
    d = block9(p, 3, 3)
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
def ekf_gap_cov(p: np.ndarray, cg: tuple, g: float, dvar: float, par: np.ndarray) -> None:
    """Covariance over ``g`` bridged seconds (DCM ``cg``): the gyro noise model over g plus the bridging error."""
    sv2 = par[P_SV] * par[P_SV]
    su2 = par[P_SU] * par[P_SU]
    ekf_propagate_cov(p, cg, g, sv2 * g + su2 * g * g * g / 3.0 + dvar, 0.5 * su2 * g * g, su2 * g)


@njit(cache=True)
def ekf_scalar_update(
    p: np.ndarray, xh: np.ndarray, i: int, r: float, rvar: float, gate: float, w: np.ndarray
) -> tuple[bool, float, float]:
    """Scalar update of axis i, ``h = -e_i`` (r ~ nu - eps), Joseph form; returns (accepted, innovation, S).

    ``P = (I - K h) P (I - K h)^T + K R K^T``: more robust to rounding than
    ``P - K h P`` and valid for any K.
    """
    innov = r + xh[i]  # r - h x_hat with h x_hat = -x_hat_i
    s = p[7 * i] + rvar
    if innov * innov > gate * s:
        return False, innov, s
    k = w[0:6]
    mm = w[6:42]
    for j in range(6):
        k[j] = -p[6 * j + i] / s
    for j in range(6):
        xh[j] += k[j] * innov
    # M = (I - K h) P = P + K P[i, :]
    for j in range(6):
        for l in range(6):
            mm[6 * j + l] = p[6 * j + l] + k[j] * p[6 * i + l]
    # P = M (I - K h)^T + R K K^T = M + M[:, i] K^T + R K K^T, symmetrised
    for j in range(6):
        for l in range(j, 6):
            a = 0.5 * (mm[6 * j + l] + mm[6 * l + j] + mm[6 * j + i] * k[l] + mm[6 * l + i] * k[j])
            a += rvar * k[j] * k[l]
            p[6 * j + l] = a
            p[6 * l + j] = a
    return True, innov, s


@njit(cache=True)
def ekf_direction_update(
    p: np.ndarray,
    xh: np.ndarray,
    v0: float,
    v1: float,
    v2: float,
    r: float,
    rvar: float,
    gate: float,
    w: np.ndarray,
) -> tuple[bool, float, float]:
    """Scalar update of the attitude error along the unit body direction ``v``: the residual
    ``r = v . r_vec ~ v . (nu - eps)``, ``h = [-v^T, 0]``, Joseph form as
    :func:`ekf_scalar_update`; returns (accepted, innovation, S)."""
    innov = r + v0 * xh[0] + v1 * xh[1] + v2 * xh[2]
    k = w[0:6]
    mm = w[6:42]
    for j in range(6):
        k[j] = p[6 * j] * v0 + p[6 * j + 1] * v1 + p[6 * j + 2] * v2  # P h^T = -this
    s = v0 * k[0] + v1 * k[1] + v2 * k[2] + rvar
    if innov * innov > gate * s:
        return False, innov, s
    for j in range(6):
        k[j] = -k[j] / s
    for j in range(6):
        xh[j] += k[j] * innov
    # M = (I - K h) P = P + K (v^T P[0:3, :])
    for j in range(6):
        for l in range(6):
            hp = v0 * p[l] + v1 * p[6 + l] + v2 * p[12 + l]
            mm[6 * j + l] = p[6 * j + l] + k[j] * hp
    # P = M (I - K h)^T + R K K^T = M + (M[:, 0:3] v) K^T + R K K^T, symmetrised
    for j in range(6):
        mj = v0 * mm[6 * j] + v1 * mm[6 * j + 1] + v2 * mm[6 * j + 2]
        for l in range(j, 6):
            ml = v0 * mm[6 * l] + v1 * mm[6 * l + 1] + v2 * mm[6 * l + 2]
            a = 0.5 * (mm[6 * j + l] + mm[6 * l + j] + mj * k[l] + ml * k[j])
            a += rvar * k[j] * k[l]
            p[6 * j + l] = a
            p[6 * l + j] = a
    return True, innov, s


@njit(cache=True)
def ekf_nadir_update(
    p: np.ndarray,
    xh: np.ndarray,
    r: np.ndarray,
    nh: np.ndarray,
    par: np.ndarray,
    m: int,
    m_innov: np.ndarray,
    m_isig: np.ndarray,
    m_rej: np.ndarray,
    w: np.ndarray,
) -> tuple[float, int]:
    """Yaw missing: the horizon angles observe the attitude error perpendicular to the
    nadir ``n_hat`` (2 dof, ``r`` = r_perp of :func:`residual`), at any attitude.

    Two scalar updates along the directions ``v_1, v_2`` perpendicular to ``n_hat`` in
    which the body-axis sensor noise ``diag(sigma_n^2)`` (MODEL.md: ``C_att = (I - [nu
    x]) C_true``) is uncorrelated, each with ``R = v^T diag(sigma_n^2) v + sigma_e^2``.
    Reported per axis (roll, pitch): the body components of ``r_perp`` and their prior
    sigma; a gated direction flags the measured axis it is closest to. Returns (NIS, dof).
    """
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
    q0 = par[P_SN] * par[P_SN]
    q1 = par[P_SN + 1] * par[P_SN + 1]
    q2 = par[P_SN + 2] * par[P_SN + 2]
    se2 = par[P_SE] * par[P_SE]
    # rotate (u1, u2) so the sensor noise is diagonal (2x2 symmetric eigenvectors)
    naa = q0 * a0 * a0 + q1 * a1 * a1 + q2 * a2 * a2
    ncc = q0 * c0 * c0 + q1 * c1 * c1 + q2 * c2 * c2
    nac = q0 * a0 * c0 + q1 * a1 * c1 + q2 * a2 * c2
    ang = 0.5 * math.atan2(2.0 * nac, naa - ncc)
    ca = math.cos(ang)
    sa = math.sin(ang)
    # reported prior sigma of the body components of r_perp: P_perp (P_att + R) P_perp
    for i in range(2):
        m_innov[m, i] = r[i]
    for i in range(2):
        ei0 = (1.0 if i == 0 else 0.0) - n0 * (n0 if i == 0 else n1)
        ei1 = (1.0 if i == 1 else 0.0) - n1 * (n0 if i == 0 else n1)
        ei2 = -n2 * (n0 if i == 0 else n1)
        v = q0 * ei0 * ei0 + q1 * ei1 * ei1 + q2 * ei2 * ei2 + se2
        for x in range(3):
            ex = ei0 if x == 0 else (ei1 if x == 1 else ei2)
            for y in range(3):
                ey = ei0 if y == 0 else (ei1 if y == 1 else ei2)
                v += ex * p[6 * x + y] * ey
        m_isig[m, i] = math.sqrt(v)
    nis = 0.0
    dof = 0
    for d in range(2):
        if d == 0:
            v0, v1, v2 = ca * a0 + sa * c0, ca * a1 + sa * c1, ca * a2 + sa * c2
        else:
            v0, v1, v2 = -sa * a0 + ca * c0, -sa * a1 + ca * c1, -sa * a2 + ca * c2
        rv = q0 * v0 * v0 + q1 * v1 * v1 + q2 * v2 * v2 + se2
        rd = v0 * r[0] + v1 * r[1] + v2 * r[2]
        ok, innov, s = ekf_direction_update(p, xh, v0, v1, v2, rd, rv, par[P_GATE], w)
        if ok:
            nis += innov * innov / s
            dof += 1
        else:
            m_rej[m, 0 if abs(v0) >= abs(v1) else 1] = True
    return nis, dof


@njit(cache=True)
def ekf_meas(
    m: int,
    meas_t: np.ndarray,
    eul: np.ndarray,
    cli: np.ndarray,
    fs: np.ndarray,
    ist: np.ndarray,
    par: np.ndarray,
    ipar: np.ndarray,
    m_used: np.ndarray,
    m_innov: np.ndarray,
    m_isig: np.ndarray,
    m_nis: np.ndarray,
    m_dof: np.ndarray,
    m_rej: np.ndarray,
    m_cov: np.ndarray,
    sc: np.ndarray,
) -> None:
    """One attitude-sensor sample through the EKF: initialise, or sequential gated scalar updates."""
    tm = meas_t[m]
    e0 = eul[m, 0]
    e1 = eul[m, 1]
    e2 = eul[m, 2]
    nvalid = clear_meas_row(m, e0, e1, e2, m_used, m_innov, m_isig, m_nis, m_dof)
    for i in range(3):
        m_rej[m, i] = False
    r = sc[36:39]
    p = fs[F_P : F_P + 36]
    if ist[I_FLAG] < 2:
        if nvalid > 0:
            init_from_measurement(
                fs, ist, tm, e0, e1, e2, cli[m], par, sc[0:9], sc[9:18], sc[18:27]
            )
            ist[I_NEXT_DUE] = tm + ipar[Q_TUP_NS]
            ekf_reset_cov(fs, par)
    elif tm - ist[I_T_STATE] > ipar[Q_TG_NS]:
        g, dvar = bridge_to_measurement(fs, ist, tm, par, ipar, sc[0:9], sc[9:18])
        if g > 0.0:
            ekf_gap_cov(p, load9(sc, 0), g, dvar, par)
    if correction_due(ist, tm, nvalid):
        nh = sc[100:103]
        residual(
            fs, ist, tm, e0, e1, e2, cli[m], par, r, sc[0:9], sc[9:18], sc[18:27], sc[27:36], nh
        )  # fmt: skip
        xh = sc[40:46]
        for j in range(6):
            xh[j] = 0.0
        se2 = par[P_SE] * par[P_SE]
        nis = 0.0
        dof = 0
        if math.isnan(e2) and nvalid == 2:
            nis, dof = ekf_nadir_update(p, xh, r, nh, par, m, m_innov, m_isig, m_rej, sc[46:100])
        for i in range(3):
            if math.isnan(eul[m, i]) or (math.isnan(e2) and nvalid == 2):
                continue
            sn = par[P_SN + i]
            # readout error on the accumulated angle is white at each measurement: R = sn^2 + se^2
            ok, innov, s = ekf_scalar_update(p, xh, i, r[i], sn * sn + se2, par[P_GATE], sc[46:100])
            m_innov[m, i] = innov
            m_isig[m, i] = math.sqrt(s)
            if ok:
                nis += innov * innov / s
                dof += 1
            else:
                m_rej[m, i] = True
        if dof > 0:
            # C_true = exp([eps x]) C_hat: remove the estimated error; b_hat -= estimated bias error
            small_rotation_inplace(-xh[0], -xh[1], -xh[2], fs[F_C : F_C + 9], sc[0:9])
            orthonormalize_inplace(fs[F_C : F_C + 9], sc[0:18])
            for i in range(3):
                fs[F_B + i] -= xh[3 + i]
            m_used[m] = True
            m_nis[m] = nis
            m_dof[m] = dof
        advance_epoch(ist, tm, ipar[Q_TUP_NS])
    ist[I_T_MEAS] = tm
    se2 = par[P_SE] * par[P_SE]
    for a in range(6):
        for b in range(6):
            m_cov[m, a, b] = p[6 * a + b]
    for i in range(3):
        m_cov[m, i, i] += se2


@njit(cache=True)
def ekf_kernel(
    gyro_t: np.ndarray,
    dth: np.ndarray,
    meas_t: np.ndarray,
    eul: np.ndarray,
    cli: np.ndarray,
    init_cli: np.ndarray,
    par: np.ndarray,
    ipar: np.ndarray,
    fs: np.ndarray,
    ist: np.ndarray,
    o_q: np.ndarray,
    o_b: np.ndarray,
    o_sa: np.ndarray,
    o_sb: np.ndarray,
    o_rate: np.ndarray,
    m_used: np.ndarray,
    m_innov: np.ndarray,
    m_isig: np.ndarray,
    m_nis: np.ndarray,
    m_dof: np.ndarray,
    m_rej: np.ndarray,
    m_cov: np.ndarray,
) -> None:
    """Fold the EKF over one block of inputs, mutating the state ``fs``/``ist`` (see module doc).

    The event loop of :func:`sskf_kernel`; the covariance is propagated in place with
    the block form of Phi (:func:`ekf_propagate_cov`).
    """
    n = gyro_t.shape[0]
    nm = meas_t.shape[0]
    sc = np.zeros(128)
    t9 = np.zeros(9)
    cg = np.zeros(9)
    tg = par[P_TG]
    inv_tg = 1.0 / tg
    alpha = par[P_ALPHA]
    se2 = par[P_SE] * par[P_SE]
    qa = par[P_QA]
    qab = par[P_QAB]
    qb = par[P_QB]
    tg_ns = ipar[Q_TG_NS]
    p = fs[F_P : F_P + 36]
    c = load9(fs, F_C)
    nstep = ist[I_NSTEP]  # held in a register, stored back at the end (resumable)
    th0 = 0.0
    th1 = 0.0
    th2 = 0.0
    k = 0
    m = 0
    pend = -1
    while True:
        if pend >= 0:
            do_meas = m < nm and meas_t[m] == gyro_t[pend]
        else:
            do_meas = m < nm and (k >= n or meas_t[m] < gyro_t[k])
        if do_meas:
            tm = meas_t[m]
            if (
                ist[I_FLAG] == 2
                and tm - ist[I_T_STATE] <= tg_ns
                and tm < ist[I_NEXT_DUE] - (tm - ist[I_T_MEAS]) // 2
            ):
                for i in range(3):
                    m_innov[m, i] = np.nan
                    m_isig[m, i] = np.nan
                    m_rej[m, i] = False
                m_nis[m] = np.nan
                m_dof[m] = 0
                m_used[m] = False
                ist[I_T_MEAS] = tm
                for a_ in range(6):
                    for b_ in range(6):
                        m_cov[m, a_, b_] = p[6 * a_ + b_]
                for i in range(3):
                    m_cov[m, i, i] += se2
            else:
                store9(fs, F_C, c)
                ekf_meas(
                    m,
                    meas_t,
                    eul,
                    cli,
                    fs,
                    ist,
                    par,
                    ipar,
                    m_used,
                    m_innov,
                    m_isig,
                    m_nis,
                    m_dof,
                    m_rej,
                    m_cov,
                    sc,
                )
                c = load9(fs, F_C)
            m += 1
            if pend < 0:
                continue
        if pend >= 0:
            quat_row(c, o_q, pend)
            o_rate[pend, 0] = th0 * inv_tg
            o_rate[pend, 1] = th1 * inv_tg
            o_rate[pend, 2] = th2 * inv_tg
            for i in range(3):
                o_b[pend, i] = fs[F_B + i]
                # reported attitude variance: the readout-free state's plus the readout (see ekf.py)
                o_sa[pend, i] = math.sqrt(p[7 * i] + se2)
                o_sb[pend, i] = math.sqrt(p[7 * (3 + i)])
            pend = -1
            continue
        if k >= n:
            break
        tk = gyro_t[k]
        if ist[I_FLAG] == 0:
            provisional_init(fs, ist, init_cli, tk, tg_ns)
            ekf_reset_cov(fs, par)
            c = load9(fs, F_C)
        if 2 * (tk - ist[I_T_STATE]) > 3 * tg_ns:
            store9(fs, F_C, c)
            gap, dvar = bridge_gap(fs, ist, tk, par, ipar, cg, t9)
            # covariance over the bridged time, plus the error of the rate used to bridge it
            ekf_gap_cov(p, load9(cg, 0), gap, dvar, par)
            c = load9(fs, F_C)
        fs[F_GAP] = 0.0
        c, a, th0, th1, th2, e0, e1, e2 = gyro_step(
            c, fs[F_EMA], fs[F_EMA + 1], fs[F_EMA + 2], dth[k, 0], dth[k, 1], dth[k, 2],
            fs[F_B], fs[F_B + 1], fs[F_B + 2], tg, alpha, ist[I_HAS_RATE] == 1,
        )  # fmt: skip
        fs[F_EMA] = e0
        fs[F_EMA + 1] = e1
        fs[F_EMA + 2] = e2
        ist[I_HAS_RATE] = 1
        ist[I_T_STATE] = tk
        ist[I_T_GYRO] = tk
        nstep += 1
        if nstep >= RENORM_STEPS:
            c = orthonormalize_tuple(c)
            nstep = 0
        # P = Phi P Phi^T + Q, Phi = [[C_inc, -T I], [0, I]]
        ekf_propagate_cov(p, a, tg, qa, qab, qb)
        pend = k
        k += 1
    store9(fs, F_C, c)
    ist[I_NSTEP] = nstep


# --- low-pass filter --------------------------------------------------------------------------


@njit(cache=True)
def lowpass_kernel(
    x: np.ndarray, b0: float, b1: float, a1: float, st: np.ndarray, y: np.ndarray
) -> None:
    """First-order IIR ``y_k = b0 x_k + b1 x_{k-1} - a1 y_{k-1}`` per column; ``st`` = [x_prev(3), y_prev(3)]."""
    n = x.shape[0]
    for k in range(n):
        for j in range(3):
            v = b0 * x[k, j] + b1 * st[j] - a1 * st[3 + j]
            st[j] = x[k, j]
            st[3 + j] = v
            y[k, j] = v
