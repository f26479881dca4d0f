"""End-to-end CLI: the few tests that run commands the way a user does."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

from toolkit.cli import main


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def test_simulate_same_seed_same_file_bytes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    a, b, c = tmp_path / "a.mcap", tmp_path / "b.mcap", tmp_path / "c.mcap"
    for p, seed in ((a, 5), (b, 5), (c, 6)):
        assert main(["simulate", "--duration", "120", "--seed", str(seed), "-q", "-o", str(p)]) == 0
    assert _sha(a) == _sha(b)
    assert _sha(a) != _sha(c)
    out = capsys.readouterr().out
    # the closing summary: duration, messages per channel, eclipse time
    assert (
        "duration 120 s" in out and "/sensors/gyro" in out and "1,200" in out and "eclipse" in out
    )


def test_demo_writes_every_output(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--out-dir", str(tmp_path), "--duration", "900", "-q"]) == 0
    for name in ("demo.mcap", "demo.rrd", "demo.parquet", "demo.summary.json"):
        assert (tmp_path / name).stat().st_size > 0, name
    s = json.loads((tmp_path / "demo.summary.json").read_text())
    assert s["truth"] is True and set(s["filters"]) == {"sskf", "ekf"}
    out = capsys.readouterr().out
    assert "toolkit view" in out and "RMS error" in out
    # no temporary file is left next to the outputs
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_python_m_toolkit_and_usage_errors(tmp_path: Path) -> None:
    r = subprocess.run(
        [sys.executable, "-m", "toolkit", "--version"], capture_output=True, text=True
    )
    assert r.returncode == 0 and r.stdout.startswith("toolkit ")
    r = subprocess.run(
        [sys.executable, "-m", "toolkit", "replay", str(tmp_path / "missing.mcap")],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2
    assert (
        r.stderr.strip().count("\n") == 0
        and "missing.mcap" in r.stderr
        and "Traceback" not in r.stderr
    )
