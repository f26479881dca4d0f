"""Shared by the benchmarks: run a command as a child process and measure it, make the
multi-day simulated recordings once.

A child's peak memory and CPU time are its own (``os.wait4`` returns the rusage of that
one child: ``ru_maxrss`` in KiB, user + system CPU), so two commands measured one after
the other in the same run compare side by side.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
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


def run_child(cmd: list[str], *, env: dict[str, str] | None = None) -> Child:
    """Run ``cmd``; its wall and CPU time and peak RSS (from wait4: that child alone).

    It runs in the temp directory: ``python -m toolkit`` started in a checkout would import
    that checkout's package first, whatever ``env`` says (see :func:`peer_env`)."""
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        p = subprocess.Popen(cmd, stdout=out, stderr=err, env=env, cwd=tempfile.gettempdir())
        _pid, status, ru = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t0
        p.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        return Child(
            wall_s=wall,
            cpu_s=ru.ru_utime + ru.ru_stime,
            peak_mb=ru.ru_maxrss / 1024.0,
            returncode=p.returncode,
            stdout=out.read().decode(errors="replace"),
            stderr=err.read().decode(errors="replace"),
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
