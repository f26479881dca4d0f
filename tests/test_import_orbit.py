"""Orbiting-spacecraft import: navigation, frames (ECI, LVLH), star tracker, MRPs, absolute time,
gyro range. The tables are built here in closed form; the expected frames come from
scipy.spatial.transform (not from the toolkit's rotations), the orbit from Kepler's circle.
"""

from __future__ import annotations

import calendar
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from scipy.spatial.transform import Rotation

from toolkit import DEG, NS_PER_S
from toolkit import rotations as rot
from toolkit.errors import EXIT_USAGE, ConfigError
from toolkit.telemetry.import_channels import navigation_at
from toolkit.telemetry.importer import import_file, run_import
from toolkit.telemetry.schema import GYRO, HORIZON, NAVIGATION, STAR_TRACKER, SUN, TRUTH

MU = 3.986004418e14  # m^3/s^2
R_ORBIT = 6378137.0 + 700e3  # 700 km circular
INC, RAAN, U0 = 97.8 * DEG, 30.0 * DEG, 10.0 * DEG
N_ORB = np.sqrt(MU / R_ORBIT**3)
RATE_HZ = 10.0
BIAS_DEG_H = np.array([3.0, -2.0, 1.0])
#: GPS seconds of 2017-01-01T00:00:00 UTC (GPS week 1930, 18 s of week: GPS - UTC = 18 s)
GPS_2017 = (calendar.timegm((2017, 1, 1, 0, 0, 0)) - 315964800) + 18


