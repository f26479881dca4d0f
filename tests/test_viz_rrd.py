"""The Rerun writer: what goes in comes back out of the .rrd (in display units)."""

from __future__ import annotations

import dataclasses
import subprocess
import uuid
from pathlib import Path

import numpy as np
import pytest
import rerun as rr  # noqa: E402 - a core dependency: a failed import fails the suite

from toolkit import DEG, HOUR, NS_PER_S  # noqa: E402
from toolkit.errors import ToolkitError  # noqa: E402
from toolkit.viz.blueprint import AXES, ERRORS_TAB, steady_state_range  # noqa: E402
from toolkit.viz.products import example_products  # noqa: E402
from toolkit.viz.rerun_log import (  # noqa: E402
    DECIMATE_ABOVE_ROWS,
    DECIMATION_BUCKET_S,
    DECIMATION_TARGET_BUCKETS,
    _minmax_indices_1d,
    change_point_indices,
    minmax_indices,
    recording_id_for,
    step_rows,
    write_replay_rrd,
)
from toolkit.viz.view import rerun_executable  # noqa: E402

DEG_PER_H = DEG / HOUR


# ----------------------------------------------------------------------------- reading back


def read_rrd(path: Path) -> dict[str, dict]:
    """{entity: {"t": int64 ns (temporal rows), component: list of per-row lists, "static": {...}}}."""
    out: dict[str, dict] = {}
    for chunk in rr.chunk.RrdReader(path).stream():
        rb = chunk.to_record_batch()
        ent = out.setdefault(chunk.entity_path, {"static": {}, "rows": []})
        data = [
            n for n in rb.schema.names if not n.startswith("rerun.controls") and n != "sim_time"
        ]
        if chunk.is_static:
            for n in data:
                ent["static"][n] = rb.column(n).to_pylist()[-1]
            continue
        t = rb.column("sim_time").cast("int64").to_numpy()
        cols = {n: rb.column(n).to_pylist() for n in data}
        for i in range(len(t)):
            ent["rows"].append((int(t[i]), {n: cols[n][i] for n in data}))
    for ent in out.values():
        ent["rows"].sort(key=lambda r: r[0])
        ent["t"] = np.array([r[0] for r in ent["rows"]], np.int64)
    return out


def column(ent: dict, component: str) -> np.ndarray:
    """(rows, k) float array of one component over time."""
    return np.array([r[1][component] for r in ent["rows"]], np.float64)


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


# ----------------------------------------------------------------------------- tests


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
            # styling is static and names the filter
            assert f.label in data[f"{base}/error_deg"]["static"]["SeriesLines:names"][0]


def test_bias_error_in_deg_per_hour(products, data):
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


def test_analytic_sigma_is_a_horizontal_line_over_the_run(products, data):
    f = next(f for f in products.filters if f.analytic_sigma_post_rad is not None)
    for j, axis in enumerate(AXES):
        ent = data[f"/att_error/{axis}/{f.name}/analytic_sigma_post_deg"]
        np.testing.assert_array_equal(ent["t"], [f.t_ns[0], f.t_ns[-1]])
        s = f.analytic_sigma_post_rad[j] / DEG
        np.testing.assert_allclose(column(ent, "Scalars:scalars"), [[s, -s], [s, -s]], rtol=1e-12)
    ekf = next(f for f in products.filters if f.analytic_sigma_post_rad is None)
    assert f"/att_error/roll/{ekf.name}/analytic_sigma_post_deg" not in data


def test_consistency_and_sensor_series(products, data):
    f = products.filters[1]
    nis = data[f"/consistency/{f.name}/nis"]
    ok = np.isfinite(f.nis)
    np.testing.assert_array_equal(nis["t"], f.nis_t_ns[ok])
    np.testing.assert_allclose(column(nis, "Scalars:scalars")[:, 0], f.nis[ok], rtol=1e-12)
    # the bounds follow the dof of each sample (2 axes in eclipse, 3 outside)
    bounds = data[f"/consistency/{f.name}/nis_bounds"]
    b = column(bounds, "Scalars:scalars")
    assert {tuple(r) for r in b} == {f.nis_bounds[2], f.nis_bounds[3]}
    assert data[f"/consistency/{f.name}/nis_bounds"]["static"]["SeriesLines:interpolation_mode"]
    nees = data[f"/consistency/{f.name}/nees"]
    np.testing.assert_allclose(column(nees, "Scalars:scalars")[:, 0], f.nees, rtol=1e-12)
    # measurement error: only where a sample exists (yaw has none in eclipse)
    yaw = data["/sensors/meas_error/yaw_deg"]
    have = np.isfinite(products.meas_error_rad[:, 2])
    assert not have.all()
    np.testing.assert_array_equal(yaw["t"], products.meas_t_ns[have])
    np.testing.assert_allclose(
        column(yaw, "Scalars:scalars")[:, 0], products.meas_error_rad[have, 2] / DEG, rtol=1e-12
    )
    # eclipse: change points only, exact under step interpolation
    ecl = data["/sensors/eclipse"]
    e = column(ecl, "Scalars:scalars")[:, 0]
    idx = np.searchsorted(ecl["t"], products.truth_t_ns, side="right") - 1
    np.testing.assert_array_equal(e[idx], products.eclipse.astype(float))
    assert len(e) <= 7  # first, last, and two rows per change (2 changes), last - 1


