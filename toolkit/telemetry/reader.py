"""Read a recording robustly: MCAP -> numpy arrays per channel, with a damage report.

The data section is scanned record by record (:mod:`.recover`): every chunk is
decompressed, its CRC checked, its records walked by a compiled scalar loop and
every channel's fixed-layout payloads decoded as one numpy array. Damage costs
only what it touched: an intact chunk is always kept whole; inside a damaged
chunk the check groups whose CRC holds are kept (older files: the messages that
parse, decode and lie in the chunk's time range in order, reported as
unverified); after a deletion or insertion the scan resynchronises on the next
valid record; a summary that fails its CRC or points wrong is not needed.
Problems that leave nothing to read (missing, empty, not MCAP) raise
:class:`InputError`; everything else is reported in :class:`ReadReport`.
The input is opened read-only and never modified.
"""

from __future__ import annotations

import contextlib
import dataclasses
import heapq
import math
import mmap
import os
import struct
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from toolkit import NS_PER_S, atomic
from toolkit.config import FilterConfig, utc_of_ns
from toolkit.errors import ConfigError, InputError
from toolkit.telemetry import metadata as M
from toolkit.telemetry import records as R
from toolkit.telemetry import schema as S
from toolkit.telemetry import validate as V
from toolkit.telemetry.blockclean import WINDOW_S, ChannelCleaner
from toolkit.telemetry.foxglove import Event
from toolkit.telemetry.records import RecordError
from toolkit.telemetry.recover import (  # noqa: F401  (re-exported: tests, benchmarks)
    Scan,
    _chunk_head_ok,
    _walk_records,
    decode_fixed,
    read_summary,
    scan,
    scan_steps,
)
from toolkit.telemetry.schema import ChannelData

FILTER_METADATA_NAME = M.FILTER_NAME

#: drop reasons that lose data the file holds (the file is then damaged: exit code 3)
LOSSY = {
    "damaged": "lost to damage",
    "nan": "NaN/inf",
    "impossible": "impossible values",
    "conflict": "repeated time stamp with different values",
    "undecodable": "undecodable",
    "late": "arrived after their block was delivered (streaming read)",
}
#: drop reasons that lose nothing: an exact duplicate row, a row moved into time order
KEPT_FIXES = {"duplicate": "exact duplicates dropped", "out_of_order_fixed": "reordered"}


@dataclass
class ReadReport:
    """What was read, dropped, fixed and lost. Counts are messages; times ns since the epoch.

    ``damaged``: data was lost, bytes (``damage`` says where) or rows the file holds
    but that cannot be used (NaN, impossible, conflicting, undecodable); exit code 3.
    """

    #: rows kept per channel after validation; every channel the file names is listed,
    #: including one that lost everything (0)
    messages_per_topic: dict[str, int] = field(default_factory=dict)
    #: per channel, reason -> rows: the LOSSY reasons (``damaged``: messages lost to damage)
    #: and the KEPT_FIXES ones, which lose nothing
    dropped_per_topic: dict[str, dict[str, int]] = field(default_factory=dict)
    damaged: bool = False
    damage: list[str] = field(default_factory=list)
    lost_bytes: int = 0
    #: the interval the lost messages span (first, last), when any were lost to damage
    lost_time_span_ns: tuple[int, int] | None = None
    #: True when the loss may reach past ``lost_time_span_ns[1]`` (a cut file: its end unknown)
    lost_time_span_open: bool = False
    issues: list[str] = field(default_factory=list)
    gaps: dict[str, list[tuple[int, int]]] = field(default_factory=dict)
    unknown_topics: dict[str, int] = field(default_factory=dict)
    #: False when damage hid how many messages were lost: the counts are then lower bounds
    counts_exact: bool = True
    #: per channel: is its ``damaged`` count exact (True) or a lower bound (False)
    exact_per_topic: dict[str, bool] = field(default_factory=dict)
    #: messages lost to damage, at least (equal to the exact total when counts_exact)
    lost_messages_min: int = 0
    #: messages kept from damaged chunks that carry no check records (older files)
    unverified_messages: int = 0
    #: messages known lost whose channel is unknown (in lost_messages_min, not per channel)
    unattributed_lost: int = 0

    def lost_messages(self) -> int:
        """Rows lost (damage, NaN, impossible, conflicting, undecodable); a lower bound
        unless ``counts_exact``. Kept fixes (duplicates, reordering) are not losses."""
        return sum(n for d in self.dropped_per_topic.values() for k, n in d.items() if k in LOSSY)

    def input_summary(self, total_messages: int) -> dict[str, Any]:
        """The replay summary's ``input`` block (JSON-ready)."""
        lost = self.lost_messages() + self.unattributed_lost
        kept_fixes = {
            k: sum(d.get(k, 0) for d in self.dropped_per_topic.values()) for k in KEPT_FIXES
        }
        return {
            "messages": int(total_messages),
            "messages_per_topic": dict(self.messages_per_topic),
            "lost_messages": lost if self.counts_exact else None,
            "lost_messages_min": lost,
            "lost_messages_exact": bool(self.counts_exact),
            "duplicates_dropped": kept_fixes["duplicate"],
            "reordered": kept_fixes["out_of_order_fixed"],
            "unverified_messages": int(self.unverified_messages),
            "lost_bytes": int(self.lost_bytes),
            "lost_time_span_s": [t / NS_PER_S for t in self.lost_time_span_ns]
            if self.lost_time_span_ns
            else None,
            "lost_time_span_open": bool(self.lost_time_span_open),
            "dropped_per_topic": {k: dict(v) for k, v in self.dropped_per_topic.items()},
            "exact_per_topic": dict(self.exact_per_topic),
            "damaged": bool(self.damaged),
            "damage": list(self.damage),
            "issues": list(self.issues),
            "unknown_topics": dict(self.unknown_topics),
        }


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
    #: message counts of the channels recovered but not decoded (foxglove frames and poses)
    other_topics: dict[str, int] = field(default_factory=dict)
    #: their log times (ns since the epoch, file order)
    other_t_ns: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def epoch_utc(self) -> str:
        """The epoch as ISO 8601 UTC text (``1970-01-01T00:00:00Z`` for old recordings)."""
        return utc_of_ns(self.epoch_ns)


