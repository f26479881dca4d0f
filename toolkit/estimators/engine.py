"""The filter engine: one compiled event loop that serves every filter (docs/model.md, sec. 4).

The loop (:func:`run_events`) owns what all attitude filters share: the gyro step
(eqs. 6-9), the correction-epoch rule, bridging of gyro gaps, initialisation from
the first measurement, the measurement models (:mod:`toolkit.estimators.measurements`)
and the output rows. What differs between filters is a small set of compiled hooks,
bundled in a :class:`Hooks` named tuple and bound at compile time: each filter module
(:mod:`~toolkit.estimators.sskf`, :mod:`~toolkit.estimators.ekf`,
:mod:`~toolkit.estimators.ekf_cal`) compiles its own kernel as
``run_events(ITS_HOOKS, ...)``, so the hooks inline into a loop specialized for it.

Hooks (``st`` the :class:`KState`, ``cp`` the :class:`Common` parameters, ``fp`` the
filter's own parameters)::

    init_cov(st, fp)                          covariance at (re-)initialisation
    increment(st, d0, d1, d2, tg) -> theta    gyro compensation: phi -> theta_hat (eq. 6)
    pre_step(st, c) -> c                      before the increment (SSKF readout take-back)
    propagate_cov(st, cp, fp, a, t0, t1, t2)  after each gyro step (a: the eq. 8 increment)
    gap_cov(st, cp, fp, cg, g, dvar)          over g bridged seconds (cg: the bridging DCM)
    correct(st, cp, fp, obs, m, mo, tm)       the update at a correction epoch (writes st.C)
    sigma_row(st, cp, fp, tk) -> 6 floats     reported 1 sigma (attitude, bias) at gyro time tk
    meas_row(st, cp, fp, tm, mo, m)           covariance (and calibration) at sample m

Inside the kernel ``st`` holds borrowed pointers to the state's arrays
(:func:`toolkit.estimators.state.borrow`): the hooks index it like the arrays.

Conventions
    DCMs are row-major flat (9,) arrays or 9-tuples (:mod:`toolkit.rotations`), passive
    (``C_BI`` maps ECI to body components). Attitude error ``eps`` (body, rad):
    ``C_hat = exp(-[eps x]) C_true``; bias error ``db = b_hat - b``.

Event order inside one call (identical for any split of the input at times):
    for each gyro sample k: every measurement with t_m < t_k (estimate extrapolated
    from the last gyro time to t_m with the smoothed rate), then the propagation over
    increment k (bridging a gap first), then measurements with t_m == t_k, then the
    output row k; measurements after the last gyro sample are processed at the end.
    A run equals the same run over consecutive blocks, bitwise (the resumability
    contract), when the input is split at times.

Speed: the per-gyro-step path holds the DCM in registers (a 9-tuple), calls only
inlined hooks and creates no array views: a call or a view carrying arrays costs a
reference-count round trip (tens of ns), more than the step's maths. Rare events
(correction epochs, initialisation, gaps) call ordinary functions.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from toolkit._jit import njit
from toolkit.estimators import measurements as M
from toolkit.estimators.state import (
    F_GAP,
    F_RD_PENDING,
    I_FLAG,
    I_HAS_RATE,
    I_NEXT_DUE,
    I_NSTEP,
    I_T_CORR,
    I_T_GYRO,
    I_T_INIT,
    I_T_MEAS,
    I_T_STATE,
    RENORM_STEPS,
    Common,
    GyroRows,
    Hooks,
    KState,
    MeasRows,
    borrow,
)
from toolkit.rotations import (
    dcm9_to_quat,
    incremental_dcm9,
    load9,
    mul9,
    mul9_tn,
    orthonormalize9,
    rotvec_to_dcm9,
    store9,
)

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

# --- input checks -----------------------------------------------------------------------------

E_OK = 0
E_GYRO_ORDER = 1
E_GYRO_BEFORE_STATE = 2
E_GYRO_NONFINITE = 3
E_MEAS_ORDER = 4
E_MEAS_BEFORE_STATE = 5
E_MEAS_NONFINITE = 6
E_CLI_NONFINITE = 7
E_INIT_NONFINITE = 8


@njit(cache=True)
def check_inputs(
    gyro_t: I64,
    dth: F64,
    meas_t: I64,
    eul: F64,
    quat: F64,
    cli: F64,
    init_cli: F64,
    ist: I64,
) -> tuple[int, int]:
    """(error code, offending index) for the inputs against the state; (0, -1) when usable.

    An Euler sample needs a finite LVLH frame (``cli``); an inertial-quaternion sample
    does not use it.
    """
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
        for j in range(4):
            if math.isinf(quat[k, j]):
                return E_MEAS_NONFINITE, k
        if not M.is_quaternion(quat, k):
            for a in range(3):
                for b in range(3):
                    if not math.isfinite(cli[k, a, b]):
                        return E_CLI_NONFINITE, k
    return E_OK, -1


# --- shared pieces of the loop ------------------------------------------------------------


@njit(cache=True)
def provisional_init(st: KState, init_cli: F64, t0: int, tg_ns: int) -> None:
    """No measurement yet: start at C_BI = init_C_LI at the start of the first increment, bias 0."""
    for a in range(3):
        for b in range(3):
            st.C[3 * a + b] = init_cli[a, b]
    for i in range(3):
        st.b[i] = 0.0
        st.ema[i] = 0.0
        st.extra[i] = 0.0
        st.i[I_T_CORR + i] = t0 - tg_ns
    st.i[I_FLAG] = 1
    st.i[I_HAS_RATE] = 0
    st.i[I_T_STATE] = t0 - tg_ns


@njit(cache=True)
def bridge(st: KState, g: float, cp: Common) -> tuple[float, tuple]:
    """Rotate the estimate over ``g`` seconds without gyro data, with the smoothed rate.

    Returns the variance this adds to each attitude axis and the bridging DCM. The rate
    error is common to the whole gap, so after a total bridged time G the variance is
    ``Var(rate) G^2`` (increments of it here). Drops a pending SSKF readout correction:
    the increment that would have removed the corrected sample's readout error from the
    accumulated angle is among the lost samples, so that error stays in the estimate and
    the readout part of the correction stays valid.
    """
    f = g / cp.t_gyro_s
    cg = rotvec_to_dcm9(st.ema[0] * f, st.ema[1] * f, st.ema[2] * f)
    store9(st.C, 0, mul9(cg, load9(st.C, 0)))
    for i in range(3):
        st.rd[i] = 0.0
    st.f[F_RD_PENDING] = 0.0
    g0 = st.f[F_GAP]
    st.f[F_GAP] = g0 + g
    return cp.bridge_var * ((g0 + g) * (g0 + g) - g0 * g0), cg


@njit(cache=True)
def bridge_gyro_gap(st: KState, tk: int, cp: Common) -> tuple[float, float, tuple]:
    """Before the increment ending at ``tk``: samples are missing (``t_k - t_state > 1.5 T``),
    rotate over the uncovered time. Returns (seconds, added variance, bridging DCM)."""
    gap = (tk - st.i[I_T_STATE] - cp.tg_ns) * 1e-9
    dvar, cg = bridge(st, gap, cp)
    return gap, dvar, cg


@njit(cache=True)
def bridge_to_measurement(st: KState, tm: int, cp: Common) -> tuple[float, float, tuple]:
    """A measurement inside a gyro gap: bridge whole gyro periods up to within one period of
    ``tm``. Stopping a period short keeps the next increment (which covers the period before
    its own time stamp) from overlapping the bridged time. Returns (bridged seconds, added
    variance, bridging DCM); (0, 0, identity) when no gap is open."""
    tg_ns = cp.tg_ns
    dt = tm - st.i[I_T_STATE]
    nb = (dt + tg_ns - 1) // tg_ns - 1
    if dt <= tg_ns or nb < 1:
        return 0.0, 0.0, incremental_dcm9(0.0, 0.0, 0.0)
    g = nb * tg_ns * 1e-9
    dvar, cg = bridge(st, g, cp)
    st.i[I_T_STATE] += nb * tg_ns
    return g, dvar, cg


@njit(cache=True)
def init_from_measurement(st: KState, tm: int, c_att: tuple, cp: Common) -> None:
    """Initialise C_BI from the first measurement's attitude ``c_att`` (C_att,I), bias 0."""
    if st.i[I_FLAG] == 1:
        # the state refers to the last gyro time: carry the measurement back to it
        f = (tm - st.i[I_T_STATE]) * 1e-9 / cp.t_gyro_s
        s = incremental_dcm9(st.ema[0] * f, st.ema[1] * f, st.ema[2] * f)
        store9(st.C, 0, mul9_tn(s, c_att))
    else:
        store9(st.C, 0, c_att)
        st.i[I_T_STATE] = tm
    for i in range(3):
        st.b[i] = 0.0
        st.extra[i] = 0.0
        st.i[I_T_CORR + i] = tm
    st.i[I_FLAG] = 2
    st.i[I_T_INIT] = tm
    st.i[I_T_MEAS] = tm


