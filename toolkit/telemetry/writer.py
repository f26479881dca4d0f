"""Write a recording: toolkit channels (arrays) -> one chunked, zstd-compressed, indexed MCAP.

The file follows the MCAP spec (https://mcap.dev/spec) record by record (the
layout lives in :mod:`.records`), but is assembled with numpy instead of the
``mcap`` package's per-message Writer, whose Python overhead (~5 us per message)
would dominate a one-day recording (~1.6 M messages). Layout::

    magic, Header(profile "toolkit")
    Schema x S, Channel x C                  (data section, outside chunks: a damaged
                                              chunk never takes the channel table with it)
    Metadata "toolkit.scenario", "toolkit.time", "toolkit.filter", "toolkit.user",
    Attachment scenario.toml
    [Chunk(zstd), MessageIndex x channels]   repeated, messages in time order
    DataEnd(data CRC)
    Summary: Schemas, Channels, Statistics, ChunkIndexes, AttachmentIndex, MetadataIndexes,
             SummaryOffsets
    Footer(summary CRC), magic

``log_time = publish_time = epoch_ns + t_ns`` (ns since the Unix epoch, the MCAP
convention, so viewers show real dates; ``toolkit.time`` records the epoch and each
channel record repeats it), sequence numbers count per channel from 0.
Everything is a function of the inputs only (no wall clock, fixed zstd level,
create/log time 0 on the attachment), so the same inputs give the same bytes.
The file is written front to back as it is assembled (:class:`_McapFile`); the
tests check the result against the ``mcap`` reader, mcap-protobuf-support and
``rerun mcap info``.
"""

from __future__ import annotations

import os
import zlib
from collections.abc import Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import zstandard
from numpy.typing import NDArray

from toolkit import __version__
from toolkit._jit import njit
from toolkit.atomic import atomic_path, check_output
from toolkit.config import FilterConfig
from toolkit.errors import InputError
from toolkit.telemetry import foxglove as F
from toolkit.telemetry import metadata as M
from toolkit.telemetry import records as R
from toolkit.telemetry import schema as S
from toolkit.telemetry.foxglove import LOG_LEVELS, POSE_FRAME_ID, Event, EventLike  # noqa: F401
from toolkit.telemetry.schema import ChannelData

LIBRARY = f"toolkit/{__version__}"
#: uncompressed bytes after which a chunk closes: 128 KiB, chosen by measurement
#: (``benchmarks/bench_io.py chunks``: the smallest file of 16 KiB-1 MiB; reading 1.3x
#: slower at 64 KiB, 3.3x at 16 KiB, the same at 256 KiB). At the paper's rates a chunk
#: holds ~85 s: a break in its zstd stream loses the rest of it (~40 s on average),
#: a bit flip zstd decodes past loses one check group (~1.3 s)
CHUNK_SIZE = 128 * 1024
#: uncompressed bytes of message records after which a check record closes a group
CHECK_GROUP_SIZE = 2048
#: check groups per zstd block: the compressor flushes a block after every this many groups,
#: so a reader whose zstd stream breaks still gets every block before the break (each
#: flush costs ~0.6 % of file size at 8 KiB)
GROUPS_PER_BLOCK = 4
ZSTD_LEVEL = 3  # fixed: the level is part of the byte-for-byte determinism
COMPRESSION = "zstd"
#: kept for callers of the previous layout; the names live in :mod:`.metadata`
FILTER_METADATA_NAME = M.FILTER_NAME
USER_METADATA_NAME = M.USER_NAME
MAGIC = R.MAGIC


@dataclass(frozen=True, slots=True)
class FrameChannel:
    """An extra ``foxglove.FrameTransform`` channel: ``child_frame_id`` in "lvlh" over time.

    ``t_ns`` (N,) int64 ns since the epoch; ``q_BL`` (N, 4) scalar-last, B rel. LVLH.
    """

    topic: str
    child_frame_id: str
    t_ns: NDArray[np.int64]
    q_BL: NDArray[np.float64]


