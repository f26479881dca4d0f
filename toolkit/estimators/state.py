"""The state, parameters and output rows every filter of the engine shares (named storage).

Everything the compiled loop touches is a named tuple, so the kernels read ``st.b[i]``
and ``cp.sigma_v`` instead of offsets into one flat buffer. The Python API copies a
state before a call, so a returned state is never mutated.

Why the kernels see the state through borrowed pointers (:func:`borrow`): numba
reference-counts every array handed to a function, inlined or not, and where the
callee branches its pruning cannot remove the atomic increments, which cost more
than a gyro step's arithmetic (measured: 25 ns per array per hook call, against a
step of about 70 ns). A named tuple of raw data pointers to the same arrays has no
reference count; the arrays themselves stay alive, held by the caller, for the whole
kernel call, and no pointer outlives it. Parameters are tuples of scalars for the
same reason.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import types
from numba.extending import intrinsic
from numpy.typing import NDArray

from toolkit._jit import njit

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

# --- the state a filter carries between calls ---------------------------------------------


class KState(NamedTuple):
    """A filter's state (arrays, mutated in place by the kernel; the Python API copies).

    C      (9,)  C_hat_BI, row-major
    b      (3,)  gyro-bias estimate (rad/s)
    ema    (3,)  smoothed bias-corrected increment (rad per gyro period): bridges gaps and
                 carries a measurement between gyro samples
    extra  (3,)  SSKF: variance added by bridged gyro gaps since the axis's last correction
    rd     (3,)  SSKF: readout part of the last correction, taken back by the next gyro step
    ainv   (9,)  inverse of the estimated gyro input-axis matrix (identity unless calibrated)
    cal    (9,)  calibration estimate: scale factors (3), misalignments (6) (zeros unless
                 calibrated; order in :mod:`toolkit.estimators.ekf_cal`)
    P      (n*n,) covariance of the error state (EKF n = 6, EKF-cal n = 15, SSKF n = 0)
    work   (w,)  a filter's own scratch (the calibrating EKF's propagation blocks)
    f      (2,)  floats: F_GAP, F_RD_PENDING
    i      (12,) ints: I_* below
    """

    C: F64
    b: F64
    ema: F64
    extra: F64
    rd: F64
    ainv: F64
    cal: F64
    P: F64
    work: F64
    f: F64
    i: I64


F_GAP = 0  # time bridged since the last gyro sample (s)
F_RD_PENDING = 1  # 1.0 while rd holds a correction to take back, else 0.0
N_F = 2

I_FLAG = 0  # 0 nothing yet, 1 provisional (from init_C_LI), 2 initialised from a measurement
I_HAS_RATE = 1  # ema holds a rate
I_T_STATE = 2  # time the attitude estimate refers to (ns)
I_T_GYRO = 3  # last gyro sample processed (ns)
I_T_MEAS = 4  # last measurement processed (ns)
I_NEXT_DUE = 5  # next correction epoch (ns)
I_T_CORR = 6  # 3: last correction per axis (ns)
I_T_INIT = 9  # time of the initialising measurement (ns)
I_NSTEP = 10  # gyro steps since the last re-orthonormalisation of C_hat
I_GATED_RUN = 11  # consecutive correction epochs whose every observed axis the gate rejected
N_I = 12

#: re-orthonormalise C_hat every this many gyro steps: the second-order increment of eq. 8
#: is orthonormal only to O(|theta|^4 / 4) (C C^T = I + [t x]^4 / 4), which at bench rates
#: (0.2 rad/s, 10 Hz) grows C C^T - I by ~1e-8 per step, 4 % over a day of gyro-only
#: propagation; corrections re-orthonormalise too, but a dropout may last hours
RENORM_STEPS = 64
T_NONE = -(2**62)


def new_state(n_cov: int, n_work: int = 0) -> KState:
    """The state before any sample, with an ``n_cov`` x ``n_cov`` covariance."""
    i = np.full(N_I, T_NONE, dtype=np.int64)
    i[I_FLAG] = 0
    i[I_HAS_RATE] = 0
    i[I_NSTEP] = 0
    i[I_GATED_RUN] = 0
    return KState(
        C=np.zeros(9),
        b=np.zeros(3),
        ema=np.zeros(3),
        extra=np.zeros(3),
        rd=np.zeros(3),
        ainv=np.eye(3).ravel(),
        cal=np.zeros(9),
        P=np.zeros(n_cov * n_cov),
        work=np.zeros(n_work),
        f=np.zeros(N_F),
        i=i,
    )


def copy_state(st: KState) -> KState:
    return KState(*(a.copy() for a in st))


@intrinsic
def _data_ptr(typingctx, arr):  # noqa: ANN001, ANN202 - numba intrinsic signature
    """The data pointer of a contiguous array (no reference count; see the module docstring)."""
    sig = types.CPointer(arr.dtype)(arr)

    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202
        return context.make_array(signature.args[0])(context, builder, args[0]).data

    return sig, codegen


@njit(cache=True, inline="always")
def borrow(st: KState) -> KState:
    """``st`` with each array replaced by its data pointer, for the kernel's duration."""
    return KState(
        _data_ptr(st.C),
        _data_ptr(st.b),
        _data_ptr(st.ema),
        _data_ptr(st.extra),
        _data_ptr(st.rd),
        _data_ptr(st.ainv),
        _data_ptr(st.cal),
        _data_ptr(st.P),
        _data_ptr(st.work),
        _data_ptr(st.f),
        _data_ptr(st.i),
    )


