"""The MCAP record layout (https://mcap.dev/spec, "Records"), shared by the writer and the reader.

One home for the byte layout: opcodes, the encoder of every record the toolkit
writes and the parser of every record it reads. Little endian; strings are a
u32 byte length then UTF-8; maps a u32 byte length then key/value strings.
Encoders return the whole record (opcode, u64 body length, body). Parsers take
the buffer and the body's ``[start, end)`` and raise :class:`RecordError` when
the record does not parse; they never read outside ``[start, end)``.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

MAGIC = b"\x89MCAP0\r\n"

OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE = 0x01, 0x02, 0x03, 0x04, 0x05
OP_CHUNK, OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_ATTACHMENT = 0x06, 0x07, 0x08, 0x09
OP_ATTACHMENT_INDEX, OP_STATISTICS, OP_METADATA, OP_METADATA_INDEX = 0x0A, 0x0B, 0x0C, 0x0D
OP_SUMMARY_OFFSET, OP_DATA_END = 0x0E, 0x0F
#: the highest opcode the spec defines (0x80-0xFF are reserved for application extensions)
OP_LAST = OP_DATA_END
#: the toolkit's check record inside chunks (an application extension: other readers skip
#: it): message count u32 and CRC-32 u32 of the message records since the previous check
#: record (or the chunk start). A chunk whose CRC fails keeps exactly the groups that pass.
OP_CHECK = 0x80
CHECK_LEN = 9 + 8

#: opcode + length (the prefix of every record)
RECORD_PREFIX = 1 + 8
#: message record up to its payload: prefix, channel u16, sequence u32, log u64, publish u64
MESSAGE_HEADER = RECORD_PREFIX + 2 + 4 + 8 + 8
#: footer record: prefix + summary start u64 + summary offset start u64 + CRC u32
FOOTER_LEN = RECORD_PREFIX + 20
#: one MessageIndex entry: log time u64, offset u64
MESSAGE_INDEX_ENTRY = np.dtype([("t", "<u8"), ("off", "<u8")])


class RecordError(Exception):
    """A record does not parse (the reader reports it as damage; it never escapes the reader)."""


# --- encoders ------------------------------------------------------------------------------


def str_field(s: str) -> bytes:
    b = s.encode()
    return struct.pack("<I", len(b)) + b


def map_field(d: Mapping[str, str]) -> bytes:
    body = b"".join(str_field(k) + str_field(v) for k, v in d.items())
    return struct.pack("<I", len(body)) + body


def record(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


def header(profile: str, library: str) -> bytes:
    return record(OP_HEADER, str_field(profile) + str_field(library))


def schema(schema_id: int, name: str, encoding: str, data: bytes) -> bytes:
    return record(
        OP_SCHEMA,
        struct.pack("<H", schema_id)
        + str_field(name)
        + str_field(encoding)
        + struct.pack("<I", len(data))
        + data,
    )


def channel(
    channel_id: int, schema_id: int, topic: str, encoding: str, metadata: Mapping[str, str]
) -> bytes:
    return record(
        OP_CHANNEL,
        struct.pack("<HH", channel_id, schema_id)
        + str_field(topic)
        + str_field(encoding)
        + map_field(metadata),
    )


def metadata(name: str, md: Mapping[str, str]) -> bytes:
    return record(OP_METADATA, str_field(name) + map_field(md))


def metadata_index(offset: int, length: int, name: str) -> bytes:
    return record(OP_METADATA_INDEX, struct.pack("<QQ", offset, length) + str_field(name))


def attachment(
    name: str, media_type: str, data: bytes, *, log_time: int = 0, create_time: int = 0
) -> bytes:
    body = (
        struct.pack("<QQ", log_time, create_time)
        + str_field(name)
        + str_field(media_type)
        + struct.pack("<Q", len(data))
        + data
    )
    return record(OP_ATTACHMENT, body + struct.pack("<I", zlib.crc32(body)))


def attachment_index(
    offset: int,
    length: int,
    name: str,
    media_type: str,
    data_size: int,
    *,
    log_time: int = 0,
    create_time: int = 0,
) -> bytes:
    return record(
        OP_ATTACHMENT_INDEX,
        struct.pack("<QQQQQ", offset, length, log_time, create_time, data_size)
        + str_field(name)
        + str_field(media_type),
    )


def chunk_head(
    t_start: int, t_end: int, uncompressed_size: int, crc: int, compression: str, data_len: int
) -> bytes:
    """The chunk record up to its (compressed) records: append ``data_len`` bytes of them."""
    body = (
        struct.pack("<QQQI", t_start, t_end, uncompressed_size, crc)
        + str_field(compression)
        + struct.pack("<Q", data_len)
    )
    return struct.pack("<BQ", OP_CHUNK, len(body) + data_len) + body


def message_index(channel_id: int, entries: NDArray) -> bytes:
    """MessageIndex of one channel in one chunk; ``entries`` of dtype MESSAGE_INDEX_ENTRY."""
    raw = np.ascontiguousarray(entries, dtype=MESSAGE_INDEX_ENTRY).tobytes()
    return record(OP_MESSAGE_INDEX, struct.pack("<HI", channel_id, len(raw)) + raw)


def chunk_index(
    t_start: int,
    t_end: int,
    chunk_offset: int,
    chunk_length: int,
    message_index_offsets: Sequence[tuple[int, int]],
    message_index_length: int,
    compression: str,
    compressed_size: int,
    uncompressed_size: int,
) -> bytes:
    off_map = b"".join(struct.pack("<HQ", cid, o) for cid, o in message_index_offsets)
    return record(
        OP_CHUNK_INDEX,
        struct.pack("<QQQQ", t_start, t_end, chunk_offset, chunk_length)
        + struct.pack("<I", len(off_map))
        + off_map
        + struct.pack("<Q", message_index_length)
        + str_field(compression)
        + struct.pack("<QQ", compressed_size, uncompressed_size),
    )


def statistics(
    *,
    message_count: int,
    schema_count: int,
    channel_count: int,
    attachment_count: int,
    metadata_count: int,
    chunk_count: int,
    t_start: int,
    t_end: int,
    channel_message_counts: Sequence[tuple[int, int]],
) -> bytes:
    """Statistics; ``channel_message_counts`` (channel id, count) in the order to write them."""
    cmc = b"".join(struct.pack("<HQ", cid, n) for cid, n in channel_message_counts)
    return record(
        OP_STATISTICS,
        struct.pack(
            "<QHIIII",
            message_count,
            schema_count,
            channel_count,
            attachment_count,
            metadata_count,
            chunk_count,
        )
        + struct.pack("<QQ", t_start, t_end)
        + struct.pack("<I", len(cmc))
        + cmc,
    )


def summary_offset(group_opcode: int, group_start: int, group_length: int) -> bytes:
    return record(OP_SUMMARY_OFFSET, struct.pack("<BQQ", group_opcode, group_start, group_length))


def data_end(data_crc: int) -> bytes:
    return record(OP_DATA_END, struct.pack("<I", data_crc))


def footer_head(summary_start: int, summary_offset_start: int) -> bytes:
    """The footer up to its CRC (the summary CRC covers the summary and these bytes)."""
    return struct.pack("<BQQQ", OP_FOOTER, 20, summary_start, summary_offset_start)


def check(count: int, crc: int) -> bytes:
    """A check record over the ``count`` message records before it (CRC-32 of their bytes)."""
    return record(OP_CHECK, struct.pack("<II", count, crc))


def parse_check(b: bytes | memoryview, s: int, e: int) -> tuple[int, int]:
    """(message count, CRC-32) of a check record."""
    if e - s != 8:
        raise RecordError("check record length is not 8")
    return struct.unpack_from("<II", b, s)


def message_dtype(payload_size: int) -> np.dtype:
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


def message_records(
    channel_id: int,
    log_time_ns: NDArray[np.int64],
    payloads: NDArray[np.uint8],
    first_sequence: int = 0,
) -> NDArray[np.uint8]:
    """(N, MESSAGE_HEADER + size) message records of one channel from (N, size) payloads.

    ``publish_time = log_time``; sequence numbers count from ``first_sequence``.
    """
    n, size = payloads.shape
    rec = np.zeros(n, dtype=message_dtype(size))
    rec["op"] = OP_MESSAGE
    rec["len"] = MESSAGE_HEADER - RECORD_PREFIX + size
    rec["channel"] = channel_id
    rec["sequence"] = np.arange(first_sequence, first_sequence + n, dtype=np.uint32)
    rec["log_time"] = log_time_ns
    rec["publish_time"] = log_time_ns
    rec["payload"] = payloads
    return rec.view(np.uint8).reshape(n, MESSAGE_HEADER + size)


_MESSAGE_HEAD = struct.Struct("<BQHIQQ")


def message_record(channel_id: int, sequence: int, log_time_ns: int, payload: bytes) -> bytes:
    """One message record (``publish_time = log_time``)."""
    return (
        _MESSAGE_HEAD.pack(
            OP_MESSAGE,
            MESSAGE_HEADER - RECORD_PREFIX + len(payload),
            channel_id,
            sequence,
            log_time_ns,
            log_time_ns,
        )
        + payload
    )


# --- parsers -------------------------------------------------------------------------------


class Cursor:
    """Bounded little-endian cursor over a buffer; raises RecordError past ``end``."""

    __slots__ = ("b", "p", "end")

    def __init__(self, b: bytes | memoryview, p: int, end: int) -> None:
        self.b, self.p, self.end = b, p, end

    def take(self, n: int) -> bytes:
        if n < 0 or self.p + n > self.end:
            raise RecordError("field runs past the record")
        out = bytes(self.b[self.p : self.p + n])
        self.p += n
        return out

    def u(self, fmt: str, n: int) -> int:
        if self.p + n > self.end:
            raise RecordError("field runs past the record")
        (v,) = struct.unpack_from(fmt, self.b, self.p)
        self.p += n
        return v

    def u8(self) -> int:
        return self.u("<B", 1)

    def u16(self) -> int:
        return self.u("<H", 2)

    def u32(self) -> int:
        return self.u("<I", 4)

    def u64(self) -> int:
        return self.u("<Q", 8)

    def str(self) -> str:
        try:
            return self.take(self.u32()).decode()
        except UnicodeDecodeError:
            raise RecordError("string is not UTF-8") from None

    def done(self) -> None:
        """The record must end exactly here (a corrupt inner length shows up as a mismatch)."""
        if self.p != self.end:
            raise RecordError("record length does not match its fields")

    def map(self) -> dict[str, str]:
        n = self.u32()
        stop = self.p + n
        if stop > self.end:
            raise RecordError("map runs past the record")
        out: dict[str, str] = {}
        while self.p < stop:
            k = self.str()
            out[k] = self.str()
        if self.p != stop:
            raise RecordError("map length mismatch")
        return out


def record_at(b: bytes | memoryview, pos: int, limit: int) -> tuple[int, int, int]:
    """(opcode, body start, body end) of the record at ``pos``; RecordError past ``limit``."""
    if pos + RECORD_PREFIX > limit:
        raise RecordError(f"record header at byte {pos} runs past the end")
    op, ln = struct.unpack_from("<BQ", b, pos)
    if ln > limit - pos - RECORD_PREFIX:
        raise RecordError(
            f"record at byte {pos} (opcode 0x{op:02x}) claims {ln} bytes, beyond the end"
        )
    return op, pos + RECORD_PREFIX, pos + RECORD_PREFIX + ln


def parse_header(b: bytes | memoryview, s: int, e: int) -> tuple[str, str]:
    """(profile, library)."""
    c = Cursor(b, s, e)
    return c.str(), c.str()


def parse_schema(b: bytes | memoryview, s: int, e: int) -> tuple[int, str, str, bytes]:
    """(schema id, name, encoding, data)."""
    c = Cursor(b, s, e)
    sid, name, enc = c.u16(), c.str(), c.str()
    data = c.take(c.u32())
    c.done()
    return sid, name, enc, data


def parse_channel(
    b: bytes | memoryview, s: int, e: int
) -> tuple[int, int, str, str, dict[str, str]]:
    """(channel id, schema id, topic, message encoding, metadata)."""
    c = Cursor(b, s, e)
    cid, sid, topic, enc = c.u16(), c.u16(), c.str(), c.str()
    md = c.map()
    c.done()
    return cid, sid, topic, enc, md


def parse_metadata(b: bytes | memoryview, s: int, e: int) -> tuple[str, dict[str, str]]:
    c = Cursor(b, s, e)
    name = c.str()
    md = c.map()
    c.done()
    return name, md


def parse_attachment(b: bytes | memoryview, s: int, e: int) -> tuple[str, str, bytes]:
    """(name, media type, data); RecordError when its CRC (if set) fails."""
    c = Cursor(b, s, e)
    c.u64(), c.u64()  # log time, create time
    name, media = c.str(), c.str()
    data = c.take(c.u64())
    crc = c.u32()
    c.done()
    if crc and zlib.crc32(memoryview(b)[s : c.p - 4]) != crc:
        raise RecordError(f"attachment '{name}' CRC mismatch")
    return name, media, data


@dataclass(slots=True)
class ChunkRecord:
    start: int  # record offset
    end: int  # record end
    t0: int
    t1: int
    usize: int
    crc: int
    compression: str
    data_start: int
    data_end: int


def parse_chunk(b: bytes | memoryview, pos: int, limit: int) -> ChunkRecord:
    """The chunk record at ``pos`` (its fields; the data is not decompressed)."""
    op, s, e = record_at(b, pos, limit)
    if op != OP_CHUNK:
        raise RecordError(f"expected a chunk at byte {pos}, found opcode 0x{op:02x}")
    c = Cursor(b, s, e)
    t0, t1, usize, crc = c.u64(), c.u64(), c.u64(), c.u32()
    comp = c.str()
    n = c.u64()
    if c.p + n != e:
        raise RecordError(f"chunk at byte {pos}: data length {n} does not match the record length")
    return ChunkRecord(pos, e, t0, t1, usize, crc, comp, c.p, e)


def parse_message_index(b: bytes | memoryview, s: int, e: int) -> tuple[int, NDArray]:
    """(channel id, entries of dtype MESSAGE_INDEX_ENTRY)."""
    c = Cursor(b, s, e)
    cid = c.u16()
    n = c.u32()
    if n != e - s - 6 or n % MESSAGE_INDEX_ENTRY.itemsize:
        raise RecordError("message index length mismatch")
    ent = np.frombuffer(b, dtype=MESSAGE_INDEX_ENTRY, count=n // 16, offset=c.p)
    return cid, ent


@dataclass(slots=True)
class ChunkIndexRecord:
    t0: int
    t1: int
    offset: int
    length: int
    message_index_offsets: dict[int, int]  # channel id -> MessageIndex record offset
    message_index_length: int
    compression: str
    compressed_size: int
    uncompressed_size: int


def parse_chunk_index(b: bytes | memoryview, s: int, e: int) -> ChunkIndexRecord:
    c = Cursor(b, s, e)
    t0, t1, off, length = c.u64(), c.u64(), c.u64(), c.u64()
    m = c.u32()
    stop = c.p + m
    if stop > e:
        raise RecordError("chunk index offsets run past the record")
    mi: dict[int, int] = {}
    while c.p < stop:
        cid = c.u16()
        mi[cid] = c.u64()
    if c.p != stop:
        raise RecordError("chunk index offsets length mismatch")
    mi_len = c.u64()
    comp = c.str()
    csize, usize = c.u64(), c.u64()
    return ChunkIndexRecord(t0, t1, off, length, mi, mi_len, comp, csize, usize)


@dataclass(slots=True)
class StatisticsRecord:
    message_count: int
    schema_count: int
    channel_count: int
    attachment_count: int
    metadata_count: int
    chunk_count: int
    t_start: int
    t_end: int
    channel_message_counts: dict[int, int]


def parse_statistics(b: bytes | memoryview, s: int, e: int) -> StatisticsRecord:
    c = Cursor(b, s, e)
    n_msg = c.u64()
    n_sch, n_ch, n_att, n_md, n_chunk = c.u16(), c.u32(), c.u32(), c.u32(), c.u32()
    t0, t1 = c.u64(), c.u64()
    m = c.u32()
    stop = c.p + m
    if stop > e:
        raise RecordError("statistics counts run past the record")
    counts: dict[int, int] = {}
    while c.p < stop:
        cid = c.u16()
        counts[cid] = c.u64()
    if c.p != stop:
        raise RecordError("statistics counts length mismatch")
    return StatisticsRecord(n_msg, n_sch, n_ch, n_att, n_md, n_chunk, t0, t1, counts)


def parse_metadata_index(b: bytes | memoryview, s: int, e: int) -> tuple[int, int, str]:
    """(offset, length, name)."""
    c = Cursor(b, s, e)
    off, length = c.u64(), c.u64()
    return off, length, c.str()


def parse_attachment_index(b: bytes | memoryview, s: int, e: int) -> tuple[int, int, str]:
    """(offset, length, name)."""
    c = Cursor(b, s, e)
    off, length = c.u64(), c.u64()
    c.u64(), c.u64(), c.u64()  # log time, create time, data size
    return off, length, c.str()


def parse_footer(b: bytes | memoryview, pos: int) -> tuple[int, int, int]:
    """(summary start, summary offset start, summary CRC) of the footer record at ``pos``."""
    if pos < 0 or pos + FOOTER_LEN > len(b):
        raise RecordError("the footer record is cut")
    op, ln, sstart, soff, crc = struct.unpack_from("<BQQQI", b, pos)
    if op != OP_FOOTER or ln != 20:
        raise RecordError("the footer record is corrupt")
    return sstart, soff, crc
