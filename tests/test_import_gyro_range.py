"""Gyro range: saturated samples are dropped, counted, and leave a gap that replay bridges with
growing sigma; without a range a fast rotation is kept (no hard-coded limit)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest
from scipy.spatial.transform import Rotation

from toolkit import DEG, NS_PER_S
from toolkit.replay import ReplayOptions, replay_recording
from toolkit.telemetry.importer import run_import
from toolkit.telemetry.reader import read_recording
from toolkit.telemetry.schema import GYRO

HZ = 100.0
AXIS = np.array([1.0, 2.0, 2.0]) / 3.0
FAST = (30.25, 30.35)  # s: the stretch where the body turns faster than the gyro's range
MAPPING = """
[time]
column = "t"
unit = "s"

[gyro]
columns = ["gx", "gy", "gz"]
unit = "rad/s"
integration = "rectangle"
{range}

[reference]
quaternion_columns = ["qx", "qy", "qz", "qw"]
quaternion_order = "xyzw"

[attitude_sensor]
attitude_sensor_hz = 1.0
sigma_roll_deg = 0.05
sigma_pitch_deg = 0.05
sigma_yaw_deg = 0.05

[filter]
t_update_s = 1.0
arw_rad_per_sqrt_s = 1e-4
rrw_rad_per_s_sqrt_s = 1e-6
readout_rad = 0.0
sigma_roll_deg = 0.05
sigma_pitch_deg = 0.05
sigma_yaw_deg = 0.05
initial_sigma_attitude_deg = 1.0
initial_sigma_bias_deg_s = 0.1
nis_gate = 1000.0
"""


def table(seconds: float = 60.0) -> pl.DataFrame:
    """A bench turning about AXIS at 2.9 rad/s (1.93 rad/s on y, z), at 3.1 rad/s (2.07) during FAST."""
    n = int(seconds * HZ) + 1
    t = np.arange(n) / HZ
    w = np.where((t > FAST[0]) & (t <= FAST[1]), 3.1, 2.9)
    ang = np.concatenate([[0.0], np.cumsum(w[1:] / HZ)])  # w_k is the mean rate of (t_k-1, t_k]
    q = Rotation.from_rotvec(ang[:, None] * AXIS).as_quat()  # body -> bench: q_BI
    rate = w[:, None] * AXIS
    return pl.DataFrame(
        {"t": t, "gx": rate[:, 0], "gy": rate[:, 1], "gz": rate[:, 2]}
        | {f"q{c}": q[:, i] for i, c in enumerate("xyzw")}
    )


@pytest.fixture(scope="module")
def imported(tmp_path_factory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("range")
    data = tmp / "bench.parquet"
    table().write_parquet(data)
    out = {}
    for name, rng in (("range", "range_rad_s = 2.0"), ("none", "")):
        m = tmp / f"{name}.toml"
        m.write_text(MAPPING.format(range=rng))
        out[name] = tmp / f"{name}.mcap"
        assert run_import(data, out[name], mapping=m, seed=1) == 0
    return out


def test_saturated_samples_leave_a_gap_not_an_increment_across_it(imported):
    d = read_recording(imported["range"])
    g = d.channels[GYRO.topic]
    # 10 samples in (30.25, 30.35] at 2.07 rad/s on y and z (>= 2 rad/s): no increment
    # there and none spanning the hole
    assert len(g) == 6000 - 10
    assert not ((g.t_s > FAST[0] + 1e-9) & (g.t_s < FAST[1] + 1e-9)).any()
    assert np.max(np.diff(g.t_ns)) == 11 * NS_PER_S // 100
    assert d.metadata["toolkit.user"]["import.gyro_saturated_samples"] == "10"
    assert float(d.metadata["toolkit.user"]["import.gyro_range_rad_s"]) == 2.0
    # without a range, 3.1 rad/s is data: every sample kept, nothing refused on replay
    full = read_recording(imported["none"])
    assert len(full.channels[GYRO.topic]) == 6000
    assert GYRO.topic not in full.report.dropped_per_topic


def test_replay_bridges_the_gap_with_growing_sigma(imported):
    """The filters' sigma grows across the hole (bridged, no gyro data); with the samples
    present it does not. The estimate is not propagated through the hole with gyro data the
    recording does not have: the attitude error right after the gap shows the unmeasured
    turn, and the corrections bring it down. (The bridged sigma grows by only ~1 % here: the
    bridge assumes the pre-gap rate, so it cannot know the body turned faster.)"""
    res = replay_recording(imported["range"], ReplayOptions())
    ref = replay_recording(imported["none"], ReplayOptions(filters=("sskf",)))
    for name in ("sskf", "ekf"):
        o, o_ref = res.outputs[name], ref.outputs["sskf"]
        i = int(np.searchsorted(o.t_ns, int(FAST[1] * NS_PER_S) + NS_PER_S // 100))
        assert o.t_ns[i] - o.t_ns[i - 1] == 11 * NS_PER_S // 100  # the step across the hole
        before = np.linalg.norm(o.sigma_att_rad[i - 1])
        after = np.linalg.norm(o.sigma_att_rad[i])
        assert after > before, (name, before / DEG, after / DEG)
        # with the samples present the same stretch is ordinary gyro steps of one period
        j = int(np.searchsorted(o_ref.t_ns, o.t_ns[i]))
        assert np.all(np.diff(o_ref.t_ns[j - 12 : j + 1]) == NS_PER_S // 100)
        e = res.evaluations[name]
        k = int(np.searchsorted(e.t_ns, o.t_ns[i]))
        # the hole hid a 0.02 rad (1.1 deg) extra turn: the bridged estimate is off by most of it (the
        # filter did not integrate data it does not have); the corrections then pull it back
        assert np.degrees(e.err_angle_rad[k]) > 0.5
        assert np.degrees(np.max(e.err_angle_rad[e.t_ns > (FAST[1] + 10) * NS_PER_S])) < 0.3
