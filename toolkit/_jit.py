"""numba set-up for every compiled kernel of the toolkit: ``from toolkit._jit import njit``.

Cache directory
    numba keys the on-disk cache of a function by the time stamp of the file that
    defines it, not by the files of the compiled functions it calls: a kernel edited in
    ``rotations.py`` would leave its callers in ``sim/`` and ``estimators/`` stale in
    the cache. So the cache lives in a directory named after a hash of every source file
    that compiles with numba: any change to any kernel starts a fresh cache.

Where
    ``$TOOLKIT_CACHE_DIR``, else ``$XDG_CACHE_HOME/toolkit/numba`` or
    ``~/.cache/toolkit/numba``, else the system temp directory. When none of them is
    writable (a read-only home and temp), the kernels compile in memory, uncached: the
    first call of each is slower, the results are the same.

Old hash directories beside the current one are removed, keeping the newest few.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numba

_PACKAGE = Path(__file__).resolve().parent
#: compiled-source hash directories kept beside the current one (other checkouts, versions)
_KEEP = 4


def _source_hash() -> str:
    """Hash of every package source file that compiles with numba (path and content)."""
    h = hashlib.sha256(numba.__version__.encode())
    for p in sorted(_PACKAGE.rglob("*.py")):
        try:
            text = p.read_bytes()
        except OSError:
            continue
        if b"njit" in text:
            h.update(str(p.relative_to(_PACKAGE)).encode())
            h.update(text)
    return h.hexdigest()[:16]


def _writable(d: Path) -> bool:
    try:
        d.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=d, prefix=".probe"):
            pass
        return True
    except OSError:
        return False


def _candidates() -> list[Path]:
    out = []
    if os.environ.get("TOOLKIT_CACHE_DIR"):
        out.append(Path(os.environ["TOOLKIT_CACHE_DIR"]))
    xdg = os.environ.get("XDG_CACHE_HOME")
    if xdg:
        out.append(Path(xdg) / "toolkit" / "numba")
    with contextlib.suppress(RuntimeError, KeyError):
        out.append(Path.home() / ".cache" / "toolkit" / "numba")
    with contextlib.suppress(OSError):
        out.append(Path(tempfile.gettempdir()) / f"toolkit-numba-{os.getuid()}")
    return out


def _prune(base: Path, current: Path) -> None:
    """Remove older hash directories, keeping the newest ``_KEEP`` besides ``current``."""
    with contextlib.suppress(OSError):
        others = sorted(
            (d for d in base.iterdir() if d.is_dir() and d != current),
            key=lambda d: d.stat().st_mtime,
            reverse=True,
        )
        for d in others[_KEEP:]:
            shutil.rmtree(d, ignore_errors=True)


def _configure() -> str | None:
    key = _source_hash()
    for base in _candidates():
        d = base / key
        if _writable(d):
            _prune(base, d)
            with contextlib.suppress(OSError):
                os.utime(d)
            return str(d)
    return None


#: the cache directory in use, or None when nothing is writable (kernels compile uncached)
CACHE_DIR: str | None = _configure()
if CACHE_DIR is not None:
    numba.config.CACHE_DIR = CACHE_DIR


def njit(*args: Any, **kwargs: Any) -> Any:
    """``numba.njit`` with ``cache=`` honoured only when a cache directory is writable."""
    if CACHE_DIR is None:
        kwargs["cache"] = False
    return numba.njit(*args, **kwargs)


__all__ = ["CACHE_DIR", "njit"]