def test_three_d_and_texts(products, data):
    q = data["/world/body"]
    assert len(q["t"]) > 0
    comp = next(c for c in q["rows"][0][1] if "quaternion" in c.lower())
    got = np.array([r[1][comp][0] for r in q["rows"]])
    rows = np.searchsorted(products.truth_t_ns, q["t"])
    np.testing.assert_allclose(got, products.truth_q_BL[rows], rtol=1e-6, atol=1e-7)
    assert data["/summary"]["static"]["TextDocument:text"] == [products.summary_table]


def test_recording_properties(products, rrd, data):
    store = rr.chunk.RrdReader(rrd).recordings()[0]
    assert store.application_id == "toolkit"
    assert store.recording_id == recording_id_for(products)
    assert data["/__properties"]["static"]["RecordingInfo:name"] == [products.recording]
    props = data["/__properties/toolkit"]["static"]
    assert props["scenario"] == ["synthetic"]
    assert props["truth_present"] == ["true"]
    assert props["rerun_decimation"][0].startswith("none")


def test_blueprint_first_tab_and_whole_range(rrd):
    reader = rr.chunk.RrdReader(rrd)
    [bp] = reader.blueprints()
    ents: dict[str, dict] = {}
    for chunk in reader.stream(store=bp):
        rb = chunk.to_record_batch()
        e = ents.setdefault(chunk.entity_path, {})
        for n in rb.schema.names:
            if not n.startswith("rerun.controls") and n not in ("log_time", "blueprint"):
                e[n] = rb.column(n).to_pylist()[-1]
    root = ents["/viewport"]["ViewportBlueprint:root_container"]
    root = np.asarray(root, np.uint8).ravel().tobytes()
    tabs = ents[f"/container/{uuid.UUID(bytes=root)}"]
    assert tabs["ContainerBlueprint:container_kind"] == [1]  # Tabs
    first = "/" + tabs["ContainerBlueprint:contents"][0].lstrip("/")
    assert ents[first]["ContainerBlueprint:display_name"] == [ERRORS_TAB]
    views = [
        p for p, e in ents.items() if e.get("ViewBlueprint:class_identifier") == ["TimeSeries"]
    ]
    assert len(views) >= 15
    for v in views:
        [rng] = ents[f"{v}/VisibleTimeRanges"]["VisibleTimeRanges:ranges"]
        assert rng["timeline"] == "sim_time"
        assert rng["range"] == {"start": None, "end": None} or (
            rng["range"]["start"]["kind"] == rng["range"]["end"]["kind"] == "infinite"
        )


def test_same_products_same_content(tmp_path, products, data):
    again = tmp_path / "again.rrd"
    write_replay_rrd(again, example_products(np.random.default_rng(7), duration_s=120.0))
    other = read_rrd(again)
    assert sorted(other) == sorted(data)
    for ent in data:
        assert other[ent]["static"] == data[ent]["static"], ent
        np.testing.assert_array_equal(other[ent]["t"], data[ent]["t"])
        assert [r[1] for r in other[ent]["rows"]] == [r[1] for r in data[ent]["rows"]], ent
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


# ----------------------------------------------------------------------------- decimation