def estimate_frame(filter_name: str, t_ns: Any, q_BL: Any) -> FrameChannel:
    """The optional channel of a filter's estimated attitude for 3D viewers.

    Topic ``/estimate/<filter>/frame``, child frame ``body_<filter>`` in ``lvlh``, so
    Foxglove's 3D panel and Rerun show it beside the truth ``body`` frame.
    """
    return FrameChannel(
        topic=S.estimate_frame_topic(filter_name),
        child_frame_id=f"{F.BODY_FRAME_ID}_{filter_name}",
        t_ns=np.asarray(t_ns, dtype=np.int64).reshape(-1),
        q_BL=np.asarray(q_BL, dtype=np.float64),
    )


@dataclass(frozen=True, slots=True)
class WriteSummary:
    path: Path
    messages_per_topic: dict[str, int]
    bytes: int
    t_start_ns: int  # first and last message time, ns since the epoch
    t_end_ns: int
    epoch_ns: int = 0  # ns since the Unix epoch of t = 0


def filter_metadata(fc: FilterConfig) -> dict[str, str]:
    """The ``toolkit.filter`` record of ``fc``: one key per value (see :mod:`.metadata`)."""
    return M.encode_filter(fc)


def scenario_metadata(scenario_toml: str | None) -> dict[str, str]:
    """The ``toolkit.scenario`` record (see :mod:`.metadata`)."""
    return M.encode_scenario(scenario_toml)


# --- input checks ----------------------------------------------------------------------------


def _check_channels(path: Path, channels: Mapping[str, ChannelData]) -> list[ChannelData]:
    """The channels in contract order (``schema.CHANNELS``), checked."""
    for topic, cd in channels.items():
        if topic not in S.BY_TOPIC:
            known = ", ".join(S.BY_TOPIC)
            raise InputError(f"{path}: unknown channel '{topic}'; toolkit channels are {known}")
        if not isinstance(cd, ChannelData) or cd.spec.topic != topic:
            raise InputError(
                f"{path}: channel '{topic}' must be ChannelData with spec {S.BY_TOPIC[topic].message}"
            )
        if len(cd) and int(cd.t_ns.min()) < 0:
            raise InputError(
                f"{path}: channel '{topic}' has negative t_ns; times are ns since the scenario epoch"
            )
    order = {c.topic: i for i, c in enumerate(S.CHANNELS)}
    return sorted(channels.values(), key=lambda c: order[c.topic])


def _check_pose(
    path: Path, pose_t_ns: Any, pose_q_BL: Any
) -> tuple[NDArray[np.int64] | None, NDArray[np.float64] | None]:
    if (pose_t_ns is None) != (pose_q_BL is None):
        raise InputError(f"{path}: pass pose_t_ns and pose_q_BL together")
    if pose_t_ns is None:
        return None, None
    t = np.asarray(pose_t_ns, dtype=np.int64).reshape(-1)
    q = np.asarray(pose_q_BL, dtype=np.float64)
    if q.shape != (len(t), 4):
        raise InputError(f"{path}: pose_q_BL must have shape ({len(t)}, 4), got {q.shape}")
    return t, q


def _check_frames(
    path: Path, frames: Sequence[FrameChannel], chans: list[ChannelData]
) -> list[FrameChannel]:
    reserved = {c.topic for c in chans} | {S.POSE_TOPIC, S.FRAME_TOPIC, S.EVENTS_TOPIC}
    seen: set[str] = set()
    out = []
    for fr in frames:
        if not isinstance(fr, FrameChannel):
            raise InputError(f"{path}: frames must be FrameChannel (see writer.estimate_frame)")
        if fr.topic in reserved or fr.topic in seen or not fr.topic.startswith("/"):
            raise InputError(f"{path}: frame channel topic {fr.topic!r} is taken or invalid")
        seen.add(fr.topic)
        t = np.asarray(fr.t_ns, dtype=np.int64).reshape(-1)
        q = np.asarray(fr.q_BL, dtype=np.float64)
        if q.shape != (len(t), 4):
            raise InputError(
                f"{path}: {fr.topic}: q_BL must have shape ({len(t)}, 4), got {q.shape}"
            )
        if len(t) and (int(t.min()) < 0 or np.any(np.diff(t) < 0)):
            raise InputError(f"{path}: {fr.topic}: t_ns must be >= 0 and ascending")
        if not np.all(np.isfinite(q)):
            raise InputError(f"{path}: {fr.topic}: q_BL has NaN or inf")
        out.append(FrameChannel(fr.topic, fr.child_frame_id, t, q))
    return out


