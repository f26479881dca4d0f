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

import dataclasses
from collections.abc import Iterable, Mapping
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
from toolkit.telemetry.foxglove import Event
from toolkit.telemetry.recover import (  # noqa: F401  (re-exported: tests, benchmarks)
    Scan,
    _walk_records,
    decode_fixed,
    read_summary,
    scan,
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


def _finish(path: Path, sc: Scan, validate: bool) -> RecordingData:
    rep = ReadReport()
    for cid, k in sc.orphans.items():
        rep.unknown_topics[f"<channel id {cid}>"] = k
        sc.lose(f"{k} messages on channel id {cid}, which has no channel record; skipped")
    md = sc.metadata
    scenario_toml = sc.attachments.get(S.ATTACHMENT_NAME) or M.scenario_toml_of(md)
    epoch = _resolve_epoch(sc)
    fc = _filter_config(sc, rep)
    t_gyro_s = fc.t_gyro_s if fc is not None else None
    gyro_range = V.gyro_range_from_metadata(md)  # None: no range stated, nothing saturates
    _losses(sc, rep)

    channels: dict[str, ChannelData] = {}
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
    rep.dropped_per_topic = {k: v for k, v in rep.dropped_per_topic.items() if v}
    if validate:
        sigma_n = fc.sigma_n if fc is not None else None
        rep.issues.extend(V.unit_warnings(channels, t_gyro_s=t_gyro_s, sigma_n=sigma_n))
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