# --- parameters every filter shares ----------------------------------------------------------


class Common(NamedTuple):
    """Timing and noise model (SI) shared by every filter; built once from a FilterConfig.

    bridge_var: variance of the smoothed rate per step^2, so a bridged angle over g
    seconds has variance ``bridge_var * g^2``; ema_alpha: smoothing factor of that rate.
    """

    t_gyro_s: float
    t_update_s: float
    tg_ns: int
    tup_ns: int
    sigma_v: float
    sigma_u: float
    sigma_e: float
    sigma_n: tuple[float, float, float]  # rad, body axes
    bridge_var: float
    ema_alpha: float


# --- outputs --------------------------------------------------------------------------------


class GyroRows(NamedTuple):
    """Per gyro step: q (N,4), b (N,3), sigma_att (N,3), sigma_bias (N,3), rate (N,3)."""

    q: F64
    b: F64
    sigma_att: F64
    sigma_bias: F64
    rate: F64


class MeasRows(NamedTuple):
    """Per attitude sample: used (M,), innov (M,3), isig (M,3), nis (M,), dof (M,),
    rejected (M,3), reset (M,), cov (M,6,6), cal (M,k), cal_sigma (M,k) (k = 0 unless
    calibrating)."""

    used: NDArray[np.bool_]
    innov: F64
    isig: F64
    nis: F64
    dof: I64
    rejected: NDArray[np.bool_]
    reset: NDArray[np.bool_]
    cov: F64
    cal: F64
    cal_sigma: F64


def alloc_rows(n: int, m: int, n_cal: int) -> tuple[GyroRows, MeasRows]:
    # positional: keyword construction of the named tuples costs a closed-loop tick ~1 us
    return (
        GyroRows(
            np.empty((n, 4)),  # q
            np.empty((n, 3)),  # b
            np.empty((n, 3)),  # sigma_att
            np.empty((n, 3)),  # sigma_bias
            np.empty((n, 3)),  # rate
        ),
        # the kernel writes every row of these (engine.clear_meas_row, the meas_row hook);
        # only cov keeps zeros where a filter writes its blocks alone (the SSKF's 2x2)
        MeasRows(
            np.empty(m, dtype=np.bool_),  # used
            np.empty((m, 3)),  # innov
            np.empty((m, 3)),  # isig
            np.empty(m),  # nis
            np.empty(m, dtype=np.int64),  # dof
            np.empty((m, 3), dtype=np.bool_),  # rejected
            np.empty(m, dtype=np.bool_),  # reset
            np.zeros((m, 6, 6)),  # cov
            np.empty((m, n_cal)),  # cal
            np.empty((m, n_cal)),  # cal_sigma
        ),
    )


class Hooks(NamedTuple):
    """A filter's compiled hooks (see the module docstring)."""

    init_cov: object
    increment: object
    pre_step: object
    propagate_cov: object
    gap_cov: object
    correct: object
    sigma_row: object
    meas_row: object
