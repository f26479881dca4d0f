"""Write a recording: toolkit channels (arrays) -> one chunked, zstd-compressed, indexed MCAP.

The file follows the MCAP spec (https://mcap.dev/spec) record by record, but is
assembled with numpy instead of the ``mcap`` package's per-message Writer, whose
Python overhead (~5 us per message) would dominate a one-day recording
(~1.6 M messages). Layout::

    magic, Header(profile "toolkit")
    Schema x S, Channel x C                  (data section, outside chunks: a damaged
                                              chunk never takes the channel table with it)
    Metadata "toolkit.scenario", "toolkit.filter", "toolkit.user", Attachment scenario.toml
    [Chunk(zstd), MessageIndex x channels]   repeated, messages in time order
    DataEnd(data CRC)
    Summary: Schemas, Channels, Statistics, ChunkIndexes, AttachmentIndex, MetadataIndexes,
             SummaryOffsets
    Footer(summary CRC), magic

``log_time = publish_time = t_ns``, sequence numbers count per channel from 0.
Everything is a function of the inputs only (no wall clock, fixed zstd level,
create/log time 0 on the attachment), so the same inputs give the same bytes.
The tests check the result against the ``mcap`` reader, mcap-protobuf-support and
``rerun mcap info``.
"""

from __future__ import annotations

import os
import struct
import tomllib
import zlib
from collections.abc import Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import zstandard
from numba import njit
from numpy.typing import NDArray

from toolkit import __version__
from toolkit.atomic import atomic_path
from toolkit.config import FilterConfig
from toolkit.errors import InputError
from toolkit.telemetry import schema as S
from toolkit.telemetry.schema import ChannelData

MAGIC = b"\x89MCAP0\r\n"
LIBRARY = f"toolkit/{__version__}"
FILTER_METADATA_NAME = "toolkit.filter"
USER_METADATA_NAME = "toolkit.user"
POSE_FRAME_ID = "lvlh"
ZSTD_LEVEL = 3  # fixed: the level is part of the byte-for-byte determinism

# MCAP opcodes (spec "Records")
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE = 0x01, 0x02, 0x03, 0x04, 0x05
OP_CHUNK, OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_ATTACHMENT = 0x06, 0x07, 0x08, 0x09
OP_ATTACHMENT_INDEX, OP_STATISTICS, OP_METADATA, OP_METADATA_INDEX = 0x0A, 0x0B, 0x0C, 0x0D
OP_SUMMARY_OFFSET, OP_DATA_END = 0x0E, 0x0F

#: message record header after opcode and length: channel u16, sequence u32, log u64, publish u64
MESSAGE_HEADER = 1 + 8 + 2 + 4 + 8 + 8

#: foxglove.Log levels (Log.Level enum values)
LOG_LEVELS: dict[str, int] = {
    "unknown": 0,
    "debug": 1,
    "info": 2,
    "warning": 3,
    "error": 4,
    "fatal": 5,
}
_LEVEL_ALIASES = {"warn": "warning", "err": "error", "critical": "fatal"}


@dataclass(frozen=True, slots=True)
class Event:
    """A discrete event (eclipse entry/exit, outage, start/end) at ``t_ns`` (ns since epoch).

    ``level`` is one of ``debug, info, warning, error, fatal`` (foxglove.Log levels).
    """

    t_ns: int
    level: str
    text: str


class EventLike(Protocol):
    t_ns: int
    level: str
    text: str


@dataclass(frozen=True, slots=True)
class WriteSummary:
    path: Path
    messages_per_topic: dict[str, int]
    bytes: int
    t_start_ns: int
    t_end_ns: int


# --- record encoding helpers (little endian, strings u32-length prefixed) -----------------


def _str(s: str) -> bytes:
    b = s.encode()
    return struct.pack("<I", len(b)) + b


def _map(d: Mapping[str, str]) -> bytes:
    body = b"".join(_str(k) + _str(v) for k, v in d.items())
    return struct.pack("<I", len(body)) + body


