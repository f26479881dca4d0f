"""Find and decode every intact record of a recording, damaged or not.

The data section is always scanned record by record from the header (the summary,
when its CRC holds, is a second source for the channel table and the exact
message counts, never the only way to find data):

- **Intact chunk** (decompresses, CRC-32 holds): every message is kept.
- **Damaged chunk** (CRC fails, zstd stops, or the chunk's length is wrong): the
  chunk's bytes up to the next chunk are decompressed as far as zstd goes, and
  its records are walked. A chunk written by the toolkit carries a check record
  after every ~2 KiB of messages (CRC-32 of that group, :data:`records.OP_CHECK`);
  exactly the groups whose CRC holds are kept, so nothing is invented. A chunk
  without check records (older or foreign files) keeps every message record that
  parses, decodes under its schema and lies inside the chunk's time range in
  order; those are counted as *unverified* and make the counts inexact.
- **Resynchronisation**: a length is never trusted on its own. A chunk whose
  claimed end is not followed by a valid record is damaged (bytes deleted or
  inserted); the scan resumes at the next position where a valid record or
  chunk starts (searched, not computed from the broken length).
- **Summary**: used when its CRC holds (also when an insertion moved it: it is
  found after the DataEnd record). Its channel records stand in for ones the
  data section lost; its statistics make every loss count exact.

Nothing here raises but :class:`records.RecordError`, which never leaves the
reader; every loss is recorded on the :class:`Scan`.
"""

from __future__ import annotations

import re
import struct
import zlib
from collections.abc import Generator
from dataclasses import dataclass, field

import numpy as np
import zstandard
from numpy.typing import NDArray

from toolkit._jit import njit
from toolkit.errors import InputError
from toolkit.telemetry import foxglove as F
from toolkit.telemetry import metadata as M
from toolkit.telemetry import records as R
from toolkit.telemetry import schema as S
from toolkit.telemetry.foxglove import Event
from toolkit.telemetry.records import RecordError

#: the most a damaged chunk may claim to decompress to (a corrupt size field)
_MAX_CHUNK_BYTES = 1 << 30
#: the toolkit's check record as it appears in a chunk: opcode, then the u64 length 8
_CHECK_SIG = bytes([R.OP_CHECK]) + (8).to_bytes(8, "little")
#: compression strings that mark a chunk record (u32 length + text), at a fixed distance
_CHUNK_SIGS = (b"\x04\x00\x00\x00zstd", b"\x03\x00\x00\x00lz4", b"\x00\x00\x00\x00\x00")
_SIG_BACK = 9 + 8 + 8 + 8 + 4  # opcode + length + t0 + t1 + usize + crc before the string
#: opcodes that may start a data-section record
_DATA_OPS = frozenset(
    (R.OP_SCHEMA, R.OP_CHANNEL, R.OP_MESSAGE, R.OP_CHUNK, R.OP_MESSAGE_INDEX, R.OP_ATTACHMENT)
    + (R.OP_METADATA, R.OP_DATA_END, R.OP_FOOTER)
)


# --- compiled scans of an uncompressed chunk -------------------------------------------------


@njit(cache=True)
def _walk_records(buf: np.ndarray):  # pragma: no cover - compiled; tests run .py_func
    """Walk the records of an uncompressed chunk (uint8 array).

    Returns per message (channel, log_time, payload offset, payload length, record
    offset), per other record (opcode, offset, body length), and the byte offset where
    the walk stopped on a malformed record (-1 when the whole buffer parsed).
    """
    n = buf.shape[0]
    cap = n // R.MESSAGE_HEADER + 1
    chan = np.empty(cap, np.int64)
    logt = np.empty(cap, np.int64)
    poff = np.empty(cap, np.int64)
    plen = np.empty(cap, np.int64)
    roff = np.empty(cap, np.int64)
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
        if ln < 0 or ln > n - pos - 9 or op == 0:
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
            roff[k] = pos
            k += 1
        else:
            oop[m] = op
            ooff[m] = pos
            olen[m] = ln
            m += 1
        pos += 9 + ln
    return chan[:k], logt[:k], poff[:k], plen[:k], roff[:k], oop[:m], ooff[:m], olen[:m], bad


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


@dataclass(slots=True)
class Walked:
    """The message records of one block of uncompressed records (arrays per message)."""

    chan: NDArray[np.int64]
    logt: NDArray[np.int64]
    poff: NDArray[np.int64]
    plen: NDArray[np.int64]
    roff: NDArray[np.int64]

    def take(self, sel: NDArray) -> Walked:
        return Walked(
            self.chan[sel], self.logt[sel], self.poff[sel], self.plen[sel], self.roff[sel]
        )

    def __len__(self) -> int:
        return len(self.chan)


