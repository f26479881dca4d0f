"""The recording contract: channel topics, protobuf messages, fields with unit and frame.

Every toolkit message is a flat proto2 message of ``double`` (and one ``bool``)
fields, all always set, numbered from 1 in the order listed here. Because
proto2 serializes every set field, each message type has one fixed byte
layout, so whole channels are encoded and decoded as numpy arrays
(:func:`encode_rows`, :func:`decode_rows`); any payload that does not match
the layout (another writer, field order, unknown fields) falls back to the
protobuf runtime, so foreign but valid encodings still decode.

``log_time`` (= ``publish_time``) of every message is the sample time in ns
since the Unix epoch: the recording's epoch (metadata ``toolkit.time``) plus the
time since the epoch that :class:`ChannelData` holds. The field tables below are the documentation of
``recordings/README.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from numpy.typing import NDArray

PACKAGE = "toolkit.telemetry"
PROFILE = "toolkit"  # MCAP header profile
METADATA_NAME = "toolkit.scenario"  # metadata record: scenario tables (flattened) + versions
ATTACHMENT_NAME = "scenario.toml"  # the scenario TOML as an attachment
SCHEMA_VERSION = "2"  # 2: log_time is ns since the Unix epoch (toolkit.time)


@dataclass(frozen=True, slots=True)
class FieldSpec:
    name: str
    unit: str
    frame: str
    doc: str
    kind: str = "double"  # "double" or "bool"


@dataclass(frozen=True, slots=True)
class ChannelSpec:
    topic: str
    message: str  # protobuf message name inside PACKAGE
    fields: tuple[FieldSpec, ...]
    rate: str  # the [rates] key (or description) that sets its rate
    doc: str
    required_for_replay: bool = False

    @property
    def full_name(self) -> str:
        return f"{PACKAGE}.{self.message}"

    @property
    def field_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.fields)


def _xyz(prefix: str, unit: str, frame: str, doc: str) -> tuple[FieldSpec, ...]:
    return tuple(FieldSpec(f"{prefix}_{a}{_u(unit)}", unit, frame, f"{doc} ({a})") for a in "xyz")


def _u(unit: str) -> str:
    return {
        "rad": "_rad",
        "rad/s": "_rad_s",
        "m": "_m",
        "m/s": "_m_s",
        "N m": "_Nm",
        "N m s": "_Nms",
        "1": "",
    }[unit]


def _quat(prefix: str, frame: str, doc: str) -> tuple[FieldSpec, ...]:
    return tuple(
        FieldSpec(f"{prefix}_{c}", "1", frame, f"{doc} ({c}, scalar-last)") for c in "xyzw"
    )


GYRO = ChannelSpec(
    topic="/sensors/gyro",
    message="GyroIncrement",
    fields=_xyz(
        "dtheta",
        "rad",
        "B",
        "rate-integrating gyro angle increment over the gyro period ending at log_time",
    ),
    rate="rates.gyro_hz",
    doc="Rate-integrating gyro output phi_k (eq. 1): angle increment, bias, noise and readout error included.",
    required_for_replay=True,
)
HORIZON = ChannelSpec(
    topic="/sensors/horizon",
    message="HorizonSensor",
    fields=(
        FieldSpec(
            "roll_rad", "rad", "B rel. L", "measured roll (3-2-1 Euler angle of B relative to LVLH)"
        ),
        FieldSpec(
            "pitch_rad",
            "rad",
            "B rel. L",
            "measured pitch (3-2-1 Euler angle of B relative to LVLH)",
        ),
    ),
    rate="rates.attitude_sensor_hz",
    doc="Horizon sensors: roll and pitch with white noise sigma_roll, sigma_pitch.",
    required_for_replay=True,
)
SUN = ChannelSpec(
    topic="/sensors/sun",
    message="SunSensor",
    fields=(
        FieldSpec(
            "yaw_rad", "rad", "B rel. L", "measured yaw (3-2-1 Euler angle of B relative to LVLH)"
        ),
    ),
    rate="rates.attitude_sensor_hz (no samples in eclipse or outages)",
    doc="Sun sensor: yaw with white noise sigma_yaw; silent in eclipse.",
    required_for_replay=False,
)
NAVIGATION = ChannelSpec(
    topic="/navigation",
    message="Navigation",
    fields=_xyz("r", "m", "I", "position") + _xyz("v", "m/s", "I", "velocity"),
    rate="rates.navigation_hz",
    doc="Navigation solution (ECI position and velocity); defines LVLH (z = -r_hat, y = -h_hat).",
    required_for_replay=True,
)
TRUTH = ChannelSpec(
    topic="/truth/state",
    message="TruthState",
    fields=(
        _quat("q_BI", "B rel. I", "true attitude quaternion q_BI")
        + _xyz("omega_BI_B", "rad/s", "B", "true body rate relative to ECI")
        + _xyz("gyro_bias", "rad/s", "B", "true gyro bias b_k")
        + (
            FieldSpec("roll_rad", "rad", "B rel. L", "true roll"),
            FieldSpec("pitch_rad", "rad", "B rel. L", "true pitch"),
            FieldSpec("yaw_rad", "rad", "B rel. L", "true yaw"),
        )
        + _xyz("h_total_I", "N m s", "I", "total angular momentum (body + wheels) in ECI")
        + (
            FieldSpec(
                "in_eclipse",
                "1",
                "-",
                "true while the sun sensor has no sun (shadow or outage)",
                "bool",
            ),
        )
    ),
    rate="rates.truth_hz",
    doc="Simulation truth; optional for replay (errors, NEES only when present).",
)
ONBOARD = ChannelSpec(
    topic="/onboard/estimate",
    message="OnboardEstimate",
    fields=(
        _quat("q_BI", "B rel. I", "on-board estimate of q_BI")
        + (
            FieldSpec("roll_rad", "rad", "B rel. L", "estimated roll"),
            FieldSpec("pitch_rad", "rad", "B rel. L", "estimated pitch"),
            FieldSpec("yaw_rad", "rad", "B rel. L", "estimated yaw"),
        )
        + _xyz("gyro_bias", "rad/s", "B", "estimated gyro bias")
        + _xyz(
            "omega_BI_B",
            "rad/s",
            "B",
            "rate estimate fed to the controller (low-pass filtered when enabled)",
        )
    ),
    rate="rates.control_hz",
    doc="The estimate that closed the loop (ideal = truth, or the steady-state KF).",
)
ACTUATORS = ChannelSpec(
    topic="/control/actuators",
    message="ControlActuators",
    fields=_xyz("torque", "N m", "B", "commanded control torque g_con (held until the next tick)")
    + _xyz("wheel_momentum", "N m s", "B", "reaction-wheel momentum h_wheels"),
    rate="rates.control_hz",
    doc="PID control torque (eq. 38) and wheel momentum.",
)

STAR_TRACKER = ChannelSpec(
    topic="/sensors/star_tracker",
    message="StarTracker",
    fields=_quat("q_BI", "B rel. I", "measured attitude quaternion q_BI (star tracker)"),
    rate="the source's star-tracker rate (imports)",
    doc="Star tracker: attitude of B relative to ECI, scalar-last, with white body-axis noise sigma_n.",
    required_for_replay=False,
)

#: toolkit channels in recording order (new channels are appended: the field numbers and the
#: order of the existing messages stay as they were)
CHANNELS: tuple[ChannelSpec, ...] = (
    GYRO,
    HORIZON,
    SUN,
    NAVIGATION,
    TRUTH,
    ONBOARD,
    ACTUATORS,
    STAR_TRACKER,
)
BY_TOPIC: dict[str, ChannelSpec] = {c.topic: c for c in CHANNELS}
BY_MESSAGE: dict[str, ChannelSpec] = {c.full_name: c for c in CHANNELS}

#: foreign-schema channels the writer adds for other viewers
POSE_TOPIC = (
    "/truth/pose"  # foxglove.PoseInFrame: attitude of B in frame "lvlh" (orientation = q_BL)
)
EVENTS_TOPIC = "/events"  # foxglove.Log: eclipse entry/exit, outages, start/end
#: foxglove.FrameTransform: the truth body frame "body" in "lvlh" (rotation = q_BL)
FRAME_TOPIC = "/truth/frame"


def estimate_frame_topic(filter_name: str) -> str:
    """The optional channel of a filter's estimated attitude (foxglove.FrameTransform)."""
    return f"/estimate/{filter_name}/frame"


