"""Read a recording robustly: MCAP -> numpy arrays per channel, with a damage report.

Fast path: the summary section (CRC-checked) gives schemas, channels, statistics
and chunk indexes; each chunk is decompressed with zstandard, its CRC checked,
its records walked by a compiled scalar loop (:func:`_walk_records`) and every
channel's fixed-layout payloads decoded as one numpy array.

Damaged files (truncated, corrupt chunk, bad CRC, no summary): the data section
is scanned record by record from the start; a corrupt chunk is skipped (by its
length when that is consistent, else by searching for the next chunk record)
so a damaged middle loses only that chunk, and every complete message before a
truncation is recovered. Nothing is invented: a chunk whose CRC fails is dropped
whole. Problems that leave nothing to read (missing, empty, not MCAP) raise
:class:`InputError`; everything else is reported in :class:`ReadReport`.
The input is opened read-only and never modified.
"""

from __future__ import annotations

import dataclasses
import struct
import zlib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import zstandard
from numba import njit
from numpy.typing import NDArray

from toolkit import NS_PER_S, atomic
from toolkit.config import FilterConfig, utc_of_ns
from toolkit.errors import ConfigError, InputError
from toolkit.telemetry import foxglove as F
from toolkit.telemetry import metadata as M
from toolkit.telemetry import records as R
from toolkit.telemetry import schema as S
from toolkit.telemetry import validate as V
from toolkit.telemetry.foxglove import Event
from toolkit.telemetry.records import (
    MAGIC,
    MESSAGE_HEADER,
    OP_ATTACHMENT,
    OP_ATTACHMENT_INDEX,
    OP_CHANNEL,
    OP_CHUNK,
    OP_CHUNK_INDEX,
    OP_DATA_END,
    OP_FOOTER,
    OP_MESSAGE,
    OP_MESSAGE_INDEX,
    OP_METADATA,
    OP_METADATA_INDEX,
    OP_SCHEMA,
    OP_STATISTICS,
    ChunkRecord,
    Cursor,
    RecordError,
    parse_chunk,
    record_at,
)
from toolkit.telemetry.schema import ChannelData

FILTER_METADATA_NAME = M.FILTER_NAME

POSE_SCHEMA = F.POSE_SCHEMA
LOG_SCHEMA = F.LOG_SCHEMA
_FOOTER_LEN = R.FOOTER_LEN


@dataclass
class ReadReport:
    """What was read, dropped, fixed and lost. Counts are messages.

    ``damaged``: data was lost, bytes (``damage`` says where) or rows the file holds
    but that cannot be used (NaN, impossible, conflicting, undecodable); exit code 3.
    """

    messages_per_topic: dict[str, int] = field(default_factory=dict)  # decoded and kept
    dropped_per_topic: dict[str, dict[str, int]] = field(default_factory=dict)  # reason -> count
    damaged: bool = False
    damage: list[str] = field(default_factory=list)
    lost_bytes: int = 0
    lost_time_span_ns: tuple[int, int] | None = None
    issues: list[str] = field(default_factory=list)
    gaps: dict[str, list[tuple[int, int]]] = field(default_factory=dict)
    unknown_topics: dict[str, int] = field(default_factory=dict)
    #: False when damage hid how many messages were lost (no intact summary statistics)
    counts_exact: bool = True


@dataclass
class RecordingData:
    """A recording as arrays. ``total_messages`` counts every message record recovered."""

    path: Path
    channels: dict[str, ChannelData]
    scenario_toml: str | None
    filter_config: FilterConfig | None
    metadata: dict[str, dict[str, str]]
    events: list[Event]
    report: ReadReport
    total_messages: int
    #: ns since the Unix epoch of the recording's t = 0 (0 for recordings before format 2);
    #: every ``t_ns`` above (channels, events, report spans) is relative to it
    epoch_ns: int = 0

    @property
    def epoch_utc(self) -> str:
        """The epoch as ISO 8601 UTC text (``1970-01-01T00:00:00Z`` for old recordings)."""
        return utc_of_ns(self.epoch_ns)


# --- byte-level parsing ------------------------------------------------------------------


_DCTX = zstandard.ZstdDecompressor()


def _decompress(b: bytes, ch: ChunkRecord) -> bytes:
    raw = memoryview(b)[ch.data_start : ch.data_end]
    if ch.usize > 1 << 34:
        raise RecordError(f"implausible uncompressed size {ch.usize}")
    if ch.compression == "zstd":
        try:
            out = _DCTX.decompress(raw, max_output_size=ch.usize)
        except zstandard.ZstdError as exc:
            raise RecordError(f"zstd: {exc}") from None
    elif ch.compression == "":
        out = bytes(raw)
    elif ch.compression == "lz4":
        try:
            import lz4.frame  # optional: the toolkit writes zstd

            out = lz4.frame.decompress(bytes(raw))
        except ImportError:
            raise RecordError("lz4 chunk and the lz4 package is not installed") from None
        except Exception as exc:  # lz4 raises RuntimeError and others on corrupt frames
            raise RecordError(f"lz4: {exc}") from None
    else:
        raise RecordError(f"unknown compression '{ch.compression[:20]}'")
    if len(out) != ch.usize:
        raise RecordError(f"decompressed {len(out)} bytes, header says {ch.usize}")
    if ch.crc and zlib.crc32(out) != ch.crc:
        raise RecordError("CRC mismatch")
    return out