def _record(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


def _message_dtype(payload_size: int) -> np.dtype:
    """Packed record layout of one Message with a fixed-size payload."""
    return np.dtype(
        [
            ("op", "u1"),
            ("len", "<u8"),
            ("channel", "<u2"),
            ("sequence", "<u4"),
            ("log_time", "<u8"),
            ("publish_time", "<u8"),
            ("payload", "u1", (payload_size,)),
        ]
    )


def _message_records(
    channel_id: int, t_ns: NDArray[np.int64], payloads: NDArray[np.uint8]
) -> NDArray[np.uint8]:
    """(N, 31 + size) message records of one channel from (N, size) fixed-layout payloads."""
    n, size = payloads.shape
    rec = np.zeros(n, dtype=_message_dtype(size))
    rec["op"] = OP_MESSAGE
    rec["len"] = MESSAGE_HEADER - 9 + size
    rec["channel"] = channel_id
    rec["sequence"] = np.arange(n, dtype=np.uint32)
    rec["log_time"] = t_ns
    rec["publish_time"] = t_ns
    rec["payload"] = payloads
    return rec.view(np.uint8).reshape(n, MESSAGE_HEADER + size)


def _variable_records(
    channel_id: int, t_ns: NDArray[np.int64], payloads: Sequence[bytes]
) -> list[bytes]:
    hdr = struct.Struct("<BQHIQQ")
    return [
        hdr.pack(OP_MESSAGE, MESSAGE_HEADER - 9 + len(p), channel_id, i, int(t), int(t)) + p
        for i, (t, p) in enumerate(zip(t_ns.tolist(), payloads, strict=True))
    ]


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


# --- foxglove payloads -------------------------------------------------------------------


def _pose_payloads(t_ns: NDArray[np.int64], q_BL: NDArray[np.float64]) -> list[bytes]:
    """foxglove.PoseInFrame payloads: frame "lvlh", position 0, orientation q_BL (x, y, z, w)."""
    from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame

    out = []
    for t, (x, y, z, w) in zip(t_ns.tolist(), q_BL.tolist(), strict=True):
        m = PoseInFrame(frame_id=POSE_FRAME_ID)
        m.timestamp.seconds, m.timestamp.nanos = divmod(t, 1_000_000_000)
        m.pose.position.SetInParent()  # explicit zero position (proto3 omits zero doubles)
        o = m.pose.orientation
        o.x, o.y, o.z, o.w = x, y, z, w
        out.append(m.SerializeToString())
    return out


def _level(level: str) -> int:
    lv = str(level).strip().lower()
    lv = _LEVEL_ALIASES.get(lv, lv)
    return LOG_LEVELS.get(lv, 0)


def _event_payloads(events: Sequence[EventLike]) -> list[bytes]:
    from foxglove_schemas_protobuf.Log_pb2 import Log

    out = []
    for e in events:
        m = Log(level=_level(e.level), message=str(e.text), name="toolkit")
        m.timestamp.seconds, m.timestamp.nanos = divmod(int(e.t_ns), 1_000_000_000)
        out.append(m.SerializeToString())
    return out


def _foxglove_schema(cls: Any) -> bytes:
    """Serialized ``FileDescriptorSet`` of a message class: its file after its dependencies.

    The same set mcap-protobuf-support builds (a test compares the bytes), without
    making that package a dependency of the writer.
    """
    from google.protobuf import descriptor_pb2

    fds = descriptor_pb2.FileDescriptorSet()
    seen: set[str] = set()

    def add(fd: Any) -> None:
        if fd.name in seen:
            return
        seen.add(fd.name)
        for dep in fd.dependencies:
            add(dep)
        fd.CopyToProto(fds.file.add())

    add(cls.DESCRIPTOR.file)
    return fds.SerializeToString()


# --- metadata ------------------------------------------------------------------------------


def filter_metadata(fc: FilterConfig) -> dict[str, str]:
    """The ``toolkit.filter`` record: every FilterConfig field as a string (floats by repr)."""
    out: dict[str, str] = {}
    for f in fields(fc):
        v = getattr(fc, f.name)
        out[f.name] = (
            ",".join(repr(float(x)) for x in v) if isinstance(v, tuple) else repr(float(v))
        )
    return out


def _flatten_toml(text: str) -> dict[str, str]:
    """``table.key`` -> value text (TOML/JSON literal) for the scenario metadata record."""
    import json

    try:
        tables = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(
            f"scenario_toml: not valid TOML ({exc}); pass Scenario.source_toml"
        ) from None
    out: dict[str, str] = {}

    def walk(prefix: str, v: Any) -> None:
        if isinstance(v, dict):
            for k, x in v.items():
                walk(f"{prefix}.{k}" if prefix else k, x)
        elif isinstance(v, str):
            out[prefix] = v
        else:
            out[prefix] = json.dumps(v)

    walk("", tables)
    return out


def scenario_metadata(scenario_toml: str | None) -> dict[str, str]:
    md = {"toolkit_version": __version__, "schema_version": S.SCHEMA_VERSION}
    if scenario_toml is not None:
        md.update(_flatten_toml(scenario_toml))
        md["scenario_toml"] = scenario_toml
    return md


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
    chunk_size: int = 1 << 20,
) -> WriteSummary:
    """Write ``channels`` (topic -> ChannelData) to the MCAP recording ``path``, atomically.

    pose_t_ns (P,) int64 ns and pose_q_BL (P, 4) scalar-last q_BL (B rel. LVLH) add the
    ``foxglove.PoseInFrame`` channel; ``events`` (objects with ``t_ns, level, text``) the
    ``foxglove.Log`` channel. ``chunk_size`` is the uncompressed chunk size (bytes) after
    which a chunk is closed. The file appears under ``path`` only when complete.
    """
    path = Path(path)
    if path.parent.exists() and not path.parent.is_dir():
        raise InputError(f"{path}: {path.parent} is a file, not a directory; choose another path")
    if not path.parent.is_dir():
        raise InputError(f"{path}: output directory {path.parent} does not exist; create it first")
    if chunk_size < 1:
        raise InputError(f"{path}: chunk_size must be >= 1, got {chunk_size}")
    chans = _check_channels(path, channels)
    if (pose_t_ns is None) != (pose_q_BL is None):
        raise InputError(f"{path}: pass pose_t_ns and pose_q_BL together")
    if pose_t_ns is not None:
        pose_t_ns = np.asarray(pose_t_ns, dtype=np.int64).reshape(-1)
        pose_q_BL = np.asarray(pose_q_BL, dtype=np.float64)
        if pose_q_BL.shape != (len(pose_t_ns), 4):
            raise InputError(
                f"{path}: pose_q_BL must have shape ({len(pose_t_ns)}, 4), got {pose_q_BL.shape}"
            )
    user = {str(k): str(v) for k, v in (metadata or {}).items()}

    blob, summary = _build(
        chans, scenario_toml, filter_config, user, events, pose_t_ns, pose_q_BL, chunk_size
    )
    with atomic_path(path) as tmp:
        tmp.write_bytes(blob)
    _fsync_dir(path.parent)
    return WriteSummary(path=path, bytes=len(blob), **summary)


