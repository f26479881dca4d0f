"""Absolute time for imports: ISO 8601 UTC epochs, Unix and GPS time, leap seconds.

A recording's epoch is the UTC instant of its ``t = 0``, kept as int64 ns since the
Unix epoch (POSIX time: 86,400 s per day, leap seconds not counted), the MCAP
``log_time`` convention. Sample times inside a recording stay elapsed time from
``t = 0``, so a leap second inside a recording does not break the filters' clock.

GPS time runs without leap seconds from 1980-01-06T00:00:00 UTC; it is ahead of UTC
by the number of leap seconds inserted since then (18 s since 2017-01-01, IERS
Bulletin C 52). :data:`GPS_UTC_LEAPS` lists each step; update it when the IERS
announces a new leap second (none is scheduled as of this writing).
"""

from __future__ import annotations

from datetime import UTC, datetime

import numpy as np
from numpy.typing import NDArray

from toolkit import NS_PER_S

#: 1980-01-06T00:00:00 UTC as Unix seconds: GPS time zero
GPS_EPOCH_UNIX_S = 315_964_800

#: (Unix seconds of the first UTC second with the new offset, GPS - UTC from then on in s),
#: from the IERS leap-second list (Bulletin C): each leap second was inserted at the end of
#: the UTC day before the date given
GPS_UTC_LEAPS: tuple[tuple[int, int], ...] = tuple(
    (int(datetime(y, m, 1, tzinfo=UTC).timestamp()), n)
    for n, (y, m) in enumerate(
        (
            (1981, 7),
            (1982, 7),
            (1983, 7),
            (1985, 7),
            (1988, 1),
            (1990, 1),
            (1991, 1),
            (1992, 7),
            (1993, 7),
            (1994, 7),
            (1996, 1),
            (1997, 7),
            (1999, 1),
            (2006, 1),
            (2009, 1),
            (2012, 7),
            (2015, 7),
            (2017, 1),
        ),
        start=1,
    )
)


def parse_utc(text: str) -> int:
    """ns since the Unix epoch of an ISO 8601 UTC time (``2027-03-01T12:00:00Z``).

    The zone must be UTC (``Z`` or ``+00:00``); a time without a zone is refused
    (raises ValueError) because a local time would silently shift the epoch.
    """
    s = text.strip()
    if s.endswith(("Z", "z")):
        s = s[:-1] + "+00:00"
    dt = datetime.fromisoformat(s)
    if dt.tzinfo is None or dt.utcoffset().total_seconds() != 0:  # type: ignore[union-attr]
        raise ValueError("not a UTC time: end it with Z or +00:00")
    whole = datetime(
        dt.year, dt.month, dt.day, dt.hour, dt.minute, dt.second, tzinfo=UTC
    ).timestamp()
    return int(whole) * NS_PER_S + dt.microsecond * 1000


def format_utc(unix_ns: int) -> str:
    """ISO 8601 UTC text (``2027-03-01T12:00:00.000000Z``) of ns since the Unix epoch."""
    s, ns = divmod(int(unix_ns), NS_PER_S)
    dt = datetime.fromtimestamp(s, tz=UTC)
    return dt.strftime("%Y-%m-%dT%H:%M:%S") + f".{ns // 1000:06d}Z"


def gps_minus_utc_s(gps_ns: NDArray[np.int64] | int) -> NDArray[np.int64]:
    """GPS - UTC (whole s) at GPS times ``gps_ns`` (ns since the GPS epoch).

    The step to ``n`` s happens at the start of the inserted second 23:59:60 UTC, GPS time
    ``U_n - GPS_EPOCH + n - 1`` with ``U_n`` the UTC midnight after it; the inserted second
    so maps to a repeated 23:59:59 in Unix time, as POSIX clocks show it.
    """
    g = np.asarray(gps_ns, dtype=np.int64)
    steps = np.array([(u - GPS_EPOCH_UNIX_S + n - 1) * NS_PER_S for u, n in GPS_UTC_LEAPS])
    return np.searchsorted(steps, g, side="right").astype(np.int64)


def gps_to_unix_ns(gps_ns: NDArray[np.int64] | int) -> NDArray[np.int64]:
    """Unix ns (UTC) of GPS times given as ns since 1980-01-06T00:00:00 UTC."""
    g = np.asarray(gps_ns, dtype=np.int64)
    return g + GPS_EPOCH_UNIX_S * NS_PER_S - gps_minus_utc_s(g) * NS_PER_S


def tai_minus_utc_s(unix_ns: NDArray[np.int64] | int) -> NDArray[np.int64]:
    """TAI - UTC (s) at Unix times from 1980 on: GPS - UTC + 19 (TAI - GPS is 19 s by definition)."""
    u = np.asarray(unix_ns, dtype=np.int64)
    starts = np.array([s * NS_PER_S for s, _ in GPS_UTC_LEAPS])
    return np.searchsorted(starts, u, side="right").astype(np.int64) + 19
