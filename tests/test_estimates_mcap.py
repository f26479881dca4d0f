"""``replay --estimates-mcap``: each filter's estimated attitude as foxglove.FrameTransform, with the
truth frame, read back by independent readers (mcap's non-seeking Python reader with the
protobuf schema from the file, Rerun's MCAP importer, Foxglove's TypeScript @mcap/core), the
rotations checked against scipy's Euler ZYX of the replay's Parquet angles."""

from __future__ import annotations

import io
import re
import subprocess
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from scipy.spatial.transform import Rotation

from toolkit.cli import main
from toolkit.config import load_scenario
from toolkit.flight import simulate_recording
from toolkit.replay import ReplayOptions, replay_recording
from toolkit.telemetry import schema as S
from toolkit.telemetry.reader import read_recording

FILTERS = ("sskf", "ekf")


class _Unseekable(io.RawIOBase):
    """A read-only stream that cannot seek (as a pipe): the reader must go front to back."""

    def __init__(self, data: bytes) -> None:
        self._b = io.BytesIO(data)

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return False

    def readinto(self, buf) -> int:  # type: ignore[override]
        n = self._b.readinto(buf)
        return n


def _read_frames(path: Path) -> tuple[list[tuple[str, int, object]], dict[str, str]]:
    """(topic, log_time, decoded message) in file order, and schema name per topic, by
    mcap's NonSeekingReader and mcap-protobuf-support's decoder (built from the file's schema)."""
    from mcap.reader import NonSeekingReader
    from mcap_protobuf.decoder import DecoderFactory

    reader = NonSeekingReader(_Unseekable(path.read_bytes()), decoder_factories=[DecoderFactory()])
    out, schemas = [], {}
    for sc, ch, m, msg in reader.iter_decoded_messages():
        out.append((ch.topic, m.log_time, msg))
        schemas[ch.topic] = sc.name
    return out, schemas


@pytest.fixture(scope="module")
def replayed(tmp_path_factory: pytest.TempPathFactory):
    d = tmp_path_factory.mktemp("estimates")
    rec = d / "rec.mcap"
    simulate_recording(load_scenario("paper", scenario={"duration_s": 300.0, "seed": 5}), rec)
    out, pq = d / "est.mcap", d / "t.parquet"
    # 60 s blocks: several evaluation parts per filter, merged in time order across filters
    res = replay_recording(
        rec,
        ReplayOptions(
            filters=FILTERS,
            estimates_mcap_path=out,
            parquet_path=pq,
            keep_arrays=False,
            block_s=60.0,
        ),
    )
    assert res.exit_code == 0
    return rec, out, pl.read_parquet(pq)


def _sign_aligned(q: np.ndarray, ref: np.ndarray) -> np.ndarray:
    return q * np.sign(np.sum(q * ref, axis=1))[:, None]


def test_nonseeking_reader_decodes_every_frame_as_scipy_says(replayed) -> None:
    rec, out, df = replayed
    msgs, schemas = _read_frames(out)
    epoch = read_recording(rec).epoch_ns
    topics = {f"/estimate/{n}/frame" for n in FILTERS}
    # one channel per filter, and the truth frame (with the recording's truth pose)
    assert set(schemas) == topics | {S.FRAME_TOPIC, S.POSE_TOPIC}
    assert {schemas[t] for t in topics | {S.FRAME_TOPIC}} == {"foxglove.FrameTransform"}
    t_log = [t for _, t, _ in msgs]
    assert t_log == sorted(t_log)  # time order across filters and truth
    for n in FILTERS:
        rows = [(t, m) for tp, t, m in msgs if tp == f"/estimate/{n}/frame"]
        f = df.filter(pl.col("filter") == n).sort("t_ns")
        assert len(rows) == f.height > 250  # the estimate at every evaluation row
        assert [t for t, _ in rows] == (f["t_ns"].to_numpy() + epoch).tolist()
        assert {(m.parent_frame_id, m.child_frame_id) for _, m in rows} == {("lvlh", f"body_{n}")}
        # the message stamp is the log time
        assert [m.timestamp.seconds * 10**9 + m.timestamp.nanos for _, m in rows] == [
            t for t, _ in rows
        ]
        q = np.array([[m.rotation.x, m.rotation.y, m.rotation.z, m.rotation.w] for _, m in rows])
        # independent: scipy's intrinsic Z-Y-X of (yaw, pitch, roll) is the active rotation
        # taking L axes onto B axes, i.e. the toolkit's passive q_BL (toolkit/__init__.py)
        ref = Rotation.from_euler(
            "ZYX", f.select("est_yaw_rad", "est_pitch_rad", "est_roll_rad").to_numpy()
        ).as_quat()
        np.testing.assert_allclose(_sign_aligned(q, ref), ref, atol=1e-12)
        assert np.abs(np.linalg.norm(q, axis=1) - 1).max() < 1e-12


