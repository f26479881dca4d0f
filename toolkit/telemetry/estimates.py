"""Estimated attitudes for 3D viewers: a replay's filters as ``foxglove.FrameTransform`` in an MCAP.

``toolkit replay REC --estimates-mcap OUT.mcap`` writes, for every replayed filter, the
channel ``/estimate/<filter>/frame`` (parent ``lvlh``, child ``body_<filter>``;
:func:`toolkit.telemetry.writer.estimate_frame`) at every evaluation row of the replay,
and, when the recording has truth, ``/truth/frame`` (child ``body``) with ``/truth/pose``
as the recording itself carries them. Foxglove's 3D panel and Rerun's MCAP importer then
show truth and estimates side by side from one file (or next to the recording).

The rotation of each frame is ``q_BL``, the quaternion of ``C_BL = R1(roll) R2(pitch)
R3(yaw)`` (Euler 3-2-1 of B relative to L, docs/model.md, and the conventions contract of
:mod:`toolkit`), from the estimated angles ``est_{roll,pitch,yaw}_rad`` of the replay's
evaluation table and from the truth channel's ``roll_rad, pitch_rad, yaw_rad``.

Streaming: the evaluation table is read one Arrow IPC part (one replay block) at a time,
the truth from the parts the replay kept of it block by block (the recording is read once),
and the streams are merged in time order into :class:`~toolkit.telemetry.writer.RecordingWriter`
block by block, so memory stays at about one block whatever the recording's length.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import polars as pl
from numpy.typing import NDArray

from toolkit import AXES
from toolkit import rotations as rot
from toolkit.config import FilterConfig
from toolkit.telemetry.writer import RecordingWriter, estimate_frame

#: the evaluation-table columns an estimate frame is made of
EST_COLUMNS = ("t_ns", *(f"est_{a}_rad" for a in AXES))
#: the truth channel's Euler angle fields (B rel. L, rad)
TRUTH_FIELDS = tuple(f"{a}_rad" for a in AXES)
#: the key of the truth stream among the filters' streams
_TRUTH = ""

_Rows = tuple[NDArray[np.int64], NDArray[np.float64]]


@dataclass(frozen=True, slots=True)
class EstimatesWrite:
    """What :func:`write_estimates_mcap` wrote: messages per topic, file size (bytes), and
    the rows left out per stream (``truth`` or a filter name) because an angle was NaN."""

    path: Path
    messages_per_topic: dict[str, int]
    bytes: int
    skipped_rows: dict[str, int]


def q_BL_of_euler(euler_BL_rad: NDArray[np.float64]) -> NDArray[np.float64]:
    """(N, 4) scalar-last ``q_BL`` of (N, 3) Euler 3-2-1 angles [roll, pitch, yaw] (rad) of
    B relative to L: the quaternion of ``C_BL = R1(roll) R2(pitch) R3(yaw)`` (docs/model.md)."""
    e = np.asarray(euler_BL_rad, dtype=np.float64).reshape(-1, 3)
    if not len(e):
        return np.zeros((0, 4))
    return rot.dcm_to_quat(rot.euler321_to_dcm(e))


def _finite(
    t: NDArray[np.int64], e: NDArray[np.float64], skipped: dict[str, int], key: str
) -> _Rows:
    """The rows whose three angles are finite, as (t_ns, q_BL); the others are counted."""
    ok = np.all(np.isfinite(e), axis=1)
    if not ok.all():
        skipped[key] = skipped.get(key, 0) + int(np.count_nonzero(~ok))
        t, e = t[ok], e[ok]
    return t.astype(np.int64), q_BL_of_euler(e)


def _estimate_rows(parts: Sequence[Path], name: str, skipped: dict[str, int]) -> Iterator[_Rows]:
    """One filter's (t_ns, q_BL) per evaluation part, in the replay's (time) order."""
    for p in parts:
        df = pl.read_ipc(p, columns=list(EST_COLUMNS))
        e = np.column_stack([df[c].to_numpy().astype(np.float64) for c in EST_COLUMNS[1:]])
        yield _finite(df["t_ns"].to_numpy(), e, skipped, name)


def _truth_rows(parts: Sequence[Path], skipped: dict[str, int]) -> Iterator[_Rows]:
    """The truth's (t_ns, q_BL) per part: the truth rows the replay kept block by block
    (``t_ns`` and :data:`TRUTH_FIELDS`), so the recording is not read a second time."""
    for p in parts:
        df = pl.read_ipc(p, columns=["t_ns", *TRUTH_FIELDS])
        e = np.column_stack([df[c].to_numpy().astype(np.float64) for c in TRUTH_FIELDS])
        yield _finite(df["t_ns"].to_numpy(), e, skipped, "truth")


def _merged(streams: Mapping[str, Iterator[_Rows]]) -> Iterator[dict[str, _Rows]]:
    """Time-ordered streams -> blocks in global time order: each block holds, of every
    stream, its rows up to the earliest last-time buffered among the streams still going
    (so no later block has a row before an earlier block's last time)."""
    buf: dict[str, _Rows] = {}
    live = dict(streams)
    while True:
        for k in list(live):  # every live stream holds at least one row
            while k not in buf or not len(buf[k][0]):
                nxt = next(live[k], None)
                if nxt is None:
                    del live[k]
                    break
                t, q = nxt
                if k in buf and len(buf[k][0]):
                    t, q = np.concatenate([buf[k][0], t]), np.vstack([buf[k][1], q])
                buf[k] = (t, q)
        if not live:
            rest = {k: v for k, v in buf.items() if len(v[0])}
            if rest:
                yield rest
            return
        cut = min(int(buf[k][0][-1]) for k in live)
        out: dict[str, _Rows] = {}
        for k, (t, q) in buf.items():
            j = int(np.searchsorted(t, cut, side="right"))
            out[k] = (t[:j], q[:j])
            buf[k] = (t[j:], q[j:])
        yield out


def write_estimates_mcap(
    out: Path,
    recording: Path,
    eval_parts: Mapping[str, Sequence[Path]],
    truth_parts: Sequence[Path],
    *,
    epoch_ns: int,
    has_truth: bool,
    filter_config: FilterConfig | None = None,
) -> EstimatesWrite:
    """Write ``out``: ``/estimate/<filter>/frame`` for every filter of ``eval_parts`` (filter
    -> its evaluation table parts (Arrow IPC) in time order, columns ``t_ns`` and ``est_*_rad``), and
    ``/truth/frame`` + ``/truth/pose`` from the truth rows in ``truth_parts`` (Arrow IPC,
    ``t_ns`` and :data:`TRUTH_FIELDS`, in time order) when ``has_truth``; ``recording`` is
    the replayed file, named in the metadata.

    ``epoch_ns``: the recording's epoch (ns since 1970; the file's log times are
    ``epoch_ns + t_ns`` like the recording's, so both open together in a viewer).
    Written through
    :class:`RecordingWriter` (atomic: in the command's output set when there is one).
    Rows with a NaN angle are left out and counted in the result.
    """
    skipped: dict[str, int] = {}
    streams: dict[str, Iterator[_Rows]] = {
        n: _estimate_rows(parts, n, skipped) for n, parts in eval_parts.items()
    }
    if has_truth:
        streams[_TRUTH] = _truth_rows(truth_parts, skipped)
    meta = {
        "estimates.source": Path(recording).name,
        "estimates.filters": ",".join(eval_parts),
    }
    empty_t, empty_q = np.zeros(0, np.int64), np.zeros((0, 4))
    w = RecordingWriter(Path(out), filter_config=filter_config, metadata=meta, epoch_ns=epoch_ns)
    with w:
        # the first block fixes the channel table: every channel, empty where it has no row
        first = True
        for block in _merged(streams):
            frames = [
                estimate_frame(n, *block.get(n, (empty_t, empty_q)))
                for n in eval_parts
                if first or n in block
            ]
            truth = block.get(_TRUTH, (empty_t, empty_q) if first and has_truth else None)
            w.write_block(
                {},
                pose_t_ns=None if truth is None else truth[0],
                pose_q_BL=None if truth is None else truth[1],
                frames=frames,
            )
            first = False
        if first:  # nothing at all: still a file with the channel table
            w.write_block(
                {},
                pose_t_ns=empty_t if has_truth else None,
                pose_q_BL=empty_q if has_truth else None,
                frames=[estimate_frame(n, empty_t, empty_q) for n in eval_parts],
            )
        summary = w.close()
    return EstimatesWrite(
        path=Path(out),
        messages_per_topic=dict(summary.messages_per_topic),
        bytes=summary.bytes,
        skipped_rows=skipped,
    )


__all__ = ["EstimatesWrite", "q_BL_of_euler", "write_estimates_mcap"]
