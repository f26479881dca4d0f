"""`toolkit view`: one-line errors, and the web viewer listens on 127.0.0.1 only and stops cleanly."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from toolkit.cli import main
from toolkit.errors import ToolkitError
from toolkit.viz.view import view, web_viewer_url

REPO = Path(__file__).resolve().parents[1]


def test_missing_file_is_one_line_toolkit_error(tmp_path, capsys):
    with pytest.raises(ToolkitError, match="no such file"):
        view(tmp_path / "absent.rrd", web=True)
    assert main(["view", str(tmp_path / "absent.rrd"), "--web"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "absent.rrd" in err and "Traceback" not in err


def test_unsupported_suffix_is_rejected(tmp_path):
    p = tmp_path / "table.csv"
    p.write_text("a,b\n")
    with pytest.raises(ToolkitError, match=r"\.csv"):
        view(p, web=True)


def test_port_in_use_is_reported(tmp_path):
    from viz_examples import example_products

    from toolkit.viz.rerun_log import write_replay_rrd

    rrd = tmp_path / "x.rrd"
    write_replay_rrd(rrd, example_products(np.random.default_rng(0), duration_s=10.0))
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(ToolkitError, match=f"port {port}"):
            view(rrd, web=True, port=port, open_browser=False)


def test_url_points_at_the_bound_address():
    url = web_viewer_url("127.0.0.1", 9090, 50051)
    assert url == "http://127.0.0.1:9090/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A50051%2Fproxy"
    assert web_viewer_url("0.0.0.0", 1, 2).startswith("http://127.0.0.1:1/")


# ----------------------------------------------------------------------------- sockets


def _tree(root: int) -> set[int]:
    """pids of ``root`` and all its descendants (from /proc/*/stat)."""
    parent: dict[int, int] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            # field 4 (ppid) follows the ")" that closes the command name
            parent[int(d.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    tree, grew = {root}, True
    while grew:
        grew = False
        for pid, pp in parent.items():
            if pp in tree and pid not in tree:
                tree.add(pid)
                grew = True
    return tree


def _socket_inodes(pids: set[int]) -> set[str]:
    inodes: set[str] = set()
    for pid in pids:
        fd_dir = Path(f"/proc/{pid}/fd")
        try:
            for fd in fd_dir.iterdir():
                try:
                    target = os.readlink(fd)
                except OSError:
                    continue
                if target.startswith("socket:["):
                    inodes.add(target[8:-1])
        except OSError:
            continue
    return inodes


def _decode(addr_hex: str) -> tuple[str, int]:
    """Local address of a /proc/net/tcp{,6} row as (ip, port)."""
    ip_hex, port_hex = addr_hex.split(":")
    raw = bytes.fromhex(ip_hex)
    if len(raw) == 4:
        ip = socket.inet_ntop(socket.AF_INET, raw[::-1])
    else:  # four little-endian 32-bit words
        words = b"".join(raw[i : i + 4][::-1] for i in range(0, 16, 4))
        ip = socket.inet_ntop(socket.AF_INET6, words)
    return ip, int(port_hex, 16)


def listening_addresses(pids: set[int]) -> list[tuple[str, int]]:
    """(ip, port) of every TCP socket in LISTEN state owned by ``pids``."""
    inodes = _socket_inodes(pids)
    out = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for row in Path(table).read_text().splitlines()[1:]:
            f = row.split()
            if f[3] == "0A" and f[9] in inodes:  # 0A = TCP_LISTEN
                out.append(_decode(f[1]))
    return out


def test_decode_proc_net_addresses():
    assert _decode("0100007F:2382") == ("127.0.0.1", 9090)
    assert _decode("00000000:1F90") == ("0.0.0.0", 8080)
    assert _decode("00000000000000000000000001000000:0050") == ("::1", 80)


def test_web_viewer_listens_only_on_localhost_and_stops_cleanly(tmp_path):
    from viz_examples import example_products

    from toolkit.viz.rerun_log import write_replay_rrd

    rrd = tmp_path / "served.rrd"
    write_replay_rrd(rrd, example_products(np.random.default_rng(1), duration_s=30.0))
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "toolkit",
            "view",
            str(rrd),
            "--web",
            "--port",
            str(port),
            "--no-browser",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=REPO,
        start_new_session=True,
        env={**os.environ, "DISPLAY": ""},
    )
    try:
        url = None
        deadline = time.monotonic() + 60
        while url is None and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line and proc.poll() is not None:
                break
            if "http://" in line:
                url = line[line.index("http://") :].strip()
        assert url is not None, "no URL printed"
        assert url.startswith(f"http://127.0.0.1:{port}/")
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10) as r:
            assert r.status == 200
        pids = _tree(proc.pid)
        assert len(pids) >= 2  # toolkit and the rerun server
        listening = listening_addresses(pids)
        ports = {p for _, p in listening}
        assert port in ports and len(ports) >= 2, listening  # web viewer + gRPC proxy
        assert {ip for ip, _ in listening} == {"127.0.0.1"}, listening
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGINT)  # what Ctrl-C sends
        try:
            rc = proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            raise
    assert rc == 0
    time.sleep(0.5)
    alive = [p for p in pids if Path(f"/proc/{p}").exists()]
    assert alive == [], f"left behind: {alive}"
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", port), timeout=1).close()