def _check_epoch(
    path: Path,
    epoch_ns: Any,
    chans: list[ChannelData],
    events: Sequence[EventLike],
    pose_t_ns: NDArray[np.int64] | None,
) -> int:
    """``epoch_ns`` as an int; every time t >= 0 and epoch + t below 2**63 ns."""
    if isinstance(epoch_ns, bool) or not isinstance(epoch_ns, (int, np.integer)):
        raise InputError(f"{path}: epoch_ns must be an integer (ns since 1970), got {epoch_ns!r}")
    epoch_ns = int(epoch_ns)
    if epoch_ns < 0:
        raise InputError(f"{path}: epoch_ns must be >= 0 (ns since 1970), got {epoch_ns}")
    t_max = [int(cd.t_ns.max()) for cd in chans if len(cd)]
    if pose_t_ns is not None and len(pose_t_ns):
        if int(pose_t_ns.min()) < 0:
            raise InputError(f"{path}: pose_t_ns is negative; times are ns since the epoch")
        t_max.append(int(pose_t_ns.max()))
    ev = [int(e.t_ns) for e in events]
    if ev and min(ev) < 0:
        raise InputError("events: negative t_ns; times are ns since the scenario epoch")
    t_max.extend(ev)
    if t_max and epoch_ns + max(t_max) > M.MAX_LOG_TIME_NS:
        raise InputError(
            f"{path}: epoch_ns + t reaches {epoch_ns + max(t_max)} ns, beyond 2**63 - 1; "
            "use an epoch before 2262"
        )
    return epoch_ns


# --- writer --------------------------------------------------------------------------------


def write_recording(
    path: Path,
    channels: Mapping[str, ChannelData],
    *,
    scenario_toml: str | None = None,
    filter_config: FilterConfig | None = None,
    metadata: Mapping[str, str] | None = None,
    events: Sequence[EventLike] = (),
    pose_t_ns: np.ndarray | None = None,
    pose_q_BL: np.ndarray | None = None,
    chunk_size: int = CHUNK_SIZE,
    epoch_ns: int = 0,
    frames: Sequence[FrameChannel] = (),
) -> WriteSummary:
    """Write ``channels`` (topic -> ChannelData) to the MCAP recording ``path``, atomically.

    pose_t_ns (P,) int64 ns and pose_q_BL (P, 4) scalar-last q_BL (B rel. LVLH) add the
    ``foxglove.PoseInFrame`` channel ``/truth/pose`` and the ``foxglove.FrameTransform``
    channel ``/truth/frame`` (parent ``lvlh``, child ``body``); ``frames`` adds more
    FrameTransform channels (:func:`estimate_frame`: a filter's estimated attitude); ``events`` (objects with ``t_ns, level, text``) the
    ``foxglove.Log`` channel. ``chunk_size`` is the uncompressed chunk size (bytes) after
    which a chunk is closed. A missing output directory is created; an existing output
    that is not a regular file is refused (:mod:`toolkit.atomic`). ``epoch_ns``: ns since the Unix epoch of t = 0 (every
    ``t_ns`` here is relative to it; the file's log times are ``epoch_ns + t_ns``).
    The file appears under ``path`` only when complete.
    """
    path = check_output(path)  # refuse devices, FIFOs, directories before any work
    if chunk_size < 1:
        raise InputError(f"{path}: chunk_size must be >= 1, got {chunk_size}")
    chans = _check_channels(path, channels)
    pose_t_ns, pose_q_BL = _check_pose(path, pose_t_ns, pose_q_BL)
    epoch_ns = _check_epoch(path, epoch_ns, chans, events, pose_t_ns)
    user = {str(k): str(v) for k, v in (metadata or {}).items()}

    frames = _check_frames(path, frames, chans)
    if frames and max((int(f.t_ns.max()) for f in frames if len(f.t_ns)), default=0) + epoch_ns > (
        M.MAX_LOG_TIME_NS
    ):
        raise InputError(f"{path}: a frame channel's epoch_ns + t passes 2**63 - 1 ns")
    table = _channel_table(chans, events, pose_t_ns, pose_q_BL, epoch_ns, frames)
    stream = _time_ordered(table)
    spans = _chunk_spans(stream.end_off, chunk_size)
    compressed = _compress_chunks(stream, spans)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        f = _McapFile(fh)
        f.head(table, M.channel_metadata(epoch_ns))
        _write_metadata(f, scenario_toml, epoch_ns, filter_config, user)
        for span, comp in zip(spans, compressed, strict=True):
            f.chunk(stream, span, comp)
        counts = f.finish(table, stream)
        size = f.pos
    per_topic = {c.topic: int(n) for c, n in zip(table, counts.tolist(), strict=True)}
    t_start = int(stream.t[0]) - epoch_ns if len(stream.t) else 0
    t_end = int(stream.t.max()) - epoch_ns if len(stream.t) else 0
    return WriteSummary(
        path=path,
        messages_per_topic=per_topic,
        bytes=size,
        t_start_ns=t_start,
        t_end_ns=t_end,
        epoch_ns=epoch_ns,
    )