def orbit(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ECI r (m), v (m/s) of the circular orbit (Kepler)."""
    u = U0 + N_ORB * t
    cO, sO, ci, si = np.cos(RAAN), np.sin(RAAN), np.cos(INC), np.sin(INC)
    p = np.array([cO, sO, 0.0])
    q = np.array([-sO * ci, cO * ci, si])
    r = R_ORBIT * (np.cos(u)[:, None] * p + np.sin(u)[:, None] * q)
    v = R_ORBIT * N_ORB * (-np.sin(u)[:, None] * p + np.cos(u)[:, None] * q)
    return r, v


def c_li_scipy_free(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """LVLH axes as rows (z to nadir, y opposite the orbit normal, x = y x z): C_LI."""
    z = -r / np.linalg.norm(r, axis=1, keepdims=True)
    h = np.cross(r, v)
    y = -h / np.linalg.norm(h, axis=1, keepdims=True)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=1)


def euler_BL(t: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (rad) of a slowly nodding Earth-pointing body."""
    return np.column_stack(
        [
            2.0 * DEG * np.sin(0.01 * t),
            -1.5 * DEG * np.cos(0.013 * t),
            3.0 * DEG * np.sin(0.007 * t),
        ]
    )


def attitude(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(C_BI, C_LI, q_BI xyzw) with C_BL from scipy's intrinsic ZYX (3-2-1) Euler angles."""
    r, v = orbit(t)
    c_li = c_li_scipy_free(r, v)
    e = euler_BL(t)
    # scipy: Rotation(B rel. L) active = body -> L; the passive C_BL is its transpose
    c_bl = Rotation.from_euler("ZYX", e[:, ::-1]).as_matrix().transpose(0, 2, 1)
    c_bi = c_bl @ c_li
    q_bi = Rotation.from_matrix(c_bi.transpose(0, 2, 1)).as_quat()
    return c_bi, c_li, q_bi


def body_rate(t: np.ndarray, dt: float = 1e-3) -> np.ndarray:
    """omega_BI_B (rad/s) by a fine central difference of the closed-form attitude (scipy)."""
    c0, _, _ = attitude(t - dt)
    c1, _, _ = attitude(t + dt)
    rel = Rotation.from_matrix((c1 @ c0.transpose(0, 2, 1)).transpose(0, 2, 1))
    return rel.as_rotvec() / (2 * dt)  # C_B+B- = exp(-[phi x]): active rotvec is phi


def orbit_table(seconds: float = 300.0) -> pl.DataFrame:
    """10 Hz rows: GPS time, gyro rates (deg/s), GPS r, v at 1 Hz (km, km/s), a star tracker at
    2 Hz (wxyz), roll/pitch/yaw at 1 Hz (deg), truth MRPs (ECI), rates and bias."""
    n = int(seconds * RATE_HZ) + 1
    t = np.arange(n) / RATE_HZ
    _, _, q = attitude(t)
    w = body_rate(t)
    gyro = w + BIAS_DEG_H * DEG / 3600.0
    r, v = orbit(t)
    every_s = (np.arange(n) % int(RATE_HZ)) == 0
    r = np.where(every_s[:, None], r / 1e3, np.nan)
    v = np.where(every_s[:, None], v / 1e3, np.nan)
    st = np.where(((np.arange(n) % 5) == 0)[:, None], np.roll(q, 1, axis=1), np.nan)  # wxyz
    eul = np.where(every_s[:, None], euler_BL(t) / DEG, np.nan)
    mrp = Rotation.from_quat(q).as_mrp()
    # GPS time as integer ns (float seconds near 1.2e9 resolve only ~0.2 us)
    cols = {"gps_ns": GPS_2017 * NS_PER_S + np.round(t * NS_PER_S).astype(np.int64)}
    for j, a in enumerate("xyz"):
        cols[f"w{a}"] = gyro[:, j] / DEG
        cols[f"r{a}"] = r[:, j]
        cols[f"v{a}"] = v[:, j]
        cols[f"p{a}"] = mrp[:, j]
        cols[f"rate{a}"] = w[:, j]
        cols[f"bias{a}"] = np.full(n, BIAS_DEG_H[j])
    for j, a in enumerate("wxyz"):
        cols[f"st{a}"] = st[:, j]
    for j, a in enumerate(("roll", "pitch", "yaw")):
        cols[a] = eul[:, j]
    return pl.DataFrame(cols)


FILTER = """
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

STAR_MAPPING = (
    """
[time]
column = "gps_ns"
unit = "ns"
scale = "gps"

[gyro]
columns = ["wx", "wy", "wz"]
unit = "deg/s"
integration = "trapezoid"

[navigation]
position_columns = ["rx", "ry", "rz"]
velocity_columns = ["vx", "vy", "vz"]
position_unit = "km"
velocity_unit = "km/s"

[reference]
frame = "eci"
mrp_columns = ["px", "py", "pz"]

[attitude_sensor]
source = "columns"
kind = "quaternion"
frame = "eci"
quaternion_columns = ["stw", "stx", "sty", "stz"]
quaternion_order = "wxyz"

[truth]
rate_columns = ["ratex", "ratey", "ratez"]
gyro_bias_columns = ["biasx", "biasy", "biasz"]
gyro_bias_unit = "deg/h"
"""
    + FILTER
)

EULER_MAPPING = (
    """
[time]
column = "t"
unit = "s"
epoch_utc = "2027-03-01T12:00:00Z"

[gyro]
columns = ["wx", "wy", "wz"]
unit = "deg/s"

[navigation]
position_columns = ["rx", "ry", "rz"]
velocity_columns = ["vx", "vy", "vz"]
position_unit = "km"
velocity_unit = "km/s"

[reference]
frame = "lvlh"
euler_columns = ["roll", "pitch", "yaw"]
euler_unit = "deg"

[attitude_sensor]
source = "columns"
columns = ["roll", "pitch", "yaw"]
unit = "deg"
"""
    + FILTER
)


def write(tmp_path: Path, df: pl.DataFrame, mapping: str) -> tuple[Path, Path]:
    data = tmp_path / "tm.csv"
    df.write_csv(data)
    m = tmp_path / "map.toml"
    m.write_text(mapping)
    return data, m


def _same_rotation(q1: np.ndarray, q2: np.ndarray) -> float:
    """Largest rotation angle (rad) between two quaternion series (sign-free)."""
    return float(np.max((Rotation.from_quat(q1).inv() * Rotation.from_quat(q2)).magnitude()))


@pytest.fixture(scope="module")
def star(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("star")
    df = orbit_table()
    data, m = write(tmp, df, STAR_MAPPING)
    res, fmt = import_file(data, mapping=m, seed=0)
    return df, res


def test_star_tracker_navigation_and_truth_frames(star):
    df, res = star
    ch = res.channels
    t_rel = (df["gps_ns"].to_numpy() - GPS_2017 * NS_PER_S) / NS_PER_S
    # navigation: the 1 Hz GPS rows, km -> m, unchanged otherwise
    nav = ch[NAVIGATION.topic]
    assert len(nav) == 301
    r, v = orbit(nav.t_s)
    np.testing.assert_allclose(nav.values[:, :3], r, rtol=0, atol=1e-6)
    np.testing.assert_allclose(nav.values[:, 3:], v, rtol=0, atol=1e-9)
    # star tracker: every 5th row, scalar-last, the body relative to ECI
    stc = ch[STAR_TRACKER.topic]
    assert len(stc) == 601 and HORIZON.topic not in ch and SUN.topic not in ch
    _, _, q = attitude(stc.t_s)
    assert _same_rotation(stc.values, q) < 1e-12
    # truth: MRPs of B rel. ECI -> q_BI; roll/pitch/yaw relative to LVLH from the orbit
    tr = ch[TRUTH.topic]
    assert len(tr) == len(df)
    _, _, q = attitude(tr.t_s)
    assert _same_rotation(tr.cols("q_BI_x", "q_BI_y", "q_BI_z", "q_BI_w"), q) < 1e-12
    eul = tr.cols("roll_rad", "pitch_rad", "yaw_rad")
    # between GPS samples LVLH comes from the Hermite interpolation replay uses: < 1 urad
    np.testing.assert_allclose(eul, euler_BL(t_rel), atol=1e-6)
    np.testing.assert_allclose(
        tr.cols("gyro_bias_x_rad_s", "gyro_bias_y_rad_s", "gyro_bias_z_rad_s"),
        np.tile(BIAS_DEG_H * DEG / 3600, (len(tr), 1)),
        rtol=1e-12,
    )
    np.testing.assert_allclose(
        tr.cols("omega_BI_B_x_rad_s", "omega_BI_B_y_rad_s", "omega_BI_B_z_rad_s"),
        body_rate(t_rel),
        rtol=1e-12,
    )
    assert "gyro_bias" in res.metadata["import.truth_real_fields"]
    assert "omega_BI_B" in res.metadata["import.truth_real_fields"]
    assert res.metadata["import.reference_frame"].startswith("ECI")
    # the pose for 3D viewers is q_BL
    c_bl = rot.quat_to_dcm(res.pose_q_BL)
    np.testing.assert_allclose(rot.dcm_to_euler321(c_bl), eul, atol=1e-12)


def test_gps_time_gives_the_utc_epoch(star):
    _, res = star
    # GPS - UTC = 18 s since 2017-01-01 (IERS Bulletin C 52): the first row is that midnight
    assert res.epoch_ns == calendar.timegm((2017, 1, 1, 0, 0, 0)) * NS_PER_S
    assert res.metadata["import.epoch_utc"] == "2017-01-01T00:00:00.000000Z"
    assert any("GPS - UTC = 18 s" in line for line in res.report)
    gyro = res.channels[GYRO.topic]
    assert gyro.t_ns[0] == NS_PER_S // 10 and len(gyro) == 3000


def test_gyro_increments_are_the_integrated_body_rate(star):
    df, res = star
    gyro = res.channels[GYRO.topic]
    # trapezoid of the rate samples; the rate is smooth, so the per-step rotation is exact to
    # (w dt)^3: compare with the closed-form attitude over the whole run
    t = np.concatenate([[0.0], gyro.t_s])
    c, _, _ = attitude(t)
    phi = rot.dcm_to_rotation_vector(c[1:] @ np.swapaxes(c[:-1], -1, -2))
    bias = BIAS_DEG_H * DEG / 3600 * 0.1
    np.testing.assert_allclose(gyro.values - bias, phi, atol=2e-9)


def test_lvlh_euler_sensor_and_reference_with_utc_epoch(tmp_path):
    df = orbit_table(120.0)
    df = df.with_columns(
        t=(pl.col("gps_ns") - GPS_2017 * NS_PER_S) / NS_PER_S + 5.0
    )  # the column's zero is epoch_utc
    data, m = write(tmp_path, df, EULER_MAPPING)
    res, _ = import_file(data, mapping=m, seed=0)
    ch = res.channels
    assert len(ch[HORIZON.topic]) == len(ch[SUN.topic]) == 121
    t_rel = ch[HORIZON.topic].t_s
    np.testing.assert_allclose(ch[HORIZON.topic].values, euler_BL(t_rel)[:, :2], atol=1e-12)
    np.testing.assert_allclose(ch[SUN.topic].values[:, 0], euler_BL(t_rel)[:, 2], atol=1e-12)
    # the LVLH reference becomes q_BI = C_BL C_LI with the orbit
    tr = ch[TRUTH.topic]
    _, _, q = attitude(tr.t_s)
    assert _same_rotation(tr.cols("q_BI_x", "q_BI_y", "q_BI_z", "q_BI_w"), q) < 2e-6
    # the first row is 5 s after the column's zero
    assert res.epoch_ns == calendar.timegm((2027, 3, 1, 12, 0, 5)) * NS_PER_S
    assert res.exit_code == 0


def test_navigation_interpolation_matches_replay(star):
    """Truth frames use the same LVLH as replay: navigation_at agrees with inputs.lvlh_at."""
    from toolkit.inputs import lvlh_at

    _, res = star
    nav = res.channels[NAVIGATION.topic]
    t = np.arange(nav.t_ns[0], nav.t_ns[-1], NS_PER_S // 7)
    r, v, ok = navigation_at(nav.t_ns, nav.values[:, :3], nav.values[:, 3:], t)
    c_ref, ok_ref = lvlh_at(nav, t)
    assert ok.all() and ok_ref.all()
    np.testing.assert_allclose(rot.lvlh_dcm(r, v), c_ref, atol=1e-15)
    r_true, v_true = orbit(t * 1e-9)
    assert np.max(np.linalg.norm(r - r_true, axis=1)) < 0.05  # m, 1 Hz Hermite on a circle


# --- refusals ------------------------------------------------------------------------------------


def _without_navigation(text: str) -> str:
    start = text.index("[navigation]")
    end = text.index("[reference]")
    return text[:start] + text[end:]


def test_lvlh_data_without_navigation_is_refused_naming_the_table(tmp_path, capsys):
    df = orbit_table(20.0).with_columns(t=(pl.col("gps_ns") - GPS_2017 * NS_PER_S) / NS_PER_S)
    data, m = write(tmp_path, df, _without_navigation(EULER_MAPPING))
    with pytest.raises(ConfigError, match=r"relative to LVLH.*no \[navigation\] table") as e:
        import_file(data, mapping=m, seed=0)
    assert e.value.exit_code == EXIT_USAGE
    assert "position_columns and velocity_columns" in str(e.value) and "tle" in str(e.value)
    # the CLI path writes nothing
    out = tmp_path / "o.mcap"
    with pytest.raises(ConfigError):
        run_import(data, out, mapping=m, seed=0)
    assert not out.exists()


def test_star_tracker_without_navigation_is_eci_for_l(tmp_path):
    """A star tracker and an ECI reference need no LVLH: written with L = I, and said so."""
    df = orbit_table(20.0)
    data, m = write(tmp_path, df, _without_navigation(STAR_MAPPING))
    res, _ = import_file(data, mapping=m, seed=0)
    assert "L = I = ECI" in res.metadata["import.reference_frame"]
    nav = res.channels[NAVIGATION.topic]
    np.testing.assert_array_equal(rot.lvlh_dcm(nav.values[0, :3], nav.values[0, 3:]), np.eye(3))


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (
            lambda s: s.replace('frame = "eci"\nmrp', 'frame = "fixed"\nmrp'),
            r'"fixed".*contradicts',
        ),
        (
            lambda s: s.replace(
                'kind = "quaternion"\nframe = "eci"', 'kind = "quaternion"\nframe = "lvlh"'
            ),
            r'frame = "lvlh" does not fit kind = "quaternion"; use eci',
        ),
        (
            lambda s: s.replace(
                'quaternion_order = "wxyz"\n\n[truth]',
                'quaternion_order = "wxyz"\nsigma_deg = 1\n\n[truth]',
            ),
            r"unknown key \[attitude_sensor\]\.sigma_deg",
        ),
        (
            lambda s: s.replace('velocity_unit = "km/s"', 'velocity_unit = "mph"'),
            r"\[navigation\]\.velocity_unit must be one of m/s, km/s",
        ),
        (
            lambda s: s.replace('velocity_columns = ["vx", "vy", "vz"]\n', ""),
            r"\[navigation\] needs either position_columns and velocity_columns",
        ),
        (
            lambda s: s.replace(
                'scale = "gps"', 'scale = "gps"\nepoch_utc = "2020-01-01T00:00:00Z"'
            ),
            r"epoch_utc is for a relative time column",
        ),
        (
            lambda s: s.replace(
                'gyro_bias_unit = "deg/h"', 'gyro_bias_unit = "deg/h"\nrate_columns2 = []'
            ),
            r"unknown key \[truth\]\.rate_columns2",
        ),
    ],
)
def test_mapping_refusals(tmp_path, edit, match):
    df = orbit_table(5.0)
    data, m = write(tmp_path, df, edit(STAR_MAPPING))
    with pytest.raises(ConfigError, match=match) as e:
        import_file(data, mapping=m, seed=0)
    assert e.value.exit_code == EXIT_USAGE


def test_epoch_utc_must_be_utc(tmp_path):
    df = orbit_table(5.0).with_columns(t=(pl.col("gps_ns") - GPS_2017 * NS_PER_S) / NS_PER_S)
    for bad in ("2027-03-01T12:00:00", "2027-03-01T12:00:00+02:00", "yesterday"):
        data, m = write(tmp_path, df, EULER_MAPPING.replace("2027-03-01T12:00:00Z", bad))
        with pytest.raises(ConfigError, match=r"\[time\]\.epoch_utc .* not an ISO 8601 UTC time"):
            import_file(data, mapping=m, seed=0)


def test_the_recording_keeps_the_source_epoch(tmp_path):
    """MCAP log_time = epoch + t (ns since 1970): viewers show the source's real date."""
    from mcap.reader import make_reader

    from toolkit.telemetry.reader import read_recording

    df = orbit_table(20.0)
    data, m = write(tmp_path, df, STAR_MAPPING)
    out = tmp_path / "o.mcap"
    assert run_import(data, out, mapping=m, seed=0) == 0
    rec = read_recording(out)
    epoch = calendar.timegm((2017, 1, 1, 0, 0, 0)) * NS_PER_S
    assert rec.epoch_ns == epoch
    g = rec.channels[GYRO.topic]
    assert g.t_ns[0] == NS_PER_S // 10  # times inside stay relative to t = 0
    with open(out, "rb") as fh:
        first = next(
            msg.log_time for _, ch, msg in make_reader(fh).iter_messages() if ch.topic == GYRO.topic
        )
    assert first == epoch + NS_PER_S // 10


def test_the_readme_worked_example_imports(tmp_path):
    """The README's orbiting-spacecraft mapping, verbatim, on a table with its column names."""
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    part = readme[readme.index("### Worked example: an orbiting spacecraft") :]
    toml = part[part.index("```toml\n") + 8 : part.index("```", part.index("```toml\n") + 8)]
    df = orbit_table(30.0)
    names = {"gps_ns": "gps_time_ns", "px": "mrp_x", "py": "mrp_y", "pz": "mrp_z"}
    for a in "xyz":
        names |= {f"r{a}": f"r{a}_km", f"v{a}": f"v{a}_km_s"}
    for a in "wxyz":
        names[f"st{a}"] = f"st_{a}"
    data, m = write(tmp_path, df.rename(names), toml)
    res, _ = import_file(data, mapping=m, seed=0)
    ch = res.channels
    assert res.exit_code == 0
    assert len(ch[STAR_TRACKER.topic]) == 61 and len(ch[NAVIGATION.topic]) == 31
    _, _, q = attitude(ch[TRUTH.topic].t_s)
    assert _same_rotation(ch[TRUTH.topic].cols("q_BI_x", "q_BI_y", "q_BI_z", "q_BI_w"), q) < 1e-12
    assert float(res.metadata["import.gyro_range_rad_s"]) == 0.35