@njit(cache=True)
def advance_epoch(st: KState, tm: int, tup_ns: int) -> None:
    """Next epoch on the grid t_init + j T_up, at least T_up/2 after this correction."""
    nd = st.i[I_NEXT_DUE] + tup_ns
    while nd < tm + tup_ns // 2:
        nd += tup_ns
    st.i[I_NEXT_DUE] = nd


@njit(cache=True, inline="always")
def quiet_sample(st: KState, tm: int, tg_ns: int) -> bool:
    """Initialised, no gyro gap open, and not a correction epoch: nothing to do but report.

    The epoch rule (shared by every filter, so they correct at the same samples): a
    correction is due at the first measurement at or after the next epoch, less half
    the last sensor interval (jitter), once initialised, never at the initialising
    sample.
    """
    return (
        st.i[I_FLAG] == 2
        and tm - st.i[I_T_STATE] <= tg_ns
        and tm < st.i[I_NEXT_DUE] - (tm - st.i[I_T_MEAS]) // 2
    )


@njit(cache=True, inline="always")
def correction_due(st: KState, tm: int, nvalid: int) -> bool:
    """The epoch rule of :func:`quiet_sample` for a sample that measured ``nvalid`` axes."""
    return (
        nvalid > 0
        and st.i[I_FLAG] == 2
        and st.i[I_T_INIT] != tm
        and tm >= st.i[I_NEXT_DUE] - (tm - st.i[I_T_MEAS]) // 2
    )