def test_truth_frame_is_the_recordings_truth(replayed) -> None:
    rec, out, _ = replayed
    msgs, _ = _read_frames(out)
    got = [(t, m) for tp, t, m in msgs if tp == S.FRAME_TOPIC]
    orig, _ = _read_frames(rec)
    want = [(t, m) for tp, t, m in orig if tp == S.FRAME_TOPIC]
    assert [t for t, _ in got] == [t for t, _ in want] and len(got) > 250
    assert {(m.parent_frame_id, m.child_frame_id) for _, m in got} == {("lvlh", "body")}

    def quats(rows):
        return np.array([[m.rotation.x, m.rotation.y, m.rotation.z, m.rotation.w] for _, m in rows])

    qg, qw = quats(got), quats(want)
    # the recording's frame comes from the simulator's C_BL, ours from the truth channel's
    # Euler angles: the same rotation to rounding
    np.testing.assert_allclose(_sign_aligned(qg, qw), qw, atol=1e-9)
    tr = read_recording(rec).channels[S.TRUTH.topic]
    ref = Rotation.from_euler("ZYX", tr.cols("yaw_rad", "pitch_rad", "roll_rad")).as_quat()
    np.testing.assert_allclose(_sign_aligned(qg, ref), ref, atol=1e-12)


def test_same_bytes_whatever_the_replay_block(replayed, tmp_path) -> None:
    """The estimates file depends on the data, not on how the replay split it into blocks."""
    rec, out, _ = replayed
    one = tmp_path / "one.mcap"
    replay_recording(
        rec, ReplayOptions(filters=FILTERS, estimates_mcap_path=one, keep_arrays=False)
    )
    assert one.read_bytes() == out.read_bytes()


def _rerun_transforms(rrd_print: str) -> dict[str, list[tuple[str, str, tuple[float, ...]]]]:
    """(child, parent, quaternion) rows per entity from ``rerun rrd print -vvv``."""
    out: dict[str, list] = {}
    entity = None
    row = re.compile(r"\[(\w+)\]\s*┆\s*\[(\w+)\]\s*┆\s*\[\[([-0-9.e, ]+)\]\]")
    for line in rrd_print.splitlines():
        m = re.match(r"Chunk\(\S+\) with \d+ rows .*? - (\S+) - ", line)
        if m:
            entity = m.group(1)
            continue
        r = row.search(line)
        if r and entity is not None:
            q = tuple(float(x) for x in r.group(3).split(","))
            out.setdefault(entity, []).append((r.group(1), r.group(2), q))
    return out


