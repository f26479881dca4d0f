"""The Rerun writer: what goes in comes back out of the .rrd (in display units), steps are
drawn at their own levels, and the file keeps its size budget."""

from __future__ import annotations

import dataclasses
import subprocess
import uuid
from pathlib import Path

import numpy as np
import pytest
import rerun as rr  # a core dependency: a failed import fails the suite
from viz_examples import example_products

from toolkit import DEG, HOUR, NS_PER_S
from toolkit.errors import ConfigError, ToolkitError
from toolkit.viz.blueprint import AXES, ERRORS_TAB, SHADE_ROOT, steady_state_range
from toolkit.viz.decimation import change_point_indices, step_rows
from toolkit.viz.rerun_log import recording_id_for, write_replay_rrd
from toolkit.viz.series import unwrapped_deg
from toolkit.viz.view import rerun_executable

DEG_PER_H = DEG / HOUR


# ----------------------------------------------------------------------------- reading back


def read_rrd(path: Path, timeline: str = "sim_time") -> dict[str, dict]:
    """{entity: {"t": int64 ns (temporal rows), "rows": [(t, {component: value})], "static": {...}}}."""
    out: dict[str, dict] = {}
    for chunk in rr.chunk.RrdReader(path).stream():
        rb = chunk.to_record_batch()
        ent = out.setdefault(chunk.entity_path, {"static": {}, "rows": []})
        data = [n for n in rb.schema.names if not n.startswith("rerun.controls") and n != timeline]
        if chunk.is_static:
            for n in data:
                ent["static"][n] = rb.column(n).to_pylist()[-1]
            continue
        t = rb.column(timeline).cast("int64").to_numpy()
        cols = {n: rb.column(n).to_pylist() for n in data}
        for i in range(len(t)):
            ent["rows"].append((int(t[i]), {n: cols[n][i] for n in data}))
    for ent in out.values():
        ent["rows"].sort(key=lambda r: r[0])
        ent["t"] = np.array([r[0] for r in ent["rows"]], np.int64)
    return out


def column(ent: dict, component: str) -> np.ndarray:
    """(rows, k) float array of one component over time (None -> NaN)."""
    return np.array(
        [[np.nan if x is None else x for x in r[1][component]] for r in ent["rows"]], np.float64
    )


def blueprint_entities(path: Path) -> dict[str, dict]:
    """{blueprint entity: {component: last value}}."""
    reader = rr.chunk.RrdReader(path)
    [bp] = reader.blueprints()
    ents: dict[str, dict] = {}
    for chunk in reader.stream(store=bp):
        rb = chunk.to_record_batch()
        e = ents.setdefault(chunk.entity_path, {})
        for n in rb.schema.names:
            if not n.startswith("rerun.controls") and n not in ("log_time", "blueprint"):
                e[n] = rb.column(n).to_pylist()[-1]
    return ents


def blueprint_views(path: Path) -> dict[str, dict]:
    """{view display name: {"contents": query, "y": (lo, hi) | None, "x": (t0, t1) | None,
    "legend": bool | None, "entity": blueprint entity}} of every view and container."""
    ents = blueprint_entities(path)
    out: dict[str, dict] = {}
    for ent, comps in ents.items():
        name = next((v for k, v in comps.items() if k.endswith(":display_name")), None)
        if not name:
            continue
        name = name[0]
        y = ents.get(f"{ent}/ScalarAxis", {}).get("ScalarAxis:range")
        xr = ents.get(f"{ent}/TimeAxis", {}).get("TimeAxis:view_range")
        x = None
        if xr:
            r = xr[0] if isinstance(xr, list) else xr
            if r["start"] is not None:  # absolute (ns); None: infinite
                x = (r["start"] / NS_PER_S, r["end"] / NS_PER_S)
        out[name] = {
            "contents": ents.get(f"{ent}/ViewContents", {}).get("ViewContents:query", []),
            "y": tuple(y[0]) if y else None,
            "x": x,
            "legend": (ents.get(f"{ent}/PlotLegend", {}).get("PlotLegend:visible") or [None])[0],
            "entity": ent,
        }
    return out


