"""No-regression check: the demo made by this checkout against the demo made by another revision.

    python benchmarks/regression_demo.py --against REV [--seed 1] [--duration S]

Checks out REV in a temporary git worktree, runs ``toolkit demo`` with each code base
(the same interpreter and packages), and compares:

* the MCAP recordings byte for byte (sha256);
* every number of the two summary JSON documents, to a relative 1e-12 (strings such as
  labels are listed when they differ, not counted as numbers);
* the Parquet tables, column by column.

Exit 0 when the MCAP bytes are identical and the numbers agree; 1 otherwise. Between
revisions that change the recording format on purpose (an epoch in log_time, another
chunk size) the MCAP bytes differ by design: the numbers still must agree.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import polars as pl

ROOT = Path(__file__).resolve().parent.parent


def run_demo(code: Path, out: Path, seed: int, duration: float | None) -> None:
    env = dict(os.environ, PYTHONPATH=str(code))
    cmd = [sys.executable, "-m", "toolkit", "demo", "--out-dir", str(out), "--seed", str(seed)]
    if duration is not None:
        cmd += ["--duration", str(duration)]
    subprocess.run(cmd, env=env, cwd=code, check=True, stdout=subprocess.DEVNULL)


def sha256(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def compare_json(a: object, b: object, path: str, out: dict) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out["keys"].append(f"{path}.{k}")
            else:
                compare_json(a[k], b[k], f"{path}.{k}", out)
    elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            compare_json(x, y, f"{path}[{i}]", out)
    elif isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        if a == b:
            return
        rel = abs(a - b) / max(abs(a), abs(b))
        if not math.isfinite(rel) or rel > out["worst"][0]:
            out["worst"] = (rel, path)
    elif a != b and path != ".recording":
        out["strings"].append(f"{path}: {a!r} -> {b!r}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", required=True, help="git revision to compare with")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--duration", type=float, default=None)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="regression-") as tmp:
        tmp = Path(tmp)
        base = tmp / "base"
        subprocess.run(
            ["git", "worktree", "add", "--detach", str(base), args.against],
            cwd=ROOT,
            check=True,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            run_demo(base, tmp / "old", args.seed, args.duration)
            run_demo(ROOT, tmp / "new", args.seed, args.duration)
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(base)], cwd=ROOT)
        old, new = tmp / "old", tmp / "new"
        same_mcap = sha256(old / "demo.mcap") == sha256(new / "demo.mcap")
        out: dict = {"worst": (0.0, None), "keys": [], "strings": []}
        compare_json(
            json.loads((old / "demo.summary.json").read_text()),
            json.loads((new / "demo.summary.json").read_text()),
            "",
            out,
        )
        a, b = pl.read_parquet(old / "demo.parquet"), pl.read_parquet(new / "demo.parquet")
        common = [c for c in a.columns if c in b.columns]
        same_table = a.shape[0] == b.shape[0] and a.select(common).equals(b.select(common))
    print(f"MCAP bytes identical: {same_mcap}")
    print(f"summary numbers: worst relative difference {out['worst'][0]:.3g} at {out['worst'][1]}")
    for s in out["strings"]:
        print(f"summary text differs: {s}")
    for k in out["keys"]:
        print(f"summary key only on one side: {k}")
    print(f"Parquet: {'identical' if same_table else 'DIFFERENT'} on {len(common)} common columns")
    ok = same_mcap and out["worst"][0] <= 1e-12 and same_table
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
