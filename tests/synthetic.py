"""Synthetic gyro and attitude-sensor data for the estimator tests (independent of toolkit.sim).

Truth: LVLH rotates uniformly about its y axis at the orbital rate
(``omega_LI_L = (0, -n, 0)``, ``C_LI(t) = R2(-n t) C_LI(0)``) and the body
wobbles slowly about LVLH (sinusoidal 3-2-1 Euler angles), so the body is
Earth-pointing-like with small angles. Everything is analytic in t, so the
truth is exact at any time.

Gyro (docs/model.md eqs. 1-5, 49-50, exact discretisation per step T):
    phi_k = theta_k + T b_{k-1} + beta_k + e_k - e_{k-1},   b_k = b_{k-1} + alpha_k
    Var beta = sigma_v^2 T + sigma_u^2 T^3/3, Var alpha = sigma_u^2 T,
    Cov(beta, alpha) = sigma_u^2 T^2/2,  e_k ~ N(0, sigma_e^2) readout on the
    accumulated angle; theta_k is the exact body rotation vector over the step.
Attitude sensor: ``C_att = exp(-[nu x]) C_true`` (= (I - [nu x]) C_true to first
order, kept orthonormal), nu ~ N(0, diag(sigma_n^2)), reported as 3-2-1 Euler
angles of B relative to L; NaN for yaw inside ``yaw_gap_s``.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import numpy as np

from toolkit.config import FilterConfig
from toolkit.estimators.types import FilterInputs
from toolkit.rotations import (
    attitude_error_B,
    dcm_to_euler321,
    dcm_to_rotation_vector,
    euler321_to_dcm,
    quat_to_dcm,
    r2,
    rotation_vector_to_dcm,
)

DEG = np.pi / 180.0
#: paper noise model (docs/model.md sec. 9.1)
PAPER = dict(
    sigma_v=7.27e-6,
    sigma_u=5.0e-10,
    sigma_e=1.0e-6,
    sigma_n=(0.0667 * DEG, 0.1 * DEG, 0.0333 * DEG),
)


@dataclass(frozen=True)
class Synthetic:
    inputs: FilterInputs
    C_BI_true: np.ndarray  # (N, 3, 3) at gyro_t_ns
    bias_true: np.ndarray  # (N, 3) b_k after increment k (rad/s)
    C_BI_true_meas: np.ndarray  # (M, 3, 3) at meas_t_ns
    bias_true_meas: np.ndarray  # (M, 3)
    nu: np.ndarray  # (M, 3) sensor noise drawn


def paper_config(**over: float) -> FilterConfig:
    kw = dict(
        t_gyro_s=0.1,
        t_update_s=3.0,
        initial_sigma_attitude_rad=0.1 * DEG,
        initial_sigma_bias_rad_s=3.0e-6 * DEG,
        nis_gate=16.0,
        **PAPER,
    )
    kw.update(over)
    return FilterConfig(**kw)


def _random_dcm(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    return quat_to_dcm(q / np.linalg.norm(q))


class Truth:
    """Analytic truth: C_LI(t), C_BL(t), C_BI(t) for t in seconds (vectorised)."""

    def __init__(
        self,
        rng: np.random.Generator,
        n_rad_s: float,
        wobble_deg: float,
        euler_offset_deg: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        self.n = n_rad_s
        self.offset = np.asarray(euler_offset_deg, dtype=float) * DEG
        self.c_li0 = _random_dcm(rng)
        self.amp = wobble_deg * DEG * rng.uniform(0.5, 1.0, size=3)
        self.period = rng.uniform(150.0, 600.0, size=3)
        self.phase = rng.uniform(0.0, 2 * np.pi, size=3)

    def c_li(self, t: np.ndarray) -> np.ndarray:
        return r2(-self.n * t) @ self.c_li0

    def c_bl(self, t: np.ndarray) -> np.ndarray:
        ang = self.offset + self.amp * np.sin(2 * np.pi * t[:, None] / self.period + self.phase)
        return euler321_to_dcm(ang)

    def c_bi(self, t: np.ndarray) -> np.ndarray:
        return self.c_bl(t) @ self.c_li(t)


def make_data(
    rng: np.random.Generator,
    *,
    duration_s: float,
    cfg: FilterConfig,
    t_att_s: float = 1.0,
    bias0_rad_s: np.ndarray | None = None,
    n_rad_s: float = 0.0011068,
    wobble_deg: float = 0.5,
    yaw_gap_s: tuple[float, float] | None = None,
    meas_offset_s: float = 0.0,
    truth_noise: dict | None = None,
    euler_offset_deg: tuple[float, float, float] = (0.0, 0.0, 0.0),
    input_axes: np.ndarray | None = None,
) -> Synthetic:
    """One seeded run of gyro and attitude-sensor data (noise per ``truth_noise`` or ``cfg``).

    ``euler_offset_deg``: mean roll, pitch, yaw of the body about LVLH (the wobble is
    added to it), for attitudes far from Earth pointing (e.g. pitch near 90 deg).
    ``input_axes``: the gyro's input-axis matrix A (eq. 3): ``phi = A theta + ...``
    (scale factors on the diagonal, misalignments off it); identity by default.
    """
    noise = dict(sigma_v=cfg.sigma_v, sigma_u=cfg.sigma_u, sigma_e=cfg.sigma_e, sigma_n=cfg.sigma_n)
    if truth_noise:
        noise.update(truth_noise)
    sv, su, se = noise["sigma_v"], noise["sigma_u"], noise["sigma_e"]
    sn = np.asarray(noise["sigma_n"], dtype=float)
    tg = cfg.t_gyro_s
    tg_ns = round(tg * 1e9)
    n = int(round(duration_s / tg))
    truth = Truth(rng, n_rad_s, wobble_deg, euler_offset_deg)
    k = np.arange(n + 1)
    t_grid = k * tg
    c = truth.c_bi(t_grid)
    # exact body rotation over each step: C_{k,k-1} = exp(-[theta x])
    theta = dcm_to_rotation_vector(c[1:] @ np.swapaxes(c[:-1], -1, -2))
    qa = sv**2 * tg + su**2 * tg**3 / 3.0
    qab = su**2 * tg**2 / 2.0
    qb = su**2 * tg
    l11 = np.sqrt(qa)
    l21 = qab / l11 if l11 > 0 else 0.0
    l22 = np.sqrt(max(qb - l21**2, 0.0))
    z1 = rng.normal(size=(n, 3))
    z2 = rng.normal(size=(n, 3))
    beta = l11 * z1
    alpha = l21 * z1 + l22 * z2
    b0 = np.zeros(3) if bias0_rad_s is None else np.asarray(bias0_rad_s, dtype=float)
    bias = b0 + np.cumsum(alpha, axis=0)  # b_k, k = 1..n
    b_prev = np.vstack([b0, bias[:-1]])
    e = se * rng.normal(size=(n + 1, 3))
    a = np.eye(3) if input_axes is None else np.asarray(input_axes, dtype=float)
    phi = theta @ a.T + tg * b_prev + beta + (e[1:] - e[:-1])
    gyro_t = k[1:].astype(np.int64) * tg_ns

    n_per = int(round(t_att_s / tg))
    meas_idx = np.arange(n_per, n + 1, n_per)  # grid indices of the sensor samples
    off_ns = round(meas_offset_s * 1e9)
    meas_t = meas_idx.astype(np.int64) * tg_ns + off_ns
    t_m = meas_t * 1e-9
    c_m = truth.c_bi(t_m)
    c_li_m = truth.c_li(t_m)
    nu = rng.normal(size=(len(meas_t), 3)) * sn
    c_att = rotation_vector_to_dcm(nu) @ c_m
    eul = dcm_to_euler321(c_att @ np.swapaxes(c_li_m, -1, -2))
    if yaw_gap_s is not None:
        gap = (t_m >= yaw_gap_s[0]) & (t_m < yaw_gap_s[1])
        eul[gap, 2] = np.nan
    # bias at the measurement times: the one of the last gyro step at or before
    jm = np.searchsorted(gyro_t, meas_t, side="right") - 1
    bias_m = np.where(jm[:, None] >= 0, bias[np.clip(jm, 0, None)], b0)
    inputs = FilterInputs(
        gyro_t_ns=gyro_t,
        gyro_dtheta_B_rad=phi,
        meas_t_ns=meas_t,
        meas_euler_BL_rad=eul,
        meas_C_LI=c_li_m,
        init_C_LI=truth.c_li(np.array([0.0]))[0],
    )
    return Synthetic(inputs, c[1:], bias, c_m, bias_m, nu)


def attitude_errors(q_BI: np.ndarray, c_true: np.ndarray) -> np.ndarray:
    """Body attitude error (rad), C_est = exp(-[e x]) C_true, (N, 3)."""
    return attitude_error_B(quat_to_dcm(q_BI), c_true)


def slice_inputs(inp: FilterInputs, t_lo_ns: int, t_hi_ns: int) -> FilterInputs:
    """The samples with t_lo < t <= t_hi (a split of the input at times)."""
    g = (inp.gyro_t_ns > t_lo_ns) & (inp.gyro_t_ns <= t_hi_ns)
    m = (inp.meas_t_ns > t_lo_ns) & (inp.meas_t_ns <= t_hi_ns)
    return FilterInputs(
        gyro_t_ns=inp.gyro_t_ns[g],
        gyro_dtheta_B_rad=inp.gyro_dtheta_B_rad[g],
        meas_t_ns=inp.meas_t_ns[m],
        meas_euler_BL_rad=inp.meas_euler_BL_rad[m],
        meas_C_LI=inp.meas_C_LI[m],
        init_C_LI=inp.init_C_LI,
    )


#: modules whose compiled functions make up the filters (the engine, its hooks, the geometry)
KERNEL_MODULES = (
    "toolkit.rotations",
    "toolkit.estimators.state",
    "toolkit.estimators.measurements",
    "toolkit.estimators.engine",
    "toolkit.estimators.sskf",
    "toolkit.estimators.ekf",
    "toolkit.estimators.ekf_cal",
)


@contextlib.contextmanager
def pure_python_kernels():
    """Swap every compiled function of the filter engine for its ``.py_func``.

    ``py_func`` looks its helpers up in the module's globals at call time, so with all
    of them swapped (and the hook tuples rebuilt from py_funcs) the whole fold runs as
    plain Python: the reference the compiled code is compared with. ``borrow`` becomes
    the identity: in Python the hooks index the state's arrays themselves.
    """
    import dataclasses
    import importlib

    from numba.core.registry import CPUDispatcher

    from toolkit.estimators import filters
    from toolkit.estimators.runner import FilterSpec
    from toolkit.estimators.state import Hooks

    saved: list[tuple[object, str, object]] = []
    try:
        for name in KERNEL_MODULES:
            mod = importlib.import_module(name)
            for k, v in list(vars(mod).items()):
                if isinstance(v, CPUDispatcher):
                    saved.append((mod, k, v))
                    setattr(mod, k, v.py_func)
                elif isinstance(v, Hooks):
                    saved.append((mod, k, v))
                    setattr(mod, k, Hooks(*(getattr(h, "py_func", h) for h in v)))
                elif isinstance(v, FilterSpec):
                    # run_sskf & co. call spec.kernel: the spec must hold the py_func too
                    saved.append((mod, k, v))
                    setattr(mod, k, dataclasses.replace(v, kernel=v.kernel.py_func))
        saved.append((filters, "FILTERS", filters.FILTERS))
        filters.FILTERS = {
            n: dataclasses.replace(sp, kernel=getattr(sp.kernel, "py_func", sp.kernel))
            for n, sp in filters.FILTERS.items()
        }
        state = importlib.import_module("toolkit.estimators.state")
        engine = importlib.import_module("toolkit.estimators.engine")
        for mod in (state, engine):
            saved.append((mod, "borrow", mod.borrow))
            mod.borrow = lambda st: st
        yield
    finally:
        for mod, k, v in reversed(saved):
            setattr(mod, k, v)


OUTPUT_FIELDS = (
    "t_ns",
    "q_BI",
    "bias_B_rad_s",
    "sigma_att_rad",
    "sigma_bias_rad_s",
    "rate_BI_B_rad_s",
    "meas_used",
    "innovation_rad",
    "innovation_sigma_rad",
    "nis",
    "nis_dof",
    "rejected",
    "reset",
    "cov_post",
)


def concat_outputs(outs: list) -> dict[str, np.ndarray]:
    return {f: np.concatenate([getattr(o, f) for o in outs]) for f in OUTPUT_FIELDS}


def split_run(run, inp: FilterInputs, cfg: FilterConfig, cuts_ns: list[int]):
    """Run ``run`` over consecutive time blocks (t_lo, t_hi]; returns (concatenated fields, state)."""
    state = None
    outs = []
    edges = [-(2**62), *cuts_ns, 2**62]
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        o, state = run(slice_inputs(inp, lo, hi), cfg, state)
        outs.append(o)
    return concat_outputs(outs), state