# --- channel table and message records ---------------------------------------------------------


@dataclass(slots=True)
class _Channel:
    """One channel of the file: its ids, schema and message records (concatenated)."""

    cid: int
    sid: int
    topic: str
    schema_name: str
    schema_data: bytes
    records: NDArray[np.uint8]  # all message records of the channel, back to back
    lengths: NDArray[np.int64]  # record lengths
    t_ns: NDArray[np.int64]  # log times


def _channel_table(
    chans: list[ChannelData],
    events: Sequence[EventLike],
    pose_t_ns: NDArray[np.int64] | None,
    pose_q_BL: NDArray[np.float64] | None,
    epoch_ns: int,
    frames: Sequence[FrameChannel] = (),
) -> list[_Channel]:
    """Schemas, channels and message records: toolkit channels, then the truth pose and
    frame, the extra frames, then events.

    Each channel gets its own schema record (ids count from 1 in this order); log
    times (and the foxglove messages' stamps) are ``epoch_ns + t``.
    """
    out: list[_Channel] = []
    for cd in chans:
        i = len(out) + 1
        rec = R.message_records(i, cd.t_ns + epoch_ns, S.encode_rows(cd.spec, cd.values))
        lengths = np.full(len(cd), rec.shape[1], dtype=np.int64)
        out.append(
            _Channel(
                i,
                i,
                cd.topic,
                cd.spec.full_name,
                S.schema_data(cd.spec),
                rec.reshape(-1),
                lengths,
                cd.t_ns + epoch_ns,
            )
        )
    variable: list[tuple[str, Any, NDArray[np.int64], list[bytes]]] = []
    if pose_t_ns is not None and pose_q_BL is not None:
        from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
        from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame

        t_abs = pose_t_ns + epoch_ns
        variable.append((S.POSE_TOPIC, PoseInFrame, pose_t_ns, F.pose_payloads(t_abs, pose_q_BL)))
        variable.append(
            (
                S.FRAME_TOPIC,
                FrameTransform,
                pose_t_ns,
                F.frame_payloads(t_abs, pose_q_BL, F.BODY_FRAME_ID),
            )
        )
    for fr in frames:
        from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform

        payloads = F.frame_payloads(fr.t_ns + epoch_ns, fr.q_BL, fr.child_frame_id)
        variable.append((fr.topic, FrameTransform, fr.t_ns, payloads))
    if events:
        from foxglove_schemas_protobuf.Log_pb2 import Log

        ev_t = np.array([int(e.t_ns) for e in events], dtype=np.int64)
        variable.append((S.EVENTS_TOPIC, Log, ev_t, F.event_payloads(events, ev_t + epoch_ns)))
    for topic, cls, t, payloads in variable:
        i = len(out) + 1
        recs = [
            R.message_record(i, k, int(tk) + epoch_ns, p)
            for k, (tk, p) in enumerate(zip(t.tolist(), payloads, strict=True))
        ]
        out.append(
            _Channel(
                i,
                i,
                topic,
                cls.DESCRIPTOR.full_name,
                F.schema_data(cls),
                np.frombuffer(b"".join(recs), dtype=np.uint8),
                np.fromiter((len(r) for r in recs), dtype=np.int64, count=len(recs)),
                t + epoch_ns,
            )
        )
    return out