# --- public API -------------------------------------------------------------------------------


def _load(path: Path) -> bytes:
    src = atomic.readable(path)
    if not src.exists():
        raise InputError(f"{path}: recording not found; check the path")
    if not src.is_file():
        raise InputError(f"{path}: not a file; give an .mcap recording")
    try:
        # an output of this command still under its temporary name reads as written
        with open(src, "rb") as fh:  # read-only: the input is never modified
            b = fh.read()
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if not b:
        raise InputError(f"{path}: empty file; not an MCAP recording")
    if len(b) < 8 or b[:8] != R.MAGIC:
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
    sc = Scan(wanted=None if topics is None else set(topics))
    summary, why = read_summary(b)
    if summary is not None:
        if summary.start != summary.stated_start:
            sc.issues.append(
                f"the summary is {summary.start - summary.stated_start:+d} bytes from where the "
                "footer says (bytes inserted or deleted before it); its CRC holds, so it was used"
            )
        _use_summary(b, sc, summary)
    data_end = scan(b, sc, summary)
    if summary is None:
        summary, why2 = read_summary(b, data_end)  # moved by bytes inserted before it?
        if summary is not None:
            sc.issues.append(
                f"the summary is {summary.start - summary.stated_start:+d} bytes from where the "
                "footer says (bytes inserted or deleted before it); its CRC holds, so it was used"
            )
            _use_summary(b, sc, summary)
        elif why is not None:
            sc.lose(f"no usable summary: {why}; the message counts come from the data section")
    sc.retry_orphans()
    _check_chunk_index(sc, summary)
    return _finish(path, sc, validate)


def _use_summary(b: bytes, sc: Scan, sm: Any) -> None:
    """The summary's schema and channel records and statistics. Its CRC holds, so its
    records replace what the data section gave (a damaged copy there may still parse)."""
    for s, e in sm.schemas:
        sid, name, enc, _ = R.parse_schema(b, s, e)
        sc.schemas[sid] = (name, enc)
    for s, e in sm.channels:
        cid = R.parse_channel(b, s, e)[0]
        sc.channels.pop(cid, None)
        sc.add_channel(b, s, e)
    if sm.stats is not None:
        sc.stats_counts = dict(sm.stats.channel_message_counts)
        sc.stats_t_end = sm.stats.t_end


def _check_chunk_index(sc: Scan, sm: Any) -> None:
    """Say when the summary's chunk index does not describe the data (the scan was used)."""
    if sm is None or not sm.chunks:
        return
    delta = sm.start - sm.stated_start
    # the scan does not keep chunk offsets; a count mismatch with statistics shows up as
    # damage anyway, so only an obviously wrong index (past the data) is reported here
    bad = [ci for ci in sm.chunks if not 8 <= ci.offset + delta < sm.start]
    if bad:
        sc.issues.append(
            f"the summary's chunk index points outside the data section for {len(bad)} chunk(s); "
            "the data section was scanned instead"
        )


def _resolve_epoch(sc: Scan) -> int:
    """The recording's epoch: ``toolkit.time``, else the channel records' copy, else 0.

    0 is the epoch of recordings written before format 2 (their log times are the
    times since the scenario start). Disagreeing copies are reported as an issue.
    """
    try:
        md_epoch = M.decode_time(sc.metadata)
    except InputError as exc:
        sc.issues.append(f"{exc}; the epoch is taken from the channel records")
        md_epoch = None
    ch = set(sc.channel_epochs.values())
    if md_epoch is not None:
        if ch - {md_epoch}:
            sc.issues.append(
                f"channel records state the epoch {sorted(ch)} ns, metadata {M.TIME_NAME} "
                f"{md_epoch} ns; used the metadata's"
            )
        return md_epoch
    if len(ch) > 1:
        sc.issues.append(f"channel records state different epochs {sorted(ch)} ns; used the first")
    if ch:
        return next(iter(sc.channel_epochs.values()))
    return 0


