"""The README's main command works with the core dependencies alone.

`pip install -e . && toolkit demo` must not need anything from the test extra:
the demo (simulate, write, read, both filters, .rrd) runs here with every
test-only package made unimportable.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

# Pillow is not blocked: rerun-sdk, a core dependency, requires it
TEST_ONLY = (
    "mcap_protobuf",
    "mcap_ros2",
    "hypothesis",
    "distributed",
    "dask",
    "playwright",
    "pytest",
)

SCRIPT = """
import sys
blocked = set(sys.argv[2].split(","))

class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in blocked:
            raise ModuleNotFoundError(f"{name} is a test-only package (blocked)")
        return None

sys.meta_path.insert(0, Block())
from toolkit.cli import main
raise SystemExit(main(["demo", "--out-dir", sys.argv[1], "--duration", "300", "-q"]))
"""


def test_demo_runs_without_test_only_packages(tmp_path: Path) -> None:
    r = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(tmp_path), ",".join(TEST_ONLY)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert (tmp_path / "demo.rrd").stat().st_size > 0
