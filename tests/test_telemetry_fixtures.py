"""Shared synthetic recordings for the telemetry tests and ``benchmarks/bench_io.py`` (no tests here).

Seeded values with the shape and rates of the paper scenario (gyro 10 Hz, attitude
sensors / navigation / truth 1 Hz, control 2 Hz); the sun sensor is silent in a
fake eclipse. Not physics: the writer and reader only need realistic layouts.
"""

from __future__ import annotations

import numpy as np

from toolkit import NS_PER_S
from toolkit.telemetry import schema as S
from toolkit.telemetry.foxglove import Event
from toolkit.telemetry.schema import ChannelData

RATES_HZ = {
    S.GYRO.topic: 10.0,
    S.HORIZON.topic: 1.0,
    S.SUN.topic: 1.0,
    S.NAVIGATION.topic: 1.0,
    S.TRUTH.topic: 1.0,
    S.ONBOARD.topic: 2.0,
    S.ACTUATORS.topic: 2.0,
    S.STAR_TRACKER.topic: 1.0,
}


def _unit_quats(rng: np.random.Generator, n: int) -> np.ndarray:
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def synthetic_channels(duration_s: float, rng: np.random.Generator) -> dict[str, ChannelData]:
    out: dict[str, ChannelData] = {}
    for ch in S.CHANNELS:
        hz = RATES_HZ[ch.topic]
        n = int(round(duration_s * hz))
        t = np.arange(1, n + 1, dtype=np.int64) * int(round(NS_PER_S / hz))
        v = rng.normal(scale=1e-3, size=(n, len(ch.fields)))
        names = ch.field_names
        if "q_BI_x" in names:
            i = names.index("q_BI_x")
            v[:, i : i + 4] = _unit_quats(rng, n)
        if "r_x_m" in names:
            v[:, :3] = rng.normal(scale=7e6, size=(n, 3))
            v[:, 3:] = rng.normal(scale=7.6e3, size=(n, 3))
        if "in_eclipse" in names:
            v[:, names.index("in_eclipse")] = (np.arange(n) % 100) > 70
        if ch is S.SUN:
            keep = (np.arange(n) % 100) <= 70  # "eclipse": no sun samples
            t, v = t[keep], v[keep]
        out[ch.topic] = ChannelData(ch, t, v)
    return out


def synthetic_pose(duration_s: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    n = int(round(duration_s))
    return np.arange(1, n + 1, dtype=np.int64) * NS_PER_S, _unit_quats(rng, n)


def synthetic_events(duration_s: float) -> list[Event]:
    ev = [Event(0, "info", "start")]
    for k in range(int(duration_s // 100)):
        ev.append(Event((k * 100 + 71) * NS_PER_S, "warning", "eclipse entry"))
        ev.append(Event((k * 100 + 100) * NS_PER_S, "info", "eclipse exit"))
    ev.append(Event(int(duration_s * NS_PER_S), "info", "end"))
    return ev
