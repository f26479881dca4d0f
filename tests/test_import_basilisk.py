"""Telemetry from an independent simulator (Basilisk 2.12) through the importer and the filters.

The slices in tests/data/basilisk/ (200 s each, made by make_basilisk.py) check the import:
frames (Basilisk's MRPs against scipy, LVLH angles against the truth), counts and units. The
full three-orbit runs are regenerated with Basilisk (the ``validation`` extra) and replayed:
each filter's RMS/sigma must lie in [0.7, 1.3] on every axis with RMS below 0.02 deg.
"""

from __future__ import annotations

import calendar
import importlib.util
import subprocess
import sys
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from scipy.spatial.transform import Rotation

from toolkit import DEG, NS_PER_S
from toolkit.replay import ReplayOptions, replay_recording
from toolkit.telemetry.importer import import_file, run_import
from toolkit.telemetry.schema import GYRO, HORIZON, NAVIGATION, STAR_TRACKER, SUN, TRUTH

DATA = Path(__file__).resolve().parent / "data" / "basilisk"
MU = 3.986004418e14
R_EARTH = 6378137.0
HAVE_BSK = importlib.util.find_spec("Basilisk") is not None
needs_bsk = pytest.mark.skipif(
    not HAVE_BSK,
    reason="Basilisk is not installed (pip install -e '.[validation]'); the full runs are "
    "regenerated with it",
)


def _truth_q(df: pl.DataFrame) -> np.ndarray:
    return Rotation.from_mrp(
        df.select("sigma_BN_x", "sigma_BN_y", "sigma_BN_z").to_numpy()
    ).as_quat()


