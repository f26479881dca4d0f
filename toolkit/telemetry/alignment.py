"""Time alignment of a rate gyro with a reference attitude (imports with a reference).

A gyro's rates and the reference's rotation come from two clocks; an IMU's internal
filtering alone delays its rates by milliseconds. At several rad/s one millisecond is
several milli-radians, far above a bench's attitude noise, and no filter state absorbs it
(the error follows the rate, not the angle). :func:`gyro_reference_lag` measures the delay
from the data, the way the import reports it; ``[gyro].time_offset_s`` applies it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from toolkit import rotations as rot

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


def delay_rates(t_ns: I64, rate_B: F64, delay_s: float) -> F64:
    """The rates on the table's clock when each row was measured ``delay_s`` before its stamp:
    linear interpolation at ``t + delay_s`` (NaN rows stay NaN; the ends hold their value)."""
    if delay_s == 0.0:
        return rate_B
    t = t_ns * 1e-9
    out = np.full_like(rate_B, np.nan)
    ok = np.all(np.isfinite(rate_B), axis=1)
    if ok.sum() < 2:
        return out
    for i in range(3):
        out[:, i] = np.interp(t + delay_s, t[ok], rate_B[ok, i])
    # a row next to a NaN row borrows from across the hole: keep the hole where it was
    out[~ok] = np.nan
    return out


def gyro_reference_lag(
    t_ns: I64, rate_B: F64, q_ref: F64, *, max_ms: float = 20.0, min_rate_rad_s: float = 0.3
) -> float | None:
    """Delay (s) of the gyro rates behind the reference's rotation, or None when the body does
    not turn enough to tell: the shift that best matches the gyro to the body rates the
    reference's consecutive attitudes imply (least squares over the rows where the body turns
    faster than ``min_rate_rad_s``), searched to ``max_ms`` at 0.1 ms."""
    ok = np.all(np.isfinite(q_ref), axis=1)
    i = np.flatnonzero(ok)
    if i.size < 10:
        return None
    c = rot.quat_to_dcm(q_ref[i])
    # body rotation between consecutive reference samples: C_k+1 C_k^T = exp(-[theta x])
    th = rot.dcm_to_rotation_vector(c[1:] @ np.swapaxes(c[:-1], -1, -2))
    t = t_ns[i] * 1e-9
    dt = np.diff(t)
    period = float(np.median(np.diff(t_ns * 1e-9)))
    w_ref = th / dt[:, None]
    t_mid = 0.5 * (t[1:] + t[:-1])
    good = np.all(np.isfinite(rate_B), axis=1)
    tg = t_ns[good] * 1e-9
    g = rate_B[good]
    if tg.size < 10:
        return None

    def at(shift: float) -> F64:
        return np.column_stack([np.interp(t_mid + shift, tg, g[:, k]) for k in range(3)])

    use = (dt < 1.5 * period) & (np.linalg.norm(at(0.0), axis=1) > min_rate_rad_s)
    if np.count_nonzero(use) < 50:
        return None

    def cost(shift: float) -> float:
        return float(np.mean((at(shift)[use] - w_ref[use]) ** 2))

    coarse = np.arange(-max_ms, max_ms + 1e-9, 0.5) * 1e-3
    best = coarse[int(np.argmin([cost(s) for s in coarse]))]
    fine = best + np.arange(-0.5, 0.5001, 0.1) * 1e-3
    return float(fine[int(np.argmin([cost(s) for s in fine]))])


def reference_noise(
    t_ns: I64, rate_B: F64, q_ref: F64, *, lag_s: float = 1.0, max_rate_rad_s: float = 0.05
) -> F64 | None:
    """The reference's own 1 sigma per body axis (rad), from samples ``lag_s`` apart at rest:
    the rotation between them less what the gyro saw over the same time, whose RMS over
    sqrt(2) is the noise of one sample. The lag is long enough to catch the reference's
    slow wander (a camera system's error is correlated over tens of ms), short enough that
    the gyro's own drift stays far below it. None with fewer than 100 such pairs."""
    t = t_ns * 1e-9
    ok = np.all(np.isfinite(q_ref), axis=1) & np.all(np.isfinite(rate_B), axis=1)
    if ok.sum() < 200:
        return None
    period = float(np.median(np.diff(t)))
    k = max(1, round(lag_s / period))
    a = np.arange(0, len(t) - k, max(1, k // 4))
    b = a + k
    # every sample between a and b present and the body at rest throughout
    okc = np.concatenate([[0], np.cumsum(ok)])
    speed = np.linalg.norm(np.where(ok[:, None], rate_B, np.inf), axis=1)
    fast = np.concatenate([[0], np.cumsum(speed >= max_rate_rad_s)])
    use = (okc[b + 1] - okc[a] == k + 1) & (fast[b + 1] - fast[a] == 0)
    a, b = a[use], b[use]
    if a.size < 100:
        return None
    c = rot.quat_to_dcm(q_ref[np.concatenate([a, b])])
    ca, cb = c[: a.size], c[a.size :]
    th = rot.dcm_to_rotation_vector(cb @ np.swapaxes(ca, -1, -2))
    inc = np.vstack(
        [np.zeros(3), np.cumsum(0.5 * (rate_B[1:] + rate_B[:-1]) * np.diff(t)[:, None], axis=0)]
    )
    resid = th - (inc[b] - inc[a])
    resid -= np.median(resid, axis=0)  # a gyro bias over the lag, not noise
    return np.sqrt(np.mean(resid**2, axis=0) / 2.0)


__all__ = ["delay_rates", "gyro_reference_lag", "reference_noise"]