@njit(cache=True, inline="always")
def clear_meas_row(mo: MeasRows, m: int) -> None:
    """Sample ``m``'s output row before any correction."""
    for i in range(3):
        mo.innov[m, i] = np.nan
        mo.isig[m, i] = np.nan
        mo.rejected[m, i] = False
    mo.reset[m] = False
    mo.nis[m] = np.nan
    mo.dof[m] = 0
    mo.used[m] = False


@njit(cache=True, inline="always")
def quat_row(c: tuple, q: F64, k: int) -> None:
    """``q[k]`` = scalar-last quaternion of the dcm9 ``c``."""
    x, y, z, w = dcm9_to_quat(c)
    q[k, 0] = x
    q[k, 1] = y
    q[k, 2] = z
    q[k, 3] = w


@njit(cache=True, inline="always")
def measurement(
    H: Hooks,
    cp: Common,
    fp: object,
    m: int,
    meas_t: I64,
    eul: F64,
    quat: F64,
    cli: F64,
    st: KState,
    mo: MeasRows,
    obs: M.Observation,
) -> None:
    """One attitude sample: initialise, bridge a gap, or correct at an epoch (eqs. 59, 60, 65-67; the corrections: eqs. 22-28 SSKF, 72-76 EKFs)."""
    tm = meas_t[m]
    nvalid = M.observed_axes(eul, quat, m)
    clear_meas_row(mo, m)
    if st.i[I_FLAG] < 2:
        if nvalid > 0:
            init_from_measurement(st, tm, M.initial_attitude(eul, quat, cli, m), cp)
            st.i[I_NEXT_DUE] = tm + cp.tup_ns
            H.init_cov(st, fp)
    elif tm - st.i[I_T_STATE] > cp.tg_ns:
        g, dvar, cg = bridge_to_measurement(st, tm, cp)
        if g > 0.0:
            H.gap_cov(st, cp, fp, cg, g, dvar)
    if correction_due(st, tm, nvalid):
        M.observe(st, cp, tm, eul, quat, cli, m, obs)
        H.correct(st, cp, fp, obs, m, mo, tm)
        advance_epoch(st, tm, cp.tup_ns)
    st.i[I_T_MEAS] = tm
    H.meas_row(st, cp, fp, tm, mo, m)


# --- the event loop -----------------------------------------------------------------------


