"""toolkit.views: what a replay hands the viewer - NEES dof from the summary, the honest window,
the sun seen from the spacecraft, the import's notes - and the products' own checks."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from viz_examples import example_products

from toolkit import NS_PER_S
from toolkit.analysis import windows
from toolkit.config import load_scenario
from toolkit.flight import simulate_recording
from toolkit.replay import ReplayOptions, replay_recording
from toolkit.sim.sun import sun_direction
from toolkit.telemetry import schema
from toolkit.telemetry.reader import read_recording
from toolkit.views import build_products
from toolkit.viz.products import crop

REPO = Path(__file__).resolve().parents[1]
SLICE = REPO / "tests" / "data" / "broad_02_slice.parquet"


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    p = tmp_path_factory.mktemp("rec") / "short.mcap"
    s = load_scenario("paper", scenario={"duration_s": 1500.0, "seed": 7})
    simulate_recording(s, p)
    res = replay_recording(p, ReplayOptions())
    data = read_recording(p)
    return res, data, build_products(res, data)


def test_simulated_products_follow_the_summary(simulated):
    res, data, prod = simulated
    s = res.summary
    assert [f.name for f in prod.filters] == list(res.outputs)
    assert [f.label for f in prod.filters] == [s.filters[n].label for n in res.outputs]
    assert prod.window_found == (s.steady_state_window_rule == windows.RULE_FOUND)
    assert prod.window_rule == s.steady_state_window_rule
    for f in prod.filters:
        e = res.evaluations[f.name]
        assert f.nees_dof == s.filters[f.name].stats.nees_dof == 6
        np.testing.assert_array_equal(f.nees, e.nees)
    truth = data.channels[schema.TRUTH.topic]
    np.testing.assert_array_equal(
        prod.true_bias_B_rad_s,
        truth.cols("gyro_bias_x_rad_s", "gyro_bias_y_rad_s", "gyro_bias_z_rad_s"),
    )


def test_sun_direction_in_lvlh_against_the_orbit(simulated):
    """z_L is nadir, -r/|r|: the sun's z component in L is -r_hat . s_I, from the navigation
    position directly (independent of the LVLH construction)."""
    _, data, prod = simulated
    assert prod.sun_L is not None and prod.sun_note == ""
    np.testing.assert_allclose(np.linalg.norm(prod.sun_L, axis=1), 1.0, atol=1e-9)
    nav = data.channels[schema.NAVIGATION.topic]
    from toolkit.config import scenario_from_toml

    sc = scenario_from_toml(data.scenario_toml)
    t = prod.truth_t_ns
    i = np.searchsorted(nav.t_ns, t)
    exact = (i < len(nav.t_ns)) & (nav.t_ns[np.minimum(i, len(nav.t_ns) - 1)] == t)
    r = nav.cols("r_x_m", "r_y_m", "r_z_m")[i[exact]]
    s_I = sun_direction(sc.sun, t[exact] / NS_PER_S)
    want = -np.sum(r / np.linalg.norm(r, axis=1)[:, None] * s_I, axis=1)
    np.testing.assert_allclose(prod.sun_L[exact, 2], want, atol=1e-7)


def test_imported_bench_products_carry_the_import_notes_and_a_3_dof_nees(tmp_path):
    from toolkit.telemetry.importer import import_file, write_result

    imp, _ = import_file(SLICE, mapping="broad", seed=0)
    out = tmp_path / "broad.mcap"
    write_result(imp, out)
    res = replay_recording(out, ReplayOptions(filters=("sskf", "ekf")))
    prod = build_products(res, read_recording(out))
    for f in prod.filters:
        # the bias truth is filled: the summary scores the attitude NEES, and so does the view
        assert f.nees_dof == res.summary.filters[f.name].stats.nees_dof == 3
        np.testing.assert_array_equal(f.nees, res.evaluations[f.name].nees_att)
        assert f.nees_bounds[1] < 10.0  # 3 dof: 9.35, not 6-dof 14.45
    assert "synthesized" in prod.import_info["import.attitude_sensor"]
    assert "import.truth_real_fields" in prod.import_info
    assert prod.mapping_toml and "[source]" in prod.mapping_toml
    assert prod.sun_L is None and "no scenario" in prod.sun_note
    assert not prod.is_lvlh
    assert any("filled" in n for n in prod.notes)


def test_products_refuse_inconsistent_shapes():
    p = example_products(np.random.default_rng(0), duration_s=30.0)
    f = p.filters[0]
    with pytest.raises(ValueError, match="sigma_att_rad"):
        dataclasses.replace(f, sigma_att_rad=f.sigma_att_rad[:-1])
    with pytest.raises(ValueError, match="sun_L"):
        dataclasses.replace(p, sun_L=p.sun_L[:, :2])
    with pytest.raises(ValueError, match="unique"):
        dataclasses.replace(p, filters=[f, f])


def test_crop_keeps_every_series_inside_the_interval():
    p = example_products(np.random.default_rng(1), duration_s=600.0)
    c = crop(p, 100.0, 200.0)
    lo, hi = 100 * NS_PER_S, 200 * NS_PER_S
    for t in (c.truth_t_ns, c.meas_t_ns, c.control_t_ns, *(f.t_ns for f in c.filters)):
        assert t[0] >= lo and t[-1] <= hi and len(t) > 0
    f0, g0 = p.filters[0], c.filters[0]
    keep = (f0.t_ns >= lo) & (f0.t_ns <= hi)
    np.testing.assert_array_equal(g0.err_att_rad, f0.err_att_rad[keep])
    np.testing.assert_array_equal(c.sun_L, p.sun_L[(p.truth_t_ns >= lo) & (p.truth_t_ns <= hi)])
    # outside the steady state: the interval is the window, not called a steady state
    assert c.steady_state_window_s == (100.0, 200.0) and not c.window_found
    inside = crop(p, 400.0, 500.0)
    assert inside.steady_state_window_s == (400.0, 500.0) and inside.window_found
    with pytest.raises(ValueError, match="after the start"):
        crop(p, 5.0, 5.0)