def _s(t_ns: int | None) -> str:
    return "?" if t_ns is None else f"{t_ns / NS_PER_S:.3f} s"


def _filter_config(sc: Scan, rep: ReadReport) -> FilterConfig | None:
    if FILTER_METADATA_NAME not in sc.metadata:
        return None
    try:
        return read_filter_config(sc.metadata)
    except (InputError, ConfigError) as exc:
        rep.issues.append(f"{exc}; filter settings not restored")
        return None


def _losses(sc: Scan, rep: ReadReport) -> None:
    """Messages lost to damage per channel: exact from the summary's statistics or the
    damaged chunks' message indexes; otherwise a lower bound, said so."""
    exact = not sc.unknown_loss or sc.stats_counts is not None
    lost: dict[str, int] = {}
    for cid, (_sid, topic, _enc) in sc.channels.items():
        if not sc.wants(topic):
            continue
        acc = sc.by_topic.get(topic)
        got = acc.count if acc is not None else 0
        if sc.stats_counts is not None:
            k = max(0, sc.stats_counts.get(cid, 0) - got)
        else:
            k = sc.known_lost.get(cid, 0)
        lost[topic] = lost.get(topic, 0) + k
    for topic, k in lost.items():
        acc = sc.by_topic.get(topic)
        kind = acc.kind if acc is not None else "toolkit"
        if kind == "unknown":
            continue
        rep.exact_per_topic[topic] = exact
        if k:
            rep.dropped_per_topic.setdefault(topic, {})["damaged"] = k
    rep.counts_exact = exact
    rep.unattributed_lost = 0 if sc.stats_counts is not None else sc.unattributed_lost
    rep.lost_messages_min = sum(lost.values()) + (
        0 if sc.stats_counts is not None else sc.unattributed_lost
    )


def _orphans(sc: Scan, rep: ReadReport) -> None:
    for cid, k in sc.orphans.items():
        rep.unknown_topics[f"<channel id {cid}>"] = k
        sc.lose(f"{k} messages on channel id {cid}, which has no channel record; skipped")


def _topics(
    sc: Scan, rep: ReadReport, epoch: int, toolkit: Callable[[str, Any], None]
) -> tuple[list[Event], dict[str, int], dict[str, np.ndarray]]:
    """Every channel's entry in the report, in the order the scan met them (a channel that
    lost every message is still listed); ``toolkit(topic, acc)`` handles the toolkit
    channels. Returns the events and the viewer channels' counts and log times."""
    events: list[Event] = []
    other: dict[str, int] = {}
    other_t: dict[str, np.ndarray] = {}
    for _cid, (_sid, topic, _enc) in sorted(sc.channels.items()):
        if topic not in sc.by_topic:  # a channel that lost every message is still listed
            sc.topic_of(_cid)
    for topic, acc in sc.by_topic.items():
        if acc.kind == "unknown":
            rep.unknown_topics[topic] = acc.count
            continue
        if acc.kind in ("pose", "frame"):
            rep.messages_per_topic[topic] = acc.count
            other[topic] = acc.count
            other_t[topic] = np.concatenate(acc.t) - epoch if acc.t else np.zeros(0, np.int64)
            continue
        if not sc.wants(topic):
            continue
        if acc.kind == "events":
            events = sorted(
                (dataclasses.replace(e, t_ns=e.t_ns - epoch) for e in acc.events),
                key=lambda e: e.t_ns,
            )
            rep.messages_per_topic[topic] = len(events)
            if acc.undecodable:
                rep.dropped_per_topic.setdefault(topic, {})["undecodable"] = acc.undecodable
            continue
        spec = acc.spec
        assert spec is not None
        dropped = rep.dropped_per_topic.setdefault(topic, {})
        if acc.undecodable:
            dropped["undecodable"] = acc.undecodable
            rep.issues.append(
                f"{topic}: dropped {acc.undecodable} messages that do not decode as {spec.message}"
            )
        toolkit(topic, acc)
    rep.dropped_per_topic = {k: v for k, v in rep.dropped_per_topic.items() if v}
    return events, other, other_t


def _close_report(sc: Scan, rep: ReadReport, epoch: int) -> None:
    """The scan's issues first, then the damage: lost bytes, rows, time span."""
    rep.issues = sc.issues + rep.issues
    rep.damage = list(sc.damage)
    rep.damaged = bool(sc.damage)
    rep.lost_bytes = sc.lost_bytes
    rep.unverified_messages = sc.unverified
    if sc.unverified:
        rep.issues.append(
            f"{sc.unverified} messages were kept from damaged chunks that carry no check "
            "records (written before format 2): they parse, decode and are in time order, "
            "but their values cannot be verified"
        )
    for topic, d in rep.dropped_per_topic.items():  # rows lost: the file is damaged
        lost = {k: n for k, n in d.items() if k in LOSSY and k != "damaged"}
        if lost:
            rep.damaged = True
            rep.damage.append(
                f"{topic}: {sum(lost.values())} rows lost ("
                + ", ".join(f"{n} {LOSSY[k]}" for k, n in lost.items())
                + ")"
            )
    if any("damaged" in d for d in rep.dropped_per_topic.values()):
        rep.damaged = True
    spans = [(a, b) for a, b in sc.lost_spans if a is not None and b is not None]
    if spans:
        a = min(x for x, _ in spans) - epoch
        z = max(y for _, y in spans) - epoch
        if sc.open_end and sc.stats_t_end is not None:
            z = max(z, sc.stats_t_end - epoch)
        rep.lost_time_span_ns = (a, z)
        rep.lost_time_span_open = sc.open_end and sc.stats_t_end is None


