"""Outputs: never onto a device or FIFO, all of a command's outputs or none, stale parts cleaned."""

from __future__ import annotations

import os
import stat
import time
from pathlib import Path

import numpy as np
import pytest

from toolkit import atomic
from toolkit.cli import main
from toolkit.errors import EXIT_USAGE, InputError
from toolkit.telemetry import schema as S
from toolkit.telemetry.writer import write_recording

GYRO = S.ChannelData(S.GYRO, np.array([1, 2], np.int64), np.zeros((2, 3)))


def _is_chr(p: str) -> bool:
    return stat.S_ISCHR(os.stat(p).st_mode)


def test_devices_fifos_and_directories_are_refused(tmp_path: Path) -> None:
    assert _is_chr("/dev/null")
    with pytest.raises(InputError, match="character device, not a regular file"):
        atomic.check_output("/dev/null", flag="-o")
    with pytest.raises(InputError, match="/dev/null"):
        write_recording(Path("/dev/null"), {S.GYRO.topic: GYRO})
    assert _is_chr("/dev/null")  # untouched
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(InputError, match="a FIFO"):
        atomic.write_text(fifo, "x")
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    link = tmp_path / "to_null"
    link.symlink_to("/dev/null")
    with pytest.raises(InputError, match="character device"):
        atomic.write_text(link, "x")
    assert link.is_symlink() and _is_chr("/dev/null")
    with pytest.raises(InputError, match="is a directory"):
        atomic.write_text(tmp_path, "x")
    (tmp_path / "plain").write_text("x")
    with pytest.raises(InputError, match="is a file, not a directory"):
        atomic.write_text(tmp_path / "plain" / "out.json", "x")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fifo", "plain", "to_null"]


def test_a_link_to_a_regular_file_keeps_the_link(tmp_path: Path) -> None:
    target = tmp_path / "real.json"
    target.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    atomic.write_text(link, "new")
    assert link.is_symlink() and target.read_text() == "new"


def test_stdout_only_where_allowed(tmp_path: Path, capfd) -> None:
    with pytest.raises(InputError, match="standard output"):
        atomic.write_text("-", "x")
    atomic.write_text("-", '{"a": 1}\n', allow_stdout=True)
    assert capfd.readouterr().out == '{"a": 1}\n'


def test_outputs_of_a_set_appear_together_or_not_at_all(tmp_path: Path) -> None:
    a, b = tmp_path / "a.json", tmp_path / "b.mcap"
    b.write_text("previous")
    with pytest.raises(RuntimeError), atomic.output_set():
        atomic.write_text(a, "A")
        assert not a.exists()  # not before the end of the set
        write_recording(b, {S.GYRO.topic: GYRO})
        raise RuntimeError("the command failed after writing both")
    assert not a.exists() and b.read_text() == "previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.mcap"]  # no .part left
    with atomic.output_set() as s:
        atomic.write_text(a, "A")
        write_recording(b, {S.GYRO.topic: GYRO})
    assert a.read_text() == "A" and b.read_bytes()[:5] == b"\x89MCAP"
    assert s.renamed == [a, b]
    assert oct(a.stat().st_mode & 0o777) == oct(0o666 & ~atomic._umask())


def test_stale_parts_of_the_same_output_are_cleaned(tmp_path: Path) -> None:
    out = tmp_path / "x.mcap"
    dead = tmp_path / ".x.mcap.999999999.abcd.part"  # no such process
    live = tmp_path / f".x.mcap.{os.getppid()}.efgh.part"  # a running process: kept
    old = tmp_path / ".x.mcap.1.ijkl.part"  # older than a day: removed whoever wrote it
    other = tmp_path / ".y.mcap.999999999.mnop.part"  # another output's: kept
    for p in (dead, live, old, other):
        p.write_text("partial")
    day = time.time() - 2 * 86400
    os.utime(old, (day, day))
    write_recording(out, {S.GYRO.topic: GYRO})
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == sorted([out.name, live.name, other.name])


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


def test_cli_simulate_exit_codes(tmp_path: Path, capsys) -> None:
    assert main(["simulate", "--duration", "1e12", "-q", "-o", str(tmp_path / "x.mcap")]) == 2
    assert "2262" in _one_line_error(capsys)
    (tmp_path / "some_file").write_text("x")
    assert (
        main(["simulate", "--duration", "2", "-q", "-o", str(tmp_path / "some_file/x.mcap")]) == 2
    )
    assert "is a file, not a directory" in _one_line_error(capsys)
    assert main(["simulate", "--duration", "2", "-q", "-o", "/dev/null"]) == EXIT_USAGE
    assert "not a regular file" in _one_line_error(capsys)
    assert _is_chr("/dev/null")
    out = tmp_path / "new_dir" / "s.mcap"
    assert main(["simulate", "--duration", "2", "-q", "-o", str(out)]) == 0
    assert out.is_file()


def test_cli_memory_error_is_exit_2(monkeypatch, tmp_path: Path, capsys) -> None:
    import toolkit.flight as flight

    def boom(*a, **k):
        raise MemoryError("Unable to allocate 72.8 TiB")

    monkeypatch.setattr(flight, "simulate_recording", boom)
    assert main(["simulate", "--duration", "1e8", "-q", "-o", str(tmp_path / "m.mcap")]) == 2
    assert "not enough memory" in _one_line_error(capsys)


def test_cli_interrupt_says_what_was_left(monkeypatch, tmp_path: Path, capsys) -> None:
    import toolkit.flight as flight

    real = flight.simulate_recording

    def interrupted(scenario, out, **kw):
        real(scenario, out, **kw)  # the recording is complete, but the command is not
        raise KeyboardInterrupt

    monkeypatch.setattr(flight, "simulate_recording", interrupted)
    out = tmp_path / "i.mcap"
    assert main(["simulate", "--duration", "2", "-q", "-o", str(out)]) == 130
    assert "none of this command's outputs was written" in _one_line_error(capsys)
    assert list(tmp_path.iterdir()) == []


def test_cli_import_creates_the_output_directory(tmp_path: Path) -> None:
    src = Path(__file__).parent / "data" / "broad_02_slice.parquet"
    out = tmp_path / "a" / "b" / "broad.mcap"
    assert main(["import", str(src), "--mapping", "broad", "-o", str(out)]) == 0
    assert out.is_file()


def test_cli_replay_with_a_fifo_output_writes_nothing(tmp_path: Path, capsys) -> None:
    """The issue's case: a FIFO as --summary-json stays a FIFO, and the .rrd is not left alone."""
    rec = Path(__file__).parent / "data" / "golden_paper_60s.mcap"
    fifo = tmp_path / "summary.fifo"
    os.mkfifo(fifo)
    rrd = tmp_path / "r.rrd"
    code = main(["replay", str(rec), "-q", "-o", str(rrd), "--summary-json", str(fifo)])
    assert code == EXIT_USAGE
    assert "FIFO" in capsys.readouterr().err
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.fifo"]  # no .rrd, no .part