@njit(cache=True, inline="always")
def run_events(
    H: Hooks,
    cp: Common,
    fp: object,
    gyro_t: I64,
    dth: F64,
    meas_t: I64,
    eul: F64,
    quat: F64,
    cli: F64,
    init_cli: F64,
    st: KState,
    go: GyroRows,
    mo: MeasRows,
) -> None:
    """Fold one filter over one block of inputs, mutating ``st`` (see the module docstring).

    Inlined into each filter's kernel: the hooks in ``H`` are the filter's own and compile
    into this loop.
    """
    st = borrow(st)
    n = gyro_t.shape[0]
    nm = meas_t.shape[0]
    obs = M.new_observation()
    tg = cp.t_gyro_s
    inv_tg = 1.0 / tg
    alpha = cp.ema_alpha
    tg_ns = cp.tg_ns
    c = load9(st.C, 0)
    nstep = st.i[I_NSTEP]  # held in a register, stored back at the end (resumable)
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
            if quiet_sample(st, tm, tg_ns):
                clear_meas_row(mo, m)
                st.i[I_T_MEAS] = tm
                H.meas_row(st, cp, fp, tm, mo, m)
            else:
                store9(st.C, 0, c)
                measurement(H, cp, fp, m, meas_t, eul, quat, cli, st, mo, obs)
                c = load9(st.C, 0)
            m += 1
            if pend < 0:
                continue
        if pend >= 0:
            # output row (after the step's propagation and any correction at its time)
            quat_row(c, go.q, pend)
            # rate estimate theta_hat / T_gyro (eq. 30)
            go.rate[pend, 0] = th0 * inv_tg
            go.rate[pend, 1] = th1 * inv_tg
            go.rate[pend, 2] = th2 * inv_tg
            sa0, sa1, sa2, sb0, sb1, sb2 = H.sigma_row(st, cp, fp, gyro_t[pend])
            go.sigma_att[pend, 0] = sa0
            go.sigma_att[pend, 1] = sa1
            go.sigma_att[pend, 2] = sa2
            go.sigma_bias[pend, 0] = sb0
            go.sigma_bias[pend, 1] = sb1
            go.sigma_bias[pend, 2] = sb2
            for i in range(3):
                go.b[pend, i] = st.b[i]
            pend = -1
            continue
        if k >= n:
            break
        # gyro step k (eqs. 6-9)
        tk = gyro_t[k]
        if st.i[I_FLAG] == 0:
            provisional_init(st, init_cli, tk, tg_ns)
            H.init_cov(st, fp)
            c = load9(st.C, 0)
        if 2 * (tk - st.i[I_T_STATE]) > 3 * tg_ns:
            store9(st.C, 0, c)
            gap, dvar, cg = bridge_gyro_gap(st, tk, cp)
            H.gap_cov(st, cp, fp, cg, gap, dvar)
            c = load9(st.C, 0)
        st.f[F_GAP] = 0.0
        c = H.pre_step(st, c)
        # theta_hat = phi - T b_hat (eq. 6; the calibrating filter: eq. 80)
        th0, th1, th2 = H.increment(st, dth[k, 0], dth[k, 1], dth[k, 2], tg)
        a = incremental_dcm9(th0, th1, th2)
        c = mul9(a, c)  # C_k,I = C_k,k-1 C_k-1,I (eq. 9)
        if st.i[I_HAS_RATE] == 1:
            st.ema[0] = st.ema[0] + alpha * (th0 - st.ema[0])
            st.ema[1] = st.ema[1] + alpha * (th1 - st.ema[1])
            st.ema[2] = st.ema[2] + alpha * (th2 - st.ema[2])
        else:
            st.ema[0] = th0
            st.ema[1] = th1
            st.ema[2] = th2
        st.i[I_HAS_RATE] = 1
        st.i[I_T_STATE] = tk
        st.i[I_T_GYRO] = tk
        nstep += 1
        if nstep >= RENORM_STEPS:
            c = orthonormalize9(c)
            nstep = 0
        H.propagate_cov(st, cp, fp, a, th0, th1, th2)
        pend = k
        k += 1
    store9(st.C, 0, c)
    st.i[I_NSTEP] = nstep


# --- hooks more than one filter uses --------------------------------------------------------


@njit(cache=True, inline="always")
def bias_increment(st: KState, d0: float, d1: float, d2: float, tg: float) -> tuple:
    """``theta_hat = phi - T b_hat`` (eq. 6): the SSKF's and the EKF's gyro compensation."""
    return d0 - tg * st.b[0], d1 - tg * st.b[1], d2 - tg * st.b[2]


@njit(cache=True, inline="always")
def no_pre_step(st: KState, c: tuple) -> tuple:
    return c