@pytest.fixture(scope="module")
def products():
    return example_products(np.random.default_rng(7), duration_s=120.0)


@pytest.fixture(scope="module")
def rrd(tmp_path_factory, products) -> Path:
    path = tmp_path_factory.mktemp("rrd") / "replay.rrd"
    write_replay_rrd(path, products)
    return path


@pytest.fixture(scope="module")
def data(rrd):
    return read_rrd(rrd)


# ----------------------------------------------------------------------------- contents


def test_rrd_verify_passes(rrd):
    res = subprocess.run(
        [rerun_executable(), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 0, res.stdout + res.stderr


def test_no_temporary_file_left(rrd):
    assert [p.name for p in rrd.parent.iterdir()] == ["replay.rrd"]


def test_attitude_error_and_sigma_come_back_in_degrees(products, data):
    for f in products.filters:
        for j, axis in enumerate(AXES):
            base = f"/att_error/{axis}/{f.name}"
            err = data[f"{base}/error_deg"]
            np.testing.assert_array_equal(err["t"], f.t_ns)
            np.testing.assert_allclose(
                column(err, "Scalars:scalars")[:, 0], f.err_att_rad[:, j] / DEG, rtol=1e-12
            )
            band = data[f"{base}/sigma_band_deg"]
            np.testing.assert_array_equal(band["t"], f.t_ns)
            np.testing.assert_array_equal(column(band, "Measurements:values")[:, 0], 0.0)
            np.testing.assert_allclose(
                column(band, "Measurements:variances")[:, 0],
                (f.sigma_att_rad[:, j] / DEG) ** 2,
                rtol=1e-12,
            )
            lines = column(data[f"{base}/sigma_deg"], "Scalars:scalars")
            np.testing.assert_allclose(lines[:, 0], f.sigma_att_rad[:, j] / DEG, rtol=1e-12)
            np.testing.assert_allclose(lines[:, 1], -f.sigma_att_rad[:, j] / DEG, rtol=1e-12)
            one = column(data[f"/sigma/{axis}/{f.name}/sigma_deg"], "Scalars:scalars")[:, 0]
            np.testing.assert_allclose(one, f.sigma_att_rad[:, j] / DEG, rtol=1e-12)
            # styling is static and names the filter by its one label
            assert data[f"{base}/error_deg"]["static"]["SeriesLines:names"][0].startswith(f.label)


def test_bias_error_estimate_and_truth_in_deg_per_hour(products, data):
    f = products.filters[0]
    for j, axis in enumerate(AXES):
        base = f"/bias_error/{axis}/{f.name}"
        np.testing.assert_allclose(
            column(data[f"{base}/error_deg_per_h"], "Scalars:scalars")[:, 0],
            f.err_bias_rad_s[:, j] / DEG_PER_H,
            rtol=1e-12,
        )
        np.testing.assert_allclose(
            column(data[f"{base}/sigma_band_deg_per_h"], "Measurements:variances")[:, 0],
            (f.sigma_bias_rad_s[:, j] / DEG_PER_H) ** 2,
            rtol=1e-12,
        )
        np.testing.assert_allclose(
            column(data[f"/bias/{axis}/{f.name}/estimate_deg_per_h"], "Scalars:scalars")[:, 0],
            f.bias_B_rad_s[:, j] / DEG_PER_H,
            rtol=1e-12,
        )
        np.testing.assert_allclose(
            column(data[f"/bias/{axis}/true_deg_per_h"], "Scalars:scalars")[:, 0],
            products.true_bias_B_rad_s[:, j] / DEG_PER_H,
            rtol=1e-12,
        )


def test_closed_form_is_a_horizontal_line_over_the_run(products, data):
    f = next(f for f in products.filters if f.analytic_sigma_post_rad is not None)
    for j, axis in enumerate(AXES):
        ent = data[f"/att_error/{axis}/{f.name}/analytic_sigma_post_deg"]
        np.testing.assert_array_equal(ent["t"], [f.t_ns[0], f.t_ns[-1]])
        s = f.analytic_sigma_post_rad[j] / DEG
        np.testing.assert_allclose(column(ent, "Scalars:scalars"), [[s, -s], [s, -s]], rtol=1e-12)
        prior = column(data[f"/sigma/{axis}/closed_form_prior_deg"], "Scalars:scalars")
        np.testing.assert_allclose(prior[:, 0], f.analytic_sigma_prior_rad[j] / DEG, rtol=1e-12)
    ekf = next(f for f in products.filters if f.analytic_sigma_post_rad is None)
    assert f"/att_error/roll/{ekf.name}/analytic_sigma_post_deg" not in data


def test_steps_are_logged_at_their_own_levels_with_aggregation_off(products, data):
    """Issue 14 point 2: averaging must not invent levels (0.5 for the no-sun flag, 8.4 for
    a chi-square bound between 7.38 and 9.35)."""
    f = products.filters[1]
    bounds = data[f"/consistency/{f.name}/nis_bounds"]
    b = column(bounds, "Scalars:scalars")
    assert {tuple(r) for r in b} == {f.nis_bounds[2], f.nis_bounds[3]}
    ecl = data["/sensors/eclipse"]
    e = column(ecl, "Scalars:scalars")[:, 0]
    assert set(e) == {0.0, 1.0}
    idx = np.searchsorted(ecl["t"], products.truth_t_ns, side="right") - 1
    np.testing.assert_array_equal(e[idx], products.eclipse.astype(float))
    for ent in (bounds, ecl):
        assert ent["static"]["SeriesLines:aggregation_policy"] == [1]  # Off
        assert ent["static"]["SeriesLines:interpolation_mode"]  # a step
    # a line keeps its per-pixel envelope (MinMax), never the average
    assert data[f"/att_error/roll/{f.name}/error_deg"]["static"][
        "SeriesLines:aggregation_policy"
    ] == [5]


def test_eclipse_is_shaded_on_every_time_view(products, rrd, data):
    views = blueprint_views(rrd)
    ts = {
        n: v
        for n, v in views.items()
        if blueprint_entities(rrd).get(v["entity"], {}).get("ViewBlueprint:class_identifier")
        == ["TimeSeries"]
    }
    assert len(ts) >= 30
    t = products.truth_t_ns
    start = t[np.argmax(products.eclipse)]
    stop = t[len(t) - 1 - np.argmax(products.eclipse[::-1]) + 1]
    for name, v in ts.items():
        shades = [c for c in v["contents"] if c.startswith(SHADE_ROOT)]
        assert len(shades) == 1, name
        ent = data[shades[0]]
        vals = column(ent, "Measurements:values")[:, 0]
        var = column(ent, "Measurements:variances")[:, 0]
        # one interval: from the first sample without sun to the first sample with sun again
        np.testing.assert_array_equal(ent["t"], [start, stop, stop + 1])
        assert np.isnan(vals[2]) and np.isnan(var[2])
        # the band fills the view's initial y range exactly
        lo, hi = v["y"]
        np.testing.assert_allclose(vals[:2], 0.5 * (lo + hi))
        np.testing.assert_allclose(np.sqrt(var[:2]), 0.5 * (hi - lo))


def test_consistency_series(products, data):
    f = products.filters[1]
    nis = data[f"/consistency/{f.name}/nis"]
    ok = np.isfinite(f.nis)
    np.testing.assert_array_equal(nis["t"], f.nis_t_ns[ok])
    np.testing.assert_allclose(column(nis, "Scalars:scalars")[:, 0], f.nis[ok], rtol=1e-12)
    nees = data[f"/consistency/{f.name}/nees"]
    np.testing.assert_allclose(column(nees, "Scalars:scalars")[:, 0], f.nees, rtol=1e-12)
    # the moving means and their bounds are there (their arithmetic: test_viz_series)
    mean = column(data[f"/consistency/{f.name}/nis_mean"], "Scalars:scalars")[:, 0]
    bounds = column(data[f"/consistency/{f.name}/nis_mean_bounds"], "Scalars:scalars")
    assert np.all(bounds[:, 0] < 3.0) and np.all(bounds[:, 1] > 2.0)
    assert 0.5 < np.nanmean(mean / ((bounds[:, 0] + bounds[:, 1]) / 2)) < 1.5
    # measurement error: only where a sample exists (yaw has none in eclipse)
    yaw = data["/sensors/meas_error/yaw_deg"]
    have = np.isfinite(products.meas_error_rad[:, 2])
    assert not have.all()
    np.testing.assert_array_equal(yaw["t"], products.meas_t_ns[have])
    np.testing.assert_allclose(
        column(yaw, "Scalars:scalars")[:, 0], products.meas_error_rad[have, 2] / DEG, rtol=1e-12
    )


def test_three_d_truth_estimates_sun_and_texts(products, data):
    from scipy.spatial.transform import Rotation

    q = data["/world/body"]
    comp = next(c for c in q["rows"][0][1] if "quaternion" in c.lower())
    got = np.array([r[1][comp][0] for r in q["rows"]])
    rows = np.searchsorted(products.truth_t_ns, q["t"])
    np.testing.assert_allclose(got, products.truth_q_BL[rows], rtol=1e-6, atol=1e-7)
    # the estimate is the truth turned by its error magnified k times (scipy as the reference:
    # C_est = exp(-[k e x]) C_true is the passive DCM of the active rotation by k e, composed)
    from toolkit.viz.series import magnification

    k = magnification(products)
    f = products.filters[0]
    est = data[f"/world/est_{f.name}"]
    q_est = np.array([r[1][comp][0] for r in est["rows"]])
    i = np.searchsorted(f.t_ns, est["t"])
    want = (
        Rotation.from_quat(products.truth_q_BL[np.searchsorted(products.truth_t_ns, est["t"])])
        * Rotation.from_rotvec(k * f.err_att_rad[i])
    ).as_quat()
    dots = np.abs(np.sum(q_est * want, axis=1))  # q and -q are the same attitude
    np.testing.assert_allclose(dots, 1.0, atol=1e-9)
    # the sun arrow exists only while lit, the grey one only in eclipse
    lit = data["/world/sun"]
    n_lit = [len(r[1]["Arrows3D:vectors"] or []) for r in lit["rows"]]
    ecl = products.eclipse[np.searchsorted(products.truth_t_ns, lit["t"])]
    np.testing.assert_array_equal(np.array(n_lit) == 0, ecl)
    assert data["/summary"]["static"]["TextDocument:text"][0].startswith(products.summary_table)
    assert f"magnified ×{k:g}" in data["/world_key"]["static"]["TextDocument:text"][0]


def test_recording_properties(products, rrd, data):
    store = rr.chunk.RrdReader(rrd).recordings()[0]
    assert store.application_id == "toolkit"
    assert store.recording_id == recording_id_for(products)
    assert data["/__properties"]["static"]["RecordingInfo:name"] == [products.recording]
    props = data["/__properties/toolkit"]["static"]
    assert props["scenario"] == ["synthetic"]
    assert props["truth_present"] == ["true"]
    assert props["rerun_decimation"][0].startswith("none")
    assert props["rerun_bucket_s"] == ["0"]
    assert props["statistics_window"] == ["steady state"]


def test_blueprint_first_tab_and_opening_ranges(rrd, products):
    ents = blueprint_entities(rrd)
    root = ents["/viewport"]["ViewportBlueprint:root_container"]
    root = np.asarray(root, np.uint8).ravel().tobytes()
    tabs = ents[f"/container/{uuid.UUID(bytes=root)}"]
    assert tabs["ContainerBlueprint:container_kind"] == [1]  # Tabs
    first = "/" + tabs["ContainerBlueprint:contents"][0].lstrip("/")
    assert ents[first]["ContainerBlueprint:display_name"] == [ERRORS_TAB]
    views = blueprint_views(rrd)
    for v in views.values():
        ent = v["entity"]
        if ents.get(ent, {}).get("ViewBlueprint:class_identifier") != ["TimeSeries"]:
            continue
        # every query spans the whole recording (zooming out shows everything)
        [rng] = ents[f"{ent}/VisibleTimeRanges"]["VisibleTimeRanges:ranges"]
        assert rng["timeline"] == "sim_time"
        assert rng["range"] == {"start": None, "end": None}  # both infinite
    # the error views open on the statistics window, zoomed to the steady state
    w = products.steady_state_window_s
    for f in products.filters:
        v = views[f"{f.label} roll error ±1σ, grey σ(+) (deg) · steady state"]
        assert v["x"] == pytest.approx(w)
        lo, hi = v["y"]
        ref = steady_state_range(products, 0)
        assert lo <= ref[0] and hi >= ref[1] and hi < 3 * ref[1]


def test_same_products_same_content(tmp_path, products, data):
    again = tmp_path / "again.rrd"
    write_replay_rrd(again, example_products(np.random.default_rng(7), duration_s=120.0))
    other = read_rrd(again)
    assert sorted(other) == sorted(data)
    for ent in data:
        assert other[ent]["static"] == data[ent]["static"], ent
        np.testing.assert_array_equal(other[ent]["t"], data[ent]["t"])
        # repr: NaN (the gaps between shades) equals itself
        assert repr([r[1] for r in other[ent]["rows"]]) == repr([r[1] for r in data[ent]["rows"]])
    assert rr.chunk.RrdReader(again).recordings()[0].recording_id == recording_id_for(products)
    different = example_products(np.random.default_rng(8), duration_s=120.0)
    assert recording_id_for(different) != recording_id_for(products)


def test_without_truth_logs_estimates_sigma_and_nis_only(tmp_path):
    p = example_products(np.random.default_rng(3), duration_s=60.0, truth=False)
    path = tmp_path / "notruth.rrd"
    write_replay_rrd(path, p)
    data = read_rrd(path)
    assert not [e for e in data if e.endswith("/error_deg") or e.endswith("/error_deg_per_h")]
    assert not [e for e in data if e.startswith("/sensors") or "nees" in e]
    for f in p.filters:
        assert f"/att_error/roll/{f.name}/sigma_band_deg" in data
        assert f"/consistency/{f.name}/nis" in data
        np.testing.assert_allclose(
            column(data[f"/estimate/{f.name}/euler_BL_deg"], "Scalars:scalars"),
            f.est_euler_BL_rad / DEG,
            rtol=1e-12,
        )
    assert data["/__properties/toolkit"]["static"]["truth_present"] == ["false"]
    views = blueprint_views(path)
    # no truth: no claim of a steady state anywhere
    assert not [n for n in views if "steady state" in n and "not" not in n], list(views)


def test_fallback_window_is_never_called_a_steady_state(tmp_path):
    """Issue 14 point 10: a window the summary did not find from the data is named honestly."""
    p = dataclasses.replace(
        example_products(np.random.default_rng(12), duration_s=120.0), window_found=False
    )
    path = tmp_path / "fallback.rrd"
    write_replay_rrd(path, p)
    views = blueprint_views(path)
    titles = list(views)
    assert any("2nd half, not a steady state" in t for t in titles)
    assert not [t for t in titles if "· steady state" in t or "before the steady state" in t]
    text = read_rrd(path)["/summary"]["static"]["TextDocument:text"][0]
    assert "not a steady state" in text
    assert read_rrd(path)["/__properties/toolkit"]["static"]["statistics_window"] == [
        "2nd half, not a steady state"
    ]


def test_unwritable_target_is_a_toolkit_error(tmp_path, products):
    (tmp_path / "taken").mkdir()
    with pytest.raises(ToolkitError, match="is a directory"):
        write_replay_rrd(tmp_path / "taken", products)
    assert [p.name for p in tmp_path.iterdir()] == ["taken"]


def test_existing_file_is_replaced_whole(tmp_path, products):
    target = tmp_path / "out.rrd"
    target.write_bytes(b"old")
    write_replay_rrd(target, products)
    assert target.read_bytes()[:4] != b"old" and target.stat().st_size > 1000
    assert [p.name for p in tmp_path.iterdir()] == ["out.rrd"]


# ----------------------------------------------------------------------------- three filters


def test_a_third_filter_gets_its_colour_and_every_per_filter_view(tmp_path):
    """Issue 11: ekf-cal appears wherever a filter does, without special-casing, and its
    calibration gets a tab with the truth."""
    from toolkit.viz.style import filter_color

    p = example_products(
        np.random.default_rng(9), duration_s=300.0, filters=("sskf", "ekf", "ekf-cal")
    )
    path = tmp_path / "three.rrd"
    write_replay_rrd(path, p)
    views = blueprint_views(path)
    colours = {filter_color(f.name, i) for i, f in enumerate(p.filters)}
    assert len(colours) == 3
    for f in p.filters:
        for axis in AXES:
            assert f"{f.label} {axis} error ±1σ, grey σ(+) (deg) · steady state" in views
            assert any(
                n.startswith(f"{f.label} bias {'xyz'[AXES.index(axis)]} error") for n in views
            )
            assert any(n.startswith(f"{f.label} {axis} innovation") for n in views)
        # the multi-filter views name every filter with its colour
        sigma = next(n for n in views if n.startswith("Roll reported 1σ"))
        assert f.label in sigma
        assert f"/sigma/roll/{f.name}/sigma_deg" in views[sigma]["contents"]
    data = read_rrd(path)
    cal = p.filters[2]
    ent = data["/calibration/scale_factor_x/ekf-cal/estimate_ppm"]
    np.testing.assert_allclose(
        column(ent, "Scalars:scalars")[:, 0], cal.calibration[:, 0] * 1e6, rtol=1e-12
    )
    true = column(data["/calibration/misalignment_xy/true_mrad"], "Scalars:scalars")[:, 0]
    np.testing.assert_allclose(true, p.true_calibration[3] * 1e3)
    assert any(n.startswith("Misalignment xy (mrad)") for n in views)


def test_nees_dof_and_bounds_follow_the_products(tmp_path):
    """Issue 14 point 3: a 3-dof NEES (bias truth filled) is drawn against 3-dof bounds."""
    p = example_products(np.random.default_rng(10), duration_s=600.0, nees_dof=3)
    path = tmp_path / "nees3.rrd"
    write_replay_rrd(path, p)
    views = blueprint_views(path)
    title = next(n for n in views if n.startswith("NEES"))
    assert title.startswith("NEES (3 dof)")
    b = column(read_rrd(path)["/consistency/nees_mean_bounds"], "Scalars:scalars")
    # bounds of a mean of 3-dof samples bracket 3, not 6
    assert np.all(b[:, 0] < 3.0) and np.all(b[:, 1] > 3.0) and np.all(b[:, 1] < 6.0 * 2)
    assert np.median(b[:, 1]) < 6.0


# ----------------------------------------------------------------------------- imported data


def test_imported_bench_views_name_its_frame_and_skip_filled_columns(tmp_path):
    # what an imported bench trial hands over: a lab frame (not LVLH), no actuators, the
    # momentum filled with zeros by the importer, attitudes far from zero, no sun
    base = example_products(np.random.default_rng(4), duration_s=60.0)
    big = np.deg2rad(np.array([170.0, 40.0, -120.0])) * np.ones((len(base.truth_t_ns), 1))
    p = dataclasses.replace(
        base,
        reference_frame="ENU",
        control_t_ns=None,
        torque_B_Nm=None,
        wheel_momentum_B_Nms=None,
        h_total_I=np.zeros_like(base.h_total_I),
        h_total_rel_change=np.zeros_like(base.h_total_rel_change),
        pointing_error_rad=big,
        sun_L=None,
        sun_note="the recording has no scenario (imported data): the sun is unknown",
        import_info={"import.attitude_sensor": "synthesized from the optical reference"},
        mapping_toml='[source]\nname = "bench"\n',
        notes=("NEES uses the attitude states only (3 dof)",),
    )
    path = tmp_path / "bench.rrd"
    write_replay_rrd(path, p)
    views = blueprint_views(path)
    assert not [v for v in views if "LVLH" in v], views
    assert any(v.startswith("True attitude: Euler angles B rel. ENU (deg, 3-2-1)") for v in views)
    assert not [v for v in views if "momentum" in v.lower() or "torque" in v.lower()], views
    assert "3D" in views and "Import and mapping" in views
    data = read_rrd(path)
    labels = data["/world/lvlh_labels"]["static"]["Points3D:labels"]
    assert labels == ["x_ENU", "y_ENU", "z_ENU"]
    assert "/world/sun" not in data and "/world/earth" not in data
    assert (
        "no sun arrow: the recording has no scenario"
        in data["/world_key"]["static"]["TextDocument:text"][0]
    )
    scen = data["/scenario"]["static"]["TextDocument:text"][0]
    assert "synthesized from the optical reference" in scen and 'name = "bench"' in scen
    assert "3 dof" in data["/summary"]["static"]["TextDocument:text"][0]


def test_control_views_zoom_past_the_initial_transient(products):
    from toolkit.viz.blueprint import robust_range

    t = products.control_t_ns
    torque = products.torque_B_Nm.copy()
    torque[:5] = 1.0  # a spike at the start: 1e5 x the steady-state torque
    lo, hi = robust_range(products, [(t, torque)])
    t_s = t / NS_PER_S
    win = (t_s >= products.steady_state_window_s[0]) & (t_s <= products.steady_state_window_s[1])
    ref = 1.2 * np.quantile(np.abs(products.torque_B_Nm[win]), 0.999)
    np.testing.assert_allclose([lo, hi], [-ref, ref], rtol=1e-12)
    assert hi < 1e-3
    assert robust_range(products, [(t, np.zeros_like(torque))]) is None
    lo, hi = robust_range(products, [(t, np.abs(torque))], from_zero=True)
    assert lo == 0.0 and hi == pytest.approx(ref)


def test_euler_views_are_unwrapped_across_the_180_degree_cut():
    yaw = np.deg2rad(np.r_[170.0, 179.0, -179.0, -170.0, np.nan, -160.0])
    a = np.stack([np.zeros(6), np.zeros(6), yaw], axis=1)
    out = unwrapped_deg(a)
    np.testing.assert_allclose(out[[0, 1, 2, 3, 5], 2], [170.0, 179.0, 181.0, 190.0, 200.0])
    assert np.isnan(out[4, 2])
    small = np.deg2rad(np.random.default_rng(1).normal(size=(50, 3)))
    np.testing.assert_allclose(unwrapped_deg(small), small / DEG, rtol=0, atol=0)


def test_change_points_reconstruct_a_step_signal():
    s = np.array([0, 0, 1, 1, 1, 0, 0, 2, 2], int)
    idx = change_point_indices(s)
    np.testing.assert_array_equal(idx, [0, 2, 5, 7, 8])
    recon = s[idx][np.searchsorted(idx, np.arange(len(s)), side="right") - 1]
    np.testing.assert_array_equal(recon, s)
    rows = step_rows(s)
    np.testing.assert_array_equal(rows, [0, 1, 2, 4, 5, 6, 7, 8])
    recon = s[rows][np.searchsorted(rows, np.arange(len(s)), side="right") - 1]
    np.testing.assert_array_equal(recon, s)
    # two columns (lower and upper chi-square bound) change together
    two = np.stack([s, 2 * s], axis=1)
    np.testing.assert_array_equal(change_point_indices(two), idx)


# ----------------------------------------------------------------------------- size budget


@pytest.fixture(scope="module")
def long_products():
    # 6 h at 10 Hz on the evaluation grid: 216,001 rows per series
    return example_products(
        np.random.default_rng(5),
        duration_s=21600.0,
        gyro_hz=10.0,
        meas_hz=0.2,
        filters=("sskf", "ekf"),
    )


def test_budget_is_met_by_choosing_the_bucket_and_stated(tmp_path, long_products):
    """Issue 12 item 2: the size budget holds, the envelopes survive, the bucket is stated."""
    p = long_products
    full = tmp_path / "full.rrd"
    res_full = write_replay_rrd(full, p, budget_bytes=None, max_line_buckets=None)
    assert res_full.bucket_ns is None
    big = full.stat().st_size
    budget = int(big / 6)
    small = tmp_path / "small.rrd"
    res = write_replay_rrd(small, p, budget_bytes=budget, max_line_buckets=None)
    assert small.stat().st_size <= budget
    assert res.bucket_ns is not None and res.bucket_ns >= 1_000_000_000
    data = read_rrd(small)
    f = p.filters[0]
    err = data["/att_error/roll/sskf/error_deg"]
    v = column(err, "Scalars:scalars")[:, 0]
    full_err = f.err_att_rad[:, 0] / DEG
    assert v.max() == full_err.max() and v.min() == full_err.min()
    assert len(v) <= 2 * (int(f.t_ns[-1] - f.t_ns[0]) // res.bucket_ns + 1)
    band = column(data["/att_error/roll/sskf/sigma_band_deg"], "Measurements:variances")[:, 0]
    np.testing.assert_allclose(np.sqrt(band.max()), (f.sigma_att_rad[:, 0] / DEG).max(), rtol=1e-12)
    word = res.describe()
    views = blueprint_views(small)
    assert any(n.endswith(f"min/max per {word}") for n in views if n.startswith("SSKF roll"))
    props = data["/__properties/toolkit"]["static"]
    assert props["rerun_bucket_s"] == [f"{res.bucket_ns / NS_PER_S:g}"]
    assert props["rerun_budget_bytes"] == [str(budget)]
    assert f"min/max per {word}" in props["rerun_decimation"][0]


def test_an_overview_keeps_at_most_max_line_buckets(tmp_path, long_products):
    from toolkit.viz.decimation import MAX_LINE_BUCKETS

    p = long_products
    res = write_replay_rrd(tmp_path / "o.rrd", p)  # the default budget is far away
    span = p.time_span_ns()[1] - p.time_span_ns()[0]
    assert res.bucket_ns >= span / MAX_LINE_BUCKETS
    n = len(read_rrd(tmp_path / "o.rrd")["/att_error/yaw/ekf/error_deg"]["t"])
    assert n <= 2 * MAX_LINE_BUCKETS + 2


def test_budget_too_small_for_any_bucket_is_refused(tmp_path, products):
    with pytest.raises(ConfigError, match="rrd-budget-mb"):
        write_replay_rrd(tmp_path / "x.rrd", products, budget_bytes=10_000)
    assert not list(tmp_path.iterdir())


def test_window_writes_full_resolution_for_the_interval_only(tmp_path, long_products):
    p = long_products
    path = tmp_path / "window.rrd"
    res = write_replay_rrd(path, p, budget_bytes=30_000_000, window_s=(1000.0, 1600.0))
    assert res.bucket_ns is None  # 600 s at 10 Hz fit: every sample
    data = read_rrd(path)
    f = p.filters[1]
    err = data["/att_error/pitch/ekf/error_deg"]
    keep = (f.t_ns >= 1000 * NS_PER_S) & (f.t_ns <= 1600 * NS_PER_S)
    np.testing.assert_array_equal(err["t"], f.t_ns[keep])
    np.testing.assert_allclose(
        column(err, "Scalars:scalars")[:, 0], f.err_att_rad[keep, 1] / DEG, rtol=1e-12
    )
    props = data["/__properties/toolkit"]["static"]
    assert props["rerun_window_s"] == ["1000 .. 1600"]
    assert "Drill-down file" in data["/summary"]["static"]["TextDocument:text"][0]
    with pytest.raises(ConfigError, match="no sample"):
        write_replay_rrd(tmp_path / "empty.rrd", p, window_s=(1e6, 2e6))
    with pytest.raises(ConfigError, match="after the start"):
        write_replay_rrd(tmp_path / "rev.rrd", p, window_s=(10.0, 5.0))
