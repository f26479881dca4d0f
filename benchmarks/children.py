"""Shared by the benchmarks: run a command as a child process and measure it, make the
multi-day simulated recordings once.

A child's peak memory and CPU time are its own (``os.wait4`` returns the rusage of that
one child: ``ru_maxrss`` in KiB, user + system CPU), so two commands measured one after
the other in the same run compare side by side.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

DAY_S = 86400.0


@dataclass(frozen=True)
class Child:
    wall_s: float
    cpu_s: float  # user + system
    peak_mb: float  # peak resident set size (MiB)
    returncode: int
    stdout: str
    stderr: str


#: the launcher: a bare interpreter that starts every measured child. A child forked from
#: the benchmark itself would start with the benchmark's resident pages, and ru_maxrss
#: keeps that high-water mark across exec (a benchmark that ran work in-process, 436 MB,
#: made every child look 436 MB); forked from this small process, a child's peak is its own
_LAUNCHER = r"""
import json, os, subprocess, sys, tempfile, time
for line in sys.stdin:
    req = json.loads(line)
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        p = subprocess.Popen(req["cmd"], stdout=out, stderr=err, env=req["env"], cwd=req["cwd"])
        _pid, status, ru = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t0
        out.seek(0)
        err.seek(0)
        res = {"wall_s": wall, "cpu_s": ru.ru_utime + ru.ru_stime, "peak_mb": ru.ru_maxrss / 1024.0,
               "returncode": os.waitstatus_to_exitcode(status),
               "stdout": out.read().decode(errors="replace"),
               "stderr": err.read().decode(errors="replace")}
    sys.stdout.write(json.dumps(res) + "\n")
    sys.stdout.flush()
"""
_launcher: subprocess.Popen | None = None


def _launch() -> subprocess.Popen:
    global _launcher
    if _launcher is None or _launcher.poll() is not None:
        _launcher = subprocess.Popen(
            [sys.executable, "-c", _LAUNCHER],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            cwd=tempfile.gettempdir(),
        )
    return _launcher


def run_child(cmd: list[str], *, env: dict[str, str] | None = None) -> Child:
    """Run ``cmd``; its wall and CPU time and peak RSS (from wait4: that child alone).

    The child is started by a small launcher process (see ``_LAUNCHER``), so its peak RSS
    is its own, not the benchmark's. It runs in the temp directory: ``python -m toolkit``
    started in a checkout would import that checkout's package first, whatever ``env``
    says (see :func:`peer_env`)."""
    la = _launch()
    assert la.stdin is not None and la.stdout is not None
    req = {
        "cmd": cmd,
        "env": dict(os.environ) if env is None else env,
        "cwd": tempfile.gettempdir(),
    }
    la.stdin.write(json.dumps(req) + "\n")
    la.stdin.flush()
    r = json.loads(la.stdout.readline())
    return Child(
        wall_s=r["wall_s"],
        cpu_s=r["cpu_s"],
        peak_mb=r["peak_mb"],
        returncode=r["returncode"],
        stdout=r["stdout"],
        stderr=r["stderr"],
    )


def toolkit_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "toolkit", *args]


def peer_env(peer: Path | None) -> dict[str, str] | None:
    """The environment that runs ``python -m toolkit`` from another checkout (None: this one)."""
    if peer is None:
        return None
    env = dict(os.environ)
    env["PYTHONPATH"] = str(Path(peer).resolve()) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def simulated_recording(work: Path, days: float, *, seed: int = 11) -> tuple[Path, Child | None]:
    """``toolkit simulate`` of the paper scenario for ``days`` days into ``work`` (kept: made
    once, reused by later runs); the measurement of the run when it was made now."""
    work.mkdir(parents=True, exist_ok=True)
    path = work / f"paper_{days:g}d_seed{seed}.mcap"
    if path.exists():
        return path, None
    c = run_child(
        toolkit_cmd(
            "simulate",
            "--duration",
            f"{days * DAY_S:g}",
            "--seed",
            str(seed),
            "-q",
            "-o",
            str(path),
        )
    )
    if c.returncode != 0:
        raise SystemExit(f"toolkit simulate failed ({c.returncode}): {c.stderr.strip()}")
    return path, c


def rerun_exe() -> str:
    from toolkit.viz.view import rerun_executable

    return rerun_executable()


def rerun_convert(path: Path, out: Path) -> Child:
    """``rerun mcap convert`` of ``path`` (the bare decode-and-write a replay is compared to)."""
    c = run_child([rerun_exe(), "mcap", "convert", str(path), "-o", str(out)])
    if c.returncode != 0:
        raise SystemExit(f"rerun mcap convert failed ({c.returncode}): {c.stderr.strip()[-400:]}")
    return c


def import_floor(modules: str) -> Child:
    """A child that only imports ``modules`` (comma-separated): the memory every run pays
    before any data (numba, polars, rerun ...)."""
    code = "import importlib\n" + "".join(
        f"importlib.import_module({m.strip()!r})\n" for m in modules.split(",")
    )
    return run_child([sys.executable, "-c", code])


def parse_days(text: str) -> list[float]:
    return [float(x) for x in text.split(",") if x.strip()]