@njit(cache=True)
def _walk_records(buf: np.ndarray):  # pragma: no cover - compiled; tests run .py_func
    """Walk the records of an uncompressed chunk (uint8 array).

    Returns per message (channel, log_time, payload offset, payload length), per
    other record (opcode, offset, body length), and the byte offset where the walk
    stopped on a malformed record (-1 when the whole buffer parsed).
    """
    n = buf.shape[0]
    cap = n // MESSAGE_HEADER + 1
    chan = np.empty(cap, np.int64)
    logt = np.empty(cap, np.int64)
    poff = np.empty(cap, np.int64)
    plen = np.empty(cap, np.int64)
    ocap = n // 9 + 1
    oop = np.empty(ocap, np.int64)
    ooff = np.empty(ocap, np.int64)
    olen = np.empty(ocap, np.int64)
    k = 0
    m = 0
    pos = 0
    bad = -1
    while pos < n:
        if pos + 9 > n:
            bad = pos
            break
        op = buf[pos]
        ln = np.int64(0)
        for j in range(8):
            ln |= np.int64(buf[pos + 1 + j]) << (8 * j)
        if ln < 0 or ln > n - pos - 9:
            bad = pos
            break
        if op == 5:
            if ln < 22:
                bad = pos
                break
            chan[k] = np.int64(buf[pos + 9]) | (np.int64(buf[pos + 10]) << 8)
            t = np.int64(0)
            for j in range(8):
                t |= np.int64(buf[pos + 15 + j]) << (8 * j)
            logt[k] = t
            poff[k] = pos + 31
            plen[k] = ln - 22
            k += 1
        else:
            oop[m] = op
            ooff[m] = pos
            olen[m] = ln
            m += 1
        pos += 9 + ln
    return chan[:k], logt[:k], poff[:k], plen[:k], oop[:m], ooff[:m], olen[:m], bad


@njit(cache=True)
def _gather_payloads(
    buf: np.ndarray, poff: np.ndarray, out: np.ndarray
) -> None:  # pragma: no cover - compiled
    """out[k, :] = buf[poff[k] : poff[k] + out.shape[1]] (fixed-size payloads of one channel)."""
    size = out.shape[1]
    for k in range(poff.shape[0]):
        s = poff[k]
        for j in range(size):
            out[k, j] = buf[s + j]