def _finish(path: Path, sc: Scan, validate: bool) -> RecordingData:
    rep = ReadReport()
    _orphans(sc, rep)
    md = sc.metadata
    scenario_toml = sc.attachments.get(S.ATTACHMENT_NAME) or M.scenario_toml_of(md)
    epoch = _resolve_epoch(sc)
    fc = _filter_config(sc, rep)
    t_gyro_s = fc.t_gyro_s if fc is not None else None
    gyro_range = V.gyro_range_from_metadata(md)  # None: no range stated, nothing saturates
    _losses(sc, rep)

    channels: dict[str, ChannelData] = {}

    def toolkit(topic: str, acc: Any) -> None:
        spec = acc.spec
        dropped = rep.dropped_per_topic[topic]
        t = np.concatenate(acc.t) - epoch if acc.t else np.zeros(0, np.int64)
        v = np.concatenate(acc.v) if acc.v else np.zeros((0, len(spec.fields)))
        cd = ChannelData(spec, t, v)
        if validate and len(cd):
            cd, gaps = V.clean_channel(
                cd,
                t_gyro_s=t_gyro_s,
                dropped=dropped,
                issues=rep.issues,
                gyro_range_rad_s=gyro_range,
            )
            if gaps:
                rep.gaps[topic] = gaps
        channels[topic] = cd
        rep.messages_per_topic[topic] = len(cd)

    events, other, other_t = _topics(sc, rep, epoch, toolkit)
    if validate:
        sigma_n = fc.sigma_n if fc is not None else None
        rep.issues.extend(V.unit_warnings(channels, t_gyro_s=t_gyro_s, sigma_n=sigma_n))
    _close_report(sc, rep, epoch)
    return RecordingData(
        path=path,
        channels=channels,
        scenario_toml=scenario_toml,
        filter_config=fc,
        metadata=md,
        events=events,
        report=rep,
        total_messages=sc.total,
        epoch_ns=epoch,
        other_topics=other,
        other_t_ns=other_t,
    )


# --- the streaming reader ---------------------------------------------------------------------

#: scan order without a usable chunk index: a block is delivered once the file has given
#: messages this much later than its end (a file in time order never gives anything later)
LOOKAHEAD_S = 600.0
#: the channels whose span is :attr:`RecordingStream.time_span_ns`
SENSOR_TOPICS = (S.GYRO.topic, S.HORIZON.topic, S.SUN.topic, S.STAR_TRACKER.topic)
#: bytes of the mapped file read since the last time their pages were handed back
_RELEASE_BYTES = 8 << 20


def open_recording(path: Path, *, viewer_times: bool = True) -> RecordingStream:
    """Open the recording at ``path`` for reading block by block (:class:`RecordingStream`).

    The head (metadata, filter settings, epoch, the channel table) is read here; the data
    when :meth:`RecordingStream.blocks` is iterated. Raises InputError when nothing is
    readable (missing, empty, not MCAP), like :func:`read_recording`. ``viewer_times``:
    keep the viewer channels' log times (``other_t_ns``; False: counted only, so memory
    does not grow with the record).
    """
    return RecordingStream(Path(path), viewer_times=viewer_times)