def _reference_minmax(t_ns, y, bucket_ns):
    """Independent numpy reference: per bucket, the first argmin and first argmax of finite y."""
    b = (t_ns - t_ns[0]) // bucket_ns
    keep = []
    for u in np.unique(b):
        idx = np.flatnonzero(b == u)
        v = y[idx]
        fin = np.isfinite(v)
        if not fin.any():
            keep.append(idx[0])
            continue
        vv = np.where(fin, v, np.inf)
        keep.append(idx[np.argmin(vv)])
        keep.append(idx[np.argmax(np.where(fin, v, -np.inf))])
    return np.unique(keep)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_minmax_decimation_matches_reference_and_py_func(seed):
    rng = np.random.default_rng(seed)
    n = 5000
    t = np.cumsum(rng.integers(50_000_000, 150_000_000, n)).astype(np.int64)
    y = rng.standard_normal(n)
    y[rng.random(n) < 0.05] = np.nan
    y[1000:1030] = np.nan  # whole buckets of NaN keep a gap marker
    bucket = NS_PER_S
    ref = _reference_minmax(t, y, bucket)
    np.testing.assert_array_equal(minmax_indices(t, y, bucket), ref)
    np.testing.assert_array_equal(_minmax_indices_1d.py_func(t, y, bucket), ref)
    # the envelope survives: per bucket, the same min and max
    keep = minmax_indices(t, y, bucket)
    b_all, b_keep = (t - t[0]) // bucket, (t[keep] - t[0]) // bucket
    for u in np.unique(b_all)[::37]:
        v = y[b_all == u]
        if np.isfinite(v).any():
            w = y[keep][b_keep == u]
            assert np.nanmax(w) == np.nanmax(v) and np.nanmin(w) == np.nanmin(v)


def test_change_points_reconstruct_a_step_signal():
    s = np.array([0, 0, 1, 1, 1, 0, 0, 2, 2], int)
    idx = change_point_indices(s)
    np.testing.assert_array_equal(idx, [0, 2, 5, 7, 8])
    recon = s[idx][np.searchsorted(idx, np.arange(len(s)), side="right") - 1]
    np.testing.assert_array_equal(recon, s)
    # step_rows adds each segment's last row, so the viewer's per-pixel averaging cannot
    # hold an averaged level across a long segment
    rows = step_rows(s)
    np.testing.assert_array_equal(rows, [0, 1, 2, 4, 5, 6, 7, 8])
    recon = s[rows][np.searchsorted(rows, np.arange(len(s)), side="right") - 1]
    np.testing.assert_array_equal(recon, s)