def _concat(parts: list[Walked]) -> Walked:
    z = np.zeros(0, np.int64)
    if not parts:
        return Walked(z, z, z, z, z)
    return Walked(*(np.concatenate([getattr(p, f) for p in parts]) for f in Walked.__slots__))


# --- decompression ---------------------------------------------------------------------------


_DCTX = zstandard.ZstdDecompressor()


def decompress(data: memoryview, compression: str, usize: int) -> bytes:
    """The whole uncompressed chunk; RecordError when it does not decompress to ``usize``."""
    if usize > _MAX_CHUNK_BYTES:
        raise RecordError(f"implausible uncompressed size {usize}")
    if compression == "zstd":
        try:
            out = _DCTX.decompress(data, max_output_size=usize)
        except zstandard.ZstdError as exc:
            raise RecordError(f"zstd: {exc}") from None
    elif compression == "":
        out = bytes(data)
    elif compression == "lz4":
        try:
            import lz4.frame  # optional: the toolkit writes zstd

            out = lz4.frame.decompress(bytes(data))
        except ImportError:
            raise RecordError("lz4 chunk and the lz4 package is not installed") from None
        except Exception as exc:  # lz4 raises RuntimeError and others on corrupt frames
            raise RecordError(f"lz4: {exc}") from None
    else:
        raise RecordError(f"unknown compression '{compression[:20]}'")
    if len(out) != usize:
        raise RecordError(f"decompressed {len(out)} bytes, header says {usize}")
    return out


def decompress_prefix(data: memoryview, compression: str, limit: int) -> bytes:
    """As many uncompressed bytes as a damaged stream yields before it breaks (<= limit)."""
    if compression == "":
        return bytes(data[:limit])
    if compression != "zstd":
        try:
            return decompress(data, compression, limit)
        except RecordError:
            return b""
    d = zstandard.ZstdDecompressor().decompressobj()
    out = bytearray()
    step = 4096  # small pieces: a failing piece costs only its own output
    for i in range(0, len(data), step):
        try:
            out += d.decompress(bytes(data[i : i + step]))
        except zstandard.ZstdError:
            break
        if len(out) >= limit or d.eof:
            break
    return bytes(out[:limit])


# --- accumulation ----------------------------------------------------------------------------


@dataclass
class Topic:
    """Accumulates one topic's decoded rows across chunks (file order); times absolute."""

    spec: S.ChannelSpec | None
    kind: str  # "toolkit", "pose", "frame", "events", "unknown"
    t: list[NDArray[np.int64]] = field(default_factory=list)
    v: list[NDArray[np.float64]] = field(default_factory=list)
    undecodable: int = 0
    count: int = 0  # message records recovered (decodable or not)
    events: list[Event] = field(default_factory=list)


