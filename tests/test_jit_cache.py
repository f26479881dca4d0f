"""numba's cache falls back when nothing is writable (issue 13, point 5): with no writable
cache directory the kernels compile in memory, uncached, instead of failing every command
with numba's "no locator available"."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

CHILD = r"""
import os, sys, tempfile
blocked = sys.argv[1]
# every candidate under a regular file: not writable even for root
tempfile.tempdir = blocked + "/tmp"
os.environ.update(TOOLKIT_CACHE_DIR=blocked + "/c", XDG_CACHE_HOME=blocked + "/x",
                  HOME=blocked + "/home")
from toolkit import _jit
assert _jit.CACHE_DIR is None, _jit.CACHE_DIR
# a function numba cannot locate (defined in -c code): cache=True would raise, as it
# did for every toolkit kernel without a writable cache
f = _jit.njit(cache=True)(lambda x: x + 1.0)
assert f(1.0) == 2.0
from toolkit.rotations import euler321_to_dcm9, dcm9_to_euler321
from toolkit._jit import njit
g = njit(lambda a, b, c: dcm9_to_euler321(euler321_to_dcm9(a, b, c)))
r = g(0.1, -0.2, 0.3)
assert max(abs(u - v) for u, v in zip(r, (0.1, -0.2, 0.3))) < 1e-12, r
print("ok")
"""


def test_kernels_compile_uncached_when_no_cache_dir_is_writable(tmp_path: Path) -> None:
    blocked = tmp_path / "a_file"
    blocked.write_text("not a directory")
    p = subprocess.run(
        [sys.executable, "-c", CHILD, str(blocked)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=300,
    )
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.strip().endswith("ok")


def test_cache_dir_is_used_when_writable(tmp_path: Path) -> None:
    code = (
        "import os, sys; os.environ['TOOLKIT_CACHE_DIR'] = sys.argv[1]\n"
        "from toolkit import _jit; print(_jit.CACHE_DIR)"
    )
    p = subprocess.run(
        [sys.executable, "-c", code, str(tmp_path / "cache")], capture_output=True, text=True
    )
    assert p.returncode == 0, p.stderr
    assert Path(p.stdout.strip()).parent == tmp_path / "cache"