def _fsync_dir(d: Path) -> None:
    try:
        dfd = os.open(d, os.O_RDONLY)
    except OSError:  # pragma: no cover - some filesystems do not allow opening directories
        return
    try:
        os.fsync(dfd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(dfd)


def _build(
    chans: list[ChannelData],
    scenario_toml: str | None,
    filter_config: FilterConfig | None,
    user: dict[str, str],
    events: Sequence[EventLike],
    pose_t_ns: NDArray[np.int64] | None,
    pose_q_BL: NDArray[np.float64] | None,
    chunk_size: int,
) -> tuple[bytes, dict[str, Any]]:
    """The whole file in memory (a one-day recording is ~30 MB compressed)."""
    # schemas and channels: toolkit messages share one FileDescriptorSet, one schema per message
    schemas: list[tuple[int, str, bytes]] = []  # (id, name, data)
    chan_recs: list[tuple[int, int, str]] = []  # (channel id, schema id, topic)
    # per channel: concatenated record bytes, record lengths, times
    srcs: list[NDArray[np.uint8]] = []
    lens: list[NDArray[np.int64]] = []
    times: list[NDArray[np.int64]] = []
    topics: list[str] = []

    def add_channel(topic: str, schema_name: str, schema_data: bytes) -> int:
        sid = len(schemas) + 1
        schemas.append((sid, schema_name, schema_data))
        cid = len(chan_recs) + 1
        chan_recs.append((cid, sid, topic))
        topics.append(topic)
        return cid

    for cd in chans:
        cid = add_channel(cd.topic, cd.spec.full_name, S.schema_data(cd.spec))
        payloads = S.encode_rows(cd.spec, cd.values)
        rec = _message_records(cid, cd.t_ns, payloads)
        srcs.append(rec.reshape(-1))
        lens.append(np.full(len(cd), rec.shape[1], dtype=np.int64))
        times.append(cd.t_ns)

    variable: list[tuple[str, Any, NDArray[np.int64], list[bytes]]] = []
    if pose_t_ns is not None and pose_q_BL is not None:
        from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame

        variable.append(
            (S.POSE_TOPIC, PoseInFrame, pose_t_ns, _pose_payloads(pose_t_ns, pose_q_BL))
        )
    if events:
        from foxglove_schemas_protobuf.Log_pb2 import Log

        ev_t = np.array([int(e.t_ns) for e in events], dtype=np.int64)
        if ev_t.size and ev_t.min() < 0:
            raise InputError("events: negative t_ns; times are ns since the scenario epoch")
        variable.append((S.EVENTS_TOPIC, Log, ev_t, _event_payloads(events)))
    for topic, cls, t, payloads in variable:
        cid = add_channel(topic, cls.DESCRIPTOR.full_name, _foxglove_schema(cls))
        recs = _variable_records(cid, t, payloads)
        srcs.append(np.frombuffer(b"".join(recs), dtype=np.uint8))
        lens.append(np.fromiter((len(r) for r in recs), dtype=np.int64, count=len(recs)))
        times.append(t)

    # global time order, ties by channel order (lexsort is stable, keeps each channel's order)
    t_all = np.concatenate(times) if times else np.zeros(0, np.int64)
    ch_all = (
        np.concatenate([np.full(len(t), i, dtype=np.int64) for i, t in enumerate(times)])
        if times
        else np.zeros(0, np.int64)
    )
    len_all = np.concatenate(lens) if lens else np.zeros(0, np.int64)
    base = np.cumsum([0] + [s.size for s in srcs])
    src_start_ch = (
        np.concatenate(
            [
                base[i] + np.concatenate(([0], np.cumsum(ln)[:-1])) if ln.size else ln
                for i, ln in enumerate(lens)
            ]
        )
        if lens
        else np.zeros(0, np.int64)
    )
    order = np.lexsort((ch_all, t_all))
    t_o, ch_o, len_o, start_o = t_all[order], ch_all[order], len_all[order], src_start_ch[order]
    src = np.concatenate(srcs) if srcs else np.zeros(0, np.uint8)
    data = np.empty(int(len_o.sum()), dtype=np.uint8)
    _gather_records(src, start_o.astype(np.int64), len_o.astype(np.int64), data)
    del src, srcs

    # chunk boundaries: close a chunk after the message that takes it past chunk_size
    end_off = np.cumsum(len_o)
    bounds = [0]
    while bounds[-1] < len(t_o):
        a = bounds[-1]
        prior = int(end_off[a - 1]) if a else 0
        b = int(np.searchsorted(end_off, prior + chunk_size, side="right")) + 1
        bounds.append(min(max(b, a + 1), len(t_o)))
    spans = list(zip(bounds[:-1], bounds[1:], strict=True))

    def chunk_bytes(ab: tuple[int, int]) -> tuple[bytes, int, int]:
        a, b = ab
        lo = int(end_off[a - 1]) if a else 0
        raw = data[lo : int(end_off[b - 1])].tobytes()
        comp = zstandard.ZstdCompressor(level=ZSTD_LEVEL).compress(raw)
        return comp, zlib.crc32(raw), len(raw)

    # zstandard releases the GIL: compress chunks on both cores (output does not depend on it)
    with ThreadPoolExecutor(max_workers=min(2, os.cpu_count() or 1)) as pool:
        compressed = list(pool.map(chunk_bytes, spans))

    # --- assemble ---
    out = bytearray(MAGIC)
    out += _record(OP_HEADER, _str(S.PROFILE) + _str(LIBRARY))
    schema_recs = [
        _record(
            OP_SCHEMA,
            struct.pack("<H", sid) + _str(nm) + _str("protobuf") + struct.pack("<I", len(d)) + d,
        )
        for sid, nm, d in schemas
    ]
    channel_recs = [
        _record(OP_CHANNEL, struct.pack("<HH", cid, sid) + _str(tp) + _str("protobuf") + _map({}))
        for cid, sid, tp in chan_recs
    ]
    for r in schema_recs + channel_recs:
        out += r

    metadata_index: list[bytes] = []
    attachment_index: list[bytes] = []

    def add_metadata(name: str, md: Mapping[str, str]) -> None:
        off = len(out)
        rec = _record(OP_METADATA, _str(name) + _map(md))
        out.extend(rec)
        metadata_index.append(
            _record(OP_METADATA_INDEX, struct.pack("<QQ", off, len(rec)) + _str(name))
        )

    add_metadata(S.METADATA_NAME, scenario_metadata(scenario_toml))
    if filter_config is not None:
        add_metadata(FILTER_METADATA_NAME, filter_metadata(filter_config))
    if user:
        add_metadata(USER_METADATA_NAME, user)
    if scenario_toml is not None:
        att = scenario_toml.encode()
        body = (
            struct.pack("<QQ", 0, 0)
            + _str(S.ATTACHMENT_NAME)
            + _str("application/toml")
            + struct.pack("<Q", len(att))
            + att
        )
        off = len(out)
        rec = _record(OP_ATTACHMENT, body + struct.pack("<I", zlib.crc32(body)))
        out += rec
        attachment_index.append(
            _record(
                OP_ATTACHMENT_INDEX,
                struct.pack("<QQQQQ", off, len(rec), 0, 0, len(att))
                + _str(S.ATTACHMENT_NAME)
                + _str("application/toml"),
            )
        )

    chunk_index: list[bytes] = []
    mi_dtype = np.dtype([("t", "<u8"), ("off", "<u8")])
    for (a, b), (comp, crc, usize) in zip(spans, compressed, strict=True):
        t0, t1 = int(t_o[a:b].min()), int(t_o[a:b].max())
        chunk_off = len(out)
        body = (
            struct.pack("<QQQI", t0, t1, usize, crc) + _str("zstd") + struct.pack("<Q", len(comp))
        )
        out += struct.pack("<BQ", OP_CHUNK, len(body) + len(comp)) + body
        out += comp
        chunk_len = len(out) - chunk_off
        mi_start = len(out)
        lo = int(end_off[a - 1]) if a else 0
        rel = end_off[a:b] - len_o[a:b] - lo  # record offsets inside the uncompressed chunk
        offsets: list[tuple[int, int]] = []
        for c in np.unique(ch_o[a:b]).tolist():
            sel = ch_o[a:b] == c
            ent = np.empty(int(sel.sum()), dtype=mi_dtype)
            ent["t"] = t_o[a:b][sel]
            ent["off"] = rel[sel]
            offsets.append((c + 1, len(out)))
            out += _record(OP_MESSAGE_INDEX, struct.pack("<HI", c + 1, ent.nbytes) + ent.tobytes())
        mi_len = len(out) - mi_start
        off_map = b"".join(struct.pack("<HQ", cid, o) for cid, o in offsets)
        chunk_index.append(
            _record(
                OP_CHUNK_INDEX,
                struct.pack("<QQQQ", t0, t1, chunk_off, chunk_len)
                + struct.pack("<I", len(off_map))
                + off_map
                + struct.pack("<Q", mi_len)
                + _str("zstd")
                + struct.pack("<QQ", len(comp), usize),
            )
        )

    out += _record(OP_DATA_END, struct.pack("<I", zlib.crc32(out)))

    # --- summary ---
    counts = (
        np.bincount(ch_o, minlength=len(chan_recs))
        if len(ch_o)
        else np.zeros(len(chan_recs), np.int64)
    )
    t_start = int(t_o[0]) if len(t_o) else 0
    t_end = int(t_o.max()) if len(t_o) else 0
    cmc = b"".join(struct.pack("<HQ", i + 1, int(n)) for i, n in enumerate(counts.tolist()) if n)
    stats = _record(
        OP_STATISTICS,
        struct.pack(
            "<QHIIII",
            len(t_o),
            len(schemas),
            len(chan_recs),
            len(attachment_index),
            len(metadata_index),
            len(spans),
        )
        + struct.pack("<QQ", t_start, t_end)
        + struct.pack("<I", len(cmc))
        + cmc,
    )
    summary_start = len(out)
    groups = [
        (OP_SCHEMA, schema_recs),
        (OP_CHANNEL, channel_recs),
        (OP_STATISTICS, [stats]),
        (OP_CHUNK_INDEX, chunk_index),
        (OP_ATTACHMENT_INDEX, attachment_index),
        (OP_METADATA_INDEX, metadata_index),
    ]
    offsets_recs = []
    for op, recs in groups:
        if not recs:
            continue
        g0 = len(out)
        for r in recs:
            out += r
        offsets_recs.append(_record(OP_SUMMARY_OFFSET, struct.pack("<BQQ", op, g0, len(out) - g0)))
    summary_offset_start = len(out)
    for r in offsets_recs:
        out += r
    footer_head = struct.pack("<BQQQ", OP_FOOTER, 20, summary_start, summary_offset_start)
    summary_crc = zlib.crc32(footer_head, zlib.crc32(memoryview(out)[summary_start:]))
    out += footer_head + struct.pack("<I", summary_crc)
    out += MAGIC
    per_topic = {tp: int(n) for tp, n in zip(topics, counts.tolist(), strict=True)}
    return bytes(out), {"messages_per_topic": per_topic, "t_start_ns": t_start, "t_end_ns": t_end}
