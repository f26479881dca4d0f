"""The real check: what a user sees in the web viewer (Debian's chromium via playwright).

The viewer draws everything into a WebGL canvas (its accessibility tree holds
only an IME text box), so the page is judged by its pixels: once rendered, the
top third of the screen - the first view of the first tab, "Errors vs 1σ",
roll - must show the translucent ±1σ band (a light, tinted area, not the
white/grey plot background) with both filters' error lines in the colours the
writer assigned (SSKF blue, EKF orange) on it.

The screenshot is kept under /tmp (path printed) for a person to look at.
"""

from __future__ import annotations

import io
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.browser

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
]
VIEWPORT = {"width": 1280, "height": 800}
#: software WebGL is slow: poll this long for the first frame with data
RENDER_TIMEOUT_S = 150.0
SCREENSHOT_DIR = Path("/tmp")
REPO = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _hue_masks(img: np.ndarray) -> dict[str, np.ndarray]:
    """Boolean masks of the colours that matter (anti-aliased lines blend with the band)."""
    r, g, b = (img[..., i].astype(int) for i in range(3))
    spread = img.max(axis=2).astype(int) - img.min(axis=2).astype(int)
    return {
        # SSKF (31, 119, 180): clearly blue
        "sskf": (b > r + 60) & (b > g + 25),
        # EKF (230, 85, 13): clearly orange-red
        "ekf": (r > g + 70) & (r > b + 100),
        # band: light and tinted (the plot background and grid are neutral grey/white)
        "band": (img.min(axis=2) > 195) & (spread >= 6),
    }


def judge(img: np.ndarray) -> dict[str, float]:
    """Fractions/counts in the top third of the screenshot (the roll view of the first tab)."""
    h, w, _ = img.shape
    top = img[int(0.08 * h) : int(0.34 * h), int(0.03 * w) : int(0.85 * w), :3]
    m = _hue_masks(top)
    return {
        "band_fraction": float(m["band"].mean()),
        "sskf_pixels": int(m["sskf"].sum()),
        "ekf_pixels": int(m["ekf"].sum()),
    }


def looks_right(j: dict[str, float]) -> bool:
    return j["band_fraction"] > 0.08 and j["sskf_pixels"] > 400 and j["ekf_pixels"] > 400


@pytest.fixture()
def chromium_page():
    if not CHROMIUM.exists():
        pytest.skip(
            "Debian's chromium (/usr/bin/chromium) is not installed; apt-get install chromium"
        )
    sync_api = pytest.importorskip(
        "playwright.sync_api", reason="playwright not installed (extra: browser)"
    )
    pytest.importorskip("PIL", reason="Pillow is needed to read the screenshot")
    with sync_api.sync_playwright() as p:
        # executable_path: never let playwright download its own browser
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            yield browser.new_page(viewport=VIEWPORT)
        finally:
            browser.close()


def _serve(rrd: Path):
    """Start `toolkit view --web` on a free port; returns (process, url)."""
    port = _free_port()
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
    )
    deadline = time.monotonic() + 60
    url = None
    while time.monotonic() < deadline and url is None:
        line = proc.stdout.readline()
        if not line:
            if proc.poll() is not None:
                break
            continue
        if "http://" in line:
            url = line[line.index("http://") :].strip()
    if url is None:
        proc.kill()
        pytest.fail(f"toolkit view --web printed no URL: {proc.stdout.read()}")
    return proc, url


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def _render_and_judge(page, url: str, shot: Path) -> dict[str, float]:
    """Poll screenshots until the check passes (or time runs out); keep the last one at ``shot``."""
    from PIL import Image

    page.goto(url)
    start = time.monotonic()
    j: dict[str, float] = {}
    png = b""
    while time.monotonic() - start < RENDER_TIMEOUT_S:
        time.sleep(2.0)
        # a screenshot under software WebGL takes seconds: it is the poll interval
        png = page.screenshot()
        j = judge(np.asarray(Image.open(io.BytesIO(png)).convert("RGB")))
        print(f"{time.monotonic() - start:.1f} s: {j}")
        if looks_right(j):
            break
    shot.write_bytes(png)
    print(f"screenshot: {shot}")
    return j


def test_judge_rejects_an_empty_viewer():
    # a dark loading screen and a blank white plot must both fail the check
    assert not looks_right(judge(np.full((1000, 1600, 3), (13, 16, 17), np.uint8)))
    assert not looks_right(judge(np.full((1000, 1600, 3), 255, np.uint8)))


def test_errors_tab_shows_error_with_band_first(tmp_path, chromium_page):
    from toolkit.viz.products import example_products
    from toolkit.viz.rerun_log import write_replay_rrd

    rrd = tmp_path / "browser.rrd"
    write_replay_rrd(rrd, example_products(np.random.default_rng(2), duration_s=600.0))
    proc, url = _serve(rrd)
    try:
        assert url.startswith("http://127.0.0.1:")
        j = _render_and_judge(chromium_page, url, SCREENSHOT_DIR / "toolkit_browser_errors_tab.png")
    finally:
        _stop(proc)
    assert proc.returncode == 0
    assert looks_right(j), f"the first view does not show both error lines on their band: {j}"


def test_demo_recording_renders(chromium_page, tmp_path_factory):
    """`toolkit view --web` on the demo's .rrd (``recordings/demo.rrd``, or a short demo made here)."""
    demo = REPO / "recordings" / "demo.rrd"
    if not demo.exists():
        from toolkit.demo import run_demo

        out = tmp_path_factory.mktemp("demo")
        assert run_demo(out_dir=out, duration_s=3000.0, progress=False) == 0
        demo = out / "demo.rrd"
    proc, url = _serve(demo)
    try:
        j = _render_and_judge(chromium_page, url, SCREENSHOT_DIR / "toolkit_browser_demo.png")
    finally:
        _stop(proc)
    assert looks_right(j), (
        f"demo.rrd: the first view does not show both error lines on their band: {j}"
    )