@dataclass(slots=True)
class _Stream:
    """Every message record in file order: global time order, ties by channel order."""

    data: NDArray[np.uint8]  # the records, back to back
    t: NDArray[np.int64]  # log time per record
    ch: NDArray[np.int64]  # channel index (0-based, table order) per record
    length: NDArray[np.int64]  # record length
    end_off: NDArray[np.int64] = field(init=False)  # end offset of each record in ``data``

    def __post_init__(self) -> None:
        self.end_off = np.cumsum(self.length)

    def start(self, a: int) -> int:
        """Byte offset in ``data`` of record ``a``."""
        return int(self.end_off[a - 1]) if a else 0


def _time_ordered(table: list[_Channel]) -> _Stream:
    """Merge the channels' records by time (lexsort is stable: each channel keeps its order)."""
    if not table:
        z = np.zeros(0, np.int64)
        return _Stream(np.zeros(0, np.uint8), z, z, z)
    t_all = np.concatenate([c.t_ns for c in table])
    ch_all = np.concatenate([np.full(len(c.t_ns), i, dtype=np.int64) for i, c in enumerate(table)])
    len_all = np.concatenate([c.lengths for c in table])
    base = np.cumsum([0] + [c.records.size for c in table])
    start_all = np.concatenate(
        [
            base[i] + np.concatenate(([0], np.cumsum(c.lengths)[:-1]))
            if c.lengths.size
            else c.lengths
            for i, c in enumerate(table)
        ]
    )
    order = np.lexsort((ch_all, t_all))
    src = np.concatenate([c.records for c in table])
    length = len_all[order]
    data = np.empty(int(length.sum()), dtype=np.uint8)
    _gather_records(src, start_all[order].astype(np.int64), length.astype(np.int64), data)
    return _Stream(data, t_all[order], ch_all[order], length)


@njit(cache=True)
def _gather_records(
    src: np.ndarray, src_start: np.ndarray, length: np.ndarray, out: np.ndarray
) -> None:  # pragma: no cover - compiled
    """Copy record k (``src[src_start[k]:src_start[k]+length[k]]``) to its place in ``out``.

    Scalar loop: records of all channels are concatenated channel by channel in
    ``src``; ``src_start`` lists them in output (time) order.
    """
    pos = 0
    for k in range(src_start.shape[0]):
        s = src_start[k]
        for j in range(length[k]):
            out[pos + j] = src[s + j]
        pos += length[k]


# --- chunks ----------------------------------------------------------------------------------


def _chunk_spans(end_off: NDArray[np.int64], chunk_size: int) -> list[tuple[int, int]]:
    """Record ranges [a, b) of the chunks: a chunk closes after the record that takes it past
    ``chunk_size`` uncompressed bytes (so every chunk holds at least one record)."""
    n = len(end_off)
    bounds = [0]
    while bounds[-1] < n:
        a = bounds[-1]
        prior = int(end_off[a - 1]) if a else 0
        b = int(np.searchsorted(end_off, prior + chunk_size, side="right")) + 1
        bounds.append(min(max(b, a + 1), n))
    return list(zip(bounds[:-1], bounds[1:], strict=True))


@dataclass(slots=True)
class _ChunkData:
    compressed: bytes
    crc: int  # CRC-32 of the uncompressed bytes
    size: int  # uncompressed bytes
    offsets: NDArray[np.int64]  # offset of each message record in the uncompressed bytes