class RecordingStream:
    """A recording read in time blocks with bounded memory: what :func:`read_recording`
    returns, delivered block by block.

    Known when opened: ``path``, ``scenario_toml``, ``filter_config``, ``metadata``,
    ``epoch_ns``, ``epoch_utc``, ``time_span_ns`` (the first and last log time of the
    sensor channels :data:`SENSOR_TOPICS`, ns since the epoch, from the summary's chunk and
    message indexes; None when the file has no usable summary) and ``message_counts``
    (per channel, as the summary states them). Complete once :meth:`blocks` is exhausted:
    ``report`` (:class:`ReadReport`), ``total_messages``, ``events``, ``other_topics``,
    ``other_t_ns``.

    How: the file is memory-mapped and scanned in file order exactly as
    :func:`read_recording` scans it (the same recovery of damaged chunks, the same counts);
    each chunk's rows are decoded as it is read, held until every row before the end of
    their block has been read, then cleaned (:mod:`.blockclean`: the same checks as the
    whole-file read) and delivered. When every row before a time has been read is known
    from the summary's chunk index (the chunks not yet read start later). A file without a
    usable index (damaged summary, chunks that do not match it, messages outside chunks)
    is taken to be in time order up to :data:`LOOKAHEAD_S`; a row that still arrives after
    its block was delivered is dropped and reported (``late``: a loss, exit code 3), never
    lost silently. Memory: about the rows of one block plus the calibration window
    (:data:`.blockclean.WINDOW_S`), one decompressed chunk, and the mapped pages of the
    recent part of the file (handed back as the scan moves on).

    The input is opened read-only and never modified; a file truncated by another process
    while it is read stops the process (SIGBUS of the mapping).
    """

    def __init__(self, path: Path, *, viewer_times: bool = True) -> None:
        self.path = Path(path)
        self._mm = _map(self.path)
        self._started = False
        self._closed = False
        b = self._mm
        sc = self._sc = Scan(wanted=None, viewer_times=viewer_times)
        summary, why = read_summary(b)
        if summary is not None:
            if summary.start != summary.stated_start:
                sc.issues.append(
                    f"the summary is {summary.start - summary.stated_start:+d} bytes from where "
                    "the footer says (bytes inserted or deleted before it); its CRC holds, so it "
                    "was used"
                )
            _use_summary(b, sc, summary)
        self._summary, self._why = summary, why
        self._steps = scan_steps(b, sc, summary)
        self._pos: int | None = None
        self._data_end: int | None = None
        # the head: every record before the first chunk (header, schemas, channels, metadata)
        self._advance(until_chunk=True)
        md = sc.metadata
        self.metadata: dict[str, dict[str, str]] = md
        self.scenario_toml: str | None = sc.attachments.get(S.ATTACHMENT_NAME) or (
            M.scenario_toml_of(md)
        )
        self.epoch_ns: int = _resolve_epoch(sc)
        self._fc_issues: list[str] = []
        rep0 = ReadReport()
        self.filter_config: FilterConfig | None = _filter_config(sc, rep0)
        self._fc_issues = rep0.issues
        self.time_span_ns: tuple[int, int] | None = self._time_span()
        if summary is not None:
            for ci in summary.chunks:  # read once above; ~1 kB a chunk held for nothing
                ci.message_index_offsets = {}
        #: messages per channel the summary's statistics state (before any cleaning; None
        #: without a usable summary): a replay can size its evaluation sample up front
        self.message_counts: dict[str, int] | None = (
            None
            if sc.stats_counts is None
            else {
                tp: int(sc.stats_counts.get(cid, 0))
                for cid, (_s, tp, _e) in sorted(sc.channels.items())
            }
        )
        self._gyro_range = V.gyro_range_from_metadata(md)
        # complete after blocks()
        self.report = ReadReport()
        self.total_messages = 0
        self.events: list[Event] = []
        self.other_topics: dict[str, int] = {}
        self.other_t_ns: dict[str, np.ndarray] = {}

    @property
    def epoch_utc(self) -> str:
        """The epoch as ISO 8601 UTC text (``1970-01-01T00:00:00Z`` for old recordings)."""
        return utc_of_ns(self.epoch_ns)

    def __enter__(self) -> RecordingStream:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Unmap the file (also when the blocks were not read to the end)."""
        if self._closed:
            return
        self._closed = True
        self._steps.close()
        try:
            self._mm.close()
        except BufferError:  # an array still views the mapping: it goes with the last one
            pass

    # -- the scan
    def _advance(self, until_chunk: bool = False) -> bool:
        """Read one top-level record (or, with ``until_chunk``, every record up to the first
        chunk); False at the end of the data section."""
        while True:
            if self._data_end is not None:
                return False
            if self._pos is not None and until_chunk and self._mm[self._pos] == R.OP_CHUNK:
                return True
            try:
                self._pos = next(self._steps)
            except StopIteration as done:
                self._data_end = int(done.value)
                return False
            if not until_chunk:
                return True

    def _time_span(self) -> tuple[int, int] | None:
        """First and last log time of the sensor channels from the summary's indexes."""
        sm = self._summary
        if sm is None or not sm.chunks:
            return None
        delta = sm.start - sm.stated_start
        cids = {cid for cid, (_s, tp, _e) in self._sc.channels.items() if tp in SENSOR_TOPICS}
        firsts: list[int] = []
        lasts: list[int] = []
        for cid in cids:
            have = [ci for ci in sm.chunks if cid in ci.message_index_offsets]
            for pick, out, key in ((min, firsts, "t0"), (max, lasts, "t1")):
                ranked = sorted(have, key=lambda ci: getattr(ci, key), reverse=pick is max)
                best: int | None = None
                for ci in ranked:  # chunks may overlap: go on while one could do better
                    edge = getattr(ci, key)
                    if best is not None and (edge > best if pick is min else edge < best):
                        break
                    off = ci.message_index_offsets[cid]
                    t = _index_times(self._mm, off, cid)
                    if t is None and delta:
                        t = _index_times(self._mm, off + delta, cid)
                    if t is not None and len(t):
                        v = int(pick(t))
                        best = v if best is None else pick(best, v)
                if best is not None:
                    out.append(best)
        if not firsts or not lasts:
            return None
        return min(firsts) - self.epoch_ns, max(lasts) - self.epoch_ns

    # -- blocks
    def blocks(self, block_s: float = 3600.0) -> Iterator[dict[str, ChannelData]]:
        """Every channel's clean rows in consecutive time blocks ``[t_lo, t_hi)`` of
        ``block_s`` seconds (edges at multiples of ``block_s`` since the epoch; blocks with
        no row at all are skipped). Every row at or before a block's last time is in that
        block or an earlier one; every toolkit channel of the file is in every block (empty
        when it has no row there). Concatenated, the blocks are :func:`read_recording`'s
        channels row for row (``math.inf``: one block). Reads the file once."""
        if self._started:
            raise RuntimeError(f"{self.path}: blocks() reads the file once; open it again")
        if not block_s > 0:
            raise ValueError(f"block_s must be > 0, got {block_s}")
        self._started = True
        return self._blocks(block_s)

    def _blocks(self, block_s: float) -> Iterator[dict[str, ChannelData]]:
        run = _BlockRun(self, block_s)
        b = self._mm
        released = 0
        while True:
            at = self._pos  # the record the scan reads now
            if not self._advance():
                break
            run.drain()
            run.index.step(at, self._pos)
            yield from run.ready()
            if self._pos is not None and self._pos - released > _RELEASE_BYTES:
                released = _release(b, released, self._pos - (1 << 20))
        # the end of the data section: what read_recording does after its scan
        sc, summary = self._sc, self._summary
        if summary is None:
            summary, why2 = read_summary(b, self._data_end)  # moved by bytes inserted before it?
            if summary is not None:
                sc.issues.append(
                    f"the summary is {summary.start - summary.stated_start:+d} bytes from where "
                    "the footer says (bytes inserted or deleted before it); its CRC holds, so it "
                    "was used"
                )
                _use_summary(b, sc, summary)
            elif self._why is not None:
                sc.lose(
                    f"no usable summary: {self._why}; the message counts come from the data section"
                )
        sc.retry_orphans()
        _check_chunk_index(sc, summary)
        self._summary = summary = None  # its chunk index (~1 kB per chunk): no longer needed
        run.drain()
        run.final = True
        yield from run.ready()
        run.finish()
        self.close()