# --- protobuf descriptors, built in code (no protoc needed) ----------------------------------


def _file_descriptor() -> descriptor_pb2.FileDescriptorProto:
    fd = descriptor_pb2.FileDescriptorProto(
        name="toolkit/telemetry.proto", package=PACKAGE, syntax="proto2"
    )
    for ch in CHANNELS:
        m = fd.message_type.add(name=ch.message)
        for i, f in enumerate(ch.fields, start=1):
            m.field.add(
                name=f.name,
                number=i,
                label=descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL,
                type=(
                    descriptor_pb2.FieldDescriptorProto.TYPE_BOOL
                    if f.kind == "bool"
                    else descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE
                ),
            )
    return fd


FILE_DESCRIPTOR: descriptor_pb2.FileDescriptorProto = _file_descriptor()
_POOL = descriptor_pool.DescriptorPool()
_POOL.Add(FILE_DESCRIPTOR)


def message_class(ch: ChannelSpec) -> type:
    """The protobuf message class of a toolkit channel."""
    return message_factory.GetMessageClass(_POOL.FindMessageTypeByName(ch.full_name))


def schema_data(ch: ChannelSpec) -> bytes:
    """Serialized ``FileDescriptorSet`` for the channel's MCAP schema record."""
    fds = descriptor_pb2.FileDescriptorSet()
    fds.file.append(FILE_DESCRIPTOR)
    return fds.SerializeToString()