def _chunk_records(stream: _Stream, a: int, b: int) -> tuple[list[bytes], NDArray[np.int64]]:
    """The uncompressed records of chunk [a, b), per check group (message records, then a
    check record over them; groups of about CHECK_GROUP_SIZE bytes), and each message
    record's offset in the chunk."""
    lo = stream.start(a)
    end_rel = stream.end_off[a:b] - lo
    groups = _chunk_spans(end_rel, CHECK_GROUP_SIZE)
    mv = memoryview(stream.data)
    parts: list[bytes] = []
    n_before = np.zeros(b - a, dtype=np.int64)  # check records before each message
    for k, (ga, gb) in enumerate(groups):
        seg = mv[lo + (int(end_rel[ga - 1]) if ga else 0) : lo + int(end_rel[gb - 1])]
        parts.append(bytes(seg) + R.check(gb - ga, zlib.crc32(seg)))
        n_before[ga:gb] = k
    offsets = end_rel - stream.length[a:b] + n_before * R.CHECK_LEN
    return parts, offsets


def _compress_chunks(stream: _Stream, spans: list[tuple[int, int]]) -> list[_ChunkData]:
    """Each chunk's records, compressed (zstd at the fixed level), with CRC and offsets."""

    def one(ab: tuple[int, int]) -> _ChunkData:
        groups, offsets = _chunk_records(stream, *ab)
        size = sum(len(g) for g in groups)
        co = zstandard.ZstdCompressor(level=ZSTD_LEVEL).compressobj(size=size)
        out: list[bytes] = []
        crc = 0
        for k, g in enumerate(groups):
            crc = zlib.crc32(g, crc)
            out.append(co.compress(g))
            if (k + 1) % GROUPS_PER_BLOCK == 0 and k + 1 < len(groups):
                out.append(co.flush(zstandard.COMPRESSOBJ_FLUSH_BLOCK))
        out.append(co.flush())
        return _ChunkData(b"".join(out), crc, size, offsets)

    # zstandard releases the GIL: compress chunks on both cores (output does not depend on it)
    with ThreadPoolExecutor(max_workers=min(2, os.cpu_count() or 1)) as pool:
        return list(pool.map(one, spans))


# --- the file --------------------------------------------------------------------------------


