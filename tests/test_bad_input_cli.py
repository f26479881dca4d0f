"""Bad input through the real CLI (``toolkit.cli.main``): exit code, one stderr line naming
the file/channel/key, and the input unchanged (DESIGN.md, "Exit codes and errors").

Inputs are made from the golden 60 s recording (damaged bytes, channels removed or
corrupted by rewriting with the writer) and small foreign files written with the ``mcap``
library. Every case fails or reads before the filters run, except the one exit-3 replay.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import struct
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import Writer

from toolkit.cli import main
from toolkit.telemetry import schema as S
from toolkit.telemetry.reader import read_recording
from toolkit.telemetry.writer import write_recording

GOLDEN = Path(__file__).parent / "data" / "golden_paper_60s.mcap"
MAPPING = (
    Path(__file__).parents[1] / "toolkit" / "telemetry" / "mappings" / "broad.toml"
).read_text()
CSV_HEAD = "time_s,imu_gyr_x,imu_gyr_y,imu_gyr_z,opt_quat_w,opt_quat_x,opt_quat_y,opt_quat_z"


def _csv(n: int = 300) -> str:
    return CSV_HEAD + "\n" + "".join(f"{k * 0.01:.2f},0.01,0,0,1,0,0,0\n" for k in range(n))


def _rewrite(path: Path, edit: Callable[[dict[str, S.ChannelData]], None]) -> None:
    """The golden recording rewritten by the toolkit writer after ``edit`` changed its channels."""
    d = read_recording(GOLDEN, validate=False)
    ch = dict(d.channels)
    edit(ch)
    write_recording(path, ch, scenario_toml=d.scenario_toml, filter_config=d.filter_config)


def _with(topic: str, *, t=None, v=None) -> Callable[[dict], None]:
    def edit(ch: dict[str, S.ChannelData]) -> None:
        c = ch[topic]
        vals = c.values.copy() if v is None else v(c.values.copy())
        ch[topic] = S.ChannelData(c.spec, c.t_ns if t is None else t(c.t_ns), vals)

    return edit


def _nan_rows(v: np.ndarray) -> np.ndarray:
    v[100:110] = np.nan
    return v


def _flip(b: bytes, at: int, n: int = 16) -> bytes:
    x = bytearray(b)
    for i in range(at, at + n):
        x[i] ^= 0xFF
    return bytes(x)


def _first(b: bytes, opcode: int) -> tuple[int, int]:
    """(offset, record length) of the first data-section record with ``opcode``."""
    pos = 8
    while True:
        op, ln = struct.unpack_from("<BQ", b, pos)
        if op == opcode:
            return pos, 9 + ln
        pos += 9 + ln


def _json_mcap(path: Path, topics: tuple[str, ...] = ("/imu",)) -> None:
    """Another tool's MCAP: JSON messages written by the mcap library's own Writer."""
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="another tool")
        sid = w.register_schema("Imu", "jsonschema", b'{"type": "object"}')
        for topic in topics:
            cid = w.register_channel(topic, "json", sid)
            for k in range(20):
                w.add_message(cid, k * 10**8, b'{"wx": 0.1}', k * 10**8)
        w.finish()


def _ros2_imu_only(path: Path) -> None:
    sys.path.insert(0, str(Path(__file__).parent))
    from test_import_ros2 import IMU_DEF, T0_NS, cdr_imu

    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2", library="test")
        sid = w.register_schema("sensor_msgs/msg/Imu", "ros2msg", IMU_DEF.encode())
        cid = w.register_channel("/imu/data", "cdr", sid)
        for k in range(50):
            t = T0_NS + k * 10_000_000
            w.add_message(cid, t, cdr_imu(t, (0.01, 0.0, 0.0)), t)
        w.finish()


def _bytes(fn: Callable[[bytes], bytes]) -> Callable[[Path], None]:
    return lambda p: p.write_bytes(fn(GOLDEN.read_bytes()))


def _chunk_flip(b: bytes) -> bytes:
    off, ln = _first(b, 0x06)
    return _flip(b, off + ln // 2)


def _summary_flip(b: bytes) -> bytes:
    sstart = struct.unpack_from("<Q", b, len(b) - 8 - 29 + 9)[0]
    return _flip(b, (sstart + len(b) - 37) // 2)


# (id, input name, make(path), argv with {in} and {tmp}, exit code, stderr fragment or None)
CASES = [
    # damaged bytes: info reports what was lost (exit 3); replay says nothing is left (exit 2)
    ("truncated-header", "a.mcap", _bytes(lambda b: b[:100]), ["info", "{in}"], 3, None),
    (
        "replay-truncated-inside-chunk",
        "a.mcap",
        _bytes(lambda b: b[: len(b) // 2]),
        ["replay", "{in}", "-q", "-o", "{tmp}/o.rrd"],
        3,  # the check groups before the cut are kept: a partial replay
        None,
    ),
    (
        "replay-corrupt-only-chunk",
        "a.mcap",
        _bytes(_chunk_flip),
        ["replay", "{in}", "-q", "-o", "{tmp}/o.rrd"],
        3,  # the chunk's intact check groups are kept: a partial replay
        None,
    ),
    ("info-corrupt-summary", "a.mcap", _bytes(_summary_flip), ["info", "{in}"], 3, None),
    (
        "info-corrupt-footer",
        "a.mcap",
        _bytes(lambda b: _flip(b, len(b) - 8 - 29 + 5, 8)),
        ["info", "{in}"],
        3,
        None,
    ),
    (
        "info-corrupt-schema-record",  # the summary's copy is intact: nothing is lost
        "a.mcap",
        _bytes(lambda b: _flip(b, _first(b, 0x03)[0] + 600, 8)),
        ["info", "{in}"],
        0,
        None,
    ),
    (
        "replay-zero-filled",
        "a.mcap",
        _bytes(lambda b: b[:8] + bytes(len(b) - 8)),
        ["replay", "{in}", "-q", "-o", "{tmp}/o.rrd"],
        2,
        "expected the header record",
    ),
    # missing or unusable channels
    (
        "replay-without-horizon",
        "a.mcap",
        lambda p: _rewrite(p, lambda ch: ch.pop(S.HORIZON.topic)),
        ["replay", "{in}", "-q", "-o", "{tmp}/o.rrd"],
        2,
        "channel /sensors/horizon is missing; the file has /sensors/gyro (600)",
    ),
    (
        "replay-only-truth",
        "a.mcap",
        lambda p: _rewrite(
            p, lambda ch: [ch.pop(t) for t in list(ch) if t != S.TRUTH.topic] and None
        ),
        ["replay", "{in}", "-q", "-o", "{tmp}/o.rrd"],
        2,
        "channel /sensors/gyro is missing; the file has /truth/state (61)",
    ),
    (
        "replay-all-gyro-nan",
        "a.mcap",
        lambda p: _rewrite(p, _with(S.GYRO.topic, v=lambda v: v * np.nan)),
        ["replay", "{in}", "-q", "-o", "{tmp}/o.rrd"],
        2,
        "channel /sensors/gyro has no usable row (all dropped: 600 nan)",
    ),
    (
        "replay-navigation-all-zero",
        "a.mcap",
        lambda p: _rewrite(p, _with(S.NAVIGATION.topic, v=lambda v: v * 0.0)),
        ["replay", "{in}", "-q", "-o", "{tmp}/o.rrd"],
        2,
        "channel /navigation has no usable row (all dropped: 61 impossible)",
    ),
    (
        "replay-one-gyro-sample",
        "a.mcap",
        lambda p: _rewrite(
            p, lambda ch: ch.update({S.GYRO.topic: S.ChannelData(S.GYRO, [10**8], [[0, 0, 0]])})
        ),
        ["replay", "{in}", "-q", "-o", "{tmp}/o.rrd"],
        2,
        "channel /sensors/gyro has 1 increment; replay needs at least two",
    ),
    (
        "replay-gyro-and-horizon-disjoint",
        "a.mcap",
        lambda p: _rewrite(p, _with(S.GYRO.topic, t=lambda t: t + 120 * 10**9)),
        ["replay", "{in}", "-q", "-o", "{tmp}/o.rrd"],
        2,
        "share no time span",
    ),
    ("info-gyro-gap-60s", "a.mcap", lambda p: _rewrite(p, _gap), ["info", "{in}"], 0, None),
    (
        "info-conflicting-duplicate-times",
        "a.mcap",
        lambda p: _rewrite(p, _with(S.GYRO.topic, t=_dup_times)),
        ["info", "{in}"],
        3,
        None,
    ),
    # another tool's recordings
    (
        "replay-json-mcap",
        "a.mcap",
        _json_mcap,
        ["replay", "{in}", "-q", "-o", "{tmp}/o.rrd"],
        2,
        "only channels the toolkit does not read: /imu (20)",
    ),
    (
        "replay-json-on-toolkit-topics",
        "a.mcap",
        lambda p: _json_mcap(p, (S.GYRO.topic, S.HORIZON.topic)),
        ["replay", "{in}", "-q", "-o", "{tmp}/o.rrd"],
        2,
        "/sensors/gyro (20), /sensors/horizon (20)",
    ),
    (
        "import-json-mcap",
        "a.mcap",
        _json_mcap,
        ["import", "{in}", "-o", "{tmp}/o.mcap"],
        2,
        "without ROS 2 (ros2msg) schemas",
    ),
    (
        "replay-ros2-bag",
        "a.mcap",
        _ros2_imu_only,
        ["replay", "{in}", "-q", "-o", "{tmp}/o.rrd"],
        2,
        "convert a ROS 2 bag with `toolkit import`",
    ),
    (
        "import-ros2-imu-only",
        "a.mcap",
        _ros2_imu_only,
        ["import", "{in}", "-o", "{tmp}/o.mcap"],
        2,
        "no geometry_msgs QuaternionStamped or PoseStamped channel (topics: /imu/data",
    ),
    # not a recording at all
    (
        "replay-empty-file",
        "a.mcap",
        lambda p: p.write_bytes(b""),
        ["replay", "{in}", "-q"],
        2,
        "empty file",
    ),
    (
        "info-csv",
        "a.csv",
        lambda p: p.write_text(_csv()),
        ["info", "{in}"],
        2,
        "not an MCAP file",
    ),
    (
        "replay-directory",
        "d",
        lambda p: p.mkdir(),
        ["replay", "{in}", "-q"],
        2,
        "holds no .mcap recording",
    ),
    # tables and mappings
    (
        "import-empty-csv",
        "a.csv",
        lambda p: p.write_text(""),
        ["import", "{in}", "-o", "{tmp}/o.mcap", "--mapping", "broad"],
        2,
        "cannot read the csv table (empty CSV)",
    ),
    (
        "import-csv-missing-column",
        "a.csv",
        lambda p: p.write_text(_csv().replace(",opt_quat_z", ",other")),
        ["import", "{in}", "-o", "{tmp}/o.mcap", "--mapping", "broad"],
        2,
        "column 'opt_quat_z' (mapping [reference].quaternion_columns) is not in the table",
    ),
    (
        "import-csv-string-in-numbers",
        "a.csv",
        lambda p: p.write_text(_csv().replace("\n0.50,0.01,", "\n0.50,abc,")),
        ["import", "{in}", "-o", "{tmp}/o.mcap", "--mapping", "broad"],
        2,
        "column 'imu_gyr_x' (mapping [gyro].columns) holds String",
    ),
    (
        "import-directory",
        "d",
        lambda p: p.mkdir(),
        ["import", "{in}", "-o", "{tmp}/o.mcap", "--mapping", "broad"],
        2,
        "is a directory; give one file",
    ),
    (
        "mapping-unknown-key",
        "m.toml",
        lambda p: p.write_text(MAPPING.replace('unit = "s"', 'unit = "s"\nfoo = 1')),
        ["import", "{tmp}/t.csv", "-o", "{tmp}/o.mcap", "--mapping", "{in}"],
        2,
        "unknown key [time].foo",
    ),
    (
        "mapping-bad-unit",
        "m.toml",
        lambda p: p.write_text(MAPPING.replace('unit = "rad/s"', 'unit = "radians"')),
        ["import", "{tmp}/t.csv", "-o", "{tmp}/o.mcap", "--mapping", "{in}"],
        2,
        "[gyro].unit must be one of rad/s, deg/s, rad, deg, got 'radians'",
    ),
    (
        "mapping-directory",
        "d",
        lambda p: p.mkdir(),
        ["import", "{tmp}/t.csv", "-o", "{tmp}/o.mcap", "--mapping", "{in}"],
        2,
        "is a directory; give the mapping TOML file",
    ),
    # scenarios
    (
        "scenario-unknown-key",
        "s.toml",
        lambda p: p.write_text("[scenario]\nsede = 2\n"),
        ["simulate", "--scenario", "{in}", "-q", "-o", "{tmp}/o.mcap"],
        2,
        "unknown key [scenario].sede",
    ),
    (
        "scenario-directory",
        "d",
        lambda p: p.mkdir(),
        ["simulate", "--scenario", "{in}", "-q", "-o", "{tmp}/o.mcap"],
        2,
        "is a directory; give a scenario .toml file",
    ),
    # outputs
    (
        "replay-output-is-directory",
        "a.mcap",
        lambda p: shutil.copy(GOLDEN, p),
        ["replay", "{in}", "-q", "-o", "{tmp}"],
        2,
        "is a directory; give a file name",
    ),
    (
        "import-output-is-directory",
        "a.csv",
        lambda p: p.write_text(_csv()),
        ["import", "{in}", "-o", "{tmp}", "--mapping", "broad"],
        2,
        "is a directory; give a file name",
    ),
    (
        "replay-output-in-missing-directory",
        "a.mcap",
        lambda p: shutil.copy(GOLDEN, p),
        ["replay", "{in}", "-q", "-o", "{in}"],
        2,
        "that is the input recording",
    ),
    (
        "replay-summary-over-the-input",  # any output flag, not only -o
        "s.mcap",
        lambda p: shutil.copy(GOLDEN, p),
        ["replay", "{in}", "-q", "-o", "{tmp}/o.rrd", "--summary-json", "{in}"],
        2,
        "that is the input recording",
    ),
    (
        "t-update-longer-than-the-record",
        "g.mcap",
        lambda p: shutil.copy(GOLDEN, p),
        ["replay", "{in}", "-q", "-o", "{tmp}/o.rrd", "--t-update", "1e9"],
        2,
        "no correction would ever be made",
    ),
    (
        "view-an-empty-mcap",
        "e.mcap",
        lambda p: p.write_bytes(b""),
        ["view", "--web", "--no-browser", "{in}"],
        2,
        "the file is empty",
    ),
    (
        "view-junk-as-rrd",
        "j.rrd",
        lambda p: p.write_bytes(b"not a recording"),
        ["view", "--web", "--no-browser", "{in}"],
        2,
        "not a Rerun recording",
    ),
    (
        "import-output-under-a-file",  # the parent "directory" is a file: cannot be created
        "a.csv",
        lambda p: p.write_text(_csv()),
        ["import", "{in}", "-o", "{in}/o.mcap", "--mapping", "broad"],
        2,
        "a.csv is a file, not a directory",
    ),
]


def _gap(ch: dict[str, S.ChannelData]) -> None:
    g = ch[S.GYRO.topic]
    keep = (g.t_ns < 20 * 10**9) | (g.t_ns >= 80 * 10**9)
    keep[-1] = True
    ch[S.GYRO.topic] = S.ChannelData(g.spec, g.t_ns[keep], g.values[keep])


def _dup_times(t: np.ndarray) -> np.ndarray:
    t = t.copy()
    t[200:210] = t[199]
    return t


def _digest(p: Path) -> str | None:
    return hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else None


@pytest.mark.parametrize(
    ("name", "make", "argv", "code", "fragment"),
    [c[1:] for c in CASES],
    ids=[c[0] for c in CASES],
)
def test_bad_input(tmp_path, capsys, name, make, argv, code, fragment):
    inp = tmp_path / name
    make(inp)
    (tmp_path / "t.csv").write_text(_csv())
    before = _digest(inp)
    args = [a.replace("{in}", str(inp)).replace("{tmp}", str(tmp_path)) for a in argv]
    rc = main(args)
    err = capsys.readouterr().err
    assert rc == code, err
    lines = err.strip().splitlines()
    if code == 2:
        assert len(lines) == 1 and lines[0].startswith("toolkit: error: "), err
        assert fragment in lines[0], lines[0]
        paths = [a for a in args if a.startswith(str(tmp_path))]
        assert any(p in lines[0] for p in paths), lines[0]  # names the file it is about
    else:
        assert lines == [], err  # results on stdout; no warning leaks to stderr
    assert _digest(inp) == before  # the input is never modified


def test_info_names_what_a_damaged_file_lost(tmp_path, capsys):
    """exit 3 from info comes with the damage spelled out (JSON), not just a flag."""
    inp = tmp_path / "a.mcap"
    _bytes(_chunk_flip)(inp)
    assert main(["info", "--json", str(inp)]) == 3
    d = json.loads(capsys.readouterr().out)
    assert d["damaged"] and d["lost_bytes"] > 0
    assert any("CRC mismatch" in s for s in d["damage"])


def test_replay_nan_rows_is_a_partial_result(tmp_path, capsys):
    """NaN rows are dropped, the rest replayed (exit 3) and the summary says how many."""
    inp = tmp_path / "a.mcap"
    _rewrite(inp, _with(S.GYRO.topic, v=_nan_rows))
    before = _digest(inp)
    summary = tmp_path / "s.json"
    rc = main(
        ["replay", str(inp), "-q", "-o", str(tmp_path / "o.rrd"), "--summary-json", str(summary)]
    )
    cap = capsys.readouterr()
    assert rc == 3, cap.err
    assert cap.err == ""
    s = json.loads(summary.read_text())["input"]
    assert s["damaged"] is True and s["lost_messages"] == 10
    assert s["dropped_per_topic"] == {S.GYRO.topic: {"nan": 10}}
    assert "/sensors/gyro: 10 rows lost (10 NaN/inf)" in s["damage"]
    assert _digest(inp) == before


def test_flag_errors_name_the_flag(tmp_path, capsys):
    """Flags that cannot work fail before any work, naming the flag."""
    for argv, fragment in (
        (["replay", str(GOLDEN), "-q", "-o", str(tmp_path / "o.rrd"), "--filters", ","], "--filters"),
        (
            ["montecarlo", "--runs", "2", "--duration", "60", "--scheduler", "junk", "-q",
             "-o", str(tmp_path / "mc.parquet")],
            "--scheduler junk",
        ),
    ):  # fmt: skip
        rc = main(argv)
        lines = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and len(lines) == 1 and fragment in lines[0], lines
    assert not list(tmp_path.iterdir())


def test_missing_output_directories_are_created(tmp_path, capsys):
    out = tmp_path / "new" / "dir"
    assert (
        main(
            [
                "replay",
                str(GOLDEN),
                "-q",
                "-o",
                str(out / "o.rrd"),
                "--summary-json",
                str(out / "s.json"),
            ]
        )
        == 0
    )
    assert (out / "o.rrd").stat().st_size > 0 and (out / "s.json").stat().st_size > 0
