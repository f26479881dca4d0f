"""Regenerate the golden recording (only when the model is meant to change; say why in the commit).

python tests/data/make_golden.py
"""

from pathlib import Path

from toolkit.config import load_scenario
from toolkit.flight import simulate_recording

GOLDEN = Path(__file__).with_name("golden_paper_60s.mcap")
SCENARIO = {"scenario": {"duration_s": 60.0, "seed": 42, "name": "golden"}}

if __name__ == "__main__":
    simulate_recording(load_scenario("paper", **SCENARIO), GOLDEN)
    print(f"wrote {GOLDEN} ({GOLDEN.stat().st_size} bytes)")
