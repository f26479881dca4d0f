"""ROS 2 MCAP import: fixtures built in code (hand-encoded CDR, and mcap-ros2-support's
writer as an independent encoder when it is installed)."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.writer import Writer
from scipy.spatial.transform import Rotation

from toolkit.errors import InputError
from toolkit.telemetry.importer import detect_format, import_file, parse_mapping
from toolkit.telemetry.ros2 import (
    CdrError,
    decode_imu,
    decode_pose_stamped,
    decode_quaternion_stamped,
)
from toolkit.telemetry.schema import GYRO, HORIZON, TRUTH

T0_NS = 1_700_000_000_123_456_789  # a Unix-epoch header stamp
AXIS = np.array([2.0, -1.0, 2.0]) / 3.0

HEADER_DEFS = """
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""
QUAT_DEF = """
================================================================================
MSG: geometry_msgs/Quaternion
float64 x
float64 y
float64 z
float64 w
"""
VEC_DEF = """
================================================================================
MSG: geometry_msgs/Vector3
float64 x
float64 y
float64 z
"""
IMU_DEF = (
    """std_msgs/Header header
geometry_msgs/Quaternion orientation
float64[9] orientation_covariance
geometry_msgs/Vector3 angular_velocity
float64[9] angular_velocity_covariance
geometry_msgs/Vector3 linear_acceleration
float64[9] linear_acceleration_covariance"""
    + HEADER_DEFS
    + QUAT_DEF
    + VEC_DEF
)
QSTAMPED_DEF = (
    "std_msgs/Header header\ngeometry_msgs/Quaternion quaternion" + HEADER_DEFS + QUAT_DEF
)
POSE_DEF = (
    "std_msgs/Header header\ngeometry_msgs/Pose pose"
    + HEADER_DEFS
    + """
================================================================================
MSG: geometry_msgs/Pose
geometry_msgs/Point position
geometry_msgs/Quaternion orientation
================================================================================
MSG: geometry_msgs/Point
float64 x
float64 y
float64 z"""
    + QUAT_DEF
)

MAPPING = """
[ros2]
{ros2}

[attitude_sensor]
attitude_sensor_hz = 1.0
sigma_roll_deg = 0.1
sigma_pitch_deg = 0.1
sigma_yaw_deg = 0.1

[filter]
t_update_s = 1.0
arw_rad_per_sqrt_s = 1e-4
rrw_rad_per_s_sqrt_s = 1e-5
readout_rad = 0.0
sigma_roll_deg = 0.2
sigma_pitch_deg = 0.2
sigma_yaw_deg = 0.2
initial_sigma_attitude_deg = 1.0
initial_sigma_bias_deg_s = 0.5
nis_gate = 25.0
"""


