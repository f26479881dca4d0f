"""The viewer-facing channels: foxglove message payloads and their schemas.

The toolkit's own channels use the messages of :mod:`.schema`; for Rerun's and
Foxglove's MCAP importers the writer adds the truth attitude and the events as
foxglove messages (``foxglove_schemas_protobuf``). Encoders and decoders of
those payloads live here, shared by the writer and the reader.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from toolkit import NS_PER_S

POSE_SCHEMA = "foxglove.PoseInFrame"
FRAME_SCHEMA = "foxglove.FrameTransform"
LOG_SCHEMA = "foxglove.Log"
#: frame id of the truth pose and the parent of every frame transform (LVLH)
POSE_FRAME_ID = "lvlh"
#: the truth body frame (child of "lvlh"); an estimate's body frame is "body_<filter>"
BODY_FRAME_ID = "body"

#: foxglove.Log levels (Log.Level enum values)
LOG_LEVELS: dict[str, int] = {
    "unknown": 0,
    "debug": 1,
    "info": 2,
    "warning": 3,
    "error": 4,
    "fatal": 5,
}
LEVEL_NAMES: dict[int, str] = {v: k for k, v in LOG_LEVELS.items()}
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


def level_value(level: str) -> int:
    """foxglove.Log level of a level name (aliases like ``warn`` accepted; else 0, unknown)."""
    lv = str(level).strip().lower()
    lv = _LEVEL_ALIASES.get(lv, lv)
    return LOG_LEVELS.get(lv, 0)


def _stamp(m: Any, t_ns: int) -> None:
    m.seconds, m.nanos = divmod(int(t_ns), NS_PER_S)


def pose_payloads(t_ns: NDArray[np.int64], q_BL: NDArray[np.float64]) -> list[bytes]:
    """foxglove.PoseInFrame payloads: frame "lvlh", position 0, orientation q_BL (x, y, z, w)."""
    from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame

    out = []
    for t, (x, y, z, w) in zip(t_ns.tolist(), q_BL.tolist(), strict=True):
        m = PoseInFrame(frame_id=POSE_FRAME_ID)
        _stamp(m.timestamp, t)
        m.pose.position.SetInParent()  # explicit zero position (proto3 omits zero doubles)
        o = m.pose.orientation
        o.x, o.y, o.z, o.w = x, y, z, w
        out.append(m.SerializeToString())
    return out


def frame_payloads(
    t_ns: NDArray[np.int64], q_BL: NDArray[np.float64], child_frame_id: str
) -> list[bytes]:
    """foxglove.FrameTransform payloads: parent "lvlh", ``child_frame_id``, no translation.

    ``rotation`` = q_BL (x, y, z, w): with the toolkit's passive quaternions, q_BL read as
    an active rotation maps body axes into LVLH (C_LB), which is what a transform from
    the parent "lvlh" to the child frame means to Foxglove and Rerun (a test checks the
    body x axis lands where C_BL says).
    """
    from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform

    out = []
    for t, (x, y, z, w) in zip(t_ns.tolist(), q_BL.tolist(), strict=True):
        m = FrameTransform(parent_frame_id=POSE_FRAME_ID, child_frame_id=child_frame_id)
        _stamp(m.timestamp, t)
        m.translation.SetInParent()  # explicit zero translation
        r = m.rotation
        r.x, r.y, r.z, r.w = x, y, z, w
        out.append(m.SerializeToString())
    return out


def decode_frame(payload: bytes) -> tuple[str, str, tuple[float, float, float, float]]:
    """(parent, child, rotation x y z w) of a foxglove.FrameTransform payload."""
    from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform

    m = FrameTransform()
    m.ParseFromString(payload)
    r = m.rotation
    return m.parent_frame_id, m.child_frame_id, (r.x, r.y, r.z, r.w)


def event_payloads(events: Sequence[EventLike], t_ns: Sequence[int] | None = None) -> list[bytes]:
    """foxglove.Log payloads (name "toolkit"); ``t_ns`` overrides each event's stamp."""
    from foxglove_schemas_protobuf.Log_pb2 import Log

    stamps = [int(e.t_ns) for e in events] if t_ns is None else [int(t) for t in t_ns]
    out = []
    for e, t in zip(events, stamps, strict=True):
        m = Log(level=level_value(e.level), message=str(e.text), name="toolkit")
        _stamp(m.timestamp, t)
        out.append(m.SerializeToString())
    return out


def decode_event(payload: bytes, t_ns: int) -> Event:
    """The Event of a foxglove.Log payload logged at ``t_ns``; raises on a corrupt payload."""
    from foxglove_schemas_protobuf.Log_pb2 import Log

    m = Log()
    m.ParseFromString(payload)
    return Event(int(t_ns), LEVEL_NAMES.get(int(m.level), "unknown"), m.message)


def schema_data(cls: Any) -> bytes:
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
