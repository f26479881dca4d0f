"""Open a ``.rrd`` (or an MCAP recording) in the Rerun viewer.

With a display (``DISPLAY`` or ``WAYLAND_DISPLAY``) and no ``--web``, the
native viewer opens the file. Otherwise the bundled web viewer is served: the
``rerun`` CLI shipped with rerun-sdk loads the file (``.mcap`` through Rerun's
own MCAP importer) into its gRPC proxy and hosts the web viewer over HTTP,
both bound to ``bind`` (127.0.0.1 by default; the rerun CLI itself defaults to
0.0.0.0, which would publish the recording to the network). The URL is
printed, and the call blocks until Ctrl-C, then stops the server's whole
process group so that nothing keeps listening.

The SDK's in-process ``rr.serve_grpc`` / ``rr.serve_web_viewer`` take no bind
address in 0.41, hence the subprocess.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import webbrowser
from pathlib import Path
from urllib.parse import quote

from toolkit.errors import ToolkitError

#: file types the viewer opens
VIEWABLE_SUFFIXES: tuple[str, ...] = (".rrd", ".rbl", ".mcap")
#: how long to wait for the server to listen before giving up (s)
STARTUP_TIMEOUT_S: float = 30.0


def rerun_executable() -> str:
    """Path of the ``rerun`` binary that ships with rerun-sdk (not the Python wrapper).

    Running the binary itself keeps the process tree to one process, so that
    stopping it stops everything.
    """
    try:
        import rerun_cli

        exe = Path(rerun_cli.__file__).parent / "rerun"
        if exe.is_file() and os.access(exe, os.X_OK):
            return str(exe)
    except ImportError:
        pass
    found = shutil.which("rerun")
    if found is None:
        raise ToolkitError("the rerun viewer is not installed; pip install 'rerun-sdk==0.41.*'")
    return found


def has_display() -> bool:
    """True when a native window can open (an X11 or Wayland display is set)."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _url_host(bind: str) -> str:
    """The host to put in a URL for a server bound to ``bind``."""
    if bind in ("0.0.0.0", ""):
        return "127.0.0.1"
    if bind == "::":
        return "[::1]"
    return f"[{bind}]" if ":" in bind else bind


def _free_port(bind: str) -> int:
    family = socket.AF_INET6 if ":" in bind else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.bind((bind, 0))
        return int(s.getsockname()[1])


def _port_open(host: str, port: int) -> bool:
    with (
        contextlib.suppress(OSError),
        socket.create_connection((host.strip("[]"), port), timeout=0.5),
    ):
        return True
    return False


def web_viewer_url(bind: str, web_port: int, grpc_port: int) -> str:
    """URL of the web viewer connected to the gRPC proxy holding the file."""
    host = _url_host(bind)
    proxy = f"rerun+http://{host}:{grpc_port}/proxy"
    return f"http://{host}:{web_port}/?url={quote(proxy, safe='')}"


