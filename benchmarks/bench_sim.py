"""Closed-loop simulator speed (DESIGN.md targets), printed as ratios measured in one run.

    python benchmarks/bench_sim.py [--no-day]

* one orbit (5,700 s, 100 Hz dynamics, 10 Hz gyro, 2 Hz control), ideal estimator:
  target <= 2 s, aim <= 0.6 s (Monte Carlo: >= 60 one-orbit runs per minute per core);
* one day (86,400 s), ideal estimator: target <= 30 s;
* one orbit through the per-tick Python protocol (a delegating estimator): the
  overhead an on-board filter adapter pays before its own work;
* the compiled RK4 step against a straightforward per-step numpy RK4 of the same
  equations (the baseline, measured here).

First-call compilation is excluded (a warm-up run fills numba's cache).

Streaming (issue 12): ``toolkit simulate`` of 1, 3 and 30 days (``--days``), each a child
process whose peak RSS and CPU come from wait4; target <= 400 MB peak whatever the
duration. The import floor (a child that only imports what ``toolkit simulate`` imports)
is measured in the same run, so "data" = peak - floor is the part that could grow with
the duration. ``--peer DIR`` runs the same commands from another checkout side by side
(e.g. the code before streaming: 952 MB for one day).

    python benchmarks/bench_sim.py [--no-day] [--days 1,3,30] [--peer DIR] [--no-stream]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from toolkit.config import load_scenario
from toolkit.sim import kernels as K
from toolkit.sim.closed_loop import simulate
from toolkit.sim.dynamics import propagate
from toolkit.sim.onboard import IdealEstimator, OnboardEstimate

sys.path.insert(0, str(Path(__file__).resolve().parent))
from children import DAY_S, import_floor, parse_days, peer_env, run_child, toolkit_cmd  # noqa: E402

#: what `toolkit simulate` imports before it reads any data
SIM_IMPORTS = "toolkit.cli,toolkit.flight,toolkit.sim.closed_loop,toolkit.telemetry.writer,numba"


class Delegating:
    """Protocol estimator returning the truth: exercises the Python path only."""

    def __init__(self) -> None:
        self._ideal = IdealEstimator()

    def set_truth(self, estimate: OnboardEstimate) -> None:
        self._ideal.set_truth(estimate)

    def step(self, **kw):
        return self._ideal.step(**kw)


def _best(fn, repeat: int, clock=time.perf_counter) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = clock()
        fn()
        best = min(best, clock() - t0)
    return best


def _cpu(fn, repeat: int) -> float:
    """Process CPU time: what the run costs when the 2 cores are shared with other work."""
    return _best(fn, repeat, time.process_time)


def _numpy_rk4(x, h, J, Jinv, n_steps):
    """Straightforward numpy RK4 of the same state (q, w, h_w, theta), torque-free."""

    def f(x):
        q, w, hw = x[0:4], x[4:7], x[7:10]
        dq = np.empty(4)
        dq[:3] = 0.5 * (q[3] * w - np.cross(w, q[:3]))
        dq[3] = -0.5 * w @ q[:3]
        dw = Jinv @ (-np.cross(w, J @ w + hw))
        return np.concatenate([dq, dw, np.zeros(3), w])

    for _ in range(n_steps):
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        x[0:4] /= np.linalg.norm(x[0:4])
    return x


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-day", action="store_true", help="skip the one-day run")
    ap.add_argument("--days", default="1,3,30", help="durations of the streaming runs (days)")
    ap.add_argument("--peer", type=Path, default=None, help="another checkout, run side by side")
    ap.add_argument("--no-stream", action="store_true", help="skip the streaming runs")
    ap.add_argument("--only-stream", action="store_true", help="only the streaming runs")
    args = ap.parse_args()
    if args.only_stream:
        streaming(parse_days(args.days), args.peer)
        return

    orbit = load_scenario("paper", scenario={"duration_s": 5700.0})
    simulate(load_scenario("paper", scenario={"duration_s": 10.0}))  # compile / load the cache
    simulate(load_scenario("paper", scenario={"duration_s": 10.0}), onboard=Delegating())

    steps_orbit = int(5700.0 * orbit.rates.dynamics_hz)
    n_ticks = int(5700.0 * orbit.rates.control_hz) + 1
    print(
        f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (wall time suffers "
        "when others share them; CPU time is the process's own cost)"
    )
    t_orbit = _best(lambda: simulate(orbit), 3)
    c_orbit = _cpu(lambda: simulate(orbit), 3)
    print(
        f"one orbit, ideal      : {t_orbit:6.3f} s wall, {c_orbit:6.3f} s CPU; "
        f"target 2 s -> wall {t_orbit / 2.0:5.2f} of it; aim 0.6 s -> wall {t_orbit / 0.6:5.2f}, "
        f"CPU {c_orbit / 0.6:5.2f}; {steps_orbit / c_orbit / 1e6:5.2f} M RK4 steps per CPU s; "
        f"{60.0 / c_orbit:5.0f} orbits per CPU minute"
    )
    t_py = _best(lambda: simulate(orbit, onboard=Delegating()), 2)
    c_py = _cpu(lambda: simulate(orbit, onboard=Delegating()), 2)
    print(
        f"one orbit, Python path: {t_py:6.3f} s wall, {c_py:6.3f} s CPU "
        f"({(c_py - c_orbit) / n_ticks * 1e6:5.1f} us CPU per control tick of protocol overhead; "
        f"{c_py / c_orbit:4.2f}x the kernel path)"
    )

    J = np.asarray(orbit.spacecraft.inertia_kg_m2, dtype=float)
    x0 = np.zeros(K.NX)
    x0[3] = 1.0
    x0[4:7] = [1e-3, -2e-3, 5e-4]
    n_np = 2000
    t_np = _cpu(lambda: _numpy_rk4(x0.copy(), 0.01, J, np.linalg.inv(J), n_np), 2) / n_np
    n_c = 500_000
    t_c = _cpu(lambda: propagate(x0[0:4], x0[4:7], J, h_s=0.01, n_steps=n_c), 3) / n_c
    print(
        f"RK4 step (CPU)        : compiled {t_c * 1e9:6.0f} ns, numpy baseline {t_np * 1e6:6.1f} us "
        f"-> {t_np / t_c:6.0f}x"
    )

    if not args.no_day:
        day = load_scenario("paper", scenario={"duration_s": 86400.0})
        t0, c0 = time.perf_counter(), time.process_time()
        simulate(day)
        t_day, c_day = time.perf_counter() - t0, time.process_time() - c0
        print(
            f"one day, ideal        : {t_day:6.2f} s wall, {c_day:6.2f} s CPU; target 30 s -> "
            f"wall {t_day / 30.0:5.2f} of it; "
            f"{86400.0 * day.rates.dynamics_hz / c_day / 1e6:5.2f} M RK4 steps per CPU s"
        )

    if not args.no_stream:
        streaming(parse_days(args.days), args.peer)


def streaming(days: list[float], peer: Path | None) -> None:
    """Peak RSS and CPU of `toolkit simulate` per duration (children measured by wait4)."""
    floor = import_floor(SIM_IMPORTS)
    print(
        f"\nstreaming `toolkit simulate` (paper scenario); target <= 400 MB peak. Floors: the "
        f"imports alone {floor.peak_mb:.0f} MB; 'growth' = peak - peak of a 60 s run (imports, "
        "compiled kernels loaded, one block): what grows with the duration"
    )
    print(
        f"{'run':>6s} {'days':>5s} {'wall s':>8s} {'CPU s':>8s} {'peak MB':>8s} "
        f"{'growth MB':>9s} {'file MB':>8s} {'CPU s/day':>9s}"
    )
    runs = [("this", None)] + ([("peer", peer)] if peer is not None else [])
    with tempfile.TemporaryDirectory(prefix="bench_sim_") as tmp:
        short: dict[str, float] = {}
        for name, where in runs:  # warms the numba cache too (compilation is not measured)
            for _ in range(2):
                c = run_child(
                    toolkit_cmd("simulate", "--duration", "60", "-q", "-o", f"{tmp}/w.mcap"),
                    env=peer_env(where),
                )
            short[name] = c.peak_mb
        for d in days:
            for name, where in runs:
                out = Path(tmp) / f"{name}_{d:g}d.mcap"
                c = run_child(
                    toolkit_cmd("simulate", "--duration", f"{d * DAY_S:g}", "-q", "-o", str(out)),
                    env=peer_env(where),
                )
                if c.returncode != 0:
                    print(f"{name:>6s} {d:5g}  failed ({c.returncode}): {c.stderr.strip()[-200:]}")
                    continue
                size = out.stat().st_size / 1e6
                out.unlink()  # 30 days are 3 GB
                print(
                    f"{name:>6s} {d:5g} {c.wall_s:8.1f} {c.cpu_s:8.1f} {c.peak_mb:8.0f} "
                    f"{c.peak_mb - short[name]:9.0f} {size:8.0f} {c.cpu_s / d:9.1f}"
                )


if __name__ == "__main__":
    main()
