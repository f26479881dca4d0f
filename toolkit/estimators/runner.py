"""The Python side of the filter engine: a filter's description, its state, and one run call.

A filter is a :class:`FilterSpec`: a name, a label, the size of its covariance, how to
build its parameters from a :class:`~toolkit.config.FilterConfig`, and its compiled
kernel (the engine's event loop with the filter's hooks). :func:`run_filter` checks the
inputs, copies the state, calls the kernel and packs a
:class:`~toolkit.estimators.types.FilterOutput`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from toolkit import NS_PER_S
from toolkit.config import FilterConfig
from toolkit.errors import ConfigError, InputError
from toolkit.estimators import engine as E
from toolkit.estimators import state as S
from toolkit.estimators.types import F64, FilterInputs, FilterOutput

#: smoothing factor of the bias-corrected rate used to bridge gyro gaps and to
#: carry a measurement between gyro samples (about a 1 s window at 10 Hz)
RATE_EMA_ALPHA = 0.1


@dataclass(frozen=True, slots=True)
class FilterSpec:
    """One filter of the engine.

    name     flag and table name (``sskf``, ``ekf``, ``ekf-cal``)
    label    the one display name used in every table, legend and title
    n_cov    size of the error-state covariance (0: analytic, no covariance state)
    n_cal    number of calibration states reported per sample (0: none)
    n_work   size of the filter's scratch in its state
    params   FilterConfig -> the kernel's filter parameters (named tuple)
    kernel   the compiled event loop with this filter's hooks
    """

    name: str
    label: str
    n_cov: int
    n_cal: int
    params: Callable[[FilterConfig], Any]
    kernel: Callable[..., None]
    n_work: int = 0


@dataclass(frozen=True, slots=True)
class FilterState:
    """What a filter carries between calls (never mutated after it is returned, unless it is
    passed to :func:`run_filter` with ``consume``).

    cfg: the settings it was made with; k: the kernel state (:class:`~toolkit.estimators.state.KState`);
    common, params: the parameters computed once from ``cfg``.
    """

    name: str
    cfg: FilterConfig
    k: S.KState
    common: S.Common
    params: Any

    @property
    def initialized(self) -> bool:
        """True once an attitude measurement initialised the estimate."""
        return int(self.k.i[S.I_FLAG]) == 2

    @property
    def C_BI(self) -> F64:
        """Current attitude estimate ``C_BI`` (3, 3), a copy."""
        return self.k.C.reshape(3, 3).copy()

    @property
    def bias_B_rad_s(self) -> F64:
        """Current gyro-bias estimate (3,) rad/s, a copy."""
        return self.k.b.copy()

    @property
    def covariance(self) -> F64:
        """The error-state covariance (n, n), a copy; (0, 0) for the analytic SSKF."""
        n = round(float(np.sqrt(self.k.P.size)))
        return self.k.P.reshape(n, n).copy()


def common_params(cfg: FilterConfig) -> S.Common:
    """The engine's shared parameters (timing, noise, gap bridging) from ``cfg``."""
    tg = cfg.t_gyro_s
    a = RATE_EMA_ALPHA
    return S.Common(
        t_gyro_s=tg,
        t_update_s=cfg.t_update_s,
        tg_ns=round(tg * NS_PER_S),
        tup_ns=round(cfg.t_update_s * NS_PER_S),
        sigma_v=cfg.sigma_v,
        sigma_u=cfg.sigma_u,
        sigma_e=cfg.sigma_e,
        sigma_n=(float(cfg.sigma_n[0]), float(cfg.sigma_n[1]), float(cfg.sigma_n[2])),
        # variance of the smoothed rate: white rate noise (ARW and the telescoped readout of
        # one increment) through an EMA of factor a has variance a / (2 - a) of the input's
        bridge_var=a / (2.0 - a) * (cfg.sigma_v**2 / tg + 2.0 * cfg.sigma_e**2 / tg**2),
        ema_alpha=a,
    )


def initial_state(spec: FilterSpec, cfg: FilterConfig) -> FilterState:
    """The state of ``spec`` before any sample."""
    return FilterState(
        spec.name, cfg, S.new_state(spec.n_cov, spec.n_work), common_params(cfg), spec.params(cfg)
    )


_MESSAGES = {
    E.E_GYRO_ORDER: "gyro channel: gyro_t_ns must be strictly ascending (sample {i}); sort or deduplicate the gyro samples",
    E.E_GYRO_BEFORE_STATE: "gyro channel: the first sample of this block is not later than the samples already "
    "processed; pass blocks in time order, each sample after every sample of the previous block",
    E.E_GYRO_NONFINITE: "gyro channel: gyro_dtheta_B_rad has a non-finite value at sample {i}; drop or repair it",
    E.E_MEAS_ORDER: "attitude-sensor channel: meas_t_ns must be strictly ascending (sample {i})",
    E.E_MEAS_BEFORE_STATE: "attitude-sensor channel: the first measurement of this block is not later than the "
    "samples already processed; split the input at times (every sample at or before the split in one block)",
    E.E_MEAS_NONFINITE: "attitude-sensor channel: a measurement is infinite at sample {i}; use NaN for a missing axis",
    E.E_CLI_NONFINITE: "navigation channel: meas_C_LI has a non-finite value at measurement {i}; repair the navigation data",
    E.E_INIT_NONFINITE: "navigation channel: init_C_LI has a non-finite value",
}


