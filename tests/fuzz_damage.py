"""Fuzz harness: damage a recording in five ways, read it, score what came back.

Categories: ``bitflip`` (1-8 flipped bits), ``truncate`` (cut anywhere), ``delete``
(1-64 bytes removed), ``insert`` (1-64 random bytes added), ``index`` (the summary
or a message index corrupted, including a chunk offset made wrong under a valid CRC).

The reference is independent of the toolkit's reader: the intact file's chunks
come from the mcap library (summary chunk indexes, ``breakup_chunk``), and what a
damaged chunk still holds is judged with python-zstandard's stream decoder. Scores:

- ``intact``: messages of chunks the damage did not touch (and that are still in the
  file) that the reader returned, over all such messages (target >= 99.5 %);
- ``damaged_intact``: messages of damaged chunks whose record bytes the damaged chunk
  still yields unchanged at their place (zstd decoding as far as it goes), that the
  reader returned, over all such messages (target >= 90 %);
- ``invented``: returned rows that are not rows of the original file (target 0).

Run ``python tests/fuzz_damage.py [N] [duration_s] [chunk_KiB]`` for the table of a run
of N files (default 2000 files of a 600 s recording in the writer's default chunks).
"""

from __future__ import annotations

import struct
import sys
import tempfile
import zlib
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import zstandard

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_telemetry_fixtures import synthetic_channels, synthetic_events, synthetic_pose  # noqa: E402

CATEGORIES = ("bitflip", "truncate", "delete", "insert", "index")


@dataclass
class Msg:
    topic: str
    t: int  # log time
    data: bytes  # payload
    record: bytes  # the whole message record
    offset: int  # in the uncompressed chunk


@dataclass
class Chunk:
    start: int  # byte range of the chunk record in the file
    end: int
    data_start: int  # its compressed data
    data_end: int
    usize: int
    msgs: list[Msg]


@dataclass
class Intact:
    blob: bytes
    chunks: list[Chunk]
    summary_start: int
    rows: dict[str, Counter] = field(default_factory=dict)  # topic -> (t, values bytes)
    topics: tuple[str, ...] = ()


def make_intact(
    path: Path, duration_s: float = 600.0, seed: int = 21, chunk_size: int | None = None
) -> Intact:
    """A synthetic recording written by the toolkit writer, described with the mcap library."""
    from toolkit.config import filter_config, load_scenario
    from toolkit.telemetry.writer import CHUNK_SIZE, write_recording

    rng = np.random.default_rng(seed)
    sc = load_scenario("paper")
    chans = synthetic_channels(duration_s, rng)
    pt, pq = synthetic_pose(duration_s, rng)
    write_recording(
        path,
        chans,
        scenario_toml=sc.source_toml,
        filter_config=filter_config(sc),
        events=synthetic_events(duration_s),
        pose_t_ns=pt,
        pose_q_BL=pq,
        epoch_ns=1_773_964_800_000_000_000,
        chunk_size=chunk_size or CHUNK_SIZE,
    )
    return describe(path, chans)


def describe(path: Path, chans) -> Intact:
    from mcap.data_stream import ReadDataStream
    from mcap.reader import make_reader
    from mcap.records import Chunk as McapChunk
    from mcap.records import Message
    from mcap.stream_reader import breakup_chunk

    blob = path.read_bytes()
    chunks = []
    with open(path, "rb") as fh:
        summ = make_reader(fh).get_summary()
        topic_of = {cid: c.topic for cid, c in summ.channels.items()}
        for ci in summ.chunk_indexes:
            fh.seek(ci.chunk_start_offset + 9)
            ch = McapChunk.read(ReadDataStream(fh))
            raw = zstandard.ZstdDecompressor().decompress(
                ch.data, max_output_size=ch.uncompressed_size
            )
            msgs = []
            for m in breakup_chunk(ch):
                if isinstance(m, Message):
                    msgs.append(Msg(topic_of[m.channel_id], m.log_time, m.data, b"", -1))
            _place(raw, msgs)
            data_start = ci.chunk_start_offset + 9 + 8 * 3 + 4 + 4 + len(ch.compression) + 8
            chunks.append(
                Chunk(
                    ci.chunk_start_offset,
                    ci.chunk_start_offset + ci.chunk_length,
                    data_start,
                    ci.chunk_start_offset + ci.chunk_length,
                    ch.uncompressed_size,
                    msgs,
                )
            )
    summary_start = struct.unpack_from("<Q", blob, len(blob) - 8 - 20)[0]
    rows = {
        t: Counter(zip(cd.t_ns.tolist(), map(bytes, cd.values), strict=False))
        for t, cd in chans.items()
    }
    return Intact(blob, chunks, summary_start, rows, tuple(chans))


