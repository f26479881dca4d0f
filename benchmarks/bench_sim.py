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
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from toolkit.config import load_scenario
from toolkit.sim import kernels as K
from toolkit.sim.closed_loop import simulate
from toolkit.sim.dynamics import propagate
from toolkit.sim.onboard import IdealEstimator, OnboardEstimate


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
    args = ap.parse_args()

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


if __name__ == "__main__":
    main()
