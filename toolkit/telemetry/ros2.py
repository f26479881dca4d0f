"""ROS 2 MCAP (CDR-encoded messages) -> toolkit recording channels.

Channels used:

- ``sensor_msgs/msg/Imu``: ``angular_velocity`` (rad/s, body frame) integrated to
  angle increments (trapezoid unless the mapping's ``[gyro].integration`` says
  otherwise);
- ``geometry_msgs/msg/QuaternionStamped`` or ``geometry_msgs/msg/PoseStamped``:
  the reference orientation (ROS orientations are the body relative to
  ``header.frame_id``, i.e. the toolkit's ``q_BI``, already scalar-last), used
  for the synthesized attitude sensor and as truth. Setting
  ``[ros2].reference_topic`` to the IMU topic uses the Imu's own ``orientation``
  (where ``orientation_covariance[0] != -1``).

The messages are decoded here rather than through mcap-ros2-support: each is a
few fixed-layout fields after a ``std_msgs/Header`` (int32 sec, uint32 nanosec,
string frame_id), in plain CDR (XCDR1, little or big endian, 8-byte alignment
of float64 counted from the end of the 4-byte encapsulation header).
``header.stamp`` gives the sample time (``[ros2].time_source = "log_time"``
uses the MCAP log time instead); times are int64 ns relative to the earliest one.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader

from toolkit.errors import InputError
from toolkit.telemetry.import_channels import (
    MD_GYRO_RANGE,
    ImportResult,
    Streams,
    base_metadata,
    build_channels,
    gyro_increments,
)
from toolkit.telemetry.import_mapping import ImportMapping

IMU = "sensor_msgs/msg/Imu"
QUAT_STAMPED = "geometry_msgs/msg/QuaternionStamped"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
ODOMETRY = "nav_msgs/msg/Odometry"
REFERENCE_TYPES = (QUAT_STAMPED, POSE_STAMPED)
NAVIGATION_TYPES = (ODOMETRY, POSE_STAMPED)


class CdrError(ValueError):
    """A payload that is not the expected plain-CDR message."""


def _body(data: bytes) -> tuple[memoryview, str]:
    if len(data) < 4:
        raise CdrError("shorter than the CDR encapsulation header")
    kind = data[1]
    if data[0] != 0 or kind not in (0, 1):
        raise CdrError(f"encapsulation {data[0]:#04x}{kind:02x} is not plain CDR (XCDR1)")
    return memoryview(data)[4:], "<" if kind == 1 else ">"


def _after_header(body: memoryview, end: str) -> tuple[int, int]:
    """(stamp in ns, offset just after std_msgs/Header) of a CDR body."""
    if len(body) < 12:
        raise CdrError("truncated header")
    sec, nsec, slen = struct.unpack_from(end + "iII", body, 0)
    pos = 12 + slen
    if slen > len(body) - 12:
        raise CdrError("frame_id runs past the end")
    return sec * 1_000_000_000 + nsec, pos


def _doubles(body: memoryview, end: str, pos: int, n: int) -> tuple[float, ...]:
    pos = (pos + 7) & ~7  # float64 aligned to 8 from the body start
    if pos + 8 * n > len(body):
        raise CdrError("truncated message")
    return struct.unpack_from(f"{end}{n}d", body, pos)


def decode_imu(data: bytes) -> tuple[int, tuple[float, ...], tuple[float, ...], float]:
    """(stamp ns, angular_velocity (3,), orientation xyzw (4,), orientation_covariance[0])."""
    body, end = _body(data)
    stamp, pos = _after_header(body, end)
    v = _doubles(body, end, pos, 4 + 9 + 3)
    return stamp, v[13:16], v[0:4], v[4]


def decode_quaternion_stamped(data: bytes) -> tuple[int, tuple[float, ...]]:
    """(stamp ns, quaternion xyzw)."""
    body, end = _body(data)
    stamp, pos = _after_header(body, end)
    return stamp, _doubles(body, end, pos, 4)


def _string(body: memoryview, end: str, pos: int) -> tuple[str, int]:
    """(text, offset after it) of a CDR string (uint32 length incl. the NUL, aligned to 4)."""
    pos = (pos + 3) & ~3
    if pos + 4 > len(body):
        raise CdrError("truncated string")
    (n,) = struct.unpack_from(end + "I", body, pos)
    if n > len(body) - pos - 4:
        raise CdrError("string runs past the end")
    return bytes(body[pos + 4 : pos + 4 + n]).rstrip(b"\0").decode("utf-8", "replace"), pos + 4 + n


def decode_odometry(
    data: bytes,
) -> tuple[int, str, str, tuple[float, ...], tuple[float, ...]]:
    """(stamp ns, frame_id, child_frame_id, pose position (3,) m, twist linear (3,) m/s)."""
    body, end = _body(data)
    if len(body) < 12:
        raise CdrError("truncated header")
    sec, nsec = struct.unpack_from(end + "iI", body, 0)
    frame, pos = _string(body, end, 8)
    child, pos = _string(body, end, pos)
    pose = _doubles(body, end, pos, 7 + 36)  # position, orientation, covariance
    pos = ((pos + 7) & ~7) + 8 * 43
    twist = _doubles(body, end, pos, 6)
    return sec * 1_000_000_000 + nsec, frame, child, pose[0:3], twist[0:3]


def decode_pose_position(data: bytes) -> tuple[int, tuple[float, ...]]:
    """(stamp ns, position (3,) m) of a PoseStamped."""
    body, end = _body(data)
    stamp, pos = _after_header(body, end)
    return stamp, _doubles(body, end, pos, 7)[0:3]


def decode_pose_stamped(data: bytes) -> tuple[int, tuple[float, ...]]:
    """(stamp ns, orientation xyzw); the position is not used."""
    body, end = _body(data)
    stamp, pos = _after_header(body, end)
    return stamp, _doubles(body, end, pos, 7)[3:7]


def _scan(
    path: Path, keep: tuple[str, ...]
) -> tuple[dict[str, str], set[str], dict[str, list], str]:
    """Read an MCAP file sequentially (no summary needed, so a truncated file still yields its
    complete records): {topic: schema name}, the schema encodings, {topic: [(log_time, payload), ...]} for channels
    whose schema is in ``keep``, and a note when reading stopped at damage ("" otherwise)."""
    schemas: dict[int, tuple[str, str]] = {}
    chan: dict[int, tuple[str, str]] = {}
    msgs: dict[str, list] = {}
    note = ""
    try:
        with open(path, "rb") as fh:
            for rec in StreamReader(fh, validate_crcs=True).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = (rec.name, rec.encoding)
                elif isinstance(rec, Channel):
                    name = schemas.get(rec.schema_id, ("", ""))[0]
                    chan[rec.id] = (rec.topic, name)
                    if name in keep:
                        msgs.setdefault(rec.topic, [])
                elif isinstance(rec, Message) and rec.channel_id in chan:
                    topic, name = chan[rec.channel_id]
                    if name in keep:
                        msgs[topic].append((rec.log_time, rec.data))
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc})") from None
    except Exception as exc:  # mcap raises several types for truncation and bad CRCs
        note = f"mcap: reading stopped at damage ({type(exc).__name__}: {exc}); the rest is lost"
    topics = {t: n for t, n in chan.values()}
    return topics, {e for _, e in schemas.values()}, msgs, note


def mcap_schema_encodings(path: Path) -> set[str]:
    """Schema encodings of an MCAP file (read sequentially; damage stops the scan)."""
    return _scan(path, ())[1]


def _pick(topics: dict[str, str], want: tuple[str, ...], given: str, what: str, path: Path) -> str:
    if given:
        if given not in topics:
            raise InputError(
                f"{path}: topic '{given}' ([ros2].{what}) is not in the file; topics: "
                f"{', '.join(f'{t} ({s})' for t, s in topics.items())}"
            )
        return given
    cand = [t for t, s in topics.items() if s in want]
    if len(cand) != 1:
        raise InputError(
            f"{path}: {'no' if not cand else 'more than one'} {' or '.join(want)} channel "
            f"({', '.join(cand) or 'none'}); name the one to use in the mapping's [ros2].{what}"
        )
    return cand[0]


def _sorted_unique(t: np.ndarray, v: np.ndarray, name: str, report: list[str]) -> tuple:
    order = np.argsort(t, kind="stable")
    t, v = t[order], v[order]
    keep = np.concatenate([[True], np.diff(t) > 0]) if len(t) else np.zeros(0, bool)
    if not np.all(order == np.arange(len(order))):
        report.append(f"{name}: stamps out of order; sorted by header stamp")
    if not keep.all():
        report.append(f"{name}: {int((~keep).sum())} messages repeat a stamp; dropped")
    return t[keep], v[keep], bool((~keep).any())


def _navigation(
    path: Path,
    topics: dict[str, str],
    msgs: dict[str, list],
    topic: str,
    use_log: bool,
    report: list[str],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, str, int]:
    """(t ns, r (K, 3) m, v (K, 3) m/s, description, undecodable count) of a position topic.

    Odometry: velocity from the twist when it is expressed in the pose's frame
    (``child_frame_id`` empty or equal to ``frame_id``; ROS gives the twist in the child
    frame otherwise); PoseStamped, or a twist in another frame: central differences of the
    positions (second order at the ends), exact for the orbit to (n dt)^2 / 6.
    """
    kind = topics[topic]
    t, r, v = [], [], []
    n_bad = 0
    frames: set[str] = set()
    twist_ok = kind == ODOMETRY
    for log_time, data in msgs.get(topic, []):
        try:
            if kind == ODOMETRY:
                stamp, frame, child, pos, lin = decode_odometry(data)
                frames.add(frame)
                twist_ok &= child in ("", frame)
                v.append(lin)
            else:
                stamp, pos = decode_pose_position(data)
        except CdrError:
            n_bad += 1
            continue
        t.append(log_time if use_log else stamp)
        r.append(pos)
    tt = np.asarray(t, dtype=np.int64)
    rr = np.asarray(r, dtype=float).reshape(-1, 3)
    order = np.argsort(tt, kind="stable")
    tt, rr = tt[order], rr[order]
    keep = np.concatenate([[True], np.diff(tt) > 0]) if len(tt) else np.zeros(0, bool)
    tt, rr = tt[keep], rr[keep]
    if twist_ok and len(v):
        vv = np.asarray(v, dtype=float).reshape(-1, 3)[order][keep]
        how = "velocity from the twist"
    else:
        if len(tt) < 3:
            raise InputError(
                f"{path}: navigation topic '{topic}' has {len(tt)} position(s); at least 3 are "
                "needed to form the velocity"
            )
        vv = np.gradient(rr, tt * 1e-9, axis=0, edge_order=2)
        how = "velocity from central differences of the positions" + (
            " (the twist is in the child frame)" if kind == ODOMETRY else ""
        )
    ok = np.all(np.isfinite(rr), axis=1) & np.all(np.isfinite(vv), axis=1)
    desc = f"ros2 topic {topic} ({kind}, frame {', '.join(sorted(frames)) or '?'} taken as ECI, m); {how}"
    return tt[ok], rr[ok], vv[ok], desc, n_bad


def convert_ros2(
    path: Path, mapping: ImportMapping, *, rng: np.random.Generator, seed: int
) -> ImportResult:
    """Convert a ROS 2 MCAP file with its mapping (pure: nothing is written)."""
    report: list[str] = []
    topics, _, msgs, note = _scan(path, (IMU, *REFERENCE_TYPES, ODOMETRY))
    damaged = bool(note)
    if note:
        report.append(note)
    r2 = mapping.ros2
    imu_topic = _pick(topics, (IMU,), r2.imu_topic, "imu_topic", path)
    nav_topic = ""
    if r2.navigation_topic:
        nav_topic = _pick(topics, NAVIGATION_TYPES, r2.navigation_topic, "navigation_topic", path)
        if topics[nav_topic] not in NAVIGATION_TYPES:
            raise InputError(
                f"{path}: [ros2].navigation_topic '{nav_topic}' is {topics[nav_topic]}; it must be "
                f"{' or '.join(NAVIGATION_TYPES)}"
            )
    elif any(s == ODOMETRY for s in topics.values()):
        nav_topic = _pick(topics, (ODOMETRY,), "", "navigation_topic", path)
    # the reference: a named topic (an Imu topic means its own orientation field), else
    # the only QuaternionStamped/PoseStamped channel (not the navigation topic), else none
    ref_topic = ""
    ref_cands = {t: s for t, s in topics.items() if t != nav_topic}
    if r2.reference_topic or any(s in REFERENCE_TYPES for s in ref_cands.values()):
        ref_topic = _pick(
            ref_cands if not r2.reference_topic else topics,
            REFERENCE_TYPES,
            r2.reference_topic,
            "reference_topic",
            path,
        )
    use_log = r2.time_source == "log_time"
    gyro_t, gyro_w, ref_t, ref_q = [], [], [], []
    n_in = n_bad = 0
    for log_time, data in msgs.get(imu_topic, []):
        n_in += 1
        try:
            stamp, w, q, qcov0 = decode_imu(data)
        except CdrError:
            n_bad += 1
            continue
        t = log_time if use_log else stamp
        gyro_t.append(t)
        gyro_w.append(w)
        if ref_topic == imu_topic and qcov0 != -1.0:
            ref_t.append(t)
            ref_q.append(q)
    if ref_topic and ref_topic != imu_topic:
        dec = (
            decode_pose_stamped if topics[ref_topic] == POSE_STAMPED else decode_quaternion_stamped
        )
        for log_time, data in msgs.get(ref_topic, []):
            n_in += 1
            try:
                stamp, q = dec(data)
            except CdrError:
                n_bad += 1
                continue
            ref_t.append(log_time if use_log else stamp)
            ref_q.append(q)
    nav = None
    if nav_topic:
        nt, nr, nv, ndesc, nbad = _navigation(path, topics, msgs, nav_topic, use_log, report)
        n_in += len(msgs.get(nav_topic, []))
        n_bad += nbad
        nav = (nt, nr, nv, ndesc)
    if n_bad:
        report.append(
            f"mcap: {n_bad} messages could not be decoded (not plain CDR or truncated); dropped"
        )
        damaged = True
    gt = np.asarray(gyro_t, dtype=np.int64)
    gw = np.asarray(gyro_w, dtype=float).reshape(-1, 3)
    rt = np.asarray(ref_t, dtype=np.int64)
    rq = np.asarray(ref_q, dtype=float).reshape(-1, 4)
    if len(gt) < 2:
        raise InputError(
            f"{path}: topic '{imu_topic}' has {len(gt)} decodable Imu messages; need two or more"
        )
    t0 = int(min(gt.min(), rt.min()) if len(rt) else gt.min())
    gt, gw, d1 = _sorted_unique(gt - t0, gw, imu_topic, report)
    gm = mapping.gyro
    rule = gm.integration if gm is not None else "trapezoid"
    range_rad_s = gm.range_rad_s if gm is not None else 0.0
    inc_t, inc, n_nan, n_sat = gyro_increments(gt, gw, rule, range_rad_s)
    if n_nan:
        report.append(
            f"{imu_topic}: {n_nan} messages with NaN angular velocity dropped; the increments they "
            "touch are left out (a gap the filters bridge)"
        )
        damaged = True
    if n_sat:
        report.append(
            f"{imu_topic}: {n_sat} samples at or beyond the range +-{range_rad_s:g} rad/s are "
            "saturated: dropped, the increments they touch are left out (a gap the filters bridge)"
        )
    report.append(
        f"gyro: {imu_topic} angular_velocity (rad/s) integrated to increments with the {rule} rule"
    )
    ref = None
    if len(rt):
        rt, rq, d2 = _sorted_unique(rt - t0, rq, ref_topic, report)
        damaged |= d2
        ref = rq
    elif ref_topic:
        report.append(f"reference: topic '{ref_topic}' gave no orientation")
    damaged |= d1
    if ref is None and mapping.attitude_sensor.source == "synthesized":
        # say what the bag lacks: the mapping's generic message would point at [reference],
        # which is a table key
        raise InputError(
            f"{path}: no reference attitude to synthesize the attitude sensor from: "
            + (
                f"topic '{ref_topic}' gave no orientation"
                if ref_topic
                else "no geometry_msgs QuaternionStamped or PoseStamped channel"
            )
            + f" (topics: {', '.join(f'{t} ({s})' for t, s in topics.items())}); record one, or "
            "name an Imu topic with a valid orientation as [ros2].reference_topic in a mapping"
        )

    md = base_metadata(path, "ros2-mcap", mapping, seed)
    md["import.gyro"] = f"{imu_topic}: angular_velocity integrated ({rule})"
    md["import.reference_topic"] = ref_topic or "(none)"
    md["import.time_source"] = r2.time_source
    md["import.t0_unix_ns"] = str(t0)
    if range_rad_s > 0:
        md[MD_GYRO_RANGE] = repr(range_rad_s)
    if n_sat:
        md["import.gyro_saturated_samples"] = str(n_sat)
    # ROS 2 stamps (header or log time) are ns since the Unix epoch, except simulated time,
    # which starts near 0: a start before 2001 is taken as no absolute time
    epoch = t0 if t0 >= 10**18 else None
    if epoch is None:
        report.append("time: the stamps start near 0 (simulated time?); no UTC epoch is known")
    streams = Streams(
        gyro_t_ns=inc_t,
        gyro_dtheta_B=inc,
        ref_t_ns=rt if ref is not None else np.zeros(0, np.int64),
        ref_q=ref,
        ref_frame=r2.reference_frame,
        ref_frame_key="[ros2].reference_frame",
        sensor_kind=mapping.attitude_sensor.kind,
        nav_t_ns=None if nav is None else nav[0] - t0,
        nav_r_m=None if nav is None else nav[1],
        nav_v_m_s=None if nav is None else nav[2],
        nav_source="" if nav is None else nav[3],
        epoch_ns=epoch,
    )
    channels, fc, pose_t, pose_q = build_channels(
        streams, mapping=mapping, rng=rng, metadata=md, report=report
    )
    md["import.report"] = "; ".join(report)
    return ImportResult(
        channels=channels,
        filter_config=fc,
        metadata=md,
        rows_in=n_in,
        report=report,
        damaged=damaged,
        epoch_ns=epoch,
        pose_t_ns=pose_t,
        pose_q_BL=pose_q,
    )
