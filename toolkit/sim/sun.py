"""Sun direction (fixed or low-precision ephemeris), cylindrical Earth shadow, outages.

``[sun].model = "fixed"`` uses ``[sun].direction_I``; ``"ephemeris"`` uses the
low-precision solar coordinates of the Astronomical Almanac (section C,
"Low precision formulas for the Sun", about 0.01 deg between 1950 and 2050)
from ``[scenario].epoch_utc`` + t (copied to ``Sun.epoch_utc``). UTC is used for
TT (the ~69 s difference moves the sun by 0.0008 deg). The shadow is a cylinder of the Earth's radius behind
the Earth along the sun line (no penumbra). ``in_eclipse`` in the recording
means "the sun sensor has no sun": Earth shadow (when ``[sun].shadow``) or a
forced outage from ``[sun].sun_sensor_outages_s`` (intervals ``[t0, t1)``).
"""

from __future__ import annotations

import math
from datetime import UTC, datetime

import numpy as np
from numpy.typing import ArrayLike, NDArray

from toolkit import DEG
from toolkit.config import Sun

F64 = NDArray[np.float64]
BOOL = NDArray[np.bool_]

#: Julian date of the Unix epoch 1970-01-01T00:00:00 UTC
JD_UNIX_EPOCH = 2440587.5
#: Julian date of J2000.0 (2000-01-01T12:00 TT)
JD_J2000 = 2451545.0
SECONDS_PER_DAY = 86400.0


def julian_date(epoch_utc: str) -> float:
    """Julian date of an ISO 8601 time (naive = UTC), e.g. ``"2026-03-20T00:00:00"``."""
    dt = datetime.fromisoformat(epoch_utc)
    if dt.tzinfo is None:
        dt = dt.replace(tzinfo=UTC)
    return JD_UNIX_EPOCH + dt.timestamp() / SECONDS_PER_DAY


def sun_direction_almanac(jd: ArrayLike) -> F64:
    """Unit ECI sun direction (mean equator and equinox of date) at Julian dates (N,) -> (N, 3).

    Astronomical Almanac low-precision formulas: ``D = JD - 2451545.0``,
    mean longitude ``L = 280.460 + 0.9856474 D`` deg, mean anomaly
    ``g = 357.528 + 0.9856003 D`` deg, ecliptic longitude
    ``lambda = L + 1.915 sin g + 0.020 sin 2g`` deg, obliquity
    ``eps = 23.439 - 0.0000004 D`` deg; direction
    ``(cos lambda, cos eps sin lambda, sin eps sin lambda)``.
    """
    d = np.atleast_1d(np.asarray(jd, dtype=float)) - JD_J2000
    mean_lon = (280.460 + 0.9856474 * d) * DEG
    g = (357.528 + 0.9856003 * d) * DEG
    lam = mean_lon + (1.915 * np.sin(g) + 0.020 * np.sin(2.0 * g)) * DEG
    eps = (23.439 - 0.0000004 * d) * DEG
    return np.stack([np.cos(lam), np.cos(eps) * np.sin(lam), np.sin(eps) * np.sin(lam)], axis=-1)


def sun_direction(sun: Sun, t_s: ArrayLike) -> F64:
    """Unit ECI sun direction at scenario times ``t_s`` (N,) (s since the epoch) -> (N, 3)."""
    t = np.atleast_1d(np.asarray(t_s, dtype=float))
    if sun.model == "ephemeris":
        return sun_direction_almanac(julian_date(sun.epoch_utc) + t / SECONDS_PER_DAY)
    s = np.asarray(sun.direction_I, dtype=float)
    return np.broadcast_to(s / np.linalg.norm(s), t.shape + (3,)).copy()


def in_cylindrical_shadow(r_I: ArrayLike, s_I: ArrayLike, earth_radius_m: float) -> BOOL:
    """True where the position (N,3) m is in the Earth's cylindrical shadow of sun (N,3) unit.

    Behind the Earth (``r . s < 0``) and within one Earth radius of the
    Earth-sun line (``|r - (r . s) s| < R``).
    """
    r = np.asarray(r_I, dtype=float)
    s = np.asarray(s_I, dtype=float)
    along = np.sum(r * s, axis=-1)
    perp = r - along[..., None] * s
    return (along < 0.0) & (np.sum(perp * perp, axis=-1) < earth_radius_m**2)


def in_outage(sun: Sun, t_s: ArrayLike) -> BOOL:
    """True where ``t_s`` falls in a forced sun-sensor outage ``[t0, t1)``."""
    t = np.atleast_1d(np.asarray(t_s, dtype=float))
    out = np.zeros(t.shape, dtype=bool)
    for t0, t1 in sun.sun_sensor_outages_s:
        out |= (t >= t0) & (t < t1)
    return out


def beta_angle_rad(orbit_normal_I: ArrayLike, s_I: ArrayLike) -> F64:
    """Sun elevation above the orbit plane (rad): ``asin(h_hat . s)``."""
    h = np.asarray(orbit_normal_I, dtype=float)
    s = np.asarray(s_I, dtype=float)
    return np.arcsin(np.clip(np.sum(h * s, axis=-1), -1.0, 1.0))


def cylindrical_eclipse_fraction(altitude_m: float, earth_radius_m: float) -> float:
    """Shadow fraction of a circular orbit at beta = 0: ``asin(R / a) / pi``."""
    return math.asin(earth_radius_m / (earth_radius_m + altitude_m)) / math.pi