class _McapFile:
    """Writes the records front to back and keeps what the summary needs.

    ``pos`` is the file offset; the data CRC (DataEnd) runs over every byte
    before the DataEnd record, the summary CRC over the summary and the footer's
    first fields.
    """

    def __init__(self, fh: BinaryIO) -> None:
        self.fh = fh
        self.pos = 0
        self.crc = 0  # running CRC of what was written since the last reset
        self.schema_recs: list[bytes] = []
        self.channel_recs: list[bytes] = []
        self.metadata_index: list[bytes] = []
        self.attachment_index: list[bytes] = []
        self.chunk_index: list[bytes] = []

    def write(self, b: bytes) -> int:
        """Write ``b``; returns its offset."""
        off = self.pos
        self.fh.write(b)
        self.crc = zlib.crc32(b, self.crc)
        self.pos += len(b)
        return off

    def head(self, table: list[_Channel], channel_md: Mapping[str, str]) -> None:
        """Magic, header, and the schema and channel records (repeated in the summary)."""
        self.write(R.MAGIC)
        self.write(R.header(S.PROFILE, LIBRARY))
        self.schema_recs = [
            R.schema(c.sid, c.schema_name, "protobuf", c.schema_data) for c in table
        ]
        self.channel_recs = [
            R.channel(c.cid, c.sid, c.topic, "protobuf", channel_md) for c in table
        ]
        for r in self.schema_recs + self.channel_recs:
            self.write(r)

    def metadata(self, name: str, md: Mapping[str, str]) -> None:
        rec = R.metadata(name, md)
        off = self.write(rec)
        self.metadata_index.append(R.metadata_index(off, len(rec), name))

    def attachment(self, name: str, media_type: str, data: bytes) -> None:
        rec = R.attachment(name, media_type, data)
        off = self.write(rec)
        self.attachment_index.append(R.attachment_index(off, len(rec), name, media_type, len(data)))

    def chunk(self, stream: _Stream, span: tuple[int, int], comp: _ChunkData) -> None:
        """One chunk of records [a, b) and its MessageIndex records (one per channel in it)."""
        a, b = span
        data, crc, usize = comp.compressed, comp.crc, comp.size
        t = stream.t[a:b]
        t0, t1 = int(t.min()), int(t.max())
        chunk_off = self.write(R.chunk_head(t0, t1, usize, crc, COMPRESSION, len(data)))
        self.write(data)
        chunk_len = self.pos - chunk_off
        mi_start = self.pos
        rel = comp.offsets  # offsets of the message records in the uncompressed chunk
        ch = stream.ch[a:b]
        offsets: list[tuple[int, int]] = []
        for c in np.unique(ch).tolist():
            sel = ch == c
            ent = np.empty(int(sel.sum()), dtype=R.MESSAGE_INDEX_ENTRY)
            ent["t"] = t[sel]
            ent["off"] = rel[sel]
            offsets.append((c + 1, self.write(R.message_index(c + 1, ent))))
        self.chunk_index.append(
            R.chunk_index(
                t0,
                t1,
                chunk_off,
                chunk_len,
                offsets,
                self.pos - mi_start,
                COMPRESSION,
                len(data),
                usize,
            )
        )

    def finish(self, table: list[_Channel], stream: _Stream) -> NDArray[np.int64]:
        """DataEnd, the summary section, the footer and the closing magic; counts per channel."""
        self.write(R.data_end(self.crc))
        counts = (
            np.bincount(stream.ch, minlength=len(table))
            if len(stream.ch)
            else np.zeros(len(table), np.int64)
        )
        stats = R.statistics(
            message_count=len(stream.t),
            schema_count=len(self.schema_recs),
            channel_count=len(self.channel_recs),
            attachment_count=len(self.attachment_index),
            metadata_count=len(self.metadata_index),
            chunk_count=len(self.chunk_index),
            t_start=int(stream.t[0]) if len(stream.t) else 0,
            t_end=int(stream.t.max()) if len(stream.t) else 0,
            channel_message_counts=[(i + 1, int(n)) for i, n in enumerate(counts.tolist()) if n],
        )
        self.crc = 0  # the summary CRC starts here
        summary_start = self.pos
        groups = [
            (R.OP_SCHEMA, self.schema_recs),
            (R.OP_CHANNEL, self.channel_recs),
            (R.OP_STATISTICS, [stats]),
            (R.OP_CHUNK_INDEX, self.chunk_index),
            (R.OP_ATTACHMENT_INDEX, self.attachment_index),
            (R.OP_METADATA_INDEX, self.metadata_index),
        ]
        offsets_recs = []
        for op, recs in groups:
            if not recs:
                continue
            g0 = self.pos
            for r in recs:
                self.write(r)
            offsets_recs.append(R.summary_offset(op, g0, self.pos - g0))
        summary_offset_start = self.pos
        for r in offsets_recs:
            self.write(r)
        self.write(R.footer_head(summary_start, summary_offset_start))
        self.fh.write(self.crc.to_bytes(4, "little") + R.MAGIC)
        self.pos += 4 + len(R.MAGIC)
        return counts


def _write_metadata(
    f: _McapFile,
    scenario_toml: str | None,
    epoch_ns: int,
    filter_config: FilterConfig | None,
    user: dict[str, str],
) -> None:
    """The metadata records and the scenario attachment (data section, before the chunks)."""
    f.metadata(M.SCENARIO_NAME, M.encode_scenario(scenario_toml))
    f.metadata(M.TIME_NAME, M.encode_time(epoch_ns))
    if filter_config is not None:
        f.metadata(M.FILTER_NAME, M.encode_filter(filter_config))
    if user:
        f.metadata(M.USER_NAME, user)
    if scenario_toml is not None:
        f.attachment(S.ATTACHMENT_NAME, "application/toml", scenario_toml.encode())