def decode_fixed(
    spec: S.ChannelSpec, raw: NDArray[np.uint8]
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Decode (N, layout size) fixed-layout payloads like ``schema.decode_rows``'s fast path."""
    lay = S.LAYOUTS[spec.topic]
    n = raw.shape[0]
    out = np.full((n, len(spec.fields)), np.nan)
    ok = np.all(raw[:, lay.tag_mask] == lay.template[lay.tag_mask], axis=1)
    rg = raw[ok]
    for j, (off, kind) in enumerate(zip(lay.offsets, lay.kinds, strict=True)):
        if kind == "bool":
            col = (rg[:, off] != 0).astype(np.float64)
        else:
            col = np.ascontiguousarray(rg[:, off : off + 8]).view("<f8")[:, 0]
        out[ok, j] = col
    return out, ok


# --- the reader ------------------------------------------------------------------------------


@dataclass
class _Topic:
    """Accumulates one topic's decoded rows across chunks (file order)."""

    spec: S.ChannelSpec | None
    kind: str  # "toolkit", "pose", "events", "unknown"
    t: list[NDArray[np.int64]] = field(default_factory=list)
    v: list[NDArray[np.float64]] = field(default_factory=list)
    undecodable: int = 0
    count: int = 0
    events: list[Event] = field(default_factory=list)


class _Reader:
    def __init__(self, path: Path, buf: bytes, topics: set[str] | None) -> None:
        self.path = path
        self.b = buf
        self.np = np.frombuffer(buf, dtype=np.uint8)
        self.wanted = topics
        self.report = ReadReport()
        self.schemas: dict[int, tuple[str, str]] = {}  # id -> (name, encoding)
        self.channels: dict[int, tuple[int, str, str]] = {}  # id -> (schema id, topic, encoding)
        self.by_topic: dict[str, _Topic] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachments: dict[str, str] = {}
        self.total = 0
        self.lost_spans: list[tuple[int, int]] = []
        self.stats_counts: dict[int, int] | None = None
        self.orphans: dict[int, int] = {}
        #: epochs as the records state them (toolkit.time; channel records): resolved in _finish
        self.channel_epochs: dict[str, int] = {}
        self.epoch_hint = 0  # for the times printed in damage lines before the epoch is resolved

    def ts(self, t_abs: int | None) -> str:
        """A log time as seconds since the recording's epoch (for messages)."""
        return _s(None if t_abs is None else t_abs - self.epoch_hint)

    # -- damage bookkeeping
    def damage(self, text: str, lost_bytes: int = 0, span: tuple[int, int] | None = None) -> None:
        self.report.damaged = True
        self.report.damage.append(text)
        self.report.lost_bytes += max(0, lost_bytes)
        if span is not None:
            self.lost_spans.append(span)

    # -- channel table
    def add_schema(self, body: tuple[int, int], buf: bytes | None = None) -> None:
        c = Cursor(self.b if buf is None else buf, *body)
        sid, name, enc = c.u16(), c.str(), c.str()
        c.take(c.u32())
        c.done()
        self.schemas.setdefault(sid, (name, enc))

    def add_channel(self, body: tuple[int, int], buf: bytes | None = None) -> None:
        c = Cursor(self.b if buf is None else buf, *body)
        cid, sid, topic, enc = c.u16(), c.u16(), c.str(), c.str()
        cmd = c.map()
        c.done()
        try:
            ep = M.decode_channel_epoch(cmd, topic)
        except InputError as exc:
            self.report.issues.append(f"{exc}; ignored")
            ep = None
        if ep is not None:
            self.channel_epochs.setdefault(topic, ep)
            if not self.epoch_hint:
                self.epoch_hint = ep
        rec = (sid, topic, enc)
        old = self.channels.get(cid)
        if old is None:
            self.channels[cid] = rec
        elif old != rec:
            self.damage(f"channel {cid} defined twice ({old[1]!r}, then {topic!r}); kept the first")

    def topic_of(self, cid: int) -> _Topic | None:
        ch = self.channels.get(cid)
        if ch is None:
            return None
        sid, topic, enc = ch
        acc = self.by_topic.get(topic)
        if acc is not None:
            return acc
        sname, senc = self.schemas.get(sid, ("", ""))
        spec = S.BY_TOPIC.get(topic)
        protobuf = enc == "protobuf" and senc == "protobuf"
        if spec is not None and protobuf and sname == spec.full_name:
            acc = _Topic(spec, "toolkit")
        elif topic == S.POSE_TOPIC and protobuf and sname == POSE_SCHEMA:
            acc = _Topic(None, "pose")
        elif topic == S.EVENTS_TOPIC and protobuf and sname == LOG_SCHEMA:
            acc = _Topic(None, "events")
        else:
            acc = _Topic(None, "unknown")
            if spec is not None:
                self.report.issues.append(
                    f"{topic}: schema '{sname}' ({enc or 'no'} encoding) is not the toolkit's "
                    f"{spec.full_name}; channel skipped"
                )
        self.by_topic[topic] = acc
        return acc

    def wants(self, topic: str) -> bool:
        return self.wanted is None or topic in self.wanted

    # -- messages
    def messages(self, data: NDArray[np.uint8], chan, logt, poff, plen) -> None:
        """Decode the message records of one block (a chunk or top-level messages)."""
        self.total += len(chan)
        if not len(chan):
            return
        order = np.argsort(chan, kind="stable")  # group by channel, file order inside
        ids, starts = np.unique(chan[order], return_index=True)
        ends = np.append(starts[1:], len(order))
        for cid, a, z in zip(ids.tolist(), starts.tolist(), ends.tolist(), strict=True):
            sel = order[a:z]
            acc = self.topic_of(cid)
            if acc is None:
                self.orphans[cid] = self.orphans.get(cid, 0) + len(sel)
                continue
            acc.count += len(sel)
            if acc.kind == "unknown" or not self.wants(self.channels[cid][1]):
                continue
            if acc.kind == "pose":
                continue
            if acc.kind == "events":
                self._events(acc, data, logt[sel], poff[sel], plen[sel])
                continue
            spec = acc.spec
            assert spec is not None
            size = S.LAYOUTS[spec.topic].size
            po, pl = poff[sel], plen[sel]
            vals = np.full((len(sel), len(spec.fields)), np.nan)
            ok = np.zeros(len(sel), dtype=bool)
            fixed = np.flatnonzero(pl == size)
            if fixed.size:
                raw = np.empty((fixed.size, size), dtype=np.uint8)
                _gather_payloads(data, po[fixed], raw)
                vf, okf = decode_fixed(spec, raw)
                vals[fixed], ok[fixed] = vf, okf
            slow = np.flatnonzero(~ok)
            if slow.size:  # foreign layouts: the protobuf runtime (schema.decode_rows)
                payloads = [data[po[j] : po[j] + pl[j]].tobytes() for j in slow]
                vs, oks = S.decode_rows(spec, payloads)
                vals[slow], ok[slow] = vs, oks
            acc.undecodable += int((~ok).sum())
            acc.t.append(logt[sel][ok])
            acc.v.append(vals[ok])

    def _events(self, acc: _Topic, data, logt, poff, plen) -> None:
        for t, o, n in zip(logt.tolist(), poff.tolist(), plen.tolist(), strict=True):
            try:
                acc.events.append(F.decode_event(data[o : o + n].tobytes(), t))
            except Exception:  # protobuf DecodeError and friends: count, do not invent
                acc.undecodable += 1

    def chunk(self, ch: ChunkRecord) -> None:
        """Decompress, check and decode one chunk; raises RecordError when it is unusable."""
        raw = _decompress(self.b, ch)
        arr = np.frombuffer(raw, dtype=np.uint8)
        chan, logt, poff, plen, oop, ooff, olen, bad = _walk_records(arr)
        for op, off, ln in zip(oop.tolist(), ooff.tolist(), olen.tolist(), strict=True):
            try:  # foreign writers put schema/channel records inside chunks
                if op == OP_SCHEMA:
                    self.add_schema((off + 9, off + 9 + ln), raw)
                elif op == OP_CHANNEL:
                    self.add_channel((off + 9, off + 9 + ln), raw)
            except RecordError as exc:
                self.damage(f"chunk at byte {ch.start}: unreadable 0x{op:02x} record ({exc})")
        self.messages(arr, chan, logt, poff, plen)
        if bad >= 0:
            self.damage(
                f"chunk at byte {ch.start}: malformed record at uncompressed offset {bad}; "
                f"kept the {len(chan)} messages before it",
                lost_bytes=len(raw) - int(bad),
                span=(ch.t0, ch.t1),
            )

    # -- metadata and attachments
    def metadata_rec(self, body: tuple[int, int]) -> None:
        c = Cursor(self.b, *body)
        name = c.str()
        md = c.map()
        c.done()
        self.metadata.setdefault(name, {}).update(md)
        if name == M.TIME_NAME:
            try:
                self.epoch_hint = M.decode_time(self.metadata) or self.epoch_hint
            except InputError:
                pass  # reported by _finish

    def attachment_rec(self, body: tuple[int, int]) -> None:
        s, e = body
        c = Cursor(self.b, s, e)
        c.u64(), c.u64()
        name, _media = c.str(), c.str()
        data = c.take(c.u64())
        crc = c.u32()
        c.done()
        if crc and zlib.crc32(memoryview(self.b)[s : c.p - 4]) != crc:
            raise RecordError(f"attachment '{name}' CRC mismatch")
        try:
            self.attachments[name] = data.decode()
        except UnicodeDecodeError:
            raise RecordError(f"attachment '{name}' is not UTF-8 text") from None


# --- summary ----------------------------------------------------------------------------------


@dataclass
class _Summary:
    schemas: list[tuple[int, int]] = field(default_factory=list)  # record bodies
    channels: list[tuple[int, int]] = field(default_factory=list)
    chunks: list[tuple[int, int, int, int, dict[int, int]]] = field(default_factory=list)
    metadata: list[tuple[int, int, str]] = field(default_factory=list)
    attachments: list[tuple[int, int, str]] = field(default_factory=list)
    counts: dict[int, int] | None = None
    message_count: int = 0
    data_end: int = 0


def _read_summary(b: bytes) -> tuple[_Summary | None, str | None]:
    """The summary section, or (None, why). ``why`` is None when the file simply has none."""
    n = len(b)
    if n < 8 + 9 + _FOOTER_LEN + 8 or b[-8:] != MAGIC:
        return None, "the file does not end with the MCAP magic (truncated?)"
    fpos = n - 8 - _FOOTER_LEN
    op, ln, sstart, soff, crc = struct.unpack_from("<BQQQI", b, fpos)
    if op != OP_FOOTER or ln != 20:
        return None, "the footer record is corrupt"
    if sstart == 0:
        return None, None
    if not 8 < sstart <= fpos:
        return None, "the footer points outside the file"
    if (
        crc
        and zlib.crc32(memoryview(b)[fpos : fpos + 9 + 16], zlib.crc32(memoryview(b)[sstart:fpos]))
        != crc
    ):
        return None, "the summary section fails its CRC"
    out = _Summary(data_end=sstart)
    pos = sstart
    try:
        while pos < fpos:
            op, s, e = record_at(b, pos, fpos)
            c = Cursor(b, s, e)
            if op == OP_SCHEMA:
                out.schemas.append((s, e))
            elif op == OP_CHANNEL:
                out.channels.append((s, e))
            elif op == OP_CHUNK_INDEX:
                t0, t1, off, length = c.u64(), c.u64(), c.u64(), c.u64()
                m = c.u32()
                stop = c.p + m
                mi: dict[int, int] = {}
                while c.p < stop:
                    cid = c.u16()
                    mi[cid] = c.u64()
                out.chunks.append((off, length, t0, t1, mi))
            elif op == OP_METADATA_INDEX:
                off, length = c.u64(), c.u64()
                out.metadata.append((off, length, c.str()))
            elif op == OP_ATTACHMENT_INDEX:
                off, length = c.u64(), c.u64()
                c.u64(), c.u64(), c.u64()
                out.attachments.append((off, length, c.str()))
            elif op == OP_STATISTICS:
                out.message_count = c.u64()
                c.u16(), c.u32(), c.u32(), c.u32(), c.u32(), c.u64(), c.u64()
                m = c.u32()
                stop = c.p + m
                counts: dict[int, int] = {}
                while c.p < stop:
                    cid = c.u16()
                    counts[cid] = c.u64()
                out.counts = counts
            pos = e
    except RecordError as exc:
        return None, f"the summary section does not parse ({exc})"
    return out, None


# --- public API -------------------------------------------------------------------------------


def _load(path: Path) -> bytes:
    src = atomic.readable(path)
    if not src.exists():
        raise InputError(f"{path}: recording not found; check the path")
    if not src.is_file():
        raise InputError(f"{path}: not a file; give an .mcap recording")
    try:
        # an output of this command still under its temporary name reads as written
        with open(atomic.readable(path), "rb") as fh:  # read-only: never modified
            b = fh.read()
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if not b:
        raise InputError(f"{path}: empty file; not an MCAP recording")
    if len(b) < 8 or b[:8] != MAGIC:
        raise InputError(f"{path}: not an MCAP file (bad magic); give an .mcap recording")
    return b


def read_recording(
    path: Path, *, topics: Iterable[str] | None = None, validate: bool = True
) -> RecordingData:
    """Read every toolkit channel of the recording at ``path`` into arrays.

    topics: only decode these (others are counted, not decoded; events only when
    ``schema.EVENTS_TOPIC`` is listed). validate: apply the content checks of
    :mod:`.validate` (NaN, impossible values, order, duplicates, gaps); without it
    the rows come back in file order and only undecodable rows are dropped.
    Raises InputError when nothing is readable; damage is reported, not raised.
    """
    path = Path(path)
    b = _load(path)
    r = _Reader(path, b, None if topics is None else set(topics))
    summary, why = _read_summary(b)
    try:
        _check_header(r)
    except RecordError as exc:
        r.damage(f"header record unreadable ({exc})")
    if summary is not None and (summary.chunks or summary.message_count == 0):
        _read_indexed(r, summary)
    else:
        if why is not None:
            r.damage(f"no usable summary: {why}; read the data section sequentially")
        _read_stream(r)
    return _finish(r, validate)


def _check_header(r: _Reader) -> None:
    op, s, e = record_at(r.b, 8, len(r.b))
    if op != 0x01:
        raise RecordError(f"expected the header record, found opcode 0x{op:02x}")
    c = Cursor(r.b, s, e)
    c.str(), c.str()  # profile, library: informational only


def _read_indexed(r: _Reader, sm: _Summary) -> None:
    for body in sm.schemas:
        r.add_schema(body)
    for body in sm.channels:
        r.add_channel(body)
    r.stats_counts = sm.counts
    for off, length, name in sm.metadata:
        try:
            op, s, e = record_at(r.b, off, sm.data_end)
            if op != OP_METADATA or e - off != length:
                raise RecordError("the index does not point at a metadata record")
            r.metadata_rec((s, e))
        except RecordError as exc:
            r.damage(f"metadata '{name}' at byte {off} unreadable ({exc})", lost_bytes=length)
    for off, length, name in sm.attachments:
        try:
            op, s, e = record_at(r.b, off, sm.data_end)
            if op != OP_ATTACHMENT or e - off != length:
                raise RecordError("the index does not point at an attachment record")
            r.attachment_rec((s, e))
        except RecordError as exc:
            r.damage(f"attachment '{name}' at byte {off} unreadable ({exc})", lost_bytes=length)
    wanted_ids = None
    if r.wanted is not None:
        wanted_ids = {cid for cid, (_, tp, _) in r.channels.items() if tp in r.wanted}
    for off, length, t0, t1, mi in sorted(sm.chunks):
        if wanted_ids is not None and mi and not (wanted_ids & set(mi)):
            _count_skipped(r, mi)
            continue
        try:
            ch = parse_chunk(r.b, off, sm.data_end)
            if ch.end - off != length:
                raise RecordError("chunk length differs from its index")
            r.chunk(ch)
        except RecordError as exc:
            r.damage(
                f"chunk at byte {off} ({length} bytes, t {r.ts(t0)}-{r.ts(t1)}) unusable ({exc}); its messages are lost",
                lost_bytes=length,
                span=(t0, t1),
            )


def _count_skipped(r: _Reader, mi: dict[int, int]) -> None:
    """Count (not decode) the messages of a chunk skipped by the topic filter."""
    for cid, off in mi.items():
        try:
            op, s, e = record_at(r.b, off, len(r.b))
            if op == OP_MESSAGE_INDEX:
                c = Cursor(r.b, s, e)
                c.u16()
                n = c.u32() // 16
                acc = r.topic_of(cid)
                if acc is not None:
                    acc.count += n
                r.total += n
        except RecordError:
            pass


_CHUNK_SIGS = (b"\x04\x00\x00\x00zstd", b"\x03\x00\x00\x00lz4")
_SIG_BACK = 9 + 8 + 8 + 8 + 4  # opcode + length + t0 + t1 + usize + crc before the string


def _next_chunk(b: bytes, frm: int) -> int:
    """Offset of the next chunk record at or after ``frm`` that parses, or -1.

    Searched by its compression string (``u32 length + "zstd"``), which sits at a
    fixed distance after the opcode.
    """
    best = -1
    for sig in _CHUNK_SIGS:
        p = frm + _SIG_BACK
        while True:
            p = b.find(sig, p)
            if p < 0 or (best >= 0 and p - _SIG_BACK > best):
                break
            cand = p - _SIG_BACK
            if b[cand] == OP_CHUNK:
                try:
                    parse_chunk(b, cand, len(b))
                except RecordError:
                    p += 1
                    continue
                best = cand if best < 0 else min(best, cand)
                break
            p += 1
    return best


def _plausible_record(b: bytes, pos: int) -> bool:
    """A known record header that fits in the file starts at ``pos``."""
    try:
        op, _, _ = record_at(b, pos, len(b))
    except RecordError:
        return False
    return 0x01 <= op <= 0x0F


def _read_stream(r: _Reader) -> None:
    """Sequential scan of the data section with resynchronisation on damage."""
    b, n = r.b, len(r.b)
    pos = 8
    last_t: int | None = None

    def resync(at: int, why: str) -> int:
        nxt = _next_chunk(b, at + 1)
        stop = nxt if nxt >= 0 else n
        span = (last_t, last_t) if last_t is not None else None
        if nxt < 0:
            r.damage(
                f"{why}; nothing readable after byte {at} ({n - at} bytes lost"
                + (f", everything after t={r.ts(last_t)} is lost" if last_t is not None else "")
                + ")",
                lost_bytes=n - at,
                span=span,
            )
        else:
            r.damage(
                f"{why}; skipped {stop - at} bytes to the next chunk at byte {nxt}",
                lost_bytes=stop - at,
            )
        return stop

    while pos < n:
        try:
            op, s, e = record_at(b, pos, n)
        except RecordError as exc:
            pos = resync(pos, f"truncated or corrupt record at byte {pos} ({exc})")
            continue
        if op == 0 or (op > 0x0F and op < 0x80):
            pos = resync(pos, f"unknown record opcode 0x{op:02x} at byte {pos}")
            continue
        try:
            if op == OP_CHUNK:
                ch = parse_chunk(b, pos, n)
                before = r.total
                try:
                    r.chunk(ch)
                    if r.total > before:
                        last_t = max(last_t or 0, ch.t1)
                except RecordError as exc:
                    lost = _lost_after(r, e)
                    r.damage(
                        f"chunk at byte {pos} ({e - pos} bytes, t {r.ts(ch.t0)}-{r.ts(ch.t1)}) unusable ({exc}); "
                        + (
                            f"{sum(lost.values())} messages lost"
                            if lost
                            else "its messages are lost"
                        ),
                        lost_bytes=e - pos,
                        span=(ch.t0, ch.t1),
                    )
                    for cid, k in lost.items():
                        acc = r.topic_of(cid)
                        if acc is not None and acc.kind != "unknown":
                            r.report.dropped_per_topic.setdefault(
                                r.channels[cid][1], {}
                            ).setdefault("damaged", 0)
                            r.report.dropped_per_topic[r.channels[cid][1]]["damaged"] += k
            elif op == OP_SCHEMA:
                r.add_schema((s, e))
            elif op == OP_CHANNEL:
                r.add_channel((s, e))
            elif op == OP_METADATA:
                r.metadata_rec((s, e))
            elif op == OP_ATTACHMENT:
                r.attachment_rec((s, e))
            elif op == OP_MESSAGE:
                _top_level_message(r, pos, e)
            elif op == OP_MESSAGE_INDEX:
                c = Cursor(b, s, e)
                c.u16()
                if c.u32() != e - s - 6:  # a wrong length here would swallow the next chunk
                    raise RecordError("message index length mismatch")
            elif op == OP_DATA_END:
                return
            elif op == OP_FOOTER:
                return
        except RecordError as exc:
            if op == OP_CHUNK:
                pos = resync(pos, f"chunk record at byte {pos} is corrupt ({exc})")
                continue
            r.damage(
                f"record 0x{op:02x} at byte {pos} unreadable ({exc}); skipped", lost_bytes=e - pos
            )
        pos = e
    r.damage(
        "the file ends before the end of the data section (truncated)"
        + (f"; messages after t={r.ts(last_t)} may be missing" if last_t is not None else "")
    )


def _lost_after(r: _Reader, pos: int) -> dict[int, int]:
    """Message counts per channel from the MessageIndex records that follow a chunk."""
    out: dict[int, int] = {}
    b, n = r.b, len(r.b)
    try:
        while pos < n:
            op, s, e = record_at(b, pos, n)
            if op != OP_MESSAGE_INDEX:
                break
            c = Cursor(b, s, e)
            cid = c.u16()
            out[cid] = out.get(cid, 0) + c.u32() // 16
            pos = e
    except RecordError:
        pass
    return out


def _top_level_message(r: _Reader, pos: int, end: int) -> None:
    if end - pos < MESSAGE_HEADER:
        raise RecordError("message record too short")
    cid = struct.unpack_from("<H", r.b, pos + 9)[0]
    t = struct.unpack_from("<Q", r.b, pos + 15)[0]
    r.messages(
        r.np,
        np.array([cid], np.int64),
        np.array([t], np.int64),
        np.array([pos + MESSAGE_HEADER], np.int64),
        np.array([end - pos - MESSAGE_HEADER], np.int64),
    )


def _s(t_ns: int | None) -> str:
    return "?" if t_ns is None else f"{t_ns / NS_PER_S:.3f} s"


#: drop reasons that lose data (the file is then damaged: exit code 3); sorting out-of-order
#: rows, exact duplicates and gaps lose nothing the file holds
_LOSSY = {
    "nan": "NaN/inf",
    "impossible": "impossible values",
    "conflict": "repeated time stamp with different values",
    "undecodable": "undecodable",
}


def _resolve_epoch(r: _Reader) -> int:
    """The recording's epoch: ``toolkit.time``, else the channel records' copy, else 0.

    0 is the epoch of recordings written before format 2 (their log times are the
    times since the scenario start). Disagreeing copies are reported as an issue.
    """
    rep = r.report
    try:
        md_epoch = M.decode_time(r.metadata)
    except InputError as exc:
        rep.issues.append(f"{exc}; the epoch is taken from the channel records")
        md_epoch = None
    ch = set(r.channel_epochs.values())
    if md_epoch is not None:
        if ch - {md_epoch}:
            rep.issues.append(
                f"channel records state the epoch {sorted(ch)} ns, metadata {M.TIME_NAME} "
                f"{md_epoch} ns; used the metadata's"
            )
        return md_epoch
    if len(ch) > 1:
        rep.issues.append(f"channel records state different epochs {sorted(ch)} ns; used the first")
    if ch:
        return next(iter(r.channel_epochs.values()))
    return 0


def _finish(r: _Reader, validate: bool) -> RecordingData:
    rep = r.report
    for cid, k in r.orphans.items():
        rep.unknown_topics[f"<channel id {cid}>"] = k
        r.damage(f"{k} messages on channel id {cid}, which has no channel record; skipped")
    md = r.metadata
    scenario_toml = r.attachments.get(S.ATTACHMENT_NAME) or md.get(S.METADATA_NAME, {}).get(
        "scenario_toml"
    )
    epoch = _resolve_epoch(r)
    for acc in r.by_topic.values():  # log times -> ns since the epoch
        acc.t = [t - epoch for t in acc.t]
        acc.events = [dataclasses.replace(e, t_ns=e.t_ns - epoch) for e in acc.events]
    r.lost_spans = [(a - epoch, b - epoch) for a, b in r.lost_spans]
    fc = None
    if FILTER_METADATA_NAME in md:
        try:
            fc = read_filter_config(md)
        except (InputError, ConfigError) as exc:
            rep.issues.append(f"{exc}; filter settings not restored")
    t_gyro_s = fc.t_gyro_s if fc is not None else None

    channels: dict[str, ChannelData] = {}
    events: list[Event] = []
    for topic, acc in r.by_topic.items():
        if acc.kind == "unknown":
            rep.unknown_topics[topic] = acc.count
            continue
        if acc.kind == "pose":
            rep.messages_per_topic[topic] = acc.count
            continue
        if acc.kind == "events":
            if r.wants(topic):
                events = sorted(acc.events, key=lambda e: e.t_ns)
                rep.messages_per_topic[topic] = len(events)
            continue
        if not r.wants(topic):
            continue
        spec = acc.spec
        assert spec is not None
        dropped = rep.dropped_per_topic.setdefault(topic, {})
        if acc.undecodable:
            dropped["undecodable"] = acc.undecodable
            rep.issues.append(
                f"{topic}: dropped {acc.undecodable} messages that do not decode as {spec.message}"
            )
        t = np.concatenate(acc.t) if acc.t else np.zeros(0, np.int64)
        v = np.concatenate(acc.v) if acc.v else np.zeros((0, len(spec.fields)))
        cd = ChannelData(spec, t, v)
        if validate:
            cd, gaps = V.clean_channel(cd, t_gyro_s=t_gyro_s, dropped=dropped, issues=rep.issues)
            if gaps:
                rep.gaps[topic] = gaps
        channels[topic] = cd
        rep.messages_per_topic[topic] = len(cd)

    if r.stats_counts is not None:  # the summary's counts make every loss exact
        for cid, expected in r.stats_counts.items():
            ch = r.channels.get(cid)
            if ch is None or not r.wants(ch[1]):
                continue
            acc = r.by_topic.get(ch[1])
            got = acc.count if acc is not None else 0
            if expected > got and acc is not None and acc.kind != "unknown":
                rep.dropped_per_topic.setdefault(ch[1], {})["damaged"] = expected - got
    rep.dropped_per_topic = {k: v for k, v in rep.dropped_per_topic.items() if v}
    if validate:
        sigma_n = fc.sigma_n if fc is not None else None
        rep.issues.extend(V.unit_warnings(channels, t_gyro_s=t_gyro_s, sigma_n=sigma_n))
    rep.counts_exact = (not rep.damaged) or r.stats_counts is not None
    for topic, d in rep.dropped_per_topic.items():  # rows the file holds but replay cannot use
        lost = {k: n for k, n in d.items() if k in _LOSSY}
        if lost:
            rep.damaged = True
            rep.damage.append(
                f"{topic}: {sum(lost.values())} rows lost ("
                + ", ".join(f"{n} {_LOSSY[k]}" for k, n in lost.items())
                + ")"
            )
    if r.lost_spans:
        rep.lost_time_span_ns = (min(s for s, _ in r.lost_spans), max(e for _, e in r.lost_spans))
    return RecordingData(
        path=r.path,
        channels=channels,
        scenario_toml=scenario_toml,
        filter_config=fc,
        metadata=md,
        events=events,
        report=rep,
        total_messages=r.total,
        epoch_ns=epoch,
    )


def read_filter_config(metadata: Mapping[str, Any]) -> FilterConfig | None:
    """FilterConfig from the ``toolkit.filter`` metadata record (see :func:`.metadata.decode_filter`).

    ``metadata`` is either all records (name -> dict) or that record itself. None
    when absent; InputError naming the key when a value does not parse.
    """
    return M.decode_filter(metadata)


def _main_damage(rep: ReadReport) -> str:
    """The damage line that says most: the lost summary alone only explains the slow path."""
    lines = [d for d in rep.damage if not d.startswith("no usable summary")] or rep.damage
    return lines[0]


def _why_nothing(data: RecordingData) -> str:
    """Why a recording has no usable toolkit channel (damage, another tool's layout, empty)."""
    rep = data.report
    if rep.damaged and rep.damage:
        return f"the file is damaged and nothing of it is readable ({_main_damage(rep)})"
    if rep.unknown_topics:
        shown = ", ".join(f"{k} ({n})" for k, n in list(rep.unknown_topics.items())[:4])
        more = f" and {len(rep.unknown_topics) - 4} more" if len(rep.unknown_topics) > 4 else ""
        return (
            f"it holds only channels the toolkit does not read: {shown}{more}; convert a ROS 2 "
            "bag with `toolkit import`, a CSV/Parquet table with `toolkit import --mapping`"
        )
    return "it holds no messages"


def require_channels(data: RecordingData, topics: Iterable[str]) -> None:
    """InputError unless every channel in ``topics`` is usable for replay.

    Names the first missing or empty channel (and why: rows dropped by validation,
    damage, another tool's layout) and lists what the file has; also refuses a gyro
    with fewer than two increments and channels whose time spans do not overlap.
    """
    topics = list(topics)
    rep = data.report
    for t in topics:
        cd = data.channels.get(t)
        if cd is not None and len(cd) > 0:
            continue
        have = ", ".join(f"{k} ({len(v)})" for k, v in data.channels.items() if len(v))
        if not have:
            raise InputError(f"{data.path}: channel {t} is missing; {_why_nothing(data)}")
        dropped = rep.dropped_per_topic.get(t, {})
        if cd is not None and dropped:
            why = ", ".join(f"{n} {reason}" for reason, n in dropped.items())
            state = f"has no usable row (all dropped: {why})"
        else:
            state = "is empty" if cd is not None else "is missing"
        damaged = (
            f"; the file is damaged ({_main_damage(rep)})" if rep.damaged and rep.damage else ""
        )
        raise InputError(f"{data.path}: channel {t} {state}; the file has {have}{damaged}")
    g = data.channels.get(S.GYRO.topic)
    if S.GYRO.topic in topics and g is not None and len(g) < 2:
        raise InputError(
            f"{data.path}: channel {S.GYRO.topic} has {len(g)} increment; replay needs at least two"
        )
    # every channel needs two samples in the span they share (else no propagation between
    # two corrections, or a navigation frame extrapolated from elsewhere)
    spans = {t: (int(data.channels[t].t_ns[0]), int(data.channels[t].t_ns[-1])) for t in topics}
    a0 = max(a for a, _ in spans.values())
    b0 = min(b for _, b in spans.values())
    for t in topics:
        tn = data.channels[t].t_ns
        inside = int(np.searchsorted(tn, b0, side="right") - np.searchsorted(tn, a0, side="left"))
        if inside < 2:
            shown = ", ".join(f"{k} {_s(a)} - {_s(b)}" for k, (a, b) in spans.items())
            common = f"share only {_s(a0)} - {_s(b0)}" if a0 <= b0 else "share no time span"
            raise InputError(
                f"{data.path}: channels {', '.join(spans)} {common} ({shown}), with {inside} "
                f"sample(s) of {t} in it; replay needs at least two of each over the same interval"
            )