# --- fixed-layout codec -------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Layout:
    """Byte layout of a message with every field set: tag bytes and value offsets."""

    size: int
    tag_mask: NDArray[np.bool_]  # bytes that hold tags (compared against `template`)
    template: NDArray[np.uint8]
    offsets: tuple[int, ...]  # value offset per field
    kinds: tuple[str, ...]


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def layout(ch: ChannelSpec) -> Layout:
    buf = bytearray()
    mask: list[bool] = []
    offsets: list[int] = []
    for i, f in enumerate(ch.fields, start=1):
        tag = _varint((i << 3) | (0 if f.kind == "bool" else 1))
        buf += tag
        mask += [True] * len(tag)
        offsets.append(len(buf))
        n = 1 if f.kind == "bool" else 8
        buf += b"\0" * n
        mask += [False] * n
    return Layout(
        size=len(buf),
        tag_mask=np.array(mask, dtype=bool),
        template=np.frombuffer(bytes(buf), dtype=np.uint8).copy(),
        offsets=tuple(offsets),
        kinds=tuple(f.kind for f in ch.fields),
    )


LAYOUTS: dict[str, Layout] = {c.topic: layout(c) for c in CHANNELS}


def encode_rows(ch: ChannelSpec, values: NDArray[np.float64]) -> NDArray[np.uint8]:
    """Encode ``values`` (N, n_fields) into N fixed-layout payloads, shape (N, size).

    Byte-identical to ``message_class(ch)(**fields).SerializeToString()``.
    """
    lay = LAYOUTS[ch.topic]
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 2 or values.shape[1] != len(ch.fields):
        raise ValueError(f"{ch.topic}: expected (N, {len(ch.fields)}) values, got {values.shape}")
    n = values.shape[0]
    out = np.broadcast_to(lay.template, (n, lay.size)).copy()
    for j, (off, kind) in enumerate(zip(lay.offsets, lay.kinds, strict=True)):
        if kind == "bool":
            out[:, off] = values[:, j] != 0
        else:
            out[:, off : off + 8] = values[:, j].astype("<f8").view(np.uint8).reshape(n, 8)
    return out


