"""Other tools read the recordings: Foxglove's TypeScript @mcap/core (a second, independent MCAP
reader, run with node), and Rerun's MCAP importer (FrameTransform -> Transform3D, damaged files)."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_telemetry_fixtures import synthetic_channels, synthetic_events, synthetic_pose

from toolkit import rotations as rot
from toolkit.config import load_scenario
from toolkit.telemetry import foxglove as F
from toolkit.telemetry import schema as S
from toolkit.telemetry.reader import read_recording
from toolkit.telemetry.writer import estimate_frame, write_recording

NODE_SCRIPT = Path(__file__).parent / "node" / "read_mcap.mjs"
EPOCH_NS = 1_773_964_800_000_000_000


def _node_modules() -> Path:
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed (the TypeScript MCAP reader needs node >= 18)")
    d = Path(
        os.environ.get("TOOLKIT_NODE_MODULES", Path.home() / ".cache/toolkit-node/node_modules")
    )
    if not (d / "@mcap" / "core").is_dir() or not (d / "fzstd").is_dir():
        pytest.skip(
            f"@mcap/core and fzstd are not installed in {d}; .ci/run installs them "
            "(npm install --prefix ~/.cache/toolkit-node @mcap/core fzstd)"
        )
    return d


def ts_read(path: Path) -> dict:
    env = dict(os.environ, NODE_PATH=str(_node_modules()))
    r = subprocess.run(
        ["node", str(NODE_SCRIPT), str(path)], capture_output=True, text=True, timeout=300, env=env
    )
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


@pytest.fixture(scope="module")
def sim_recording(tmp_path_factory) -> Path:
    from toolkit.flight import simulate_recording

    p = tmp_path_factory.mktemp("interop") / "sim.mcap"
    simulate_recording(load_scenario("paper", scenario={"duration_s": 300.0, "seed": 3}), p)
    return p


@pytest.fixture(scope="module")
def frames_recording(tmp_path_factory):
    rng = np.random.default_rng(8)
    chans = synthetic_channels(200.0, rng)
    pt, pq = synthetic_pose(200.0, rng)
    est = estimate_frame("sskf", pt, pq[::-1].copy())
    p = tmp_path_factory.mktemp("interop") / "frames.mcap"
    write_recording(
        p,
        chans,
        events=synthetic_events(200.0),
        pose_t_ns=pt,
        pose_q_BL=pq,
        frames=[est],
        epoch_ns=EPOCH_NS,
    )
    return p, chans, pt, pq, est


def _toolkit_counts(path: Path) -> tuple[dict[str, int], dict[str, tuple[int, int]], int]:
    data = read_recording(path, validate=False)
    counts = {t: len(cd) for t, cd in data.channels.items()} | dict(data.other_topics)
    counts[S.EVENTS_TOPIC] = len(data.events)
    span = {
        t: (int(cd.t_ns[0]) + data.epoch_ns, int(cd.t_ns[-1]) + data.epoch_ns)
        for t, cd in data.channels.items()
    }
    return {t: n for t, n in counts.items() if n}, span, data.total_messages


@pytest.mark.parametrize("which", ["sim", "frames"])
def test_typescript_reader_agrees(which, sim_recording, frames_recording) -> None:
    path = sim_recording if which == "sim" else frames_recording[0]
    ts = ts_read(path)
    assert ts["errors"] == [], ts["errors"]
    counts, span, total = _toolkit_counts(path)
    for mode in ("stream", "indexed"):
        got = {t: c["count"] for t, c in ts[mode].items()}
        assert got == counts, mode
        for topic, (a, z) in span.items():
            assert (int(ts[mode][topic]["first"]), int(ts[mode][topic]["last"])) == (a, z), topic
        for topic, c in ts[mode].items():
            assert c["encoding"] == "protobuf"
            if topic in S.BY_TOPIC:
                assert c["schema"] == S.BY_TOPIC[topic].full_name
    st = ts["statistics"]
    assert int(st["messageCount"]) == total
    assert {t: int(n) for t, n in st["channelMessageCounts"].items()} == counts
    assert int(st["start"]) == min(a for a, _ in span.values()) or int(st["start"]) >= EPOCH_NS


def test_frame_transform_rotation_means_what_c_bl_says(frames_recording) -> None:
    """Foxglove/Rerun read rotation as parent(lvlh) <- child(body): body x lands on C_LB[:, 0]."""
    from mcap.reader import make_reader

    p, _chans, pt, pq, est = frames_recording
    by_topic: dict[str, list] = {}
    with open(p, "rb") as fh:
        for _s, ch, m in make_reader(fh).iter_messages(log_time_order=False):
            if ch.topic in (S.FRAME_TOPIC, est.topic):
                by_topic.setdefault(ch.topic, []).append((m.log_time, F.decode_frame(m.data)))
    truth = by_topic[S.FRAME_TOPIC]
    assert [t for t, _ in truth] == (pt + EPOCH_NS).tolist()
    assert {(a, b) for _, (a, b, _) in truth} == {("lvlh", "body")}
    assert {(a, b) for _, (a, b, _) in by_topic[est.topic]} == {("lvlh", "body_sskf")}
    q = np.array([r for _, (_, _, r) in truth])
    np.testing.assert_array_equal(q, pq)
    C_BL = rot.quat_to_dcm(q)
    for e in np.eye(3):
        np.testing.assert_allclose(
            Rotation.from_quat(q).apply(e), np.swapaxes(C_BL, 1, 2) @ e, atol=1e-12
        )


def _rerun() -> str:
    exe = shutil.which("rerun") or str(Path(os.sys.executable).with_name("rerun"))
    if not Path(exe).exists():
        pytest.skip("the rerun CLI is not installed")
    return exe


def rerun_rows(path: Path, tmp: Path, timeout_s: float = 300) -> dict[tuple[str, str], int] | None:
    """Rows per (entity, columns) that Rerun's MCAP importer makes of ``path``.

    None when it fails or hangs past ``timeout_s`` (rerun-sdk 0.41 does on some bit flips).
    """
    exe = _rerun()
    rrd = tmp / (path.stem + ".rrd")
    # the rerun entry point starts the real binary as a child: run both in their own
    # process group, and end the group on a hang (killing the wrapper alone leaves it)
    proc = subprocess.Popen(
        [exe, "mcap", "convert", str(path), "-o", str(rrd)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        return None
    if not rrd.exists():
        return None
    pr = subprocess.run(
        [exe, "rrd", "print", str(rrd)], capture_output=True, text=True, timeout=300
    )
    rows: dict[tuple[str, str], int] = {}
    for m in re.finditer(r"with (\d+) rows .*? - (\S+) - data columns: \[([^\]]*)\]", pr.stdout):
        key = (m.group(2), m.group(3))
        rows[key] = rows.get(key, 0) + int(m.group(1))
    return rows


def test_rerun_imports_the_frames_as_transforms(frames_recording, tmp_path) -> None:
    p, _chans, pt, _pq, est = frames_recording
    rows = rerun_rows(p, tmp_path)
    assert rows is not None
    for topic in (S.FRAME_TOPIC, est.topic):
        n = sum(
            v
            for (ent, cols), v in rows.items()
            if ent == topic and "Transform3D:quaternion" in cols
        )
        assert n == len(pt), topic


def _rerun_message_rows(rows: dict[tuple[str, str], int]) -> int:
    return sum(
        v for (ent, cols), v in rows.items() if ent in S.BY_TOPIC and cols.endswith(":message")
    )


@pytest.mark.slow
def test_rerun_on_damaged_files_recovers_no_more_than_the_toolkit(tmp_path) -> None:
    """Rerun's importer and the toolkit's reader on the same damaged files (fuzz categories).

    Measured with rerun-sdk 0.41: on cut, deleted-from and inserted-into files Rerun's
    importer writes no message rows; on some bit flips it hangs (stopped after 15 s) or
    keeps what its decoder yields. Per file the toolkit must recover at least what Rerun
    does, less one check group (~40 messages) per damaged byte: Rerun keeps a group whose
    values zstd decoded wrongly, the toolkit drops it as unverified."""
    from fuzz_damage import CATEGORIES, damage, make_intact

    intact = make_intact(tmp_path / "intact.mcap")
    rng = np.random.default_rng(5)
    lines = []
    for k in range(8):
        cat = CATEGORIES[k % 4]  # bitflip, truncate, delete, insert
        d = damage(intact, cat, rng)
        p = tmp_path / f"d{k}.mcap"
        p.write_bytes(d.blob)
        rows = rerun_rows(p, tmp_path, timeout_s=15)
        r = _rerun_message_rows(rows) if rows is not None else 0
        data = read_recording(p, validate=False)
        t = sum(len(cd) for cd in data.channels.values())
        note = "" if rows is not None else " (rerun failed or hung)"
        lines.append(f"{cat:9s} toolkit {t:6d} rerun {r:6d}{note}")
        assert t >= r - 64 * len(d.touched), lines[-1]
    print("\n".join(lines))
