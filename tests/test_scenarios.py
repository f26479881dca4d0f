"""The named scenarios load, and differ from the paper's only where they say they do."""

from __future__ import annotations

import math

import numpy as np
import pytest

from toolkit.config import SCENARIO_NAMES, load_scenario, to_dict

PAPER = to_dict(load_scenario("paper"))

#: scenario -> the keys ((table, key)) allowed to differ from paper.toml besides name/description
INTENDED: dict[str, set[tuple[str, str]]] = {
    "eclipse": {("sun", "direction_I")},
    "long-update-10": {("estimator", "t_update_s")},
    "long-update-30": {("estimator", "t_update_s")},
    "no-lpf": {("control", "lpf_enabled"), ("estimator", "onboard")},
    "transient": {("scenario", "duration_s"), ("gyro", "bias_initial_deg_s")},
}


def _diff(a: dict, b: dict) -> set[tuple[str, str]]:
    return {(sec, k) for sec in a for k in a[sec] if a[sec][k] != b[sec][k]}


def test_all_scenarios_ship():
    assert set(INTENDED) | {"paper"} <= set(SCENARIO_NAMES)


@pytest.mark.parametrize("name", sorted(INTENDED))
def test_scenario_differs_from_paper_only_where_intended(name):
    s = load_scenario(name)
    assert s.scenario.name == name
    d = _diff(to_dict(s), PAPER) - {("scenario", "name"), ("scenario", "description")}
    assert d == INTENDED[name]


def test_changed_values():
    assert load_scenario("long-update-10").estimator.t_update_s == 10.0
    assert load_scenario("long-update-30").estimator.t_update_s == 30.0
    s = load_scenario("no-lpf")
    assert s.control.lpf_enabled is False and s.estimator.onboard == "sskf"
    t = load_scenario("transient")
    np.testing.assert_allclose(
        t.gyro.bias_initial_deg_s, 10 * np.asarray(load_scenario("paper").gyro.bias_initial_deg_s)
    )


def _beta_and_shadow(s) -> tuple[float, float, tuple[float, float]]:
    """Sun beta angle, cylindrical-shadow duration (closed form) and first shadow interval."""
    o = s.orbit
    i, raan = math.radians(o.inclination_deg), math.radians(o.raan_deg)
    h = np.array([math.sin(i) * math.sin(raan), -math.sin(i) * math.cos(raan), math.cos(i)])
    node = np.array([math.cos(raan), math.sin(raan), 0.0])
    m = np.cross(h, node)
    sun = np.asarray(s.sun.direction_I) / np.linalg.norm(s.sun.direction_I)
    beta = math.asin(float(h @ sun))
    r_over_a = o.earth_radius_m / o.semi_major_axis_m
    dur = o.period_s / math.pi * math.acos(math.sqrt(1 - r_over_a**2) / math.cos(beta))
    t = np.arange(0.0, o.period_s, 0.1)
    u = math.radians(o.arg_latitude_initial_deg) + o.mean_motion_rad_s * t
    r = o.semi_major_axis_m * (np.cos(u)[:, None] * node + np.sin(u)[:, None] * m)
    along = r @ sun
    perp = np.linalg.norm(r - along[:, None] * sun, axis=1)
    shadow = (along < 0) & (perp < o.earth_radius_m)
    return beta, dur, (float(t[shadow][0]), float(t[shadow][-1]))


def test_eclipse_geometry_gives_1800_s_shadow_after_the_transient():
    s = load_scenario("eclipse")
    assert s.sun.shadow and s.sun.sun_sensor_outages_s == ()
    beta, dur, (t0, t1) = _beta_and_shadow(s)
    assert math.degrees(beta) == pytest.approx(46.48, abs=0.01)
    assert dur == pytest.approx(1800.0, abs=0.5)  # closed form for the cylindrical shadow
    assert t0 == pytest.approx(2400.0, abs=1.0) and t1 == pytest.approx(4200.0, abs=1.0)
    # the paper's own geometry is dawn-dusk (beta 84.7 deg): never in shadow
    # the paper's own geometry is dawn-dusk (beta = asin(h . [1, 0, 0]) = 84.7 deg): no shadow
    beta_p = math.asin(math.sin(math.radians(95.3)) * math.sin(math.radians(90.0)))
    assert math.degrees(beta_p) == pytest.approx(84.7, abs=0.01)


def test_user_file_can_build_on_a_named_scenario(tmp_path):
    p = tmp_path / "mine.toml"
    p.write_text('base = "long-update-30"\n[scenario]\nseed = 7\n')
    s = load_scenario(p)
    assert s.estimator.t_update_s == 30.0 and s.scenario.seed == 7


def test_eclipse_scenario_simulated_shadow_matches_geometry():
    from toolkit.sim import closed_loop as sim

    s = load_scenario("eclipse", scenario={"duration_s": 4800.0})
    out = sim.simulate(s)
    truth = out.channels["/truth/state"]
    ecl = truth.col("in_eclipse") > 0.5
    t = truth.t_s
    assert t[ecl][0] == pytest.approx(2400.0, abs=2.0)
    assert t[ecl][-1] == pytest.approx(4200.0, abs=2.0)
    sun = out.channels["/sensors/sun"]
    assert not np.isin(sun.t_ns, truth.t_ns[ecl]).any()  # no sun sample in the shadow
