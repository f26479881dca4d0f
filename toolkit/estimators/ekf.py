"""Recursive multiplicative EKF: attitude error (3, body) and gyro bias (3), 6x6 covariance.

Error state ``x = [eps, db]`` with ``C_hat = exp(-[eps x]) C_true`` and
``db = b_hat - b``. At every gyro step the attitude is propagated exactly as in
the SSKF (eqs. 6-9) and the covariance with

    Phi = [[C_inc, -T I], [0, I]],   P = Phi P Phi^T + Q,
    Q = [[qa I, -qab I], [-qab I, qb I]],
    qa = sigma_v^2 T + sigma_u^2 T^3/3,  qab = sigma_u^2 T^2/2,  qb = sigma_u^2 T

(MODEL.md eqs. 1-5; the block structure is exploited, no 6x6 products).

Readout noise
    The rate-integrating gyro's readout error e (sigma_e) sits on the
    accumulated angle, so the increments carry ``e_k - e_{k-1}`` and the
    estimate's error is ``eps_k = y_k + e_k`` with ``y`` free of readout noise.
    The filter's state is ``y``: its propagation has no readout term and the
    residual ``r = nu - y - e`` has the white noise ``R = sigma_n^2 + sigma_e^2``.
    This is exact for the model (no augmentation needed) and reproduces the
    closed-form steady state: ``P_yy(-) + sigma_e^2 = P_tt(-)`` exactly and
    ``P(+)`` to O(S_e^2). The reported attitude covariance (``sigma_att_rad``,
    ``cov_post``) adds the readout variance back: ``diag P + sigma_e^2``.

Corrections
    At the SSKF's epochs (same rule, see :mod:`toolkit.estimators.sskf`), per
    measured axis in order roll, pitch, yaw: sequential scalar updates in
    Joseph form ``P = (I-KH)P(I-KH)' + KRK'`` with ``H = -e_i`` (the residual is
    ``~ nu - eps``), each axis gated: rejected when ``innovation^2 / S >
    cfg.nis_gate`` (flagged in ``rejected``, its innovation still reported, no
    update, excluded from ``nis``). The accumulated error estimate is applied
    once: ``C(+) = (I + [eps_hat x]) C(-)``, ``b_hat -= db_hat``.
Initialisation
    As the SSKF; then ``P = diag(initial_sigma_attitude^2 I, initial_sigma_bias^2 I)``.
Gyro gaps
    The bridged time propagates the covariance with ``Phi(g)``, ``Q(g)`` plus
    the variance of the bridging rate times ``g^2`` on the attitude.
Resumable
    Bitwise, like the SSKF.
"""

from __future__ import annotations

from dataclasses import dataclass

from toolkit.config import FilterConfig
from toolkit.estimators import _kernels as K
from toolkit.estimators import _runner as R
from toolkit.estimators.types import F64, I64, FilterInputs, FilterOutput


@dataclass(frozen=True, slots=True)
class EkfState(R.KernelState):
    """The EKF's state between calls: floats (59,) hold the attitude, bias, smoothed rate and the
    6x6 covariance (``_kernels.F_P``); ints (11,) the times, flags and step counter."""

    @property
    def covariance(self) -> F64:
        """The filter's 6x6 covariance of [y, b_hat - b] (rad^2, rad^2/s, rad^2/s^2), without readout."""
        return self.floats[K.F_P : K.F_P + 36].reshape(6, 6).copy()


def ekf_params(cfg: FilterConfig) -> tuple[F64, I64]:
    """Parameter vectors of the EKF kernel."""
    R.check_config(cfg)
    par = R.base_params(cfg)
    t = cfg.t_gyro_s
    par[K.P_P0A] = cfg.initial_sigma_attitude_rad**2
    par[K.P_P0B] = cfg.initial_sigma_bias_rad_s**2
    par[K.P_GATE] = cfg.nis_gate
    par[K.P_QA] = cfg.sigma_v**2 * t + cfg.sigma_u**2 * t**3 / 3.0
    par[K.P_QAB] = 0.5 * cfg.sigma_u**2 * t**2
    par[K.P_QB] = cfg.sigma_u**2 * t
    return par, R.int_params(cfg)


def initial_ekf_state(cfg: FilterConfig) -> EkfState:
    """The state before any sample."""
    par, ipar = ekf_params(cfg)
    fs, ist = R.new_state()
    return EkfState(cfg, fs, ist, par, ipar)


def run_ekf(
    inputs: FilterInputs, cfg: FilterConfig, state: EkfState | None = None
) -> tuple[FilterOutput, EkfState]:
    """Run the EKF over ``inputs`` (continuing from ``state``); returns the output and the new state."""
    if state is None:
        state = initial_ekf_state(cfg)
    else:
        R.check_state_config(state, cfg, "run_ekf")
    fs = state.floats.copy()
    ist = state.ints.copy()
    gt, dth, mt, eul, cli, icli = R.prepare(inputs, ist)
    o = R.alloc_outputs(len(gt), len(mt))
    K.ekf_kernel(
        gt, dth, mt, eul, cli, icli, state.par, state.ipar, fs, ist,
        o["q_BI"], o["bias_B_rad_s"], o["sigma_att_rad"], o["sigma_bias_rad_s"], o["rate_BI_B_rad_s"],
        o["meas_used"], o["innovation_rad"], o["innovation_sigma_rad"], o["nis"], o["nis_dof"],
        o["rejected"], o["cov_post"],
    )  # fmt: skip
    out = FilterOutput(name="ekf", t_ns=gt, **o)
    return out, EkfState(state.cfg, fs, ist, state.par, state.ipar)


__all__ = ["EkfState", "ekf_params", "initial_ekf_state", "run_ekf"]
