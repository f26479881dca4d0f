"""Monte Carlo throughput: one-orbit runs per minute per core (target >= 60, DESIGN.md).

Run: python benchmarks/bench_montecarlo.py [--runs N]

Baseline measured in the same process: the serial in-process campaign (one core,
compiled kernels warm). Then the local process pool with every core and, when
Dask is installed, a 2-worker LocalCluster. Printed as runs/min, runs/min/core and
the ratio to the serial baseline and to the 60 runs/min/core target.
"""

from __future__ import annotations

import argparse
import os
import time

from toolkit.analysis.montecarlo import run_campaign, run_one
from toolkit.config import load_scenario

TARGET_PER_CORE = 60.0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=16)
    args = ap.parse_args()
    s = load_scenario("paper", scenario={"duration_s": 5700.0})
    run_one(s, 0, 0)  # compile / load numba caches outside the timing
    cores = os.cpu_count() or 1
    rows = []

    t = time.perf_counter()
    base = run_campaign(s, args.runs, workers=1, base_seed=7)
    serial = args.runs / (time.perf_counter() - t) * 60.0
    rows.append(("serial (in-process, 1 core)", 1, serial))

    t = time.perf_counter()
    pool = run_campaign(s, args.runs, workers=cores, base_seed=7)
    rate = args.runs / (time.perf_counter() - t) * 60.0
    rows.append((f"process pool ({cores} workers, incl. spawn)", cores, rate))
    assert pool.metrics.equals(base.metrics), "pool and serial tables differ"

    try:
        from distributed import LocalCluster
    except ImportError:
        LocalCluster = None
    if LocalCluster is not None:
        with LocalCluster(
            n_workers=cores, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cl:
            run_campaign(s, cores, scheduler=cl.scheduler_address, base_seed=99)  # warm the workers
            t = time.perf_counter()
            dk = run_campaign(s, args.runs, scheduler=cl.scheduler_address, base_seed=7)
            rate = args.runs / (time.perf_counter() - t) * 60.0
        rows.append((f"Dask LocalCluster ({cores} workers, warm)", cores, rate))
        assert dk.metrics.equals(base.metrics), "Dask and serial tables differ"

    print(
        f"one-orbit runs (5,700 s, simulate + SSKF + EKF + metrics), {args.runs} runs per backend"
    )
    print(f"{'backend':44s} {'runs/min':>9s} {'per core':>9s} {'x serial':>9s} {'x target':>9s}")
    for name, n, r in rows:
        print(f"{name:44s} {r:9.1f} {r / n:9.1f} {r / serial:9.2f} {r / n / TARGET_PER_CORE:9.2f}")


if __name__ == "__main__":
    main()