def _angle(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    return (Rotation.from_quat(q1).inv() * Rotation.from_quat(q2)).magnitude()


@pytest.fixture(scope="module", params=["lvlh", "star"])
def sliced(request):
    case = request.param
    path = DATA / f"basilisk_{case}_slice.parquet"
    res, fmt = import_file(path, mapping=DATA / f"{case}.toml", seed=0)
    return case, pl.read_parquet(path), res


def test_slice_counts_units_and_epoch(sliced):
    case, df, res = sliced
    ch = res.channels
    assert res.exit_code == 0 and df.height == 2000  # Basilisk 0.1 .. 200.0 s at 10 Hz
    assert len(ch[GYRO.topic]) == 2000
    assert res.filter_config.t_gyro_s == pytest.approx(0.1)
    nav = ch[NAVIGATION.topic]
    assert len(nav) == 200  # GPS at 1 Hz, Basilisk 1 .. 200 s
    alt = 700e3 if case == "lvlh" else 420e3
    r = np.linalg.norm(nav.values[:, :3], axis=1)
    v = np.linalg.norm(nav.values[:, 3:], axis=1)
    np.testing.assert_allclose(r, R_EARTH + alt, atol=20.0)  # m (km columns in "star")
    np.testing.assert_allclose(v, np.sqrt(MU / (R_EARTH + alt)), atol=0.2)  # m/s
    # the gyro turns with LVLH: about -y at the orbital rate, plus a bias of ~1e-7 rad/s
    n = np.sqrt(MU / (R_EARTH + alt) ** 3)
    late = ch[GYRO.topic].t_s > 100  # after the 2 deg initial offset has been removed
    rate_y = ch[GYRO.topic].values[late, 1].mean() / 0.1
    assert rate_y == pytest.approx(-n, rel=0.05)  # rad, not deg (57x)
    # truth bias: deg/h columns -> rad/s, the script's initial bias
    tr = ch[TRUTH.topic]
    b = tr.cols("gyro_bias_x_rad_s", "gyro_bias_y_rad_s", "gyro_bias_z_rad_s")
    np.testing.assert_allclose(b[0], np.radians([3e-6, -2e-6, 4e-6]), atol=1e-8)
    if case == "lvlh":
        assert res.epoch_ns == calendar.timegm((2027, 3, 1, 12, 0, 0)) * NS_PER_S + NS_PER_S // 10
    else:
        assert res.epoch_ns == calendar.timegm((2026, 10, 1, 0, 0, 0)) * NS_PER_S + NS_PER_S // 10


def test_slice_frames(sliced):
    """Truth q_BI is Basilisk's sigma_BN (scipy's MRP convention: the same rotation); the
    sensors measure it with the noise the script added."""
    case, df, res = sliced
    ch = res.channels
    tr = ch[TRUTH.topic]
    rows = tr.t_ns // (NS_PER_S // 10)  # row i of the table is at i * 0.1 s after the first
    q_true = _truth_q(df)[rows]
    assert np.max(_angle(tr.cols("q_BI_x", "q_BI_y", "q_BI_z", "q_BI_w"), q_true)) < 1e-12
    omega = df.select("omega_BN_B_x_rad_s", "omega_BN_B_y_rad_s", "omega_BN_B_z_rad_s").to_numpy()[
        rows
    ]
    np.testing.assert_array_equal(
        tr.cols("omega_BI_B_x_rad_s", "omega_BI_B_y_rad_s", "omega_BI_B_z_rad_s"), omega
    )
    late = tr.t_s > 100
    # Earth pointing: after the initial 2 deg offset the truth roll/pitch/yaw (from the orbit)
    # stay within a fraction of a degree of LVLH
    assert np.max(np.abs(tr.cols("roll_rad", "pitch_rad", "yaw_rad")[late])) < 0.2 * DEG
    if case == "lvlh":
        hz, sun = ch[HORIZON.topic], ch[SUN.topic]
        assert len(hz) == len(sun) == 200 and STAR_TRACKER.topic not in ch
        j = np.searchsorted(tr.t_ns, hz.t_ns)
        err = (
            np.column_stack([hz.values, sun.values])
            - tr.cols("roll_rad", "pitch_rad", "yaw_rad")[j]
        )
        rms = np.sqrt(np.mean(err**2, axis=0)) / DEG
        np.testing.assert_allclose(rms, [0.0667, 0.1, 0.0333], rtol=0.2)
    else:
        st = ch[STAR_TRACKER.topic]
        assert len(st) == 200 and HORIZON.topic not in ch
        j = np.searchsorted(tr.t_ns, st.t_ns)
        ang = _angle(st.values, tr.cols("q_BI_x", "q_BI_y", "q_BI_z", "q_BI_w")[j])
        # three body axes of 0.002 deg white noise: RMS rotation angle 0.002 sqrt(3) deg
        assert np.sqrt(np.mean(ang**2)) / DEG == pytest.approx(0.002 * np.sqrt(3), rel=0.2)


def test_lvlh_slice_replays_inside_its_sigma(tmp_path):
    out = tmp_path / "s.mcap"
    assert (
        run_import(DATA / "basilisk_lvlh_slice.parquet", out, mapping=DATA / "lvlh.toml", seed=0)
        == 0
    )
    res = replay_recording(out, ReplayOptions())
    # 200 s is the transient: the EKF is inside its sigma from 100 s on; the SSKF's constant
    # gains remove the 2 deg start error more slowly (its steady state starts ~750 s in the
    # full run) but its error is already below 0.05 deg
    e = res.evaluations["ekf"]
    late = e.t_ns > 100 * NS_PER_S
    assert np.mean(np.abs(e.err_att_rad[late] / e.sigma_att_rad[late]) < 3) > 0.97
    for name, e in res.evaluations.items():
        late = e.t_ns > 100 * NS_PER_S
        assert np.max(np.abs(e.err_att_rad[late])) < 0.05 * DEG, name


def test_star_slice_replays_inside_its_sigma(tmp_path):
    out = tmp_path / "s.mcap"
    assert (
        run_import(DATA / "basilisk_star_slice.parquet", out, mapping=DATA / "star.toml", seed=0)
        == 0
    )
    res = replay_recording(out, ReplayOptions())
    for name, e in res.evaluations.items():
        late = e.t_ns > 100 * NS_PER_S
        z = e.err_att_rad[late] / e.sigma_att_rad[late]
        assert np.mean(np.abs(z) < 3) > 0.97, name


# --- the full three-orbit runs -------------------------------------------------------------------


@pytest.fixture(scope="module")
def full_runs(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("bsk")
    # regenerate into a temporary folder; the script also rewrites the committed slices, so
    # run it on a copy of the script directory
    work = out / "script"
    work.mkdir()
    (work / "make_basilisk.py").write_text((DATA / "make_basilisk.py").read_text())
    subprocess.run(
        [sys.executable, str(work / "make_basilisk.py"), "--out", str(out)],
        check=True,
        capture_output=True,
    )
    return out


def _validate(path: Path, mapping: Path, tmp: Path) -> dict:
    rec = tmp / (path.stem + ".mcap")
    assert run_import(path, rec, mapping=mapping, seed=0) == 0
    res = replay_recording(rec, ReplayOptions())
    return res.summary.to_dict()


def _check(summary: dict) -> None:
    for name, f in summary["filters"].items():
        for axis in ("roll", "pitch", "yaw"):
            rms, sig = f["rms_error_deg"][axis], f["sigma_deg"][axis]
            assert rms < 0.02, (name, axis, rms)
            assert 0.7 <= rms / sig <= 1.3, (name, axis, rms / sig)


@pytest.mark.slow
@needs_bsk
def test_full_lvlh_run_filters_are_consistent(full_runs, tmp_path):
    _check(_validate(full_runs / "basilisk_lvlh.parquet", DATA / "lvlh.toml", tmp_path))


@pytest.mark.slow
@needs_bsk
def test_full_star_tracker_run_filters_are_consistent(full_runs, tmp_path):
    _check(_validate(full_runs / "basilisk_star.parquet", DATA / "star.toml", tmp_path))