def _place(raw: bytes, msgs: list[Msg]) -> None:
    """Each message's record bytes and offset in the uncompressed chunk (in file order)."""
    pos = 0
    k = 0
    while pos + 9 <= len(raw) and k < len(msgs):
        op, ln = struct.unpack_from("<BQ", raw, pos)
        if op == 0x05:
            msgs[k].record = raw[pos : pos + 9 + ln]
            msgs[k].offset = pos
            k += 1
        pos += 9 + ln


# --- damage --------------------------------------------------------------------------------


@dataclass
class Damage:
    category: str
    blob: bytes
    #: byte ranges of the original file that changed (for insert/delete: the position)
    touched: list[tuple[int, int]]
    cut: int | None = None  # truncation point (original offsets)
    shift_at: int | None = None  # insert/delete position
    shift: int = 0  # bytes added (+) or removed (-) at shift_at


def damage(intact: Intact, category: str, rng: np.random.Generator) -> Damage:
    b = bytearray(intact.blob)
    n = len(b)
    data_end = intact.summary_start
    if category == "bitflip":
        touched = []
        for _ in range(int(rng.integers(1, 9))):
            i = int(rng.integers(8, n - 8))
            b[i] ^= 1 << int(rng.integers(0, 8))
            touched.append((i, i + 1))
        return Damage(category, bytes(b), touched)
    if category == "truncate":
        cut = int(rng.integers(16, n))
        return Damage(category, bytes(b[:cut]), [(cut, n)], cut=cut)
    if category == "delete":
        i = int(rng.integers(8, data_end))
        k = int(rng.integers(1, 65))
        del b[i : i + k]
        return Damage(category, bytes(b), [(i, i + k)], shift_at=i, shift=-k)
    if category == "insert":
        i = int(rng.integers(8, data_end))
        k = int(rng.integers(1, 65))
        b[i:i] = rng.integers(0, 256, k).astype(np.uint8).tobytes()
        return Damage(category, bytes(b), [(i, i)], shift_at=i, shift=k)
    # index: the summary section or a message index
    kind = int(rng.integers(0, 3))
    if kind == 0:  # random bytes in the summary section
        i = int(rng.integers(data_end, n - 8))
        k = int(rng.integers(1, 9))
        b[i : i + k] = rng.integers(0, 256, k).astype(np.uint8).tobytes()
        return Damage(category, bytes(b), [(i, i + k)])
    if kind == 1:  # a chunk index offset made wrong, the summary CRC recomputed (valid)
        _wrong_chunk_offset(b, intact, rng)
        return Damage(category, bytes(b), [(data_end, n)])
    # a message index record after a chunk: a byte of it changed
    ch = intact.chunks[int(rng.integers(0, len(intact.chunks)))]
    nxt = [c.start for c in intact.chunks if c.start > ch.start] + [data_end]
    lo, hi = ch.end, min(nxt)
    i = int(rng.integers(lo, max(lo + 1, hi - 1)))
    b[i] ^= 0xFF
    return Damage(category, bytes(b), [(i, i + 1)])


def _wrong_chunk_offset(b: bytearray, intact: Intact, rng: np.random.Generator) -> None:
    n = len(b)
    fpos = n - 8 - 29
    start = intact.summary_start
    pos = start
    cis = []
    while pos < fpos:
        op, ln = struct.unpack_from("<BQ", b, pos)
        if op == 0x08:
            cis.append(pos)
        pos += 9 + ln
    p = cis[int(rng.integers(0, len(cis)))]
    off = struct.unpack_from("<Q", b, p + 9 + 16)[0]
    struct.pack_into("<Q", b, p + 9 + 16, off + int(rng.integers(1, 1000)))
    crc = zlib.crc32(bytes(b[fpos : fpos + 9 + 16]), zlib.crc32(bytes(b[start:fpos])))
    struct.pack_into("<I", b, fpos + 9 + 16, crc)


# --- scoring -------------------------------------------------------------------------------


@dataclass
class Score:
    intact_total: int = 0
    intact_got: int = 0
    damaged_intact_total: int = 0
    damaged_intact_got: int = 0
    invented: int = 0
    files: int = 0
    unreadable: int = 0  # InputError (nothing readable)