def test_long_replay_is_decimated_with_envelopes_intact(tmp_path):
    # 2.5 h at 10 Hz: 90,001 gyro steps > DECIMATE_ABOVE_ROWS
    p = example_products(
        np.random.default_rng(5), duration_s=9000.0, filters=("sskf",), meas_hz=0.2
    )
    f = p.filters[0]
    assert len(f.t_ns) > DECIMATE_ABOVE_ROWS
    path = tmp_path / "long.rrd"
    write_replay_rrd(path, p)
    data = read_rrd(path)
    err = data["/att_error/roll/sskf/error_deg"]
    # 9000 s / 4,000 target buckets = 2.25 s: a long run gets the 1 s cap
    span = int(f.t_ns[-1] - f.t_ns[0])
    bucket = min(int(DECIMATION_BUCKET_S * NS_PER_S), span // DECIMATION_TARGET_BUCKETS)
    assert bucket == NS_PER_S
    n_buckets = span // bucket + 1
    assert n_buckets <= len(err["t"]) <= 2 * n_buckets <= 2 * DECIMATE_ABOVE_ROWS + 2
    v = column(err, "Scalars:scalars")[:, 0]
    full = f.err_att_rad[:, 0] / DEG
    assert v.max() == full.max() and v.min() == full.min()
    band = column(data["/att_error/roll/sskf/sigma_band_deg"], "Measurements:variances")[:, 0]
    np.testing.assert_allclose(np.sqrt(band.max()), (f.sigma_att_rad[:, 0] / DEG).max(), rtol=1e-12)
    props = data["/__properties/toolkit"]["static"]
    assert "min/max per 1 s bucket" in props["rerun_decimation"][0]


def test_short_fast_run_keeps_target_buckets_not_one_per_second(tmp_path):
    # a 3-minute bench trial at 200 Hz (like BROAD's 286 Hz): 1 s buckets would leave 180
    # min/max zig-zags across the plot; the bucket shrinks to span / target instead
    p = example_products(
        np.random.default_rng(6), duration_s=180.0, gyro_hz=200.0, filters=("ekf",)
    )
    f = p.filters[0]
    path = tmp_path / "fast.rrd"
    write_replay_rrd(path, p)
    data = read_rrd(path)
    err = data["/att_error/pitch/ekf/error_deg"]
    span = int(f.t_ns[-1] - f.t_ns[0])
    bucket = span // DECIMATION_TARGET_BUCKETS
    assert bucket == 45_000_000  # 45 ms
    assert DECIMATION_TARGET_BUCKETS <= len(err["t"]) <= 2 * (span // bucket + 1)
    # the envelope is the data's, bucket by bucket (same rows as the reference min/max)
    full = f.err_att_rad[:, 1] / DEG
    ref = _reference_minmax(np.asarray(f.t_ns), full, bucket)
    np.testing.assert_array_equal(err["t"], f.t_ns[ref])
    np.testing.assert_allclose(column(err, "Scalars:scalars")[:, 0], full[ref], rtol=1e-12)
    props = data["/__properties/toolkit"]["static"]
    assert "min/max per 0.045 s bucket" in props["rerun_decimation"][0]


def test_steady_state_range_covers_sigma_and_errors():
    # 600 s: the synthetic sigma has converged (time constant 60 s) over the second half
    products = example_products(np.random.default_rng(11), duration_s=600.0)
    lo, hi = steady_state_range(products, 0)
    assert lo == -hi
    t0, t1 = products.steady_state_window_s
    for f in products.filters:
        t = f.t_ns / NS_PER_S
        w = (t >= t0) & (t <= t1)
        # 4 x the typical (median) sigma: a dropout's growing sigma must not flatten the view
        assert hi >= 4 * np.median(f.sigma_att_rad[w, 0] / DEG)
        if f.err_att_rad is not None:
            assert hi >= np.quantile(np.abs(f.err_att_rad[w, 0]) / DEG, 0.999)
    # it zooms: far below the initial transient
    assert hi < 0.2 * (products.filters[0].sigma_att_rad[0, 0] / DEG)


# ----------------------------------------------------------------------------- blueprint content


def blueprint_views(path: Path) -> dict[str, list[str]]:
    """{view or container display name: view contents query (empty for a container)}."""
    reader = rr.chunk.RrdReader(path)
    [bp] = reader.blueprints()
    names: dict[str, str] = {}
    queries: dict[str, list[str]] = {}
    for chunk in reader.stream(store=bp):
        rb = chunk.to_record_batch()
        for n in rb.schema.names:
            if n.endswith(":display_name"):
                names[chunk.entity_path] = rb.column(n).to_pylist()[-1][0]
            elif n == "ViewContents:query":
                queries[chunk.entity_path.rsplit("/", 1)[0]] = rb.column(n).to_pylist()[-1]
    return {name: queries.get(ent, []) for ent, name in names.items()}


def test_blueprint_one_nees_bound_and_estimates_per_filter(rrd, products):
    views = blueprint_views(rrd)
    # identical chi-square bounds for both filters: drawn (and listed in the legend) once
    nees = views["NEES with 95 % bounds"]
    assert [q for q in nees if q.endswith("nees_bounds")] == ["/consistency/sskf/nees_bounds"]
    assert {f"/consistency/{f.name}/nees" for f in products.filters} <= set(nees)
    # colour means the axis inside an estimate view: one view per filter keeps filters apart
    for f in products.filters:
        assert f"{f.label}: estimated roll, pitch, yaw rel. LVLH (deg)" in views
        assert f"{f.label}: estimated gyro bias (deg/h, body)" in views
    assert any("Pointing error" in v for v in views)
    assert any("Total angular momentum" in v for v in views)


def test_lvlh_axes_say_what_they_are(data):
    labels = data["/world/lvlh_axes"]["static"]["Arrows3D:labels"]
    assert labels == ["x_L (velocity)", "y_L (−orbit normal)", "z_L (nadir)"]


def test_imported_bench_views_name_its_frame_and_skip_filled_columns(tmp_path):
    # what an imported bench trial hands over: a lab frame (not LVLH), no actuators, the
    # momentum filled with zeros by the importer, attitudes far from zero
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
    )
    path = tmp_path / "bench.rrd"
    write_replay_rrd(path, p)
    views = blueprint_views(path)
    assert not [v for v in views if "LVLH" in v], views
    assert "True attitude: Euler angles B rel. ENU (deg, 3-2-1)" in views
    assert not [v for v in views if "momentum" in v.lower() or "torque" in v.lower()], views
    assert "3D" in views
    labels = read_rrd(path)["/world/lvlh_axes"]["static"]["Arrows3D:labels"]
    assert labels == ["x_ENU", "y_ENU", "z_ENU"]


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
    from toolkit.viz.rerun_log import unwrapped_deg

    yaw = np.deg2rad(np.r_[170.0, 179.0, -179.0, -170.0, np.nan, -160.0])
    a = np.stack([np.zeros(6), np.zeros(6), yaw], axis=1)
    out = unwrapped_deg(a)
    np.testing.assert_allclose(out[[0, 1, 2, 3, 5], 2], [170.0, 179.0, 181.0, 190.0, 200.0])
    assert np.isnan(out[4, 2])
    small = np.deg2rad(np.random.default_rng(1).normal(size=(50, 3)))
    np.testing.assert_allclose(unwrapped_deg(small), small / DEG, rtol=0, atol=0)
