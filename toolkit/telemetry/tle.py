"""Navigation from a two-line element set: SGP4 (the ``sgp4`` library) and TEME -> ECI.

The ``sgp4`` library returns position and velocity in TEME (true equator, mean
equinox of date), km and km/s, and documents that the conversion to other inertial
frames is left to an astronomy library. The toolkit's ECI is the J2000 mean
equator and equinox; TEME -> J2000 is done as in Vallado et al., "Revisiting
Spacetrack Report #3", AIAA 2006-6753, sec. on coordinate frames (``teme2eci``):

    r_J2000 = P N R3(-Eq_eq) r_TEME,   Eq_eq = dpsi cos(eps_mean)

with the IAU-1976 precession ``P = R3(zeta) R2(-theta) R3(z)`` and the IAU-1980
nutation ``N = R1(-eps_mean) R3(dpsi) R1(eps_mean + deps)`` (R1..R3 passive
elementary rotations). The nutation series is truncated to its largest terms
(below 0.05 arcsec left out, about 2 m at LEO radius: far below what changes the
LVLH frame); velocities are rotated with the same matrix (the frame's own rotation,
about 50 arcsec per year, is negligible). A test checks the result against
skyfield's TEME -> GCRS (IAU 2000A) and the TEME output against Vallado's
verification file shipped with ``sgp4``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from toolkit import NS_PER_S
from toolkit.rotations import r1, r2, r3
from toolkit.telemetry.timescales import tai_minus_utc_s

ARCSEC = np.pi / (180.0 * 3600.0)
_JD_UNIX_EPOCH = 2440587.5
_JD_J2000 = 2451545.0

# IAU-1980 nutation, largest terms: multipliers of (l, l', F, D, Omega), dpsi = (A + B T),
# deps = (C + D T), in 0.0001 arcsec (Seidelmann 1982; Vallado, Fundamentals, table D-6)
_NUT80 = np.array(
    [
        (0, 0, 0, 0, 1, -171996.0, -174.2, 92025.0, 8.9),
        (0, 0, 2, -2, 2, -13187.0, -1.6, 5736.0, -3.1),
        (0, 0, 2, 0, 2, -2274.0, -0.2, 977.0, -0.5),
        (0, 0, 0, 0, 2, 2062.0, 0.2, -895.0, 0.5),
        (0, 1, 0, 0, 0, 1426.0, -3.4, 54.0, -0.1),
        (1, 0, 0, 0, 0, 712.0, 0.1, -7.0, 0.0),
        (0, 1, 2, -2, 2, -517.0, 1.2, 224.0, -0.6),
        (0, 0, 2, 0, 1, -386.0, -0.4, 200.0, 0.0),
        (1, 0, 2, 0, 2, -301.0, 0.0, 129.0, -0.1),
        (0, -1, 2, -2, 2, 217.0, -0.5, -95.0, 0.3),
        (1, 0, 0, -2, 0, -158.0, 0.0, -1.0, 0.0),
        (0, 0, 2, -2, 1, 129.0, 0.1, -70.0, 0.0),
        (-1, 0, 2, 0, 2, 123.0, 0.0, -53.0, 0.0),
        (1, 0, 0, 0, 1, 63.0, 0.1, -33.0, 0.0),
        (0, 0, 0, 2, 0, 63.0, 0.0, -2.0, 0.0),
        (-1, 0, 2, 2, 2, -59.0, 0.0, 26.0, 0.0),
        (-1, 0, 0, 0, 1, -58.0, -0.1, 32.0, 0.0),
        (1, 0, 2, 0, 1, -51.0, 0.0, 27.0, 0.0),
    ]
)


def _centuries_tt(unix_ns: NDArray[np.int64]) -> NDArray[np.float64]:
    """Julian centuries of TT since J2000 at UTC Unix times: TT = UTC + (TAI - UTC) + 32.184 s."""
    tt_s = unix_ns / NS_PER_S + tai_minus_utc_s(unix_ns) + 32.184
    return (tt_s / 86400.0 + _JD_UNIX_EPOCH - _JD_J2000) / 36525.0


def teme_to_j2000(unix_ns: NDArray[np.int64]) -> NDArray[np.float64]:
    """DCMs (N, 3, 3) with ``r_J2000 = M @ r_TEME`` at UTC times ``unix_ns`` (ns since 1970)."""
    t = _centuries_tt(np.asarray(unix_ns, dtype=np.int64))
    # IAU-1976 precession angles (arcsec)
    zeta = (2306.2181 * t + 0.30188 * t**2 + 0.017998 * t**3) * ARCSEC
    theta = (2004.3109 * t - 0.42665 * t**2 - 0.041833 * t**3) * ARCSEC
    z = (2306.2181 * t + 1.09468 * t**2 + 0.018203 * t**3) * ARCSEC
    # IAU-1980 fundamental arguments (arcsec, one revolution = 1,296,000 arcsec)
    rev = 1296000.0
    fund = (
        np.stack(
            [
                485866.733 + (1325 * rev + 715922.633) * t + 31.310 * t**2 + 0.064 * t**3,
                1287099.804 + (99 * rev + 1292581.224) * t - 0.577 * t**2 - 0.012 * t**3,
                335778.877 + (1342 * rev + 295263.137) * t - 13.257 * t**2 + 0.011 * t**3,
                1072261.307 + (1236 * rev + 1105601.328) * t - 6.891 * t**2 + 0.019 * t**3,
                450160.280 - (5 * rev + 482890.539) * t + 7.455 * t**2 + 0.008 * t**3,
            ],
            axis=-1,
        )
        * ARCSEC
    )
    arg = fund @ _NUT80[:, :5].T  # (N, terms)
    dpsi = (np.sin(arg) * (_NUT80[:, 5] + _NUT80[:, 6] * t[:, None])).sum(axis=1) * 1e-4 * ARCSEC
    deps = (np.cos(arg) * (_NUT80[:, 7] + _NUT80[:, 8] * t[:, None])).sum(axis=1) * 1e-4 * ARCSEC
    eps = (84381.448 - 46.8150 * t - 0.00059 * t**2 + 0.001813 * t**3) * ARCSEC
    prec = r3(zeta) @ r2(-theta) @ r3(z)
    nut = r1(-eps) @ r3(dpsi) @ r1(eps + deps)
    return prec @ nut @ r3(-dpsi * np.cos(eps))


def parse_tle(line1: str, line2: str) -> object:
    """The ``sgp4`` satellite record of a TLE; ValueError with the library's reason if it is bad."""
    from sgp4.api import Satrec

    l1, l2 = line1.rstrip(), line2.rstrip()
    if not (l1.startswith("1 ") and l2.startswith("2 ")):
        raise ValueError("line 1 must start with '1 ' and line 2 with '2 '")
    sat = Satrec.twoline2rv(l1, l2)
    if sat.error:
        raise ValueError(f"sgp4 error {sat.error} while reading the elements")
    return sat


