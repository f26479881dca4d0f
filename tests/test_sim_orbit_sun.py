"""Orbit, LVLH, J2 nodal drift, sun ephemeris, cylindrical shadow."""

from __future__ import annotations

import math

import numpy as np
import pytest

from toolkit import DEG
from toolkit.config import load_scenario
from toolkit.rotations import r1, r3
from toolkit.sim import kernels as K
from toolkit.sim.orbit import (
    nodal_drift_rate,
    orbit_normal,
    orbit_params,
    orbit_state,
    position_velocity,
)
from toolkit.sim.sun import (
    beta_angle_rad,
    cylindrical_eclipse_fraction,
    in_cylindrical_shadow,
    in_outage,
    julian_date,
    sun_direction,
    sun_direction_almanac,
)


@pytest.fixture(scope="module")
def paper():
    return load_scenario("paper")


def test_position_matches_classical_elements_and_lvlh_definition(paper):
    o = paper.orbit
    t = np.linspace(0.0, 2 * o.period_s, 97)
    st = orbit_state(o, t)
    a, n = o.semi_major_axis_m, o.mean_motion_rad_s
    assert n == pytest.approx(0.0011068, abs=5e-7)  # docs/model.md eq. 106, sec. 9.1
    # r = a C_OI^T e1 with C_OI = R3(u) R1(i) R3(W)  (docs/model.md eqs. 37, 105)
    c_oi = r3(n * t) @ r1(o.inclination_deg * DEG) @ r3(o.raan_deg * DEG)
    np.testing.assert_allclose(st.r_I, a * c_oi[:, 0, :], rtol=0, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(st.v_I, axis=1), a * n, rtol=1e-12)
    np.testing.assert_allclose(np.sum(st.r_I * st.v_I, axis=1), 0.0, atol=1e-3)
    # LVLH: z nadir, y = -orbit normal, x along velocity; C_OI rows are (radial, along, normal)
    np.testing.assert_allclose(st.C_LI[:, 2], -c_oi[:, 0], atol=1e-12)
    np.testing.assert_allclose(st.C_LI[:, 1], -c_oi[:, 2], atol=1e-12)
    np.testing.assert_allclose(st.C_LI[:, 0], c_oi[:, 1], atol=1e-12)
    np.testing.assert_allclose(st.C_LI[:, 0], st.v_I / (a * n), atol=1e-12)


def test_compiled_orbit_matches_numpy_with_j2(paper):
    o = paper.replace(orbit={"j2_nodal_drift": True}).orbit
    p = orbit_params(o)
    t = np.array([0.0, 10.0, 1234.5, 86400.0])
    r, v = position_velocity(o, t)
    for k, tk in enumerate(t):
        rk, vk = np.empty(3), np.empty(3)
        K.orbit_rv(tk, p, rk, vk)
        np.testing.assert_allclose(rk, r[k], rtol=0, atol=1e-7)
        np.testing.assert_allclose(vk, v[k], rtol=0, atol=1e-10)
        K.orbit_rv.py_func(tk, p, rk, vk)
        np.testing.assert_allclose(rk, r[k], rtol=0, atol=1e-7)


def test_j2_nodal_drift_rate(paper):
    o = paper.replace(orbit={"j2_nodal_drift": True}).orbit
    expected = (
        -1.5
        * o.mean_motion_rad_s
        * 1.08262668e-3
        * (6378137.0 / 6878137.0) ** 2
        * math.cos(95.3 * DEG)
    )
    assert nodal_drift_rate(o) == pytest.approx(expected, rel=1e-12)
    assert nodal_drift_rate(paper.orbit) == 0.0
    # the node of the propagated orbit (from h) moves at that rate; 95.3 deg: 0.707 deg/day eastward
    t = np.array([0.0, 86400.0])
    h = orbit_normal(o, t)
    node = np.cross([0.0, 0.0, 1.0], h)
    raan = np.arctan2(node[:, 1], node[:, 0])
    assert (raan[1] - raan[0]) == pytest.approx(expected * 86400.0, rel=1e-6)
    assert expected * 86400.0 / DEG == pytest.approx(0.7068, abs=5e-4)


def test_paper_beta_angle_and_no_eclipse(paper):
    t = np.linspace(0.0, paper.orbit.period_s, 2000)
    beta = beta_angle_rad(orbit_normal(paper.orbit, t), sun_direction(paper.sun, t))
    np.testing.assert_allclose(beta / DEG, 84.7, atol=1e-9)
    r, _ = position_velocity(paper.orbit, t)
    assert not in_cylindrical_shadow(
        r, sun_direction(paper.sun, t), paper.orbit.earth_radius_m
    ).any()


def test_eclipse_fraction_at_beta_zero(paper):
    s = paper.replace(sun={"direction_I": [0.0, 1.0, 0.0]})
    o = s.orbit
    t = np.arange(0.0, o.period_s, 0.25)
    beta = beta_angle_rad(orbit_normal(o, t[:1]), sun_direction(s.sun, t[:1]))
    assert abs(beta[0]) < 1e-12
    r, _ = position_velocity(o, t)
    frac = in_cylindrical_shadow(r, sun_direction(s.sun, t), o.earth_radius_m).mean()
    expected = math.asin(o.earth_radius_m / o.semi_major_axis_m) / math.pi
    assert expected == pytest.approx(0.378, abs=5e-4)
    assert cylindrical_eclipse_fraction(o.altitude_m, o.earth_radius_m) == pytest.approx(expected)
    assert abs(frac - expected) < 0.005


def test_shadow_geometry():
    s = np.array([[1.0, 0.0, 0.0]] * 4)
    r = np.array([[-7e6, 0, 0], [7e6, 0, 0], [-7e6, 6.4e6, 0], [-7e6, 6.3e6, 0]])
    assert in_cylindrical_shadow(r, s, 6.378e6).tolist() == [True, False, False, True]


# USNO: 2024 equinoxes and solstices (UTC); the almanac formula is good to ~0.01 deg
@pytest.mark.parametrize(
    ("epoch", "lon_deg"),
    [
        ("2024-03-20T03:06:00", 0.0),
        ("2024-06-20T20:51:00", 90.0),
        ("2024-09-22T12:44:00", 180.0),
        ("2024-12-21T09:20:00", 270.0),
    ],
)
def test_solar_ephemeris_at_equinoxes_and_solstices(epoch, lon_deg):
    eps = 23.4393 * DEG
    lam = lon_deg * DEG
    ref = np.array([math.cos(lam), math.cos(eps) * math.sin(lam), math.sin(eps) * math.sin(lam)])
    s = sun_direction_almanac(julian_date(epoch))[0]
    assert np.linalg.norm(s) == pytest.approx(1.0, abs=1e-15)
    assert math.degrees(math.acos(min(1.0, float(s @ ref)))) < 0.015


def test_ephemeris_model_and_outages(paper):
    s = paper.replace(
        sun={
            "model": "ephemeris",
            "epoch_utc": "2024-03-20T03:06:00",
            "sun_sensor_outages_s": [[10.0, 20.0]],
        }
    )
    d = sun_direction(s.sun, [0.0, 86400.0 * 91.8])
    assert d[0] @ [1.0, 0.0, 0.0] > math.cos(0.015 * DEG)
    assert julian_date("2000-01-01T12:00:00") == 2451545.0
    assert in_outage(s.sun, [9.999, 10.0, 19.999, 20.0]).tolist() == [False, True, True, False]