def test_rerun_imports_the_estimates_as_transforms(replayed, tmp_path) -> None:
    from toolkit.viz.view import rerun_executable

    _rec, out, df = replayed
    exe = rerun_executable()
    rrd = tmp_path / "est.rrd"
    r = subprocess.run(
        [exe, "mcap", "convert", str(out), "-o", str(rrd)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0 and rrd.is_file(), r.stderr
    pr = subprocess.run(
        [exe, "rrd", "print", "-vvv", str(rrd)],
        capture_output=True,
        text=True,
        timeout=300,
        env={"COLUMNS": "400", "PATH": "/usr/bin:/bin"},
    )
    assert pr.returncode == 0, pr.stderr
    rows = _rerun_transforms(pr.stdout)
    for n in FILTERS:
        got = rows.get(f"/estimate/{n}/frame")
        f = df.filter(pl.col("filter") == n).sort("t_ns")
        assert got is not None and len(got) == f.height, n
        assert {(c, p) for c, p, _ in got} == {(f"body_{n}", "lvlh")}
        q = np.array([g[2] for g in got])
        ref = Rotation.from_euler(
            "ZYX", f.select("est_yaw_rad", "est_pitch_rad", "est_roll_rad").to_numpy()
        ).as_quat()
        np.testing.assert_allclose(_sign_aligned(q, ref), ref, atol=2e-7)  # Rerun keeps float32
    assert {c for c, _, _ in rows[S.FRAME_TOPIC]} == {"body"}


def test_typescript_reader_reads_the_estimates(replayed) -> None:
    from test_interop import ts_read  # skips when node or @mcap/core is missing

    _rec, out, df = replayed
    ts = ts_read(out)
    assert ts["errors"] == []
    counts = {f"/estimate/{n}/frame": df.filter(pl.col("filter") == n).height for n in FILTERS}
    for mode in ("stream", "indexed"):
        for topic, n in counts.items():
            assert ts[mode][topic]["count"] == n and ts[mode][topic]["schema"] == (
                "foxglove.FrameTransform"
            )
    stated = {t: int(v) for t, v in ts["statistics"]["channelMessageCounts"].items()}
    assert stated.items() >= counts.items()


def test_bad_estimates_paths_are_refused(replayed, tmp_path, capsys) -> None:
    rec, _out, _ = replayed
    before = rec.read_bytes()
    for target, fragment in (("/dev/null", "--estimates-mcap /dev/null"), (str(rec), "input")):
        code = main(["replay", str(rec), "-q", "--no-rrd", "--estimates-mcap", target])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and fragment in err[0], err
    assert Path("/dev/null").is_char_device() and rec.read_bytes() == before
    # a fleet replay: one line, nothing run
    other = tmp_path / "b.mcap"
    other.write_bytes(before)
    est = tmp_path / "e.mcap"
    code = main(["replay", str(rec), str(other), "-q", "--no-rrd", "--estimates-mcap", str(est)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--estimates-mcap" in err[0] and not est.exists()


def test_merge_keeps_every_row_in_global_time_order() -> None:
    """The streams' parts (of unequal, random lengths) come out whole and in time order:
    no block has a row before the previous block's last time (what the writer needs)."""
    from toolkit.telemetry.estimates import _merged

    rng = np.random.default_rng(11)
    data = {k: np.sort(rng.integers(0, 10_000, size=int(rng.integers(0, 400)))) for k in "abc"}

    def parts(t: np.ndarray):
        cuts = np.sort(rng.integers(0, len(t) + 1, size=5))
        for a, b in zip(np.r_[0, cuts], np.r_[cuts, len(t)], strict=True):
            yield t[a:b], np.tile(t[a:b, None].astype(float), (1, 4))

    got: dict[str, list[np.ndarray]] = {k: [] for k in data}
    last = -1
    for block in _merged({k: parts(t) for k, t in data.items()}):
        ts = np.concatenate([t for t, _ in block.values()])
        if len(ts):
            assert ts.min() >= last
            last = int(ts.max())
        for k, (t, q) in block.items():
            assert np.array_equal(q[:, 0], t)
            got[k].append(t)
    for k, t in data.items():
        assert np.array_equal(np.concatenate(got[k]) if got[k] else np.zeros(0), t), k