class _BlockRun:
    """The state of one pass of :meth:`RecordingStream.blocks`."""

    def __init__(self, rs: RecordingStream, block_s: float) -> None:
        self.rs = rs
        self.sc = rs._sc
        self.block_ns = None if math.isinf(block_s) else max(1, round(block_s * NS_PER_S))
        self.final = False
        self.epoch = rs.epoch_ns
        self.cleaners: dict[str, ChannelCleaner] = {}
        self.pending: dict[str, _Rows] = {}
        self.late: dict[str, int] = {}
        self.hi_done: int | None = None  # the end of the last delivered block
        self.max_t: int | None = None  # the latest row time read (scan-order look-ahead)
        #: each channel's cleaned calibration window (its first WINDOW_S of rows)
        self.windows: dict[str, ChannelData] = {}
        self.index = _IndexBound(rs._mm, rs._summary, self.sc, self.epoch)

    # -- rows in
    def drain(self) -> None:
        """Move the rows the scan decoded since the last call into the pending blocks."""
        sc = self.sc
        for topic, acc in sc.by_topic.items():
            if acc.kind in ("pose", "frame") and len(acc.t) > 64:
                acc.t[:] = [np.concatenate(acc.t)]  # keep the list short
            if acc.kind != "toolkit" or not acc.t:
                continue
            ts, vs = acc.t, acc.v
            acc.t, acc.v = [], []
            t = np.concatenate(ts) - self.epoch if len(ts) > 1 else ts[0] - self.epoch
            v = np.concatenate(vs) if len(vs) > 1 else vs[0]
            if len(t):
                hi = int(t.max())
                self.max_t = hi if self.max_t is None else max(self.max_t, hi)
            cl = self.cleaners.get(topic)
            if cl is None:
                cl = self.cleaners[topic] = ChannelCleaner(
                    acc.spec, gyro_range_rad_s=self.rs._gyro_range
                )
            t, v = cl.admit(t, v)
            if self.hi_done is not None and len(t):
                late = t < self.hi_done
                if late.any():
                    self.late[topic] = self.late.get(topic, 0) + int(late.sum())
                    t, v = t[~late], v[~late]
            if len(t):
                rows = self.pending.get(topic)
                if rows is None:
                    rows = self.pending[topic] = _Rows()
                rows.add(t, v)

    def safe(self) -> float:
        """Every row earlier than this (ns since the epoch) has been read."""
        if self.final:
            return math.inf
        bound = self.index.bound()
        if bound is not None:
            return bound
        if self.max_t is None:
            return -math.inf
        return self.max_t - LOOKAHEAD_S * NS_PER_S

    # -- blocks out
    def _pending_min(self) -> int | None:
        mins = [r.t_min() for r in self.pending.values() if r.parts]
        return min(mins) if mins else None

    def ready(self) -> Iterator[dict[str, ChannelData]]:
        safe = self.safe()
        while True:
            t0 = self._pending_min()
            if t0 is None:
                return
            if self.block_ns is None:
                if not self.final:
                    return
                lo, hi = t0, math.inf
            else:
                lo = (t0 // self.block_ns) * self.block_ns
                if self.hi_done is not None:
                    lo = max(lo, self.hi_done)
                hi = lo + self.block_ns
            if hi > safe:
                return
            if not self._calibrated(hi, safe):
                return
            yield self._block(hi)
            self.hi_done = hi if not math.isinf(hi) else None

    def _calibrated(self, hi: float, safe: float) -> bool:
        """Calibrate every channel with rows before ``hi`` (its window read), if it can."""
        todo = [
            topic
            for topic, rows in self.pending.items()
            if not self.cleaners[topic].calibrated and rows.parts and rows.t_min() < hi
        ]
        window = WINDOW_S * NS_PER_S
        for topic in todo:
            cl = self.cleaners[topic]
            assert cl.t_min is not None
            if cl.t_min + window > safe:
                return False
        for topic in todo:
            cl = self.cleaners[topic]
            assert cl.t_min is not None
            end = cl.t_min + window
            t, v = self.pending[topic].all()
            w = t < end
            # the cleaned window: the unit checks look at it at the end
            self.windows[topic] = cl.calibrate(t[w], v[w])
        return True

    def _block(self, hi: float) -> dict[str, ChannelData]:
        out: dict[str, ChannelData] = {}
        for topic, spec in self._toolkit_channels():
            rows = self.pending.get(topic)
            got = rows.take_before(hi) if rows is not None else None
            if got is not None:
                out[topic] = self.cleaners[topic].clean(*got)
            else:
                out[topic] = ChannelData(
                    spec, np.zeros(0, np.int64), np.zeros((0, len(spec.fields)))
                )
        return out

    def _toolkit_channels(self) -> list[tuple[str, S.ChannelSpec]]:
        """The toolkit channels of the channel table known so far (table order)."""
        seen: dict[str, S.ChannelSpec] = {}
        for cid, (_sid, topic, _enc) in sorted(self.sc.channels.items()):
            acc = self.sc.by_topic.get(topic)
            kind = (acc.kind, acc.spec) if acc is not None else self.sc.kind_of(cid)
            if kind is not None and kind[0] == "toolkit" and topic not in seen:
                seen[topic] = kind[1]
        return list(seen.items())

    # -- the report
    def finish(self) -> None:
        rs, sc, epoch = self.rs, self.sc, self.epoch
        rep = ReadReport()
        _orphans(sc, rep)
        rep.issues.extend(rs._fc_issues)
        _losses(sc, rep)

        def toolkit(topic: str, acc: Any) -> None:
            dropped = rep.dropped_per_topic[topic]
            cl = self.cleaners.get(topic)
            if cl is None:
                rep.messages_per_topic[topic] = 0
                return
            gaps = cl.report(dropped, rep.issues)
            if gaps:
                rep.gaps[topic] = gaps
            late = self.late.get(topic, 0)
            if late:
                dropped["late"] = late
                rep.issues.append(
                    f"{topic}: {late} rows arrived after the block holding their time had been "
                    f"delivered (the file is out of time order beyond the reader's look-ahead of "
                    f"{LOOKAHEAD_S:g} s, or its chunk index is wrong); dropped: read_recording "
                    "keeps them"
                )
            rep.messages_per_topic[topic] = cl.rows_out

        rs.events, rs.other_topics, rs.other_t_ns = _topics(sc, rep, epoch, toolkit)
        # the wrong-unit heuristics on the calibration windows (the whole channels when
        # they are shorter than the window)
        fc = rs.filter_config
        windows = {k: self.windows[k] for k in rep.messages_per_topic if k in self.windows}
        rep.issues.extend(
            V.unit_warnings(
                windows,
                t_gyro_s=fc.t_gyro_s if fc is not None else None,
                sigma_n=fc.sigma_n if fc is not None else None,
            )
        )
        _close_report(sc, rep, epoch)
        rs.report = rep
        rs.total_messages = sc.total


class _Rows:
    """One channel's rows waiting for their block, in file order, as parts (one per
    chunk read); each part knows its time range and whether it is sorted, so taking the
    rows before a block's end is a slice for the usual, time-ordered part."""

    #: parts are merged (file order kept) beyond this many
    MAX_PARTS = 32

    def __init__(self) -> None:
        self.parts: list[tuple[np.ndarray, np.ndarray, int, int, bool]] = []

    @staticmethod
    def _part(t: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, int, int, bool]:
        srt = bool(len(t) < 2 or np.all(t[1:] >= t[:-1]))
        lo, hi = (int(t[0]), int(t[-1])) if srt else (int(t.min()), int(t.max()))
        return t, v, lo, hi, srt

    def add(self, t: np.ndarray, v: np.ndarray) -> None:
        self.parts.append(self._part(t, v))
        if len(self.parts) > self.MAX_PARTS:
            self.parts = [self._part(*self.all())]

    def t_min(self) -> int:
        return min(p[2] for p in self.parts)

    def all(self) -> tuple[np.ndarray, np.ndarray]:
        """Every row (file order)."""
        if len(self.parts) == 1:
            return self.parts[0][0], self.parts[0][1]
        return (
            np.concatenate([p[0] for p in self.parts]),
            np.concatenate([p[1] for p in self.parts]),
        )

    def take_before(self, hi: float) -> tuple[np.ndarray, np.ndarray] | None:
        """Remove and return the rows with t < ``hi`` (file order); None when there is none."""
        take_t, take_v, keep = [], [], []
        for part in self.parts:
            t, v, lo, top, srt = part
            if top < hi:
                take_t.append(t)
                take_v.append(v)
            elif lo >= hi:
                keep.append(part)
            elif srt:
                k = int(np.searchsorted(t, hi, side="left"))
                take_t.append(t[:k])
                take_v.append(v[:k])
                keep.append((t[k:], v[k:], int(t[k]), top, True))
            else:
                m = t < hi
                take_t.append(t[m])
                take_v.append(v[m])
                keep.append(self._part(t[~m], v[~m]))
        self.parts = keep
        if not take_t:
            return None
        if len(take_t) == 1:
            return take_t[0], take_v[0]
        return np.concatenate(take_t), np.concatenate(take_v)


class _IndexBound:
    """When every row before a time has been read, from the summary's chunk index: the
    earliest start time of the indexed chunks the scan has not passed yet."""

    def __init__(self, b: Any, sm: Any, sc: Scan, epoch: int) -> None:
        self.b, self.sc = b, sc
        self.ok = sm is not None and bool(sm.chunks)
        self.epoch = epoch
        if not self.ok:
            return
        self.delta = sm.start - sm.stated_start  # bytes inserted (+) or deleted before it
        chunks = sorted(sm.chunks, key=lambda ci: ci.offset)
        self.ends = [ci.offset + ci.length + max(self.delta, 0) for ci in chunks]
        self.at = {ci.offset: i for i, ci in enumerate(chunks)}
        self.heap = [(ci.t0, i) for i, ci in enumerate(chunks)]
        heapq.heapify(self.heap)
        self.passed = [False] * len(chunks)
        self.next = 0  # entries before this one are passed by position

    def step(self, at: int | None, pos: int | None) -> None:
        """The scan has read the record at ``at`` and everything before ``pos``."""
        if not self.ok or pos is None:
            return
        if self.sc.top_level_messages:
            self.ok = False  # messages outside chunks: the index does not bound them
            return
        if at is not None and self.b[at] == R.OP_CHUNK and _chunk_head_ok(self.b, at):
            i = self.at.get(at, self.at.get(at - self.delta))
            if i is None:
                self.ok = False  # a chunk the index does not list: the index is not the file's
                return
            self.passed[i] = True
        while self.next < len(self.ends) and self.ends[self.next] <= pos:
            self.passed[self.next] = True
            self.next += 1

    def bound(self) -> float | None:
        if not self.ok:
            return None
        while self.heap and self.passed[self.heap[0][1]]:
            heapq.heappop(self.heap)
        return self.heap[0][0] - self.epoch if self.heap else math.inf


def _index_times(b: Any, off: int, cid: int) -> np.ndarray | None:
    """The log times of a MessageIndex record at ``off`` (None when it is not one of ``cid``)."""
    try:
        op, s, e = R.record_at(b, off, len(b))
        if op != R.OP_MESSAGE_INDEX:
            return None
        got, ent = R.parse_message_index(b, s, e)
    except (RecordError, ValueError, struct.error):
        return None
    return ent["t"].astype(np.int64) if got == cid else None


def _map(path: Path) -> mmap.mmap:
    """The recording mapped read-only; InputError as :func:`_load` says it."""
    src = atomic.readable(path)
    if not src.exists():
        raise InputError(f"{path}: recording not found; check the path")
    if not src.is_file():
        raise InputError(f"{path}: not a file; give an .mcap recording")
    try:
        with open(src, "rb") as fh:  # read-only: the input is never modified
            size = os.fstat(fh.fileno()).st_size
            if not size:
                raise InputError(f"{path}: empty file; not an MCAP recording")
            mm = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if len(mm) < 8 or mm[:8] != R.MAGIC:
        mm.close()
        raise InputError(f"{path}: not an MCAP file (bad magic); give an .mcap recording")
    return mm


def _release(mm: mmap.mmap, start: int, stop: int) -> int:
    """Hand back the mapped pages of ``[start, stop)`` (they are read again if needed)."""
    page = mmap.PAGESIZE
    a = start - start % page
    z = stop - stop % page
    if z > a and hasattr(mm, "madvise"):
        with contextlib.suppress(OSError, ValueError):
            mm.madvise(mmap.MADV_DONTNEED, a, z - a)
        return z
    return start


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
