"""ROS 2 navigation: nav_msgs/Odometry (and PoseStamped) positions as the orbit, written with an
independent encoder (mcap-ros2-support); the orbit and attitude are the closed forms of
test_import_orbit (Kepler circle, scipy rotations)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_import_orbit import attitude, body_rate, orbit
from test_import_ros2 import HEADER_DEFS, IMU_DEF, QSTAMPED_DEF, QUAT_DEF, VEC_DEF

from toolkit.errors import ConfigError
from toolkit.telemetry.importer import import_file
from toolkit.telemetry.schema import NAVIGATION, TRUTH

ros2_writer = pytest.importorskip("mcap_ros2.writer")

T0_NS = 1_800_000_000_000_000_000  # 2027-01-15T08:00:00 UTC
POINT_DEF = """
================================================================================
MSG: geometry_msgs/Point
float64 x
float64 y
float64 z"""
POSE_PART = (
    """
================================================================================
MSG: geometry_msgs/Pose
geometry_msgs/Point position
geometry_msgs/Quaternion orientation"""
    + POINT_DEF
    + QUAT_DEF
)
ODOM_DEF = (
    """std_msgs/Header header
string child_frame_id
geometry_msgs/PoseWithCovariance pose
geometry_msgs/TwistWithCovariance twist"""
    + HEADER_DEFS
    + """
================================================================================
MSG: geometry_msgs/PoseWithCovariance
geometry_msgs/Pose pose
float64[36] covariance
================================================================================
MSG: geometry_msgs/TwistWithCovariance
geometry_msgs/Twist twist
float64[36] covariance
================================================================================
MSG: geometry_msgs/Twist
geometry_msgs/Vector3 linear
geometry_msgs/Vector3 angular"""
    + POSE_PART
    + VEC_DEF
)
POSE_DEF = "std_msgs/Header header\ngeometry_msgs/Pose pose" + HEADER_DEFS + POSE_PART

MAPPING = """
[ros2]
reference_frame = "{frame}"
{nav}

[attitude_sensor]
attitude_sensor_hz = 1.0
sigma_roll_deg = 0.01
sigma_pitch_deg = 0.01
sigma_yaw_deg = 0.01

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


def _stamp(t: int) -> dict:
    return {"sec": t // 1_000_000_000, "nanosec": t % 1_000_000_000}


def write_bag(path: Path, *, child: str = "", pose: bool = False, seconds: float = 60.0) -> None:
    t_imu = np.arange(int(seconds * 10)) / 10.0
    w = body_rate(t_imu)
    _, _, q = attitude(t_imu)
    t_nav = np.arange(int(seconds)) * 1.0
    r, v = orbit(t_nav)
    with open(path, "wb") as fh:
        wr = ros2_writer.Writer(fh)
        s_imu = wr.register_msgdef("sensor_msgs/msg/Imu", IMU_DEF)
        s_q = wr.register_msgdef("geometry_msgs/msg/QuaternionStamped", QSTAMPED_DEF)
        s_nav = (
            wr.register_msgdef("geometry_msgs/msg/PoseStamped", POSE_DEF)
            if pose
            else wr.register_msgdef("nav_msgs/msg/Odometry", ODOM_DEF)
        )
        zero9, zero36 = [0.0] * 9, [0.0] * 36
        for k, t in enumerate(t_imu):
            tn = T0_NS + int(round(t * 1e9))
            hdr = {"stamp": _stamp(tn), "frame_id": "body"}
            wr.write_message(
                "/imu",
                s_imu,
                {
                    "header": hdr,
                    "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
                    "orientation_covariance": [-1.0] + [0.0] * 8,
                    "angular_velocity": dict(zip("xyz", map(float, w[k]), strict=True)),
                    "angular_velocity_covariance": zero9,
                    "linear_acceleration": {"x": 0.0, "y": 0.0, "z": 0.0},
                    "linear_acceleration_covariance": zero9,
                },
                log_time=tn,
            )
            wr.write_message(
                "/attitude",
                s_q,
                {
                    "header": {"stamp": _stamp(tn), "frame_id": "eci"},
                    "quaternion": dict(zip("xyzw", map(float, q[k]), strict=True)),
                },
                log_time=tn,
            )
        for k, t in enumerate(t_nav):
            tn = T0_NS + int(round(t * 1e9))
            p = {
                "position": dict(zip("xyz", map(float, r[k]), strict=True)),
                "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
            }
            hdr = {"stamp": _stamp(tn), "frame_id": "eci"}
            if pose:
                msg = {"header": hdr, "pose": p}
            else:
                msg = {
                    "header": hdr,
                    "child_frame_id": child,
                    "pose": {"pose": p, "covariance": zero36},
                    "twist": {
                        "twist": {
                            "linear": dict(zip("xyz", map(float, v[k]), strict=True)),
                            "angular": {"x": 0.0, "y": 0.0, "z": 0.0},
                        },
                        "covariance": zero36,
                    },
                }
            wr.write_message("/gnss", s_nav, msg, log_time=tn)
        wr.finish()


def _mapping(tmp: Path, frame: str, nav: str = "") -> Path:
    m = tmp / "m.toml"
    m.write_text(MAPPING.format(frame=frame, nav=nav))
    return m


@pytest.mark.parametrize(
    ("child", "pose", "v_tol"),
    [("", False, 1e-9), ("eci", False, 1e-9), ("body", False, 0.01), ("", True, 0.01)],
)
def test_odometry_and_pose_positions_are_the_orbit(tmp_path, child, pose, v_tol):
    bag = tmp_path / "b.mcap"
    write_bag(bag, child=child, pose=pose)
    nav_key = 'navigation_topic = "/gnss"' if pose else ""
    res, fmt = import_file(bag, mapping=_mapping(tmp_path, "eci", nav_key), seed=0)
    assert fmt == "ros2" and res.exit_code == 0
    nav = res.channels[NAVIGATION.topic]
    assert len(nav) == 60
    r, v = orbit(nav.t_s)
    np.testing.assert_allclose(nav.values[:, :3], r, atol=1e-6)
    # the twist is used when it is given in the pose's frame, else central differences of the
    # 1 Hz positions (error (n dt)^2 / 6 of |v|, about 1 mm/s)
    np.testing.assert_allclose(nav.values[:, 3:], v, atol=v_tol)
    used_twist = "velocity from the twist" in res.metadata["import.navigation"]
    assert used_twist == (not pose and child in ("", "eci"))
    assert res.epoch_ns == T0_NS
    # truth roll/pitch/yaw relative to LVLH come from the orbit
    from test_import_orbit import euler_BL

    tr = res.channels[TRUTH.topic]
    np.testing.assert_allclose(
        tr.cols("roll_rad", "pitch_rad", "yaw_rad"), euler_BL(tr.t_s), atol=2e-6
    )


def test_lvlh_reference_without_navigation_is_refused(tmp_path):
    bag = tmp_path / "b.mcap"
    write_bag(bag, pose=True, seconds=5.0)  # a PoseStamped is not taken as navigation unnamed
    with pytest.raises(
        ConfigError, match=r"\[ros2\]\.reference_frame = \"lvlh\".*\[ros2\]\.navigation_topic"
    ):
        import_file(
            bag, mapping=_mapping(tmp_path, "lvlh", 'reference_topic = "/attitude"'), seed=0
        )
