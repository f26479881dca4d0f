"""ChannelCleaner block by block against validate.clean_channel on the whole channel.

Channels with every defect clean_channel fixes (NaN, impossible values, exact duplicates,
conflicting repeats, rows out of file order, gaps, saturated gyro increments), fed the way
the streaming reader feeds them: rows admitted in file order, a time block's rows
cleaned once every row before its end has arrived. The rows, counts, report lines and
gaps must be clean_channel's.
"""

from __future__ import annotations

import zlib

import numpy as np
import pytest

from toolkit import NS_PER_S
from toolkit.telemetry import schema as S
from toolkit.telemetry import validate as V
from toolkit.telemetry.blockclean import ChannelCleaner
from toolkit.telemetry.schema import ChannelData


def _damaged_channel(spec: S.ChannelSpec, rng: np.random.Generator, n: int = 3000):
    period = 100_000_000 if spec is S.GYRO else NS_PER_S
    t = np.arange(1, n + 1, dtype=np.int64) * period
    keep = np.ones(n, dtype=bool)
    keep[rng.choice(n, 40, replace=False)] = False  # short gaps
    keep[1000:1030] = False  # a long one
    t = t[keep]
    v = rng.normal(scale=1e-3, size=(len(t), len(spec.fields)))
    if spec is S.NAVIGATION:
        v[:, :3] = rng.normal(scale=7e6, size=(len(t), 3))
        v[:, 3:] = rng.normal(scale=7e3, size=(len(t), 3))
    if "q_BI_x" in spec.field_names:
        i = spec.field_names.index("q_BI_x")
        q = rng.normal(size=(len(t), 4))
        v[:, i : i + 4] = q / np.linalg.norm(q, axis=1, keepdims=True)
    v[rng.choice(len(t), 15, replace=False), 0] = np.nan
    if spec is S.HORIZON:
        v[rng.choice(len(t), 9, replace=False), 1] = 3.0  # pitch > pi/2: impossible
    if spec is S.NAVIGATION:
        v[rng.choice(len(t), 5, replace=False), :3] = 0.0  # r = 0: no LVLH
    # exact duplicates and conflicting repeats, placed a little later in the file
    dup = rng.choice(len(t), 30, replace=False)
    conf = rng.choice(len(t), 12, replace=False)
    vc = v[conf].copy()
    vc[:, -1] += 1.0
    t = np.concatenate([t, t[dup], t[conf]])
    v = np.concatenate([v, v[dup], vc])
    order = np.arange(len(t), dtype=float)
    order[-42:] = rng.uniform(0, len(t) - 42, 42)  # repeats land near their originals
    # local shuffles: rows that arrive up to ~20 rows late
    order[: len(t) - 42] += rng.uniform(0, 20, len(t) - 42) * (rng.random(len(t) - 42) < 0.05)
    idx = np.argsort(order, kind="stable")
    return ChannelData(spec, t[idx], v[idx])


def _blockwise(cd: ChannelData, block_ns: int, chunk: int, gyro_range: float | None):
    """The cleaner fed as the reader feeds it: chunks of rows in file order, blocks cut at
    multiples of ``block_ns`` once every row before a block's end has been admitted (here:
    all of them, the channel fitting in the calibration window)."""
    cl = ChannelCleaner(cd.spec, gyro_range_rad_s=gyro_range)
    ts, vs = [], []
    for a in range(0, len(cd), chunk):
        t, v = cl.admit(cd.t_ns[a : a + chunk], cd.values[a : a + chunk])
        ts.append(t)
        vs.append(v)
    t, v = np.concatenate(ts), np.concatenate(vs)
    cl.calibrate(t, v)
    out = []
    k = t // block_ns
    for b in np.unique(k):
        m = k == b  # file order kept inside the block
        out.append(cl.clean(t[m], v[m]))
    dropped: dict[str, int] = {}
    issues: list[str] = []
    gaps = cl.report(dropped, issues)
    return out, dropped, issues, gaps


@pytest.mark.parametrize("spec", [S.GYRO, S.HORIZON, S.SUN, S.NAVIGATION, S.TRUTH])
@pytest.mark.parametrize("block_s", [0.35, 7.0, 333.0])
def test_blocks_give_clean_channels_rows_and_lines(spec, block_s) -> None:
    rng = np.random.default_rng([zlib.crc32(spec.topic.encode()), int(block_s * 100)])
    cd = _damaged_channel(spec, rng)
    d_ref: dict[str, int] = {}
    i_ref: list[str] = []
    ref, g_ref = V.clean_channel(cd, t_gyro_s=None, dropped=d_ref, issues=i_ref)
    assert d_ref.get("out_of_order_fixed") and d_ref.get("duplicate") and d_ref.get("conflict")
    blocks, dropped, issues, gaps = _blockwise(cd, round(block_s * NS_PER_S), 97, None)
    t = np.concatenate([b.t_ns for b in blocks])
    v = np.concatenate([b.values for b in blocks])
    assert np.array_equal(t, ref.t_ns)
    assert np.array_equal(v.view(np.uint64), ref.values.view(np.uint64))
    assert dropped == d_ref
    assert issues == i_ref
    assert gaps == g_ref
    notes = [n for b in blocks for n in b.notes if n.startswith("gap ")]
    assert notes[: V.MAX_GAP_NOTES] == [n for n in ref.notes if n.startswith("gap ")]


@pytest.mark.parametrize("block_s", [0.25, 7.0, 1e6])
def test_saturated_gyro_rows_across_block_edges(block_s) -> None:
    """The rate of an increment is over the spacing to the previous row, carried across
    block edges, and over the median spacing after a gap or a repeat."""
    rng = np.random.default_rng(3)
    n = 4000
    t = np.arange(1, n + 1, dtype=np.int64) * 100_000_000
    keep = np.ones(n, dtype=bool)
    keep[rng.choice(n, 60, replace=False)] = False
    t = t[keep]
    v = rng.normal(scale=1e-3, size=(len(t), 3))
    rng_rad_s = 0.05
    hot = rng.choice(len(t), 80, replace=False)
    v[hot, rng.integers(0, 3, 80)] = rng.choice([1, -1], 80) * rng.uniform(0.004, 0.007, 80)
    dup = rng.choice(len(t), 10, replace=False)
    t = np.concatenate([t, t[dup]])
    v = np.concatenate([v, v[dup]])
    idx = np.argsort(np.concatenate([np.arange(len(t) - 10), dup + 0.5]), kind="stable")
    cd = ChannelData(S.GYRO, t[idx], v[idx])
    d_ref: dict[str, int] = {}
    i_ref: list[str] = []
    ref, g_ref = V.clean_channel(
        cd, t_gyro_s=0.1, dropped=d_ref, issues=i_ref, gyro_range_rad_s=rng_rad_s
    )
    assert 0 < d_ref["saturated"] < 80  # some hot rows pass: over a gap the rate is lower
    blocks, dropped, issues, gaps = _blockwise(cd, round(block_s * NS_PER_S), 50, rng_rad_s)
    t = np.concatenate([b.t_ns for b in blocks])
    assert np.array_equal(t, ref.t_ns)
    assert dropped == d_ref
    assert issues == i_ref
    assert gaps == g_ref
