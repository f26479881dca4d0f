"""Absolute time (UTC epochs, GPS leap seconds), TLE propagation and MRPs, against published
numbers and independent libraries (scipy, sgp4's Vallado verification file, skyfield)."""

from __future__ import annotations

import calendar
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from toolkit import NS_PER_S
from toolkit import rotations as rot
from toolkit.telemetry import timescales as ts
from toolkit.telemetry.tle import propagate_tle, teme_to_j2000

# ISS, 2024-01-01 12:00 UTC epoch (a public NORAD element set of that day)
ISS1 = "1 25544U 98067A   24001.50000000  .00016717  00000-0  10270-3 0  9005"
ISS2 = "2 25544  51.6416 247.4627 0006703 130.5360 325.0288 15.49815329 28193"


def unix_ns(*ymdhms: int) -> int:
    return calendar.timegm(ymdhms) * NS_PER_S


def test_parse_and_format_utc():
    assert ts.parse_utc("2027-03-01T12:00:00Z") == unix_ns(2027, 3, 1, 12, 0, 0)
    assert (
        ts.parse_utc("2027-03-01T12:00:00.25+00:00")
        == unix_ns(2027, 3, 1, 12, 0, 0) + NS_PER_S // 4
    )
    assert ts.format_utc(unix_ns(2017, 1, 1, 0, 0, 0) + 1500) == "2017-01-01T00:00:00.000001Z"
    for bad in ("2027-03-01T12:00:00", "2027-03-01T14:00:00+02:00"):
        with pytest.raises(ValueError):
            ts.parse_utc(bad)


@pytest.mark.parametrize(
    ("utc", "gps_week", "gps_sow", "leaps"),
    [
        # GPS time zero: 1980-01-06 00:00:00 UTC, no offset
        ((1980, 1, 6, 0, 0, 0), 0, 0, 0),
        # GPS - UTC = 13 s from 1999-01-01 (IERS Bulletin C 16)
        ((1999, 1, 1, 0, 0, 0), 990, 432013, 13),
        # 2006-01-01: 14 s (Bulletin C 30); 2012-07-01: 16 s (C 43); 2015-07-01: 17 s (C 49)
        ((2006, 1, 1, 0, 0, 0), 1356, 14, 14),
        ((2012, 7, 1, 0, 0, 0), 1695, 16, 16),
        ((2015, 7, 1, 0, 0, 0), 1851, 259217, 17),
        # 2017-01-01 00:00:00 UTC = GPS week 1930, 18 s (Bulletin C 52): the Sunday the week began
        ((2017, 1, 1, 0, 0, 0), 1930, 18, 18),
    ],
)
def test_gps_to_utc_at_published_leap_epochs(utc, gps_week, gps_sow, leaps):
    gps_ns = (gps_week * 604800 + gps_sow) * NS_PER_S
    assert int(ts.gps_minus_utc_s(gps_ns)) == leaps
    assert int(ts.gps_to_unix_ns(gps_ns)) == unix_ns(*utc)