def motion(t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Body rate (a + b t) AXIS and the body-relative-to-world quaternion (xyzw) it gives."""
    a, b = 0.2, 0.01
    rot = Rotation.from_euler("ZYX", [30.0, -15.0, 5.0], degrees=True) * Rotation.from_rotvec(
        (a * t_s + 0.5 * b * t_s**2)[:, None] * AXIS
    )
    return (a + b * t_s)[:, None] * AXIS, rot.as_quat()


# --- hand-encoded plain CDR ---------------------------------------------------------------------


def _header(stamp_ns: int, frame: str, e: str) -> bytes:
    fid = frame.encode() + b"\0"
    return (
        struct.pack(e + "iII", stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000, len(fid)) + fid
    )


def _pad8(b: bytes) -> bytes:
    return b + b"\0" * (-len(b) % 8)


def cdr_imu(
    stamp_ns: int, w, q=(0.0, 0.0, 0.0, 1.0), big: bool = False, qcov0: float = -1.0
) -> bytes:
    e = ">" if big else "<"
    body = _pad8(_header(stamp_ns, "imu_link", e))
    body += struct.pack(e + "4d", *q) + struct.pack(e + "9d", qcov0, *[0.0] * 8)
    body += struct.pack(e + "3d", *w) + struct.pack(e + "9d", *[0.0] * 9)
    body += struct.pack(e + "3d", 0.0, 0.0, 9.81) + struct.pack(e + "9d", *[0.0] * 9)
    return (b"\0\0\0\0" if big else b"\0\x01\0\0") + body


def cdr_quat_stamped(stamp_ns: int, q, big: bool = False) -> bytes:
    e = ">" if big else "<"
    body = _pad8(_header(stamp_ns, "world", e)) + struct.pack(e + "4d", *q)
    return (b"\0\0\0\0" if big else b"\0\x01\0\0") + body


def cdr_pose_stamped(stamp_ns: int, q) -> bytes:
    body = (
        _pad8(_header(stamp_ns, "map", "<"))
        + struct.pack("<3d", 1.0, 2.0, 3.0)
        + struct.pack("<4d", *q)
    )
    return b"\0\x01\0\0" + body


def write_fixture(
    path: Path,
    *,
    seconds: float = 12.0,
    imu_hz: float = 100.0,
    ref_hz: float = 50.0,
    reference: str = "quat",
    big: bool = False,
    extra_imu_topic: bool = False,
    damage_every: int = 0,
) -> None:
    n = int(seconds * imu_hz)
    ti = T0_NS + np.arange(n, dtype=np.int64) * int(1e9 / imu_hz)
    wi, qi = motion((ti - T0_NS) * 1e-9)
    m = int(seconds * ref_hz)
    tr = T0_NS + 3_000_000 + np.arange(m, dtype=np.int64) * int(1e9 / ref_hz)
    _, qr = motion((tr - T0_NS) * 1e-9)
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2", library="test")
        sid = w.register_schema("sensor_msgs/msg/Imu", "ros2msg", IMU_DEF.encode())
        cid = w.register_channel("/imu/data", "cdr", sid)
        if extra_imu_topic:
            cid2 = w.register_channel("/imu2/data", "cdr", sid)
            w.add_message(cid2, int(ti[0]), cdr_imu(int(ti[0]), wi[0]), int(ti[0]))
        if reference == "quat":
            rsid = w.register_schema(
                "geometry_msgs/msg/QuaternionStamped", "ros2msg", QSTAMPED_DEF.encode()
            )
            enc = lambda t, q: cdr_quat_stamped(t, q, big)  # noqa: E731
        else:
            rsid = w.register_schema("geometry_msgs/msg/PoseStamped", "ros2msg", POSE_DEF.encode())
            enc = cdr_pose_stamped
        rcid = w.register_channel("/reference", "cdr", rsid)
        events = [(int(t) + 1_000_000, 0, k) for k, t in enumerate(ti)] + [
            (int(t) + 2_000_000, 1, k) for k, t in enumerate(tr)
        ]
        for log_t, kind, k in sorted(events):
            if kind == 0:
                data = cdr_imu(int(ti[k]), wi[k], big=big)
                if damage_every and k % damage_every == 7:
                    data = data[:40]  # truncated payload
                w.add_message(cid, log_t, data, log_t)
            else:
                w.add_message(rcid, log_t, enc(int(tr[k]), qr[k]), log_t)
        w.finish()


def mapping_file(tmp_path: Path, ros2: str = "") -> Path:
    p = tmp_path / "ros2map.toml"
    p.write_text(MAPPING.format(ros2=ros2))
    return p


# --- tests --------------------------------------------------------------------------------------


@pytest.mark.parametrize(("reference", "big"), [("quat", False), ("quat", True), ("pose", False)])
def test_ros2_imu_and_reference_to_channels(tmp_path, reference, big):
    path = tmp_path / "bag.mcap"
    write_fixture(path, reference=reference, big=big)
    assert detect_format(path) == "ros2"
    res, fmt = import_file(path, mapping=mapping_file(tmp_path), seed=4)
    assert fmt == "ros2"
    gyro = res.channels[GYRO.topic]
    # header stamps relative to the earliest one (the first Imu stamp); increments exact
    # for a linear rate with the trapezoid rule: a dt + b (t1^2 - t0^2) / 2 about AXIS
    np.testing.assert_array_equal(gyro.t_ns, np.arange(1, 1200, dtype=np.int64) * 10_000_000)
    t1 = gyro.t_s
    t0 = t1 - 0.01
    exact = (0.2 * (t1 - t0) + 0.005 * (t1**2 - t0**2))[:, None] * AXIS
    np.testing.assert_allclose(gyro.values, exact, atol=1e-13)
    truth = res.channels[TRUTH.topic]
    np.testing.assert_array_equal(
        truth.t_ns, 3_000_000 + np.arange(600, dtype=np.int64) * 20_000_000
    )
    _, q = motion(truth.t_s)
    np.testing.assert_allclose(
        np.abs(np.sum(truth.cols("q_BI_x", "q_BI_y", "q_BI_z", "q_BI_w") * q, axis=1)),
        1.0,
        atol=1e-12,
    )
    hor = res.channels[HORIZON.topic]
    assert len(hor) == 12 and np.all(np.diff(hor.t_ns) == 1_000_000_000)
    assert res.metadata["import.t0_unix_ns"] == str(T0_NS)
    assert res.filter_config.t_gyro_s == pytest.approx(0.01)
    assert res.exit_code == 0


def test_default_mapping_and_imu_orientation_as_reference(tmp_path):
    path = tmp_path / "bag.mcap"
    write_fixture(path, seconds=3.0)
    res, _ = import_file(path, mapping=None, seed=0)  # the built-in ros2 mapping
    assert len(res.channels[GYRO.topic]) == 299
    assert res.metadata["import.mapping"] == "mapping 'ros2'"
    # the fixture's Imu orientation is "unknown" (covariance[0] = -1): no reference from it
    with pytest.raises(Exception, match="reference"):
        import_file(path, mapping=mapping_file(tmp_path, 'reference_topic = "/imu/data"'), seed=0)


def test_two_imu_topics_need_the_mapping_to_choose(tmp_path):
    path = tmp_path / "bag.mcap"
    write_fixture(path, seconds=2.0, extra_imu_topic=True)
    with pytest.raises(
        InputError, match=r"more than one sensor_msgs/msg/Imu channel .*\[ros2\]\.imu_topic"
    ):
        import_file(path, mapping=mapping_file(tmp_path), seed=0)
    res, _ = import_file(path, mapping=mapping_file(tmp_path, 'imu_topic = "/imu/data"'), seed=0)
    assert len(res.channels[GYRO.topic]) == 199
    with pytest.raises(InputError, match="topic '/nope'.*not in the file"):
        import_file(path, mapping=mapping_file(tmp_path, 'imu_topic = "/nope"'), seed=0)


def test_truncated_messages_are_dropped_and_reported(tmp_path):
    path = tmp_path / "bag.mcap"
    write_fixture(path, seconds=5.0, damage_every=100)
    res, _ = import_file(path, mapping=mapping_file(tmp_path), seed=0)
    assert res.exit_code == 3
    assert any("5 messages could not be decoded" in line for line in res.report)
    # 495 decodable samples give 494 spacings; the 5 two-period spacings left by the lost
    # messages get no increment: holes the filters bridge, not increments across them
    gyro = res.channels[GYRO.topic]
    assert len(gyro) == 500 - 5 - 1 - 5
    period = np.median(np.diff(gyro.t_ns))
    assert int(np.sum(np.diff(gyro.t_ns) > 1.5 * period)) == 5


def test_cdr_decoders_reject_bad_payloads():
    with pytest.raises(CdrError):
        decode_imu(b"\0\x01")
    with pytest.raises(CdrError, match="not plain CDR"):
        decode_quaternion_stamped(b"\0\x07\0\0" + b"\0" * 64)
    with pytest.raises(CdrError, match="truncated"):
        decode_pose_stamped(cdr_pose_stamped(5, (0, 0, 0, 1))[:-8])
    with pytest.raises(CdrError, match="frame_id"):
        decode_quaternion_stamped(b"\0\x01\0\0" + struct.pack("<iII", 0, 0, 1000))


def test_ros2_mapping_keys_are_validated():
    with pytest.raises(Exception, match=r"\[ros2\]\.time_source must be one of header, log_time"):
        parse_mapping(MAPPING.format(ros2='time_source = "wall"'), "m.toml")


def test_decoder_agrees_with_mcap_ros2_support(tmp_path):
    """An independent encoder (mcap-ros2-support) against the hand-written decoder."""
    ros2_writer = pytest.importorskip("mcap_ros2.writer")
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path = tmp_path / "lib.mcap"
    with open(path, "wb") as fh:
        w = ros2_writer.Writer(fh)
        s_imu = w.register_msgdef("sensor_msgs/msg/Imu", IMU_DEF)
        s_q = w.register_msgdef("geometry_msgs/msg/QuaternionStamped", QSTAMPED_DEF)
        s_p = w.register_msgdef("geometry_msgs/msg/PoseStamped", POSE_DEF)
        hdr = {"stamp": {"sec": 1_700_000_001, "nanosec": 999}, "frame_id": "a_longer_frame_name"}
        w.write_message(
            "/imu",
            s_imu,
            {
                "header": hdr,
                "orientation": {"x": 0.1, "y": 0.2, "z": 0.3, "w": 0.9},
                "orientation_covariance": [0.5] + [0.0] * 8,
                "angular_velocity": {"x": 1.5, "y": -2.5, "z": 3.25},
                "angular_velocity_covariance": [0.0] * 9,
                "linear_acceleration": {"x": 0.0, "y": 0.0, "z": 9.81},
                "linear_acceleration_covariance": [0.0] * 9,
            },
            log_time=1,
        )
        w.write_message(
            "/q",
            s_q,
            {"header": hdr, "quaternion": {"x": 0.5, "y": -0.5, "z": 0.5, "w": 0.5}},
            log_time=2,
        )
        w.write_message(
            "/p",
            s_p,
            {
                "header": {**hdr, "frame_id": "m"},
                "pose": {
                    "position": {"x": 1, "y": 2, "z": 3},
                    "orientation": {"x": 0, "y": 0, "z": 0.6, "w": 0.8},
                },
            },
            log_time=3,
        )
        w.finish()
    with open(path, "rb") as fh:
        msgs = {c.topic: m.data for _, c, m in make_reader(fh).iter_messages()}
    stamp, wv, q, c0 = decode_imu(msgs["/imu"])
    assert stamp == 1_700_000_001_000_000_999
    assert wv == (1.5, -2.5, 3.25) and q == (0.1, 0.2, 0.3, 0.9) and c0 == 0.5
    assert decode_quaternion_stamped(msgs["/q"]) == (stamp, (0.5, -0.5, 0.5, 0.5))
    assert decode_pose_stamped(msgs["/p"]) == (stamp, (0.0, 0.0, 0.6, 0.8))
    # and the hand encoder of this file's fixtures against the library's decoder
    with open(tmp_path / "hand.mcap", "wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2")
        sid = w.register_schema("sensor_msgs/msg/Imu", "ros2msg", IMU_DEF.encode())
        cid = w.register_channel("/imu", "cdr", sid)
        w.add_message(cid, 1, cdr_imu(T0_NS, (0.25, 0.5, -0.75), big=True), 1)
        w.finish()
    with open(tmp_path / "hand.mcap", "rb") as fh:
        (_, _, _, msg) = next(
            make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages()
        )
    assert (msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z) == (
        0.25,
        0.5,
        -0.75,
    )
    assert msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec == T0_NS


def test_truncated_file_keeps_the_complete_part(tmp_path):
    """A bag cut short (no summary, a partial chunk): the complete records are converted and
    the loss is reported (exit code 3)."""
    path = tmp_path / "bag.mcap"
    write_fixture(path, seconds=30.0)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: int(path.stat().st_size * 0.6)])
    assert detect_format(cut) == "ros2"
    res, _ = import_file(cut, mapping=mapping_file(tmp_path), seed=0)
    assert res.exit_code == 3
    assert any("reading stopped at damage" in line for line in res.report)
    n = len(res.channels[GYRO.topic])
    assert 0 < n < 2999
    full, _ = import_file(path, mapping=mapping_file(tmp_path), seed=0)
    np.testing.assert_array_equal(
        res.channels[GYRO.topic].values, full.channels[GYRO.topic].values[:n]
    )


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=400))
def test_cdr_decoders_raise_only_their_own_error(data):
    for dec in (decode_imu, decode_quaternion_stamped, decode_pose_stamped):
        try:
            dec(data)
        except CdrError:
            pass