def _stop(proc: subprocess.Popen) -> None:
    """Stop the server's process group: SIGTERM, then SIGKILL after 5 s."""
    if proc.poll() is not None:
        return
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(timeout=5.0)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def _last_line(log: Path) -> str:
    try:
        lines = [ln.strip() for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    # prefer the line that says what went wrong
    for ln in reversed(lines):
        if "WARN" in ln or "ERROR" in ln or "error" in ln:
            return ln
    return lines[-1] if lines else ""


def _check_file(path: Path) -> Path:
    if not path.exists():
        raise ToolkitError(
            f"{path}: no such file; give a .rrd written by `toolkit replay` or a .mcap recording"
        )
    if not path.is_file():
        raise ToolkitError(f"{path}: not a file; give a .rrd or .mcap file")
    if path.suffix.lower() not in VIEWABLE_SUFFIXES:
        raise ToolkitError(
            f"{path}: cannot view a '{path.suffix}' file; give a .rrd (from `toolkit replay`) or a .mcap"
        )
    # the viewer would serve an empty page for a file it cannot read: look at the magic first
    magic = {".rrd": b"RRF", ".rbl": b"RRF", ".mcap": b"\x89MCAP"}.get(path.suffix.lower())
    try:
        with path.open("rb") as fh:
            head = fh.read(8)
    except OSError as exc:
        raise ToolkitError(f"{path}: cannot read ({exc.strerror})") from None
    if not head:
        raise ToolkitError(f"{path}: the file is empty; give a recording with data")
    if magic is not None and not head.startswith(magic):
        kind = "Rerun recording" if magic == b"RRF" else "MCAP file"
        raise ToolkitError(f"{path}: not a {kind} (bad magic bytes); is it the right file?")
    return path


def _die_with_parent() -> None:  # pragma: no cover - runs in the child before exec
    """Linux: the server gets SIGTERM if toolkit dies (it lives in its own session)."""
    with contextlib.suppress(Exception):
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def view(
    path: Path, *, web: bool, bind: str = "127.0.0.1", port: int = 9090, open_browser: bool = True
) -> int:
    """Show ``path`` (.rrd, .rbl or .mcap) in the Rerun viewer; returns an exit code.

    Native viewer when a display exists and ``web`` is False; otherwise serves
    the web viewer on ``bind``:``port`` (the gRPC proxy on a free port of the
    same address), prints the URL, optionally opens a browser, and blocks
    until Ctrl-C. Raises ToolkitError (one line) for a missing or unsupported
    file, a port in use or a server that does not start.
    """
    path = _check_file(Path(path))
    exe = rerun_executable()
    if not web and has_display():
        # the native viewer also starts a local gRPC server: bind it like the web one
        cmd = [exe, "--bind", bind, "--port", str(_free_port(bind)), str(path)]
        return _run(cmd, url=None, open_browser=False, bind=bind, port=None)
    if not web:
        print("toolkit: no display found (DISPLAY/WAYLAND_DISPLAY unset): serving the web viewer")
    if _port_open(_url_host(bind), port):
        raise ToolkitError(f"port {port} on {bind} is already in use; pass another --port")
    grpc_port = _free_port(bind)
    cmd = [
        exe,
        "--serve-web",
        "--bind",
        bind,
        "--port",
        str(grpc_port),
        "--web-viewer-port",
        str(port),
        "--hide-welcome-screen",
        str(path),
    ]
    url = web_viewer_url(bind, port, grpc_port)
    return _run(cmd, url=url, open_browser=open_browser, bind=bind, port=port)


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def _run(
    cmd: list[str], *, url: str | None, open_browser: bool, bind: str, port: int | None
) -> int:
    """Run the viewer/server in its own process group until it exits or Ctrl-C.

    SIGINT (even if inherited as ignored, as in a background job), SIGTERM and
    SIGHUP all make the same clean stop (the server lives in its own session,
    so it would otherwise outlive us).
    """
    import threading

    previous: dict[int, object] = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            previous[sig] = signal.signal(sig, _interrupt)
    try:
        return _run_server(cmd, url=url, open_browser=open_browser, bind=bind, port=port)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)  # type: ignore[arg-type]


def _run_server(
    cmd: list[str], *, url: str | None, open_browser: bool, bind: str, port: int | None
) -> int:
    with tempfile.NamedTemporaryFile(
        "w+b", prefix="toolkit-rerun-", suffix=".log", delete=False
    ) as lf:
        log = Path(lf.name)
    env = dict(os.environ)
    env.setdefault("RUST_LOG", "warn")  # the server's info lines would bury the URL
    try:
        with log.open("wb") as out:
            proc = subprocess.Popen(
                cmd,
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=subprocess.STDOUT,
                start_new_session=True,  # own process group: one killpg stops all of it
                env=env,
                preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None,
            )
        try:
            if port is not None and url is not None:
                deadline = time.monotonic() + STARTUP_TIMEOUT_S
                while not _port_open(_url_host(bind), port):
                    if proc.poll() is not None:
                        raise ToolkitError(
                            f"the Rerun web viewer did not start on {bind}:{port} ({_last_line(log)})"
                        )
                    if time.monotonic() > deadline:
                        raise ToolkitError(
                            f"the Rerun web viewer did not listen on {bind}:{port} within "
                            f"{STARTUP_TIMEOUT_S:g} s ({_last_line(log)})"
                        )
                    time.sleep(0.1)
                print(f"Rerun web viewer: {url}", flush=True)
                print("Press Ctrl-C to stop.", flush=True)
                if open_browser:
                    with contextlib.suppress(Exception):
                        webbrowser.open(url)
            rc = proc.wait()
            if rc != 0:
                raise ToolkitError(f"the Rerun viewer exited with code {rc} ({_last_line(log)})")
            return 0
        except KeyboardInterrupt:
            print("stopping the viewer", file=sys.stderr)
            return 0
        finally:
            _stop(proc)
    finally:
        log.unlink(missing_ok=True)
