"""Table import (CSV/Parquet + mapping): conversion checked against scipy and closed forms."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from scipy.spatial.transform import Rotation

from toolkit import DEG
from toolkit.errors import ConfigError, InputError, ToolkitError
from toolkit.rotations import dcm_to_rotation_vector, euler321_to_dcm
from toolkit.telemetry.importer import (
    fd_body_rate,
    import_file,
    parse_mapping,
    rates_to_increments,
    run_import,
)
from toolkit.telemetry.schema import GYRO, HORIZON, NAVIGATION, SUN, TRUTH

RATE_HZ = 50.0
AXIS = np.array([1.0, 2.0, -2.0]) / 3.0  # fixed body axis of the test rotation
BIAS_DEG_S = np.array([0.2, -0.1, 0.3])

MAPPING = """
[time]
column = "t"
unit = "{time_unit}"

[gyro]
columns = ["gx", "gy", "gz"]
unit = "deg/s"
integration = "{rule}"

[reference]
quaternion_columns = {qcols}
quaternion_order = "{order}"
quaternion_frame = "{frame}"

[attitude_sensor]
attitude_sensor_hz = 1.0
sigma_roll_deg = 0.05
sigma_pitch_deg = 0.1
sigma_yaw_deg = 0.2

[truth]
gyro_bias_deg_s = [0.2, -0.1, 0.3]

