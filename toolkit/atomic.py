"""Atomic outputs: write to a temporary name beside the target, then rename; one set per command.

- A crash or Ctrl-C never leaves a half-written file under the final name, and an
  existing file there survives until the new one is complete.
- An existing output path that is not a regular file (``/dev/null``, a FIFO, a
  socket, a directory, a link to one of them) is refused with one line (InputError,
  exit 2): nothing is ever renamed onto it. A symbolic link to a regular file is
  followed: its target is replaced and the link kept.
- ``-`` stands for standard output where a command allows it: the output is
  written to a temporary file and copied to stdout when the command succeeds.
- The outputs of one command form a set (:func:`output_set`): every
  :func:`atomic_path` inside the ``with`` block writes its temporary file, and the
  renames happen together at the end, after every file is complete and fsynced, or
  not at all when the command fails. (The renames run back to back; a kill in
  those microseconds can still leave part of the set, never a partial file.)
- Inside a set, a pending output reads as its new content (:func:`readable`), so a
  command may read what it has written before the set is renamed.
- Temporary names are ``.NAME.PID.RANDOM.part``; a ``.part`` of the same output left
  by a process that no longer runs (or older than a day) is removed on the next run.
- The result has the permissions a plain ``open(path, "w")`` would give (mkstemp's
  0600 is relaxed to 0666 minus the umask).
"""

from __future__ import annotations

import contextlib
import contextvars
import os
import shutil
import stat
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from toolkit.errors import InputError

#: the output path that means standard output
STDOUT = "-"
#: a .part file of a live process is left alone unless it is older than this (s)
STALE_AFTER_S = 86400.0


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def is_stdout(path: str | Path) -> bool:
    return str(path) == STDOUT


def check_output(path: str | Path, *, flag: str = "", allow_stdout: bool = False) -> Path:
    """The file that writing ``path`` will replace, after refusing what must not be written.

    Refuses (InputError naming ``flag`` and the path): an existing path that is not a
    regular file, a parent that is a file, ``-`` unless ``allow_stdout``. Follows a
    symbolic link to a regular file (its target is what gets replaced). Creates nothing.
    """
    name = f"{flag} {path}" if flag else f"{path}"
    if is_stdout(path):
        if allow_stdout:
            return Path(STDOUT)
        raise InputError(f"{name}: this output cannot go to standard output; give a file name")
    p = Path(path)
    try:
        st = os.stat(p)  # follows links: a link to /dev/null is /dev/null
    except FileNotFoundError:
        st = None
    except NotADirectoryError:
        st = None  # a parent is a file: reported below
    except OSError as exc:
        raise InputError(f"{name}: cannot check the output ({exc.strerror})") from None
    if st is not None:
        if stat.S_ISDIR(st.st_mode):
            raise InputError(f"{name}: is a directory; give a file name for the output")
        if not stat.S_ISREG(st.st_mode):
            kind = (
                "a character device"
                if stat.S_ISCHR(st.st_mode)
                else "a FIFO"
                if stat.S_ISFIFO(st.st_mode)
                else "a socket"
                if stat.S_ISSOCK(st.st_mode)
                else "a block device"
                if stat.S_ISBLK(st.st_mode)
                else "not a regular file"
            )
            hint = "; use - for standard output" if allow_stdout else ""
            raise InputError(
                f"{name}: exists and is {kind}, not a regular file; refusing to replace it{hint}"
            )
        if p.is_symlink():
            p = p.resolve()
    parent = next((q for q in p.absolute().parents if q.exists()), None)
    if parent is not None and not parent.is_dir():
        raise InputError(f"{name}: {parent} is a file, not a directory; choose another path")
    return p


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # exists, owned by someone else
    except OSError:
        return True
    return True


def clean_stale_parts(path: Path) -> list[Path]:
    """Remove ``.NAME.PID.*.part`` files of ``path`` left by dead processes (or > 1 day old)."""
    removed: list[Path] = []
    d = path.parent
    if not d.is_dir():
        return removed
    prefix = f".{path.name}."
    now = time.time()
    try:
        entries = list(d.iterdir())
    except OSError:
        return removed
    for q in entries:
        n = q.name
        if not (n.startswith(prefix) and n.endswith(".part")):
            continue
        mid = n[len(prefix) : -len(".part")].split(".")
        try:
            pid = int(mid[0])
        except (ValueError, IndexError):
            pid = -1  # an older naming scheme: judged by age alone
        try:
            st = q.lstat()
        except OSError:
            continue
        if not stat.S_ISREG(st.st_mode):
            continue
        old = now - st.st_mtime > STALE_AFTER_S
        if old or (pid > 0 and not _pid_alive(pid)):
            with contextlib.suppress(OSError):
                q.unlink()
                removed.append(q)
    return removed


@dataclass
class _Pending:
    final: Path  # the file to replace, or Path("-") for stdout
    tmp: Path