def _chunk_state(ch: Chunk, d: Damage) -> str:
    """'intact', 'damaged' or 'gone' for one original chunk under damage ``d``."""
    if d.cut is not None:
        if ch.end <= d.cut:
            return "intact"
        return "damaged" if ch.start < d.cut else "gone"
    if d.shift_at is not None:
        a, z = d.touched[0]
        if d.shift < 0:
            return "damaged" if a < ch.end and z > ch.start else "intact"
        return "damaged" if ch.start < a < ch.end else "intact"
    for a, z in d.touched:
        if a < ch.end and z > ch.start:
            return "damaged"
    return "intact"


def _still_intact(ch: Chunk, d: Damage) -> list[Msg]:
    """Messages of a damaged chunk whose records the damaged chunk still yields unchanged."""
    if d.cut is not None:
        data = d.blob[ch.data_start : min(ch.data_end, len(d.blob))]
    elif d.shift_at is not None:
        data = d.blob[ch.data_start : ch.data_end + d.shift]
    else:
        data = d.blob[ch.data_start : ch.data_end]
    dec = zstandard.ZstdDecompressor().decompressobj()
    out = bytearray()
    for i in range(0, len(data), 1024):
        try:
            out += dec.decompress(data[i : i + 1024])
        except zstandard.ZstdError:
            break
    raw = bytes(out)
    return [m for m in ch.msgs if raw[m.offset : m.offset + len(m.record)] == m.record]


def score_one(intact: Intact, d: Damage, path: Path, sc: Score) -> None:
    from toolkit.errors import InputError
    from toolkit.telemetry.reader import read_recording

    path.write_bytes(d.blob)
    sc.files += 1
    try:
        data = read_recording(path, validate=False)
    except InputError:
        data = None
        sc.unreadable += 1
    got: dict[str, Counter] = {}
    if data is not None:
        for topic, cd in data.channels.items():
            got[topic] = Counter(zip(cd.t_ns.tolist(), map(bytes, cd.values), strict=False))
            sc.invented += sum((got[topic] - intact.rows[topic]).values())
    got_t = {topic: {t for t, _ in c} for topic, c in got.items()}
    epoch = data.epoch_ns if data is not None else 0
    for ch in intact.chunks:
        state = _chunk_state(ch, d)
        if state == "gone":
            continue
        msgs = [m for m in ch.msgs if m.topic in intact.rows]
        if state == "damaged":
            msgs = [m for m in _still_intact(ch, d) if m.topic in intact.rows]
        found = sum(1 for m in msgs if m.t - epoch in got_t.get(m.topic, ()))
        if state == "intact":
            sc.intact_total += len(msgs)
            sc.intact_got += found
        else:
            sc.damaged_intact_total += len(msgs)
            sc.damaged_intact_got += found


def run(n_files: int, seed: int = 0, intact: Intact | None = None) -> dict[str, Score]:
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if intact is None:
            intact = make_intact(tmp / "intact.mcap")
        rng = np.random.default_rng(seed)
        out = {c: Score() for c in CATEGORIES}
        for k in range(n_files):
            cat = CATEGORIES[k % len(CATEGORIES)]
            score_one(intact, damage(intact, cat, rng), tmp / "d.mcap", out[cat])
        return out


def table(scores: dict[str, Score]) -> str:
    lines = [
        f"{'category':10s} {'files':>6s} {'intact chunks':>20s} {'damaged chunks, intact msgs':>30s} {'invented':>9s}"
    ]
    tot = Score()
    for cat, s in scores.items():
        for f in tot.__dataclass_fields__:
            setattr(tot, f, getattr(tot, f) + getattr(s, f))
        lines.append(_row(cat, s))
    lines.append(_row("all", tot))
    return "\n".join(lines)


def _row(name: str, s: Score) -> str:
    a = 100.0 * s.intact_got / s.intact_total if s.intact_total else float("nan")
    b = (
        100.0 * s.damaged_intact_got / s.damaged_intact_total
        if s.damaged_intact_total
        else float("nan")
    )
    return (
        f"{name:10s} {s.files:6d} {a:9.3f} % of {s.intact_total:8d} "
        f"{b:9.3f} % of {s.damaged_intact_total:8d}      {s.invented:9d}"
    )


if __name__ == "__main__":
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 2000
    dur = float(sys.argv[2]) if len(sys.argv) > 2 else 600.0
    kib = int(sys.argv[3]) if len(sys.argv) > 3 else None
    with tempfile.TemporaryDirectory() as tmp:
        rec = make_intact(Path(tmp) / "intact.mcap", dur, chunk_size=kib * 1024 if kib else None)
        print(f"{n} files of a {dur:.0f} s recording, {len(rec.chunks)} chunks")
        print(table(run(n, intact=rec)))