[filter]
t_update_s = 2.0
arw_rad_per_sqrt_s = 1e-4
rrw_rad_per_s_sqrt_s = 1e-5
readout_rad = 0.0
sigma_roll_deg = 0.1
sigma_pitch_deg = 0.1
sigma_yaw_deg = 0.2
initial_sigma_attitude_deg = 1.0
initial_sigma_bias_deg_s = 0.5
nis_gate = 25.0
"""


def mapping_text(**kw: str) -> str:
    d = dict(
        time_unit="s",
        rule="trapezoid",
        qcols='["qw", "qx", "qy", "qz"]',
        order="wxyz",
        frame="body_rel_reference",
    )
    d.update(kw)
    return MAPPING.format(**d)


def motion(t_s: np.ndarray) -> tuple[np.ndarray, Rotation]:
    """Body rate about a fixed axis, linear in time, and the attitude it produces.

    omega_B(t) = (a + b t) AXIS, so the rotation from the start is about AXIS by
    a t + b t^2 / 2 (exact); R(t) = R0 * exp(angle AXIS) maps body to reference.
    """
    a, b = 0.3, 0.004  # rad/s, rad/s^2
    omega = (a + b * t_s)[:, None] * AXIS
    angle = a * t_s + 0.5 * b * t_s**2
    r0 = Rotation.from_euler("ZYX", [40.0, 10.0, -20.0], degrees=True)
    return omega, r0 * Rotation.from_rotvec(angle[:, None] * AXIS)


def make_table(n: int = 3000) -> pl.DataFrame:
    t = np.arange(n) / RATE_HZ
    omega, rot = motion(t)
    g = omega / DEG + BIAS_DEG_S
    q = rot.as_quat()  # xyzw: v_ref = R v_B, the body relative to the reference
    return pl.DataFrame(
        {
            "t": t,
            "gx": g[:, 0],
            "gy": g[:, 1],
            "gz": g[:, 2],
            "qw": q[:, 3],
            "qx": q[:, 0],
            "qy": q[:, 1],
            "qz": q[:, 2],
            "other": np.zeros(n),
        }
    )


def write(
    tmp_path: Path, df: pl.DataFrame, mapping: str, fmt: str = "parquet"
) -> tuple[Path, Path]:
    data = tmp_path / f"table.{fmt}"
    if fmt == "parquet":
        df.write_parquet(data)
    else:
        df.write_csv(data, float_precision=17)
    m = tmp_path / "map.toml"
    m.write_text(mapping)
    return data, m


# --- closed forms -------------------------------------------------------------------------------


def test_trapezoid_exact_for_linear_rate_rectangle_for_piecewise_constant():
    t_ns = np.array([0, 100_000_000, 250_000_000, 400_000_000], dtype=np.int64)
    t = t_ns * 1e-9
    a, b = 0.5, 2.0
    rate = np.column_stack([a + b * t, -(a + b * t), np.zeros(4)])
    ti, inc = rates_to_increments(t_ns, rate, "trapezoid")
    exact = a * np.diff(t) + 0.5 * b * np.diff(t**2)  # integral of a + b t
    np.testing.assert_array_equal(ti, t_ns[1:])
    np.testing.assert_allclose(inc[:, 0], exact, rtol=1e-12)
    np.testing.assert_allclose(inc[:, 1], -exact, rtol=1e-12)
    _, rect = rates_to_increments(t_ns, rate, "rectangle")
    np.testing.assert_allclose(rect[:, 0], (a + b * t[1:]) * np.diff(t), rtol=1e-12)
    assert not np.allclose(rect[:, 0], exact)


def test_finite_difference_rate_matches_constant_rate():
    t_ns = np.arange(50, dtype=np.int64) * 20_000_000
    w = np.array([0.3, -0.2, 0.5])
    rot = Rotation.from_rotvec([0.1, 0.2, 0.3]) * Rotation.from_rotvec(np.outer(t_ns * 1e-9, w))
    np.testing.assert_allclose(fd_body_rate(t_ns, rot.as_quat()), np.tile(w, (50, 1)), atol=1e-9)


# --- conversion --------------------------------------------------------------------------------


@pytest.mark.parametrize("fmt", ["parquet", "csv"])
def test_table_conversion_against_scipy(tmp_path, fmt):
    df = make_table()
    data, m = write(tmp_path, df, mapping_text(), fmt)
    res, kind = import_file(data, mapping=m, seed=7)
    assert kind == fmt
    ch = res.channels
    t = df["t"].to_numpy()
    _, rot = motion(t)

    # gyro: increments at rows 1..N-1; their sum over 5 s equals the rotation angle about
    # AXIS (from scipy) plus the bias times the duration (5 s: 1.55 rad, no wrap)
    gyro = ch[GYRO.topic]
    np.testing.assert_array_equal(gyro.t_ns, np.round(t[1:] * 1e9).astype(np.int64))
    k = int(5 * RATE_HZ)
    summed = gyro.values[:k].sum(axis=0)
    rel = (rot[0].inv() * rot[k]).as_rotvec()
    np.testing.assert_allclose(summed - BIAS_DEG_S * DEG * t[k], rel, atol=1e-9)
    assert res.filter_config.t_gyro_s == pytest.approx(1 / RATE_HZ)

    # truth: the reference quaternion as q_BI; Euler angles equal scipy's intrinsic ZYX
    truth = ch[TRUTH.topic]
    assert len(truth) == len(t)
    q = truth.cols("q_BI_x", "q_BI_y", "q_BI_z", "q_BI_w")
    assert np.all(np.abs(np.sum(q * rot.as_quat(), axis=1)) > 1 - 1e-12)
    ypr = rot.as_euler("ZYX")
    np.testing.assert_allclose(
        truth.cols("roll_rad", "pitch_rad", "yaw_rad"), ypr[:, ::-1], atol=1e-9
    )
    np.testing.assert_allclose(
        truth.cols("gyro_bias_x_rad_s", "gyro_bias_y_rad_s", "gyro_bias_z_rad_s")[0],
        BIAS_DEG_S * DEG,
    )
    omega, _ = motion(t)
    w_fd = truth.cols("omega_BI_B_x_rad_s", "omega_BI_B_y_rad_s", "omega_BI_B_z_rad_s")
    np.testing.assert_allclose(w_fd[1:-1], omega[1:-1], atol=1e-6)

    # attitude sensor at 1 Hz on table rows; navigation defines C_LI = identity
    hor, sun, nav = ch[HORIZON.topic], ch[SUN.topic], ch[NAVIGATION.topic]
    np.testing.assert_array_equal(hor.t_ns, np.arange(60) * 1_000_000_000)
    np.testing.assert_array_equal(sun.t_ns, hor.t_ns)
    np.testing.assert_array_equal(nav.t_ns, hor.t_ns)
    from toolkit.rotations import lvlh_dcm

    c_li = lvlh_dcm(nav.cols("r_x_m", "r_y_m", "r_z_m"), nav.cols("v_x_m_s", "v_y_m_s", "v_z_m_s"))
    np.testing.assert_allclose(c_li, np.broadcast_to(np.eye(3), c_li.shape), atol=1e-15)
    assert "synthesized" in res.metadata["import.attitude_sensor"]
    assert res.exit_code == 0


@pytest.mark.slow
def test_synthesized_noise_is_body_axis_white_noise_of_the_given_sigmas(tmp_path):
    n = int(2400 * RATE_HZ)  # 2,400 sensor samples
    data, m = write(tmp_path, make_table(n), mapping_text())
    res, _ = import_file(data, mapping=m, seed=3)
    hor, sun = res.channels[HORIZON.topic], res.channels[SUN.topic]
    rows = np.round(hor.t_s * RATE_HZ).astype(int)
    _, rot = motion(rows / RATE_HZ)
    meas = np.column_stack([hor.values, sun.values])
    c_att = euler321_to_dcm(meas)
    c_true = np.swapaxes(rot.as_matrix(), -1, -2)  # passive C_BI
    nu = dcm_to_rotation_vector(c_att @ np.swapaxes(c_true, -1, -2))
    sd = nu.std(axis=0) / DEG
    # 4 sigma of a sample standard deviation: sigma * 4 / sqrt(2 N)
    np.testing.assert_allclose(sd, [0.05, 0.1, 0.2], rtol=4 / np.sqrt(2 * len(nu)))
    assert np.all(np.abs(nu.mean(axis=0) / DEG) < 4 * np.array([0.05, 0.1, 0.2]) / np.sqrt(len(nu)))
    corr = np.corrcoef(nu.T)
    assert np.all(np.abs(corr[np.triu_indices(3, 1)]) < 4 / np.sqrt(len(nu)))


def test_same_seed_same_values_other_seed_differs(tmp_path):
    data, m = write(tmp_path, make_table(600), mapping_text())
    a, _ = import_file(data, mapping=m, seed=5)
    b, _ = import_file(data, mapping=m, seed=5)
    c, _ = import_file(data, mapping=m, seed=6)
    assert a.channels[HORIZON.topic].values.tobytes() == b.channels[HORIZON.topic].values.tobytes()
    assert not np.array_equal(a.channels[HORIZON.topic].values, c.channels[HORIZON.topic].values)
    np.testing.assert_array_equal(a.channels[GYRO.topic].values, c.channels[GYRO.topic].values)


def test_quaternion_order_and_frame_conventions_agree(tmp_path):
    df = make_table(300)
    base, _ = import_file(
        *write(tmp_path, df, mapping_text())[:1], mapping=tmp_path / "map.toml", seed=1
    )
    # the same attitude given scalar-last, and as the conjugate (reference relative to body)
    df2 = df.with_columns(pl.col("qx") * -1, pl.col("qy") * -1, pl.col("qz") * -1)
    sub = tmp_path / "b"
    sub.mkdir()
    data2, m2 = write(
        sub,
        df2,
        mapping_text(qcols='["qx", "qy", "qz", "qw"]', order="xyzw", frame="reference_rel_body"),
    )
    other, _ = import_file(data2, mapping=m2, seed=1)
    for topic in (TRUTH.topic, HORIZON.topic, SUN.topic):
        np.testing.assert_allclose(
            other.channels[topic].values, base.channels[topic].values, atol=1e-12
        )


def test_euler_reference_columns(tmp_path):
    df = make_table(300)
    _, rot = motion(df["t"].to_numpy())
    ypr = rot.as_euler("ZYX", degrees=True)
    df = df.with_columns(roll=ypr[:, 2], pitch=ypr[:, 1], yaw=ypr[:, 0])
    text = mapping_text().replace(
        'quaternion_columns = ["qw", "qx", "qy", "qz"]',
        'euler_columns = ["roll", "pitch", "yaw"]\neuler_unit = "deg"',
    )
    res, _ = import_file(*write(tmp_path, df, text)[:1], mapping=tmp_path / "map.toml", seed=1)
    q = res.channels[TRUTH.topic].cols("q_BI_x", "q_BI_y", "q_BI_z", "q_BI_w")
    assert np.all(np.abs(np.sum(q * rot.as_quat(), axis=1)) > 1 - 1e-12)


def test_nan_reference_rows_give_no_sensor_sample_and_no_truth(tmp_path):
    df = make_table(600)
    lost = (df["t"] >= 3.0) & (df["t"] < 5.5)
    df = df.with_columns(
        *(
            pl.when(lost).then(float("nan")).otherwise(pl.col(c)).alias(c)
            for c in ("qw", "qx", "qy", "qz")
        )
    )
    res, _ = import_file(
        *write(tmp_path, df, mapping_text())[:1], mapping=tmp_path / "map.toml", seed=1
    )
    hor = res.channels[HORIZON.topic]
    np.testing.assert_array_equal(hor.t_ns // 1_000_000_000, [0, 1, 2, 6, 7, 8, 9, 10, 11])
    truth = res.channels[TRUTH.topic]
    assert len(truth) == 600 - int(lost.sum())
    assert not np.any((truth.t_s >= 3.0) & (truth.t_s < 5.5))
    assert res.exit_code == 0
    assert any("3 samples dropped" in line for line in res.report)


# --- bad input --------------------------------------------------------------------------------


def test_missing_column_names_it_and_lists_the_columns(tmp_path):
    df = make_table(100).drop("gy")
    data, m = write(tmp_path, df, mapping_text())
    with pytest.raises(
        InputError, match=r"column 'gy' \(mapping \[gyro\]\.columns\).*columns are: t, gx, gz"
    ):
        import_file(data, mapping=m, seed=0)


def test_decreasing_time_is_an_error_naming_the_row(tmp_path):
    df = make_table(100)
    t = df["t"].to_numpy().copy()
    t[40] = t[38]
    data, m = write(tmp_path, df.with_columns(t=t), mapping_text())
    with pytest.raises(
        InputError,
        match=r"time column 't' decreases at row 40 \(0.76 after 0.78; 1 places\); sort the table",
    ):
        import_file(data, mapping=m, seed=0)


def test_repeated_stamp_and_nan_gyro_are_dropped_and_reported_as_damage(tmp_path):
    df = make_table(500)
    t = df["t"].to_numpy().copy()
    t[101] = t[100]
    gx = df["gx"].to_numpy().copy()
    gx[200:203] = np.nan
    data, m = write(tmp_path, df.with_columns(t=t, gx=gx), mapping_text())
    res, _ = import_file(data, mapping=m, seed=0)
    assert res.exit_code == 3
    assert any("1 rows repeat" in line for line in res.report)
    assert any("gyro: 3 rows with NaN (first at row 200)" in line for line in res.report)
    gyro = res.channels[GYRO.topic]
    # trapezoid: the 3 NaN rows take the 4 increments that use them, the dropped repeat
    # leaves a 2-period spacing with no increment; each hole stays a hole (the filters
    # bridge it with growing sigma) instead of one increment across it
    assert len(gyro) == 500 - 1 - 1 - 1 - 4
    assert np.all(np.diff(gyro.t_ns) > 0) and np.all(np.isfinite(gyro.values))
    period = np.median(np.diff(gyro.t_ns))
    long = np.flatnonzero(np.diff(gyro.t_ns) > 1.5 * period)
    t_ns = np.round((t - t[0]) * 1e9).astype(np.int64)
    assert [(gyro.t_ns[i], gyro.t_ns[i + 1]) for i in long] == [
        (t_ns[100], t_ns[103]),
        (t_ns[199], t_ns[204]),
    ]

    # outside the holes the increments are exact: total angle = the reference rotation minus
    # what the rotation did during the holes (about the fixed AXIS by a T + b T^2 / 2)
    def angle(tt):
        return 0.3 * tt + 0.002 * tt**2

    # (an increment covers the period that ends at its time stamp)
    holes = [(t[100], t[102]), (t[199], t[203])]
    missing = sum(angle(b) - angle(a) for a, b in holes)
    total = gyro.values.sum(axis=0) - BIAS_DEG_S * DEG * (t[-1] - sum(b - a for a, b in holes))
    np.testing.assert_allclose(total, (angle(t[-1]) - missing) * AXIS, atol=1e-9)


def test_table_without_mapping_and_unknown_builtin(tmp_path):
    data, _ = write(tmp_path, make_table(50), mapping_text())
    with pytest.raises(ConfigError, match="needs a column mapping"):
        import_file(data, mapping=None, seed=0)
    with pytest.raises(ConfigError, match="mapping file not found.*broad"):
        import_file(data, mapping="nope", seed=0)


@pytest.mark.parametrize(
    ("edit", "pattern"),
    [
        (
            ("[gyro]\n", "[gyro]\nspeed = 3\n"),
            r"map\.toml: unknown key \[gyro\]\.speed; known keys: columns",
        ),
        (
            ('unit = "deg/s"', 'unit = "furlong"'),
            r"\[gyro\]\.unit must be one of rad/s, deg/s, rad, deg",
        ),
        (("t_update_s = 2.0", "t_update_s = -1.0"), r"\[filter\]\.t_update_s must be > 0"),
        (("nis_gate = 25.0\n", ""), r"\[filter\]\.nis_gate is missing"),
        (("[truth]", "[truths]"), r"unknown table \[truths\]"),
        (("t_update_s = 2.0", "t_update_s = 2.5"), r"t_update_s must be a whole multiple"),
        (
            ('columns = ["gx", "gy", "gz"]', 'columns = ["gx", "gy"]'),
            r"\[gyro\]\.columns must have 3 elements",
        ),
        (("[filter]", "[filter"), r"not valid TOML"),
    ],
)
def test_mapping_errors_name_file_and_key(tmp_path, edit, pattern):
    text = mapping_text()
    assert edit[0] in text
    data, m = write(tmp_path, make_table(200), text.replace(edit[0], edit[1], 1))
    with pytest.raises(ConfigError, match=pattern) as info:
        import_file(data, mapping=m, seed=0)
    assert "\n" not in str(info.value)


def test_unreadable_table_is_an_input_error(tmp_path):
    bad = tmp_path / "x.parquet"
    bad.write_bytes(b"PAR1 this is not parquet")
    m = tmp_path / "map.toml"
    m.write_text(mapping_text())
    with pytest.raises(InputError, match="cannot read the parquet table"):
        import_file(bad, mapping=m, seed=0)
    with pytest.raises(InputError, match="not found"):
        import_file(tmp_path / "absent.csv", mapping=m, seed=0)


def test_parse_mapping_defaults():
    m = parse_mapping(mapping_text(), "x.toml")
    assert m.attitude_sensor.source == "synthesized"
    assert m.truth.omega == "finite_difference"
    assert m.filter.lpf_cutoff_hz == 1.0


# --- end to end: the writer (and reader, when it is there) -------------------------------------


def test_run_import_writes_a_recording_and_leaves_the_input_alone(tmp_path, capsys):
    data, m = write(tmp_path, make_table(600), mapping_text(), "csv")
    digest = hashlib.sha256(data.read_bytes()).hexdigest()
    out = tmp_path / "rec.mcap"
    assert run_import(data, out, mapping=m, seed=2) == 0
    assert hashlib.sha256(data.read_bytes()).hexdigest() == digest
    text = capsys.readouterr().out
    assert "/sensors/gyro" in text and "599 messages" in text and "synthesized" in text
    first = out.read_bytes()
    out2 = tmp_path / "rec2.mcap"
    run_import(data, out2, mapping=m, seed=2)
    assert out2.read_bytes() == first  # deterministic: same seed, same bytes
    try:
        from toolkit.telemetry.reader import read_recording
    except ImportError:
        return
    rec = read_recording(out)
    res, _ = import_file(data, mapping=m, seed=2)
    for topic, ch in res.channels.items():
        np.testing.assert_array_equal(rec.channels[topic].t_ns, ch.t_ns)
        np.testing.assert_allclose(rec.channels[topic].values, ch.values, rtol=0, atol=0)
    assert rec.filter_config == res.filter_config


def test_run_import_refuses_to_overwrite_the_input(tmp_path):
    data, m = write(tmp_path, make_table(50), mapping_text())
    with pytest.raises(ToolkitError, match="overwrite the input"):
        run_import(data, data, mapping=m, seed=0)


def test_cli_exit_codes_and_one_line_errors(tmp_path, capsys):
    from toolkit.cli import main

    data, m = write(tmp_path, make_table(300), mapping_text(), "csv")
    out = tmp_path / "o.mcap"
    assert main(["import", str(data), "-o", str(out)]) == 2  # a table needs a mapping
    err = capsys.readouterr().err.strip()
    assert err.startswith("toolkit: error:") and "--mapping" in err and "\n" not in err
    assert not out.exists()
    df = make_table(300)
    gx = df["gx"].to_numpy().copy()
    gx[50] = np.nan
    bad, m = write(tmp_path, df.with_columns(gx=gx), mapping_text(), "csv")
    assert main(["import", str(bad), "-o", str(out), "--mapping", str(m)]) == 3
    assert out.exists()
    assert "damaged" in capsys.readouterr().out