@dataclass
class OutputSet:
    """Outputs written to temporary names and renamed together by :meth:`commit`."""

    pending: list[_Pending] = field(default_factory=list)
    fsync: bool = True
    renamed: list[Path] = field(default_factory=list)

    def new_temp(self, path: str | Path, *, flag: str = "", allow_stdout: bool = False) -> Path:
        """Check ``path``, clean its stale ``.part`` files, and return a new temporary file."""
        final = check_output(path, flag=flag, allow_stdout=allow_stdout)
        name = f"{flag} {path}" if flag else f"{path}"
        if is_stdout(final):
            fd, tmp_name = tempfile.mkstemp(prefix=".toolkit-stdout.", suffix=".part")
        else:
            if not final.parent.exists():
                try:
                    final.parent.mkdir(parents=True, exist_ok=True)
                except OSError as exc:
                    raise InputError(
                        f"{name}: cannot create the output directory ({exc.strerror})"
                    ) from None
            clean_stale_parts(final)
            try:
                fd, tmp_name = tempfile.mkstemp(
                    prefix=f".{final.name}.{os.getpid()}.", suffix=".part", dir=final.parent
                )
            except OSError as exc:
                raise InputError(f"{name}: cannot write here ({exc.strerror})") from None
        os.close(fd)
        tmp = Path(tmp_name)
        self.pending.append(_Pending(final, tmp))
        return tmp

    def commit(self) -> None:
        """fsync every temporary file, then rename them all (stdout ones are copied out).

        ``renamed`` lists the outputs already in place, should the renames be interrupted.
        """
        mode = 0o666 & ~_umask()
        for p in self.pending:
            if not is_stdout(p.final):
                os.chmod(p.tmp, mode)
            if self.fsync and not is_stdout(p.final):
                with open(p.tmp, "rb") as fh:
                    os.fsync(fh.fileno())
        dirs: set[Path] = set()
        for p in self.pending:
            if is_stdout(p.final):
                continue
            os.replace(p.tmp, p.final)
            self.renamed.append(p.final)
            dirs.add(p.final.parent)
        for p in self.pending:
            if is_stdout(p.final):
                out = sys.stdout.buffer
                sys.stdout.flush()
                with open(p.tmp, "rb") as fh:
                    shutil.copyfileobj(fh, out)
                out.flush()
        if self.fsync:
            for d in dirs:
                _fsync_dir(d)
        self.abort()  # removes what is left (the stdout copies)

    def abort(self) -> None:
        """Remove every temporary file (nothing is renamed)."""
        for p in self.pending:
            with contextlib.suppress(OSError):
                p.tmp.unlink()
        self.pending.clear()


def _fsync_dir(d: Path) -> None:
    try:
        dfd = os.open(d, os.O_RDONLY)
    except OSError:  # pragma: no cover - some filesystems do not allow opening directories
        return
    try:
        os.fsync(dfd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(dfd)


#: the last top-level set (the CLI says after an interrupt what it had renamed)
_LAST: OutputSet | None = None
_CURRENT: contextvars.ContextVar[OutputSet | None] = contextvars.ContextVar(
    "toolkit_output_set", default=None
)


@contextlib.contextmanager
def output_set(*, fsync: bool = True) -> Iterator[OutputSet]:
    """Collect every :func:`atomic_path` inside the block; rename them together at its end.

    On an exception (or Ctrl-C) nothing is renamed and every temporary file is removed.
    Nested sets join the outer one.
    """
    outer = _CURRENT.get()
    if outer is not None:
        yield outer
        return
    global _LAST
    s = OutputSet(fsync=fsync)
    _LAST = s
    token = _CURRENT.set(s)
    try:
        yield s
        _CURRENT.reset(token)
        token = None
        s.commit()
    finally:
        if token is not None:
            _CURRENT.reset(token)
        s.abort()


@contextlib.contextmanager
def atomic_path(
    path: str | Path, *, fsync: bool = True, flag: str = "", allow_stdout: bool = False
) -> Iterator[Path]:
    """Yield a temporary path in ``path``'s directory; on success it replaces ``path``.

    Inside :func:`output_set` the rename waits for the end of the set. ``flag`` names
    the command-line option in error messages; ``allow_stdout`` lets ``-`` mean stdout.
    """
    outer = _CURRENT.get()
    with output_set(fsync=fsync) as s:
        tmp = s.new_temp(path, flag=flag, allow_stdout=allow_stdout)
        try:
            yield tmp
        except BaseException:
            if outer is not None:  # the set's abort would remove it too; do it now
                with contextlib.suppress(OSError):
                    tmp.unlink()
            raise


def write_text(path: str | Path, text: str, *, flag: str = "", allow_stdout: bool = False) -> None:
    """Atomically write ``text`` (UTF-8) to ``path`` (``-``: stdout, when allowed)."""
    with atomic_path(path, flag=flag, allow_stdout=allow_stdout) as tmp:
        tmp.write_text(text, encoding="utf-8")


def readable(path: str | Path) -> Path:
    """Where to read ``path`` from: inside an output set, a pending output reads as its new
    content (``toolkit demo`` replays the recording it has just written); else ``path``."""
    s = _CURRENT.get()
    p = Path(path)
    if s is not None:
        try:
            key = p.resolve()
        except OSError:
            return p
        for q in reversed(s.pending):
            if not is_stdout(q.final) and q.final.resolve() == key and q.tmp.exists():
                return q.tmp
    return p


def last_set() -> OutputSet | None:
    """The most recent top-level output set of this process (None before the first)."""
    return _LAST