def tle_epoch_unix_ns(sat: object) -> int:
    """The TLE's epoch (UTC) as ns since the Unix epoch."""
    jd = sat.jdsatepoch + sat.jdsatepochF  # type: ignore[attr-defined]
    return int(round((jd - _JD_UNIX_EPOCH) * 86400.0 * NS_PER_S))


def propagate_tle(
    line1: str, line2: str, unix_ns: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """ECI (J2000) position (N, 3) m and velocity (N, 3) m/s at UTC times ``unix_ns``.

    Also returns sgp4's error code per time (0 = ok; e.g. 6 = decayed), so the caller can
    say which samples are unusable.
    """
    sat = parse_tle(line1, line2)
    u = np.asarray(unix_ns, dtype=np.int64)
    # split the Julian date in whole days and fraction: the fraction keeps ns resolution
    days, rem = np.divmod(u, 86400 * NS_PER_S)
    jd = days + _JD_UNIX_EPOCH
    fr = rem / (86400.0 * NS_PER_S)
    err, r_km, v_km_s = sat.sgp4_array(jd.astype(float), fr)  # type: ignore[attr-defined]
    m = teme_to_j2000(u)
    r = np.einsum("nij,nj->ni", m, r_km) * 1e3
    v = np.einsum("nij,nj->ni", m, v_km_s) * 1e3
    return r, v, np.asarray(err, dtype=np.int64)