def test_gps_time_across_the_2016_leap_second():
    """23:59:60 of 2016-12-31 exists in GPS time: the second before it maps to 23:59:59, the
    inserted one repeats 23:59:59 (POSIX has no :60), the next is 2017-01-01 00:00:00."""
    g0 = (1930 * 604800 + 18) * NS_PER_S  # GPS of 2017-01-01T00:00:00 UTC
    u = ts.gps_to_unix_ns(np.array([g0 - 2 * NS_PER_S, g0 - NS_PER_S, g0, g0 + NS_PER_S]))
    m = unix_ns(2017, 1, 1, 0, 0, 0)
    assert list((u - m) // NS_PER_S) == [-1, -1, 0, 1]
    assert list(ts.gps_minus_utc_s(np.array([g0 - 2 * NS_PER_S, g0]))) == [17, 18]


def test_tai_minus_utc():
    # TAI - UTC = 37 s since 2017-01-01, 36 s before (IERS Bulletin C 52)
    assert int(ts.tai_minus_utc_s(unix_ns(2017, 1, 1, 0, 0, 0))) == 37
    assert int(ts.tai_minus_utc_s(unix_ns(2016, 12, 31, 23, 59, 59))) == 36


def test_mrp_quaternion_against_scipy():
    rng = np.random.default_rng(4)
    r = Rotation.random(500, random_state=rng)
    q = r.as_quat()
    np.testing.assert_allclose(rot.quat_to_mrp(q), r.as_mrp(), atol=1e-14)
    # from_mrp accepts the shadow set too (|p| > 1): the same rotation
    p = r.as_mrp()
    shadow = -p / np.sum(p * p, axis=1, keepdims=True)
    for pp in (p, shadow):
        qq = rot.mrp_to_quat(pp)
        ref = Rotation.from_mrp(pp).as_quat()
        np.testing.assert_allclose(np.abs(np.sum(qq * ref, axis=1)), 1.0, atol=1e-13)
    # and the passive DCM of the result is the toolkit's C for q
    np.testing.assert_allclose(rot.quat_to_dcm(rot.mrp_to_quat(p)), rot.quat_to_dcm(q), atol=1e-13)


def test_sgp4_teme_output_matches_vallado_verification_file():
    """The propagator itself, against Vallado's tcppver.out (shipped with sgp4): satellite 00005
    at 4320 min (AIAA 2006-6753)."""
    import sgp4

    from toolkit.telemetry.tle import parse_tle

    root = Path(sgp4.__file__).parent
    tles = (root / "SGP4-VER.TLE").read_text().splitlines()
    i = next(k for k, line in enumerate(tles) if line.startswith("1 00005"))
    sat = parse_tle(tles[i], tles[i + 1][:69])
    ver = (root / "tcppver.out").read_text().splitlines()
    j = ver.index("5 xx")
    row = next(line.split() for line in ver[j + 1 :] if line.split()[0] == "4320.00000000")
    e, r, v = sat.sgp4_tsince(4320.0)
    assert e == 0
    np.testing.assert_allclose(r, [float(x) for x in row[1:4]], atol=1e-6)  # km
    np.testing.assert_allclose(v, [float(x) for x in row[4:7]], atol=1e-9)  # km/s


def test_teme_to_j2000_is_precession_since_j2000():
    """At J2000 the rotation is nutation only (< 20 arcsec); 24 years later it is dominated by
    the general precession, 50.3 arcsec/yr (IAU 1976), to within the nutation amplitude."""
    j2000 = unix_ns(2000, 1, 1, 11, 58, 56)  # 12:00 TT
    m0, m24 = teme_to_j2000(np.array([j2000, unix_ns(2024, 1, 1, 12, 0, 0)]))
    arcsec = np.pi / 180 / 3600
    a0 = Rotation.from_matrix(m0).magnitude() / arcsec
    a24 = Rotation.from_matrix(m24).magnitude() / arcsec
    assert a0 < 20
    assert abs(a24 - 50.29 * 24) < 25
    np.testing.assert_allclose(m24 @ m24.T, np.eye(3), atol=1e-15)


def test_tle_propagation_against_skyfield():
    """skyfield (independent: IAU 2000A nutation, its own time scales) puts the same TLE in
    GCRS; the toolkit's J2000 agrees to a few metres (frame bias and the truncated IAU-1980
    series), which changes LVLH by under a microradian."""
    sf = pytest.importorskip("skyfield.api", reason="skyfield (test extra) is not installed")
    tsc = sf.load.timescale()
    sat = sf.EarthSatellite(ISS1, ISS2, ts=tsc)
    secs = np.arange(0, 2 * 5560, 300)
    t = tsc.utc(2024, 1, 1, 12, 0, secs)
    pos = sat.at(t)
    r, v, err = propagate_tle(ISS1, ISS2, unix_ns(2024, 1, 1, 12, 0, 0) + secs * NS_PER_S)
    assert (err == 0).all()
    assert np.max(np.linalg.norm(r - pos.position.m.T, axis=1)) < 5.0
    assert np.max(np.linalg.norm(v - pos.velocity.m_per_s.T, axis=1)) < 0.01
    c = rot.lvlh_dcm(r, v)
    c_sf = rot.lvlh_dcm(pos.position.m.T, pos.velocity.m_per_s.T)
    ang = Rotation.from_matrix(np.swapaxes(c, -1, -2) @ c_sf).magnitude()
    assert np.max(ang) < 1e-6


TLE_MAPPING = f"""
[time]
column = "t"
unit = "s"
epoch_utc = "2024-01-01T12:00:00Z"

[gyro]
columns = ["gx", "gy", "gz"]
unit = "rad/s"

[navigation]
tle = ["{ISS1}", "{ISS2}"]
tle_step_s = 2.0

[reference]
frame = "lvlh"
euler_columns = ["roll", "pitch", "yaw"]

[attitude_sensor]
source = "columns"
columns = ["roll", "pitch", "yaw"]

[filter]
t_update_s = 1.0
arw_rad_per_sqrt_s = 1e-6
rrw_rad_per_s_sqrt_s = 1e-9
readout_rad = 0.0
sigma_roll_deg = 0.01
sigma_pitch_deg = 0.01
sigma_yaw_deg = 0.01
initial_sigma_attitude_deg = 1.0
initial_sigma_bias_deg_s = 0.01
nis_gate = 25.0
"""


def test_table_with_a_tle_gets_sgp4_navigation(tmp_path):
    import polars as pl

    from toolkit.errors import ConfigError
    from toolkit.telemetry.importer import import_file
    from toolkit.telemetry.schema import NAVIGATION, TRUTH

    n = 301
    t = np.arange(n) * 0.1 + 10.0  # the first row is 10 s after epoch_utc
    df = pl.DataFrame(
        {"t": t, "gx": np.zeros(n), "gy": np.full(n, -1.1e-3), "gz": np.zeros(n)}
        | {a: np.zeros(n) for a in ("roll", "pitch", "yaw")}
    )
    data = tmp_path / "t.parquet"
    df.write_parquet(data)
    m = tmp_path / "m.toml"
    m.write_text(TLE_MAPPING)
    res, _ = import_file(data, mapping=m, seed=0)
    nav = res.channels[NAVIGATION.topic]
    assert res.epoch_ns == unix_ns(2024, 1, 1, 12, 0, 10)
    np.testing.assert_array_equal(nav.t_ns, np.arange(0, 32, 2) * NS_PER_S)  # covers 0..30 s
    r, v, _ = propagate_tle(ISS1, ISS2, res.epoch_ns + nav.t_ns)
    np.testing.assert_array_equal(nav.values, np.column_stack([r, v]))
    assert "SGP4" in res.metadata["import.navigation"]
    # the LVLH truth (identity) becomes q_BI = quaternion of C_LI from the TLE orbit
    tr = res.channels[TRUTH.topic]
    c_li = rot.lvlh_dcm(*propagate_tle(ISS1, ISS2, res.epoch_ns + tr.t_ns[:1])[:2])
    np.testing.assert_allclose(
        rot.quat_to_dcm(tr.cols("q_BI_x", "q_BI_y", "q_BI_z", "q_BI_w")[0]), c_li[0], atol=1e-9
    )
    m.write_text(TLE_MAPPING.replace('epoch_utc = "2024-01-01T12:00:00Z"\n', ""))
    with pytest.raises(ConfigError, match=r"\[navigation\]\.tle needs absolute time"):
        import_file(data, mapping=m, seed=0)
    m.write_text(TLE_MAPPING.replace(ISS2, ISS2[:30]))
    with pytest.raises(ConfigError, match=r"\[navigation\]\.tle is not a usable TLE"):
        import_file(data, mapping=m, seed=0)