#: dimensions of the arrays prepare() hands to the compiled code (checked before any call:
#: the cached entry points below skip numba's type dispatch, so nothing else would)
_NDIM = (1, 2, 1, 2, 2, 3, 2)
#: compiled entry point of engine.check_inputs, once resolved
_CHECK: list[Callable[..., tuple[int, int]] | None] = [None]


def prepare(inputs: FilterInputs, ints: np.ndarray) -> tuple[np.ndarray, ...]:
    """Contiguous typed arrays of the inputs, checked against each other and the state."""
    gt = np.ascontiguousarray(inputs.gyro_t_ns, dtype=np.int64)
    dth = np.ascontiguousarray(inputs.gyro_dtheta_B_rad, dtype=np.float64)
    mt = np.ascontiguousarray(inputs.meas_t_ns, dtype=np.int64)
    eul = np.ascontiguousarray(inputs.meas_euler_BL_rad, dtype=np.float64)
    quat = (
        np.full((len(mt), 4), np.nan)
        if inputs.meas_q_BI is None
        else np.ascontiguousarray(inputs.meas_q_BI, dtype=np.float64)
    )
    cli = np.ascontiguousarray(inputs.meas_C_LI, dtype=np.float64)
    icli = np.ascontiguousarray(inputs.init_C_LI, dtype=np.float64)
    ndim = (gt.ndim, dth.ndim, mt.ndim, eul.ndim, quat.ndim, cli.ndim, icli.ndim)
    if ndim != _NDIM:
        names = ("gyro_t_ns", "gyro_dtheta_B_rad", "meas_t_ns", "meas_euler_BL_rad", "meas_q_BI")
        bad = [
            f"{n} has {d} dimensions, not {w}"
            for n, d, w in zip((*names, "meas_C_LI", "init_C_LI"), ndim, _NDIM, strict=True)
            if d != w
        ]
        raise InputError("filter inputs: " + "; ".join(bad))
    check = _CHECK[0]
    if check is None:
        code, idx = E.check_inputs(gt, dth, mt, eul, quat, cli, icli, ints)
        if hasattr(E.check_inputs, "overloads"):  # compiled: as for the kernels (run_filter)
            sig = E.check_inputs.signatures[-1]
            _CHECK[0] = E.check_inputs.overloads[sig].entry_point
    else:
        code, idx = check(gt, dth, mt, eul, quat, cli, icli, ints)
    if code != E.E_OK:
        raise InputError(_MESSAGES[code].format(i=idx))
    return gt, dth, mt, eul, quat, cli, icli


#: compiled entry points of the kernels, by kernel (see run_filter)
_ENTRY: dict[str, Callable[..., None]] = {}


def run_filter(
    spec: FilterSpec,
    inputs: FilterInputs,
    cfg: FilterConfig,
    state: FilterState | None = None,
    *,
    consume: bool = False,
) -> tuple[FilterOutput, FilterState]:
    """Run ``spec`` over ``inputs`` (continuing from ``state``); returns the output and the new state.

    ``state`` is left as it was, unless ``consume``: then its arrays are updated in place and
    the returned state shares them (a closed loop that never goes back to an old state saves
    the copy; ``state`` must not be used again).

    Shapes and units are those of :class:`~toolkit.estimators.types.FilterOutput`.
    Raises :class:`~toolkit.errors.InputError` for unusable inputs and
    :class:`~toolkit.errors.ConfigError` for a state made by another filter or with
    another configuration.
    """
    if state is None:
        state = initial_state(spec, cfg)
    elif state.name != spec.name or (state.cfg is not cfg and state.cfg != cfg):
        raise ConfigError(
            f"{spec.name}: the state was made by {state.name} with another filter config; "
            "start a new state"
        )
    st = state.k if consume else S.copy_state(state.k)
    gt, dth, mt, eul, quat, cli, icli = prepare(inputs, st.i)
    go, mo = S.alloc_rows(len(gt), len(mt), spec.n_cal)
    args = (state.common, state.params, gt, dth, mt, eul, quat, cli, icli, st, go, mo)
    kernel = spec.kernel
    entry = _ENTRY.get(id(kernel))
    if entry is not None:
        entry(*args)
    else:
        kernel(*args)
        if hasattr(kernel, "overloads"):  # compiled (a test may pass the pure-Python py_func)
            # later calls skip numba's dispatch: resolving the types of these named tuples
            # costs more than the kernel on a closed-loop tick (5 gyro steps); prepare()
            # fixes the argument types, so the one compiled signature serves every call
            _ENTRY[id(kernel)] = kernel.overloads[kernel.signatures[-1]].entry_point
    out = FilterOutput(
        name=spec.name,
        t_ns=gt,
        q_BI=go.q,
        bias_B_rad_s=go.b,
        sigma_att_rad=go.sigma_att,
        sigma_bias_rad_s=go.sigma_bias,
        rate_BI_B_rad_s=go.rate,
        meas_used=mo.used,
        innovation_rad=mo.innov,
        innovation_sigma_rad=mo.isig,
        nis=mo.nis,
        nis_dof=mo.dof,
        rejected=mo.rejected,
        reset=mo.reset,
        cov_post=mo.cov,
        calibration=mo.cal if spec.n_cal else None,
        calibration_sigma=mo.cal_sigma if spec.n_cal else None,
    )
    return out, FilterState(spec.name, state.cfg, st, state.common, state.params)