def decode_rows(
    ch: ChannelSpec, payloads: list[bytes]
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Decode payloads into (N, n_fields) float64 and a per-row ``ok`` flag.

    Rows that fail to parse (or miss a field) are NaN with ``ok`` False; the
    caller counts and reports them.
    """
    lay = LAYOUTS[ch.topic]
    n = len(payloads)
    out = np.full((n, len(ch.fields)), np.nan)
    ok = np.zeros(n, dtype=bool)
    if n == 0:
        return out, ok
    lengths = np.fromiter((len(p) for p in payloads), dtype=np.int64, count=n)
    fixed = lengths == lay.size
    if fixed.any():
        idx = np.flatnonzero(fixed)
        raw = np.frombuffer(b"".join(payloads[i] for i in idx), dtype=np.uint8).reshape(
            -1, lay.size
        )
        tags_ok = np.all(raw[:, lay.tag_mask] == lay.template[lay.tag_mask], axis=1)
        good = idx[tags_ok]
        rg = raw[tags_ok]
        for j, (off, kind) in enumerate(zip(lay.offsets, lay.kinds, strict=True)):
            if kind == "bool":
                out[good, j] = (rg[:, off] != 0).astype(np.float64)
            else:
                out[good, j] = np.ascontiguousarray(rg[:, off : off + 8]).view("<f8")[:, 0]
        ok[good] = True
        fixed[idx[~tags_ok]] = False
    slow = np.flatnonzero(~ok)
    if slow.size:
        cls = message_class(ch)
        names = ch.field_names
        for i in slow:
            msg = cls()
            try:
                msg.ParseFromString(payloads[i])
            except Exception:  # protobuf raises DecodeError and others; the row is reported lost
                continue
            if all(msg.HasField(nm) for nm in names):
                out[i] = [float(getattr(msg, nm)) for nm in names]
                ok[i] = True
    return out, ok


def encode_one(ch: ChannelSpec, values: list[float]) -> bytes:
    """One payload (slow path; tests compare it with :func:`encode_rows`)."""
    cls = message_class(ch)
    kw = {}
    for f, v in zip(ch.fields, values, strict=True):
        kw[f.name] = bool(v) if f.kind == "bool" else float(v)
    return cls(**kw).SerializeToString()


@dataclass(slots=True)
class ChannelData:
    """One channel as arrays: the contract between simulator, writer, reader and replay.

    ``t_ns`` int64 (N,) log times in ns since the scenario epoch, ascending;
    ``values`` float64 (N, n_fields) in the field order of the channel's spec
    (bools as 0.0/1.0). ``col("roll_rad")`` returns one column.
    """

    spec: ChannelSpec
    t_ns: NDArray[np.int64]
    values: NDArray[np.float64]
    notes: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.t_ns = np.asarray(self.t_ns, dtype=np.int64)
        vals = np.asarray(self.values, dtype=np.float64)
        # an empty channel (every row dropped) keeps its field count: reshape(0, -1) cannot
        self.values = vals.reshape(len(self.t_ns), -1 if vals.size else len(self.spec.fields))
        if self.values.shape[1] != len(self.spec.fields):
            raise ValueError(
                f"{self.spec.topic}: {self.values.shape[1]} value columns for {len(self.spec.fields)} fields"
            )

    def __len__(self) -> int:
        return len(self.t_ns)

    @property
    def topic(self) -> str:
        return self.spec.topic

    def col(self, name: str) -> NDArray[np.float64]:
        return self.values[:, self.spec.field_names.index(name)]

    def cols(self, *names: str) -> NDArray[np.float64]:
        idx = [self.spec.field_names.index(n) for n in names]
        return self.values[:, idx]

    @property
    def t_s(self) -> NDArray[np.float64]:
        return self.t_ns * 1e-9
