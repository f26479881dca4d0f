"""The simulator in blocks: the same numbers as the run in one piece, the same MCAP bytes.

References: numpy's Generator drawn at once (the noise), ``gyro_errors`` (the up-front
draw of the gyro error model), the run in one block, and ``write_recording`` of the
in-memory run (the file the streamed writer must reproduce byte for byte). The bytes of
``toolkit simulate`` were also compared with the code before streaming (sha256 of the
demo, the day and eleven other scenarios; see the commit message).
"""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.config import filter_config, load_scenario
from toolkit.flight import make_onboard, simulate_recording
from toolkit.sim.closed_loop import simulate, simulate_blocks
from toolkit.sim.sensors import GyroErrorStream, GyroParams, gyro_errors
from toolkit.telemetry.writer import Event, write_recording


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a).view(np.uint8)


def test_generator_draws_the_same_normals_in_pieces() -> None:
    """The assumption under the block noise, checked rather than assumed."""
    whole = np.random.default_rng(17).standard_normal((10_001, 2, 3))
    rng = np.random.default_rng(17)
    parts = [rng.standard_normal((n, 2, 3)) for n in (0, 1, 2, 4_999, 3, 4_996)]
    assert np.array_equal(_bits(np.concatenate(parts)), _bits(whole))


@pytest.mark.parametrize("sizes", [[1, 0, 6, 999, 2, 8_993], [10_001], [7] * 1_428 + [5]])
def test_gyro_error_stream_pieces_equal_the_up_front_draw(sizes) -> None:
    gp = GyroParams.from_scenario(load_scenario("calibration"))  # nonzero bias, errors
    n = sum(sizes)
    ref = gyro_errors(n, gp, *np.random.default_rng(5).spawn(2))
    st = GyroErrorStream(gp, *np.random.default_rng(5).spawn(2))
    got = [st.next(k) for k in sizes]
    err = np.concatenate([g.error_B_rad for g in got])
    bias = np.concatenate([got[0].bias_B_rad_s] + [g.bias_B_rad_s[1:] for g in got[1:]])
    e = np.concatenate([got[0].readout_rad] + [g.readout_rad[1:] for g in got[1:]])
    assert np.array_equal(_bits(err), _bits(ref.error_B_rad))
    assert np.array_equal(_bits(bias), _bits(ref.bias_B_rad_s))  # the random walk carried
    assert np.array_equal(_bits(e), _bits(ref.readout_rad))  # the readout error carried


SCENARIOS = {
    "paper": lambda: load_scenario("paper", scenario={"duration_s": 400.0, "seed": 3}),
    # the on-board SSKF through the per-tick protocol, gyro samples between control ticks
    "sskf, 25 Hz gyro, 4 Hz control": lambda: load_scenario(
        "paper",
        scenario={"duration_s": 150.3, "seed": 8},
        rates={"control_hz": 4.0, "gyro_hz": 25.0},
        estimator={"onboard": "sskf"},
    ),
    # no sun at t = 0 and an outage edge off the sample grid; slews
    "outages, slews": lambda: load_scenario(
        "calibration",
        scenario={"duration_s": 600.0, "seed": 9},
        sun={"sun_sensor_outages_s": [[0.0, 30.0], [200.0, 350.5]]},
    ),
}


@pytest.mark.parametrize("name", SCENARIOS)
def test_blocks_concatenated_are_the_run_in_one_piece(name) -> None:
    s = SCENARIOS[name]()
    ref = simulate(s, onboard=make_onboard(s))
    for block_s in (0.5, 7.0, 37.3):  # one control tick, a few seconds, off the grids
        blocks = list(simulate_blocks(s, onboard=make_onboard(s), block_s=block_s))
        assert len(blocks) > 1
        for topic, cd in ref.channels.items():
            t = np.concatenate([b.channels[topic].t_ns for b in blocks])
            v = np.concatenate([b.channels[topic].values for b in blocks])
            assert np.array_equal(t, cd.t_ns), (topic, block_s)
            assert np.array_equal(_bits(v), _bits(cd.values)), (topic, block_s)
        q = np.concatenate([b.pose_q_BL for b in blocks])
        assert np.array_equal(_bits(q), _bits(ref.pose_q_BL))
        assert [e for b in blocks for e in b.events] == ref.events
        assert blocks[-1].eclipse_time_s == ref.eclipse_time_s


def test_streamed_recording_has_the_bytes_of_the_in_memory_run(tmp_path) -> None:
    s = SCENARIOS["outages, slews"]()
    sim = simulate(s)
    ref = tmp_path / "ref.mcap"
    write_recording(
        ref,
        sim.channels,
        scenario_toml=s.source_toml,
        filter_config=filter_config(s),
        metadata={"onboard_estimator": s.estimator.onboard, "producer": "toolkit simulate"},
        events=[Event(t_ns=e.t_ns, level=e.level, text=e.text) for e in sim.events],
        pose_t_ns=sim.pose_t_ns,
        pose_q_BL=sim.pose_q_BL,
        epoch_ns=s.scenario.epoch_ns,
    )
    for block_s in (None, 7.0):
        out = tmp_path / f"streamed_{block_s}.mcap"
        summary = simulate_recording(s, out, block_s=block_s)
        assert out.read_bytes() == ref.read_bytes(), block_s
        assert summary.eclipse_time_s == sim.eclipse_time_s
        assert summary.messages_per_topic["/sensors/gyro"] == len(sim.channels["/sensors/gyro"])
