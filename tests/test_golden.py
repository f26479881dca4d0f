"""Golden recording: the simulator must reproduce a committed 60 s recording of the paper scenario.

Byte identity is checked within one machine by the determinism tests; across
machines the compiled kernels may round differently in the last bits, so here
the decoded channels must agree to 1e-9 relative (a model change moves them
by far more).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

from toolkit.config import load_scenario
from toolkit.sim.closed_loop import simulate
from toolkit.telemetry.reader import read_recording

HERE = Path(__file__).parent / "data"
_spec = importlib.util.spec_from_file_location("make_golden", HERE / "make_golden.py")
_mg = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_mg)


def test_simulator_reproduces_golden_recording() -> None:
    golden = read_recording(_mg.GOLDEN)
    sim = simulate(load_scenario("paper", **_mg.SCENARIO))
    assert set(sim.channels) <= set(golden.channels)
    for topic, ch in sim.channels.items():
        g = golden.channels[topic]
        assert np.array_equal(ch.t_ns, g.t_ns), topic
        scale = np.maximum(np.abs(g.values).max(axis=0), 1e-300)
        assert np.all(np.abs(ch.values - g.values) <= 1e-9 * scale + 1e-300), topic
    assert golden.scenario_toml == load_scenario("paper", **_mg.SCENARIO).source_toml