@dataclass
class Scan:
    """Everything the scan recovered and lost. Times are absolute log times (ns)."""

    wanted: set[str] | None
    #: keep the log times of the viewer channels (pose, frame) for their rates and spans;
    #: a streamed replay counts them only (the times would grow with the record)
    viewer_times: bool = True
    damage: list[str] = field(default_factory=list)
    issues: list[str] = field(default_factory=list)
    lost_bytes: int = 0
    lost_spans: list[tuple[int, int]] = field(default_factory=list)
    #: True when data may be lost past the last lost span's end (a cut file, no summary)
    open_end: bool = False
    schemas: dict[int, tuple[str, str]] = field(default_factory=dict)
    channels: dict[int, tuple[int, str, str]] = field(default_factory=dict)
    channel_epochs: dict[str, int] = field(default_factory=dict)
    by_topic: dict[str, Topic] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, str] = field(default_factory=dict)
    total: int = 0
    orphans: dict[int, int] = field(default_factory=dict)
    #: summary statistics (exact expected counts per channel id), when the summary holds
    stats_counts: dict[int, int] | None = None
    stats_t_end: int | None = None
    #: per channel id, messages known lost in damaged chunks (from their message indexes)
    known_lost: dict[int, int] = field(default_factory=dict)
    #: messages lost whose channel is unknown (check groups of chunks without an index)
    unattributed_lost: int = 0
    #: a loss whose size nothing in the file tells (bytes skipped, chunk without index)
    unknown_loss: bool = False
    #: messages kept from damaged chunks without check records (cannot be verified)
    unverified: int = 0
    #: message blocks whose channel was not (yet) known: decoded again after the scan
    orphan_blocks: list[tuple[NDArray[np.uint8], Walked]] = field(default_factory=list)
    epoch_hint: int = 0
    #: message records outside chunks (a chunk index does not bound their times)
    top_level_messages: int = 0

    def lose(self, text: str, lost_bytes: int = 0, span: tuple[int, int] | None = None) -> None:
        self.damage.append(text)
        self.lost_bytes += max(0, lost_bytes)
        if span is not None:
            self.lost_spans.append(span)

    def ts(self, t_abs: int | None) -> str:
        """A log time as seconds since the recording's epoch (for messages)."""
        return "?" if t_abs is None else f"{(t_abs - self.epoch_hint) / 1e9:.3f} s"

    # -- channel table
    def add_schema(self, buf: bytes | memoryview, s: int, e: int) -> None:
        sid, name, enc, _data = R.parse_schema(buf, s, e)
        self.schemas.setdefault(sid, (name, enc))

    def add_channel(self, buf: bytes | memoryview, s: int, e: int) -> None:
        cid, sid, topic, enc, cmd = R.parse_channel(buf, s, e)
        try:
            ep = M.decode_channel_epoch(cmd, topic)
        except InputError as exc:
            self.issues.append(f"{exc}; ignored")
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
            self.issues.append(
                f"channel {cid} defined twice ({old[1]!r}, then {topic!r}); kept the first"
            )

    def add_metadata(self, buf: bytes | memoryview, s: int, e: int) -> None:
        name, md = R.parse_metadata(buf, s, e)
        self.metadata.setdefault(name, {}).update(md)
        if name == M.TIME_NAME:
            try:
                self.epoch_hint = M.decode_time(self.metadata) or self.epoch_hint
            except InputError:
                pass  # reported when the epoch is resolved

    def add_attachment(self, buf: bytes | memoryview, s: int, e: int) -> None:
        name, _media, data = R.parse_attachment(buf, s, e)
        try:
            self.attachments[name] = data.decode()
        except UnicodeDecodeError:
            raise RecordError(f"attachment '{name}' is not UTF-8 text") from None

    def kind_of(self, cid: int) -> tuple[str, S.ChannelSpec | None] | None:
        """How channel ``cid`` is read: (kind, toolkit spec), None when it has no channel
        record. Kinds: "toolkit", "pose", "frame", "events", "unknown" (counted only)."""
        ch = self.channels.get(cid)
        if ch is None:
            return None
        sid, topic, enc = ch
        sname, senc = self.schemas.get(sid, ("", ""))
        spec = S.BY_TOPIC.get(topic)
        protobuf = enc == "protobuf" and senc == "protobuf"
        if spec is not None and protobuf and sname == spec.full_name:
            return "toolkit", spec
        if topic == S.POSE_TOPIC and protobuf and sname == F.POSE_SCHEMA:
            return "pose", None
        if protobuf and sname == F.FRAME_SCHEMA:
            return "frame", None
        if topic == S.EVENTS_TOPIC and protobuf and sname == F.LOG_SCHEMA:
            return "events", None
        return "unknown", None

    def topic_of(self, cid: int) -> Topic | None:
        ch = self.channels.get(cid)
        if ch is None:
            return None
        sid, topic, enc = ch
        acc = self.by_topic.get(topic)
        if acc is not None:
            return acc
        kind, spec = self.kind_of(cid)  # type: ignore[misc]
        acc = Topic(spec, kind)
        named = S.BY_TOPIC.get(topic)
        if kind == "unknown" and named is not None:
            sname = self.schemas.get(sid, ("", ""))[0]
            self.issues.append(
                f"{topic}: schema '{sname}' ({enc or 'no'} encoding) is not the toolkit's "
                f"{named.full_name}; channel skipped"
            )
        self.by_topic[topic] = acc
        return acc

    def wants(self, topic: str) -> bool:
        return self.wanted is None or topic in self.wanted

    # -- messages
    def decodes(self, data: NDArray[np.uint8], w: Walked) -> NDArray[np.bool_]:
        """Which messages of ``w`` decode under their channel's schema (unknown: False)."""
        ok = np.zeros(len(w), dtype=bool)
        for cid in np.unique(w.chan).tolist():
            sel = np.flatnonzero(w.chan == cid)
            acc = self.topic_of(cid)
            if acc is None:
                continue
            if acc.kind == "toolkit":
                assert acc.spec is not None
                ok[sel] = self._decode_toolkit(acc.spec, data, w.poff[sel], w.plen[sel])[1]
            elif acc.kind in ("events", "pose", "frame"):
                for j in sel.tolist():
                    try:
                        _parse_foxglove(acc.kind, data[w.poff[j] : w.poff[j] + w.plen[j]].tobytes())
                        ok[j] = True
                    except Exception:  # protobuf DecodeError and friends
                        pass
            else:
                ok[sel] = True  # another tool's channel: counted, never decoded
        return ok

    def _decode_toolkit(
        self, spec: S.ChannelSpec, data: NDArray[np.uint8], po: NDArray, pl: NDArray
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        size = S.LAYOUTS[spec.topic].size
        vals = np.full((len(po), len(spec.fields)), np.nan)
        ok = np.zeros(len(po), dtype=bool)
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
        return vals, ok

    def messages(self, data: NDArray[np.uint8], w: Walked) -> None:
        """Decode and keep the message records ``w`` of one block (file order kept)."""
        self.total += len(w)
        if not len(w):
            return
        order = np.argsort(w.chan, kind="stable")  # group by channel, file order inside
        ids, starts = np.unique(w.chan[order], return_index=True)
        ends = np.append(starts[1:], len(order))
        for cid, a, z in zip(ids.tolist(), starts.tolist(), ends.tolist(), strict=True):
            sel = order[a:z]
            acc = self.topic_of(cid)
            if acc is None:
                self.orphans[cid] = self.orphans.get(cid, 0) + len(sel)
                self.orphan_blocks.append((data, w.take(sel)))
                continue
            acc.count += len(sel)
            if acc.kind in ("pose", "frame"):  # times only: for rates and spans
                if self.viewer_times:
                    acc.t.append(w.logt[sel])
                continue
            if acc.kind == "unknown" or not self.wants(self.channels[cid][1]):
                continue
            if acc.kind == "events":
                for t, o, n in zip(
                    w.logt[sel].tolist(), w.poff[sel].tolist(), w.plen[sel].tolist(), strict=True
                ):
                    try:
                        acc.events.append(F.decode_event(data[o : o + n].tobytes(), t))
                    except Exception:  # protobuf DecodeError and friends: count, do not invent
                        acc.undecodable += 1
                continue
            assert acc.spec is not None
            vals, ok = self._decode_toolkit(acc.spec, data, w.poff[sel], w.plen[sel])
            acc.undecodable += int((~ok).sum())
            acc.t.append(w.logt[sel][ok])
            acc.v.append(vals[ok])

    def retry_orphans(self) -> None:
        """Decode the messages whose channel record turned up later (e.g. in the summary)."""
        blocks, self.orphan_blocks = self.orphan_blocks, []
        self.orphans = {}
        for data, w in blocks:
            self.total -= len(w)  # messages() counts them again
            self.messages(data, w)

    def count_only(self, counts: dict[int, int]) -> None:
        """Count (not decode) the messages of a chunk skipped by the topic filter."""
        for cid, n in counts.items():
            acc = self.topic_of(cid)
            if acc is not None:
                acc.count += n
            self.total += n


def _parse_foxglove(kind: str, payload: bytes) -> None:
    if kind == "events":
        F.decode_event(payload, 0)
    elif kind == "frame":
        F.decode_frame(payload)
    else:
        from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame

        PoseInFrame().ParseFromString(payload)


# --- summary ---------------------------------------------------------------------------------


@dataclass
class Summary:
    start: int  # offset of the summary section (where it really is)
    stated_start: int  # where the footer says it is
    schemas: list[tuple[int, int]] = field(default_factory=list)  # record bodies
    channels: list[tuple[int, int]] = field(default_factory=list)
    chunks: list[R.ChunkIndexRecord] = field(default_factory=list)
    stats: R.StatisticsRecord | None = None


def read_summary(b: bytes, data_end: int | None = None) -> tuple[Summary | None, str | None]:
    """The summary section when its CRC holds, or (None, why); why is None for "no summary".

    ``data_end``: where the scan found the end of the data section; a summary whose
    CRC fails at the footer's offset is tried there too (bytes inserted before it).
    """
    n = len(b)
    if n < 8 + 9 + R.FOOTER_LEN + 8 or b[-8:] != R.MAGIC:
        return None, "the file does not end with the MCAP magic (truncated?)"
    fpos = n - 8 - R.FOOTER_LEN
    try:
        sstart, _soff, crc = R.parse_footer(b, fpos)
    except RecordError as exc:
        return None, str(exc)
    if sstart == 0:
        return None, None
    cands = [sstart] if 8 < sstart <= fpos else []
    moved = _moved_summary_start(b, sstart, _soff, fpos)
    if moved is not None and moved not in cands:
        cands.append(moved)
    if data_end is not None and data_end != sstart and 8 < data_end <= fpos:
        cands.append(data_end)
    if not cands:
        return None, "the footer points outside the file"
    foot = memoryview(b)[fpos : fpos + 9 + 16]
    for start in cands:
        if crc and zlib.crc32(foot, zlib.crc32(memoryview(b)[start:fpos])) != crc:
            continue
        try:
            return _parse_summary(b, start, sstart, fpos), None
        except RecordError as exc:
            return None, f"the summary section does not parse ({exc})"
    return None, "the summary section fails its CRC"


def _moved_summary_start(b: bytes, sstart: int, soff: int, fpos: int) -> int | None:
    """Where the summary starts when bytes were inserted or deleted before it.

    The summary offset records (26 bytes each) end at the footer; walking back over them
    gives their real start, and the footer's stated offsets differ from the real ones by
    the same amount for the summary's start.
    """
    if not soff or soff <= sstart:
        return None
    p = fpos
    while (
        p - 26 >= 8
        and b[p - 26] == R.OP_SUMMARY_OFFSET
        and b[p - 25 : p - 17] == (17).to_bytes(8, "little")
    ):
        p -= 26
    if p == fpos:
        return None
    start = sstart + (p - soff)
    return start if 8 < start < p else None


def _parse_summary(b: bytes, start: int, stated: int, fpos: int) -> Summary:
    out = Summary(start=start, stated_start=stated)
    pos = start
    while pos < fpos:
        op, s, e = R.record_at(b, pos, fpos)
        if op == R.OP_SCHEMA:
            out.schemas.append((s, e))
        elif op == R.OP_CHANNEL:
            out.channels.append((s, e))
        elif op == R.OP_CHUNK_INDEX:
            out.chunks.append(R.parse_chunk_index(b, s, e))
        elif op == R.OP_STATISTICS:
            out.stats = R.parse_statistics(b, s, e)
        pos = e
    return out


# --- the scan --------------------------------------------------------------------------------


def _record_ok(b: bytes, pos: int, end: int, channels: dict | None = None) -> int:
    """End offset of a valid data-section record at ``pos`` (strictly parsed), else -1."""
    try:
        op, s, e = R.record_at(b, pos, end)
        if op == R.OP_CHUNK:
            R.parse_chunk(b, pos, end)
        elif op == R.OP_SCHEMA:
            R.parse_schema(b, s, e)
        elif op == R.OP_CHANNEL:
            R.parse_channel(b, s, e)
        elif op == R.OP_METADATA:
            R.parse_metadata(b, s, e)
        elif op == R.OP_ATTACHMENT:
            R.parse_attachment(b, s, e)
        elif op == R.OP_MESSAGE_INDEX:
            cid, ent = R.parse_message_index(b, s, e)
            if channels is not None and channels and cid not in channels:
                return -1
        elif op == R.OP_DATA_END:
            if e - s != 4:
                return -1
        elif op == R.OP_MESSAGE:
            if e - s < 22:
                return -1
        elif op == R.OP_FOOTER:
            R.parse_footer(b, pos)
        else:
            return -1
        return e
    except RecordError:
        return -1


def _chunk_head_ok(b: bytes, pos: int) -> bool:
    """A chunk header (fields up to its data) parses at ``pos``, whatever its length says."""
    if pos + _SIG_BACK + 8 > len(b) or b[pos] != R.OP_CHUNK:
        return False
    c = R.Cursor(b, pos + R.RECORD_PREFIX + 28, len(b))
    try:
        return c.str() in ("zstd", "lz4", "")
    except RecordError:
        return False


def _follows(b: bytes, pos: int, end: int) -> bool:
    """What starts at ``pos`` is the end, a valid record, or a chunk cut by the file's end."""
    return pos == end or _record_ok(b, pos, end) > 0 or _chunk_head_ok(b, pos)


def next_chunk(b: bytes, frm: int, end: int) -> int:
    """Offset of the next chunk record at or after ``frm`` that parses, or -1."""
    best = -1
    for sig in _CHUNK_SIGS:
        p = frm + _SIG_BACK
        while True:
            p = b.find(sig, p, end)
            if p < 0 or (best >= 0 and p - _SIG_BACK > best):
                break
            cand = p - _SIG_BACK
            if b[cand] == R.OP_CHUNK and _record_ok(b, cand, end) > 0:
                best = cand if best < 0 else min(best, cand)
                break
            p += 1
    return best


_OPS_RE = re.compile(b"[" + re.escape(bytes(sorted(_DATA_OPS - {R.OP_CHUNK}))) + b"]")


def resync(b: bytes, frm: int, end: int, channels: dict) -> int:
    """The next offset after ``frm`` where a valid record starts (a chunk found by its
    signature, or any other record that parses strictly and is followed by a valid
    record or the end); ``end`` when there is none."""
    c = next_chunk(b, frm, end)
    stop = c if c >= 0 else end
    for m in _OPS_RE.finditer(b, frm, stop):
        p = m.start()
        e = _record_ok(b, p, end, channels)
        if e < 0:
            continue
        if e == stop or _follows(b, e, end):
            return p
    return stop


def _mi_chain(b: bytes, pos: int, end: int, channels: dict) -> tuple[int, dict[int, NDArray]]:
    """The MessageIndex records from ``pos`` on: (end offset, channel id -> entries)."""
    out: dict[int, NDArray] = {}
    while pos < end:
        try:
            op, s, e = R.record_at(b, pos, end)
        except RecordError:
            break
        if op != R.OP_MESSAGE_INDEX:
            break
        try:
            cid, ent = R.parse_message_index(b, s, e)
        except RecordError:
            break
        if channels and cid not in channels:
            break
        if not _follows(b, e, end):
            break  # its length leads nowhere valid: bytes were deleted or inserted in it
        out[cid] = ent
        pos = e
    return pos, out


def _mi_before(b: bytes, lo: int, stop: int, channels: dict) -> tuple[int, dict[int, NDArray]]:
    """The MessageIndex records that end exactly at ``stop`` (they follow a chunk whose
    length is wrong): (their start or ``stop``, channel id -> entries)."""
    p = lo
    while True:
        p = b.find(bytes([R.OP_MESSAGE_INDEX]), p, stop)
        if p < 0:
            return stop, {}
        e, mi = _mi_chain(b, p, stop, channels)
        if mi and e == stop:
            return p, mi
        p += 1


def scan(b: bytes, sc: Scan, summary: Summary | None) -> int:
    """Scan the data section; returns where it ended (the DataEnd record's end, or len(b))."""
    steps = scan_steps(b, sc, summary)
    while True:
        try:
            next(steps)
        except StopIteration as done:
            return int(done.value)


def scan_steps(b: bytes, sc: Scan, summary: Summary | None) -> Generator[int, None, int]:
    """:func:`scan` one top-level record at a time: yields the offset of each record before
    reading it (a streaming reader drains ``sc`` between steps and may look at the opcode
    there); returns where the data section ended. ``b`` may be an mmap."""
    n = len(b)
    end = summary.start if summary is not None else n
    pos = 8
    try:  # the header
        op, s, e = R.record_at(b, pos, end)
        if op != R.OP_HEADER:
            raise RecordError(f"expected the header record, found opcode 0x{op:02x}")
        R.parse_header(b, s, e)
        pos = e
    except RecordError as exc:
        sc.lose(f"header record unreadable ({exc})")
        pos = resync(b, pos, end, sc.channels)
    last_t: int | None = None
    while pos < end:
        yield pos
        e = _record_ok(b, pos, end)
        op = b[pos]
        if e > 0 and op != R.OP_CHUNK and not _follows(b, e, end):
            e = -1  # a length that leads nowhere valid is not trusted (see resync)
        if e < 0 or op not in _DATA_OPS:
            if op == R.OP_CHUNK:  # a chunk whose header holds but whose length overruns
                nxt = _damaged_chunk(b, sc, pos, end)
                if nxt is not None:
                    pos = nxt
                    continue
            if 0x80 <= op:  # a private record: skip it when what follows is valid
                try:
                    _, _, pe = R.record_at(b, pos, end)
                    if _follows(b, pe, end):
                        pos = pe
                        continue
                except RecordError:
                    pass
            nxt = resync(b, pos + 1, end, sc.channels)
            what = (
                "the file ends inside a record (truncated)"
                if nxt >= n and _truncated_at(b, pos, n)
                else f"unreadable record at byte {pos} (opcode 0x{op:02x})"
            )
            sc.lose(
                f"{what}; skipped {nxt - pos} bytes"
                + (f" to the next record at byte {nxt}" if nxt < end else ""),
                lost_bytes=nxt - pos,
                span=(last_t, last_t) if last_t is not None and nxt >= end else None,
            )
            sc.unknown_loss = True
            if nxt >= end:
                sc.open_end = summary is None
            pos = nxt
            continue
        s = pos + R.RECORD_PREFIX
        try:
            if op == R.OP_CHUNK:
                ch = R.parse_chunk(b, pos, end)
                follow = _follows(b, ch.end, end)
                if not follow:  # its length is wrong: bytes were deleted or inserted
                    nxt = _damaged_chunk(b, sc, pos, end)
                    pos = nxt if nxt is not None else resync(b, pos + 1, end, sc.channels)
                    continue
                mi_end, mi = _mi_chain(b, ch.end, end, {})
                t = _chunk(b, sc, ch, mi, ch.end)
                if t is not None:
                    last_t = t if last_t is None else max(last_t, t)
                pos = max(mi_end, ch.end)
                continue
            if op == R.OP_SCHEMA:
                sc.add_schema(b, s, e)
            elif op == R.OP_CHANNEL:
                sc.add_channel(b, s, e)
            elif op == R.OP_METADATA:
                sc.add_metadata(b, s, e)
            elif op == R.OP_ATTACHMENT:
                sc.add_attachment(b, s, e)
            elif op == R.OP_MESSAGE:
                _top_level_message(b, sc, pos, e)
            elif op in (R.OP_DATA_END, R.OP_FOOTER):
                return e if op == R.OP_DATA_END else pos
        except RecordError as exc:
            sc.lose(f"record 0x{op:02x} at byte {pos} unreadable ({exc}); skipped", e - pos)
        pos = e
    if summary is None:
        sc.lose(
            "the file ends before the end of the data section (truncated)"
            + (f"; messages after t={sc.ts(last_t)} may be missing" if last_t is not None else ""),
            span=(last_t, last_t) if last_t is not None else None,
        )
        sc.open_end = True
        sc.unknown_loss = True
    return pos


def _truncated_at(b: bytes, pos: int, n: int) -> bool:
    try:
        R.record_at(b, pos, n)
        return False
    except RecordError:
        return True


def _top_level_message(b: bytes, sc: Scan, pos: int, end: int) -> None:
    sc.top_level_messages += 1
    cid = struct.unpack_from("<H", b, pos + 9)[0]
    t = struct.unpack_from("<Q", b, pos + 15)[0]
    arr = np.frombuffer(b, dtype=np.uint8)
    one = np.array([0], np.int64)
    w = Walked(
        one + cid,
        one + t,
        one + pos + R.MESSAGE_HEADER,
        one + end - pos - R.MESSAGE_HEADER,
        one + pos,
    )
    sc.messages(arr, w)


def _mi_counts(mi: dict[int, NDArray]) -> dict[int, int]:
    return {cid: len(ent) for cid, ent in mi.items()}


def _chunk(
    b: bytes, sc: Scan, ch: R.ChunkRecord, mi: dict[int, NDArray], region_end: int
) -> int | None:
    """Read one chunk whose record parses; returns its last kept log time (None: none)."""
    if sc.wanted is not None and mi:
        wanted = {cid for cid, (_, tp, _) in sc.channels.items() if tp in sc.wanted}
        if not wanted & set(mi):
            sc.count_only(_mi_counts(mi))
            return ch.t1
    data = memoryview(b)[ch.data_start : ch.data_end]
    try:
        raw = decompress(data, ch.compression, ch.usize)
        if ch.crc and zlib.crc32(raw) != ch.crc:
            raise RecordError("CRC mismatch")
    except RecordError as exc:
        return _salvage(b, sc, ch, data, mi, str(exc), ch.end - ch.start)
    arr = np.frombuffer(raw, dtype=np.uint8)
    chan, logt, poff, plen, roff, oop, ooff, olen, bad = _walk_records(arr)
    _inner_records(sc, raw, oop, ooff, olen, ch.start)
    w = Walked(chan, logt, poff, plen, roff)
    sc.messages(arr, w)
    if bad >= 0:  # a CRC-valid chunk that does not walk: a foreign writer's bug
        sc.lose(
            f"chunk at byte {ch.start}: malformed record at uncompressed offset {bad}; "
            f"kept the {len(chan)} messages before it",
            lost_bytes=len(raw) - int(bad),
            span=(ch.t0, ch.t1),
        )
        sc.unknown_loss = True
    return int(logt.max()) if len(logt) else None


def _inner_records(sc: Scan, raw: bytes, oop, ooff, olen, at: int) -> None:
    for op, off, ln in zip(oop.tolist(), ooff.tolist(), olen.tolist(), strict=True):
        try:  # foreign writers put schema/channel records inside chunks
            if op == R.OP_SCHEMA:
                sc.add_schema(raw, off + 9, off + 9 + ln)
            elif op == R.OP_CHANNEL:
                sc.add_channel(raw, off + 9, off + 9 + ln)
        except RecordError as exc:
            sc.issues.append(f"chunk at byte {at}: unreadable 0x{op:02x} record ({exc})")


def _damaged_chunk(b: bytes, sc: Scan, pos: int, end: int) -> int | None:
    """A chunk whose header parses but whose length is wrong or overruns the file.

    Its data are taken up to the message indexes before the next chunk (or the end);
    returns where the scan goes on, or None when no chunk header parses at ``pos``.
    """
    try:
        op, s, _ = R.record_at(b, pos, 1 << 62)
        c = R.Cursor(b, s, min(len(b), end))
        t0, t1, usize, crc = c.u64(), c.u64(), c.u64(), c.u32()
        comp = c.str()
        c.u64()
        data_start = c.p
    except RecordError:
        return None
    if op != R.OP_CHUNK:
        return None
    nxt = next_chunk(b, pos + 1, end)
    stop = nxt if nxt >= 0 else end
    mi_start, mi = _mi_before(b, data_start, stop, {})
    ch = R.ChunkRecord(pos, mi_start, t0, t1, usize, crc, comp, data_start, mi_start)
    data = memoryview(b)[data_start:mi_start]
    why = "its length is wrong (bytes deleted or inserted)" if nxt >= 0 else "it is cut"
    _salvage(b, sc, ch, data, mi, why, stop - pos)
    if nxt < 0 and not mi:
        sc.open_end = True
    return stop


def _salvage(
    b: bytes,
    sc: Scan,
    ch: R.ChunkRecord,
    data: memoryview,
    mi: dict[int, NDArray],
    why: str,
    nbytes: int,
) -> int | None:
    """Message-level recovery inside a damaged chunk; returns its last kept log time."""
    limit = ch.usize if 0 < ch.usize <= _MAX_CHUNK_BYTES else min(_MAX_CHUNK_BYTES, 64 * len(data))
    raw = decompress_prefix(data, ch.compression, limit)
    arr = np.frombuffer(raw, dtype=np.uint8)
    checked = raw.find(_CHECK_SIG) >= 0
    kept, lost_groups, unverified = (
        _verified(arr, raw, sc, ch) if checked else _plausible(arr, raw, sc, ch, mi)
    )
    sc.messages(arr, kept)
    sc.unverified += unverified
    # what was lost: exactly, from the message index; else the check groups' counts
    if mi:
        kept_by = {
            int(c): int(k) for c, k in zip(*np.unique(kept.chan, return_counts=True), strict=True)
        }
        lost = {cid: len(ent) - kept_by.get(cid, 0) for cid, ent in mi.items()}
        lost = {cid: k for cid, k in lost.items() if k > 0}
        for cid, k in lost.items():
            sc.known_lost[cid] = sc.known_lost.get(cid, 0) + k
        n_lost = sum(lost.values())
        kept_keys = set(zip(kept.chan.tolist(), kept.roff.tolist(), strict=True))
        lost_t = [
            int(t)
            for cid, ent in mi.items()
            for t, off in zip(ent["t"].tolist(), ent["off"].tolist(), strict=True)
            if (cid, off) not in kept_keys
        ]
        span = (min(lost_t), max(lost_t)) if lost_t else None
        count_txt = f"{n_lost} messages lost"
    else:
        n_lost = lost_groups
        sc.unattributed_lost += lost_groups
        sc.unknown_loss = True  # what the broken tail held is unknown
        span = (ch.t0, ch.t1)
        count_txt = f"at least {n_lost} messages lost" if n_lost else "its lost messages uncounted"
    kept_txt = f"kept {len(kept)} messages" + (
        " (verified by its check records)" if checked else ""
    )
    if unverified:
        kept_txt += f", {unverified} of them unverified (no check records)"
    sc.lose(
        f"chunk at byte {ch.start} ({nbytes} bytes, t {sc.ts(ch.t0)}-{sc.ts(ch.t1)}) is damaged "
        f"({why}); {kept_txt}; {count_txt}",
        lost_bytes=nbytes,
        span=span if n_lost or not mi else None,
    )
    return int(kept.logt.max()) if len(kept) else None


def _verified(
    arr: NDArray[np.uint8], raw: bytes, sc: Scan, ch: R.ChunkRecord
) -> tuple[Walked, int, int]:
    """The messages of the check groups whose CRC holds: (kept, messages lost, 0).

    The walk restarts after every check record, so a broken record loses only its group.
    """
    parts: list[Walked] = []
    lost = 0
    start = 0
    n = len(raw)
    while start < n:
        chk = raw.find(_CHECK_SIG, start)
        if chk < 0:
            break  # a tail with no check record: unverifiable (its count is unknown)
        cend = chk + R.CHECK_LEN
        if cend > n:
            break
        count, crc = struct.unpack_from("<II", raw, chk + 9)
        seg = arr[start:chk]
        chan, logt, poff, plen, roff, oop, _ooff, _olen, bad = _walk_records(seg)
        if bad < 0 and len(chan) == count and len(oop) == 0 and zlib.crc32(raw[start:chk]) == crc:
            parts.append(Walked(chan, logt, poff + start, plen, roff + start))
        else:
            lost += count if count < (chk - start) // R.MESSAGE_HEADER + 2 else 0
        start = cend
    return _concat(parts), lost, 0


def _plausible(
    arr: NDArray[np.uint8], raw: bytes, sc: Scan, ch: R.ChunkRecord, mi: dict[int, NDArray]
) -> tuple[Walked, int, int]:
    """Messages of a damaged chunk without check records that parse, decode under their
    schema and lie inside the chunk's time range in order (message index agreeing, when
    there is one): (kept, 0, kept count as unverified)."""
    chan, logt, poff, plen, roff, oop, ooff, olen, _bad = _walk_records(arr)
    w = Walked(chan, logt, poff, plen, roff)
    if not len(w):
        return w, 0, 0
    ok = (w.logt >= ch.t0) & (w.logt <= ch.t1) & np.isin(w.chan, list(sc.channels))
    ok &= w.logt >= np.maximum.accumulate(np.where(ok, w.logt, 0))  # in order
    if mi:
        index = {
            (cid, int(off)): int(t)
            for cid, ent in mi.items()
            for t, off in zip(ent["t"], ent["off"], strict=True)
        }
        ok &= np.array(
            [
                index.get((c, o)) == t
                for c, o, t in zip(w.chan.tolist(), w.roff.tolist(), w.logt.tolist(), strict=True)
            ],
            dtype=bool,
        )
    w = w.take(ok)
    w = w.take(sc.decodes(arr, w))
    return w, 0, len(w)
