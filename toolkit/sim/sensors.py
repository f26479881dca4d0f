"""Sensor models: rate-integrating gyro (eqs. 1-5) and attitude sensors (eq. 20).

Gyro
----
Over period k, covering ``((k-1) T, k T]``, the output is (eq. 1)

    phi_k = A theta_k + T b_{k-1} + beta_k + (e_k - e_{k-1})

* ``theta_k`` the true body angle increment (integral of omega_BI_B, eq. 2);
  ``A = I + diag(scale_factor_ppm 1e-6) + offdiag(misalignment_rad)`` (eq. 3, 5);
* ``b`` the drift-rate bias, a continuous random walk of intensity sigma_u
  sampled at ``k T``: ``b_k = b_{k-1} + alpha_k`` (eq. 4);
* ``beta_k`` the angle noise over the period: the angle random walk (sigma_v)
  plus the integral of the bias change inside the period. Discretized exactly,
  ``(beta_k, alpha_k)`` per axis is jointly Gaussian with covariance
  ``[[sv^2 T + su^2 T^3/3, su^2 T^2/2], [su^2 T^2/2, su^2 T]]``;
* ``e_k`` the readout (quantization) error sigma_e on the ACCUMULATED angle,
  so increments carry ``e_k - e_{k-1}`` and their sum over any interval is
  ``e_end - e_start`` (the errors telescope).

Noise is independent of the motion, so the error sequence is drawn in one
vectorized pass (:func:`gyro_errors`) and added to the true increments,
inside the closed-loop kernel or by :func:`gyro_measure`.

Attitude sensors
----------------
``C_att = (I - [nu x]) C_BL``, ``nu ~ N(0, diag(sigma^2))``; the sensors report
the 3-2-1 Euler angles of ``C_att`` (horizon sensors roll and pitch, sun sensor
yaw, none in eclipse). Compiled in :func:`toolkit.sim.kernels.attitude_sensor`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from toolkit import DEG
from toolkit.config import Scenario
from toolkit.sim import kernels as K

F64 = NDArray[np.float64]


@dataclass(frozen=True, slots=True, kw_only=True)
class GyroParams:
    """Gyro error model, SI: period (s), sigma_v (rad/s^0.5), sigma_u (rad/s^1.5),
    sigma_e (rad), initial bias (3,) rad/s, input-axis matrix A (3, 3)."""

    t_gyro_s: float
    sigma_v: float
    sigma_u: float
    sigma_e: float
    bias0_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    A: tuple[tuple[float, ...], ...] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))

    @classmethod
    def from_scenario(cls, s: Scenario) -> GyroParams:
        g = s.gyro
        return cls(
            t_gyro_s=1.0 / s.rates.gyro_hz,
            sigma_v=g.arw_rad_per_sqrt_s,
            sigma_u=g.rrw_rad_per_s_sqrt_s,
            sigma_e=g.readout_rad,
            bias0_rad_s=tuple(b * DEG for b in g.bias_initial_deg_s),
            A=tuple(map(tuple, input_axis_matrix(g.scale_factor_ppm, g.misalignment_rad))),
        )

    def noise_covariance(self) -> F64:
        """Per-axis covariance (2, 2) of ``(beta_k, alpha_k)`` over one gyro period."""
        t, sv, su = self.t_gyro_s, self.sigma_v, self.sigma_u
        return np.array(
            [[sv**2 * t + su**2 * t**3 / 3.0, su**2 * t**2 / 2.0], [su**2 * t**2 / 2.0, su**2 * t]]
        )


def input_axis_matrix(scale_factor_ppm: ArrayLike, misalignment_rad: ArrayLike) -> F64:
    """``A_misalign`` (3, 3) of eq. 5: ``I + diag(sf 1e-6)`` plus the OFF-diagonal misalignments."""
    m = np.array(misalignment_rad, dtype=float)
    np.fill_diagonal(m, 0.0)  # the diagonal belongs to the scale factors
    return np.eye(3) + np.diag(np.asarray(scale_factor_ppm, dtype=float) * 1e-6) + m


@dataclass(frozen=True, slots=True)
class GyroErrors:
    """Pre-drawn gyro errors for n periods.

    error_B_rad   (n, 3)   ``T b_{k-1} + beta_k + e_k - e_{k-1}``: everything in phi_k but A theta_k
    bias_B_rad_s  (n+1, 3) ``b_k`` at ``t = k T`` (row 0 = initial bias)
    angle_noise_B_rad (n, 3) ``beta_k``
    readout_rad   (n+1, 3) ``e_k`` on the accumulated angle at ``t = k T``
    """

    error_B_rad: F64
    bias_B_rad_s: F64
    angle_noise_B_rad: F64
    readout_rad: F64


def gyro_errors(
    n: int,
    params: GyroParams,
    rng_random_walk: np.random.Generator,
    rng_readout: np.random.Generator,
) -> GyroErrors:
    """Draw the error terms of ``n`` gyro periods (vectorized; two independent streams)."""
    cov = params.noise_covariance()
    # per-axis Cholesky factor of the joint (beta, alpha) covariance, guarded for zeros
    l11 = math.sqrt(cov[0, 0])
    l21 = cov[1, 0] / l11 if l11 > 0 else 0.0
    l22 = math.sqrt(max(cov[1, 1] - l21 * l21, 0.0))
    z = rng_random_walk.standard_normal((n, 2, 3))
    beta = l11 * z[:, 0]
    alpha = l21 * z[:, 0] + l22 * z[:, 1]
    bias = np.empty((n + 1, 3))
    bias[0] = params.bias0_rad_s
    np.cumsum(alpha, axis=0, out=bias[1:])
    bias[1:] += bias[0]
    e = params.sigma_e * rng_readout.standard_normal((n + 1, 3))
    err = params.t_gyro_s * bias[:-1] + beta + (e[1:] - e[:-1])
    return GyroErrors(error_B_rad=err, bias_B_rad_s=bias, angle_noise_B_rad=beta, readout_rad=e)


class GyroErrorStream:
    """The error terms of :func:`gyro_errors` drawn a piece at a time, for a run in blocks.

    ``next(n)`` returns the next ``n`` periods (a :class:`GyroErrors` whose ``bias_B_rad_s``
    and ``readout_rad`` hold ``n + 1`` rows: the last period's end, then the new ones).
    Concatenated, the pieces are bitwise those of one ``gyro_errors(N, ...)`` call: numpy's
    Generator draws the same normals in pieces as at once (the two streams are consumed
    in the same order), the bias random walk carries its running sum (a cumulative sum is
    sequential, so summing on from the carried value adds in the same order) and the
    readout error carries the last accumulated-angle error ``e``.
    """

    def __init__(
        self,
        params: GyroParams,
        rng_random_walk: np.random.Generator,
        rng_readout: np.random.Generator,
    ) -> None:
        cov = params.noise_covariance()
        # the same Cholesky factor as gyro_errors
        self._l11 = math.sqrt(cov[0, 0])
        self._l21 = cov[1, 0] / self._l11 if self._l11 > 0 else 0.0
        self._l22 = math.sqrt(max(cov[1, 1] - self._l21 * self._l21, 0.0))
        self._p = params
        self._rw, self._ro = rng_random_walk, rng_readout
        self._bias0 = np.empty(3)
        self._bias0[:] = params.bias0_rad_s
        self._sum: F64 | None = None  # running sum of alpha (None before the first period)
        self._bias_last = self._bias0.copy()
        self._e_last: F64 | None = None  # e at the last period's end (None: not drawn yet)

    def next(self, n: int) -> GyroErrors:
        """The next ``n`` >= 0 periods."""
        z = self._rw.standard_normal((n, 2, 3))
        beta = self._l11 * z[:, 0]
        alpha = self._l21 * z[:, 0] + self._l22 * z[:, 1]
        bias = np.empty((n + 1, 3))
        bias[0] = self._bias_last
        if n:
            if self._sum is None:
                s = np.cumsum(alpha, axis=0)
            else:
                s = np.cumsum(np.concatenate([self._sum[None], alpha]), axis=0)[1:]
            self._sum = s[-1].copy()
            bias[1:] = s
            bias[1:] += self._bias0
        if self._e_last is None:  # the first piece draws e_0 too
            e = self._p.sigma_e * self._ro.standard_normal((n + 1, 3))
        else:
            e = np.empty((n + 1, 3))
            e[0] = self._e_last
            e[1:] = self._p.sigma_e * self._ro.standard_normal((n, 3))
        self._e_last = e[-1].copy()
        self._bias_last = bias[-1].copy()
        err = self._p.t_gyro_s * bias[:-1] + beta + (e[1:] - e[:-1])
        return GyroErrors(error_B_rad=err, bias_B_rad_s=bias, angle_noise_B_rad=beta, readout_rad=e)


@dataclass(frozen=True, slots=True)
class GyroMeasurement:
    """dtheta_B_rad (n, 3) measured increments phi_k; bias_B_rad_s (n+1, 3) true bias at k T;
    readout_rad (n+1, 3) readout error on the accumulated angle at k T."""

    dtheta_B_rad: F64
    bias_B_rad_s: F64
    readout_rad: F64


def gyro_measure(
    true_dtheta_B_rad: ArrayLike, params: GyroParams, rng: np.random.Generator
) -> GyroMeasurement:
    """Rate-integrating gyro (eqs. 1-5) on true body angle increments (n, 3) rad.

    ``rng`` is split into two independent streams (random walks, readout), as in
    the closed loop.
    """
    theta = np.asarray(true_dtheta_B_rad, dtype=float).reshape(-1, 3)
    rw, ro = rng.spawn(2)
    err = gyro_errors(theta.shape[0], params, rw, ro)
    A = np.asarray(params.A, dtype=float)
    return GyroMeasurement(
        dtheta_B_rad=theta @ A.T + err.error_B_rad,
        bias_B_rad_s=err.bias_B_rad_s,
        readout_rad=err.readout_rad,
    )


def attitude_sensor_euler(C_BL: ArrayLike, nu_rad: ArrayLike) -> F64:
    """3-2-1 Euler angles (N, 3) rad of ``(I - [nu x]) C_BL`` for C_BL (N,3,3), nu (N,3)."""
    c = np.ascontiguousarray(np.asarray(C_BL, dtype=float).reshape(-1, 3, 3))
    nu = np.ascontiguousarray(np.asarray(nu_rad, dtype=float).reshape(-1, 3))
    out = np.empty((c.shape[0], 3))
    K.attitude_sensor_array(c, nu, out)
    return out


def attitude_sensor_noise(n: int, sigma_rad: ArrayLike, rng: np.random.Generator) -> F64:
    """``nu`` (n, 3) rad: white, per-axis sigma (roll, pitch, yaw)."""
    return rng.standard_normal((n, 3)) * np.asarray(sigma_rad, dtype=float)
