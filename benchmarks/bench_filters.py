"""Filter kernels: ns per gyro step, compiled (numba) against a straightforward numpy loop, same run.

    python benchmarks/bench_filters.py [--steps 864000] [--numpy-steps 20000] [--peer DIR]

Prints a table: compiled ns/step (whole array), numpy-loop ns/step (same maths,
per-step numpy 3x3 / 6x6 operations), the speed-up, the DESIGN.md target, and the
cost of one closed-loop call (5 gyro samples + 1 measurement, i.e. 0.5 s at 2 Hz).
Timings are the best CPU (process) time of several repeats, since the 2-core machine is
shared; the compiled figure is the whole ``run_sskf``/``run_ekf`` call (output
allocation included); the ratios are measured in the same process.

``--peer DIR`` also times another checkout of the toolkit (for example the code before the
filter engine: ``git worktree add /tmp/old cd5534e``) on the same seeded inputs, in a child
process importing ``toolkit`` from DIR, interleaved with this checkout's runs, and prints
the ratio of the two: the old code is the peer, not a target number.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

from toolkit import DEG
from toolkit.config import FilterConfig
from toolkit.estimators.ekf import run_ekf
from toolkit.estimators.sskf import run_sskf
from toolkit.estimators.steady_state import steady_state
from toolkit.estimators.types import FilterInputs
from toolkit.rotations import dcm_to_quat, euler321_to_dcm, incremental_dcm, r2, skew

N_ORBIT = 0.0011068


def make_inputs(n: int, rng: np.random.Generator) -> FilterInputs:
    """Earth-pointing at the orbital rate: 10 Hz increments with ARW, 1 Hz sensor angles with noise."""
    tg = 0.1
    t = np.arange(1, n + 1, dtype=np.int64) * 100_000_000
    dth = np.array([0.0, -N_ORBIT * tg, 0.0]) + rng.normal(scale=7.27e-6 * np.sqrt(tg), size=(n, 3))
    mt = t[9::10]
    m = len(mt)
    eul = rng.normal(size=(m, 3)) * np.array([0.0667, 0.1, 0.0333]) * DEG
    cli = r2(-N_ORBIT * mt * 1e-9)
    return FilterInputs(
        gyro_t_ns=t,
        gyro_dtheta_B_rad=dth,
        meas_t_ns=mt,
        meas_euler_BL_rad=eul,
        meas_C_LI=cli,
        init_C_LI=np.eye(3),
    )


def config() -> FilterConfig:
    return FilterConfig(
        t_gyro_s=0.1,
        t_update_s=3.0,
        sigma_v=7.27e-6,
        sigma_u=5e-10,
        sigma_e=1e-6,
        sigma_n=(0.0667 * DEG, 0.1 * DEG, 0.0333 * DEG),
        initial_sigma_attitude_rad=0.1 * DEG,
        initial_sigma_bias_rad_s=1e-4 * DEG,
        nis_gate=16.0,
    )


def _residual(c_hat: np.ndarray, eul: np.ndarray, c_li: np.ndarray) -> np.ndarray:
    e = euler321_to_dcm(eul) @ c_li @ c_hat.T
    return 0.5 * np.array([e[1, 2] - e[2, 1], e[2, 0] - e[0, 2], e[0, 1] - e[1, 0]])


def numpy_sskf(inp: FilterInputs, cfg: FilterConfig) -> None:
    """The SSKF step by step with numpy 3x3 operations (eqs. 6-28), outputs as the kernel writes them."""
    ss = steady_state(
        cfg.sigma_v, cfg.sigma_u, cfg.sigma_e, np.asarray(cfg.sigma_n), cfg.t_update_s
    )
    tg, n = cfg.t_gyro_s, len(inp.gyro_t_ns)
    c = euler321_to_dcm(inp.meas_euler_BL_rad[0]) @ inp.meas_C_LI[0]
    b = np.zeros(3)
    t_corr = np.full(3, inp.meas_t_ns[0])
    q = np.empty((n, 4))
    sig = np.empty((n, 3))
    m, next_due = 1, inp.meas_t_ns[0] + round(cfg.t_update_s * 1e9)
    for k in range(n):
        th = inp.gyro_dtheta_B_rad[k] - tg * b
        c = incremental_dcm(th) @ c
        tk = inp.gyro_t_ns[k]
        if m < len(inp.meas_t_ns) and inp.meas_t_ns[m] == tk:
            if tk >= next_due:
                r = _residual(c, inp.meas_euler_BL_rad[m], inp.meas_C_LI[m])
                c = (np.eye(3) - skew(ss.gain_theta * r)) @ c
                c = c + 0.5 * (np.eye(3) - c @ c.T) @ c
                b = b - ss.gain_bias * r
                t_corr[:] = tk
                next_due += round(cfg.t_update_s * 1e9)
            m += 1
        tau = (tk - t_corr) * 1e-9
        p = np.where(
            tau > 0,
            ss.p_theta_fwd + 2 * tau * ss.p_theta_bias_fwd + tau**2 * ss.p_bias_post
            + cfg.sigma_v**2 * tau + cfg.sigma_u**2 * tau**3 / 3,
            ss.p_theta_post,
        )  # fmt: skip
        sig[k] = np.sqrt(p)
        q[k] = dcm_to_quat(c)


def numpy_ekf(inp: FilterInputs, cfg: FilterConfig) -> None:
    """The EKF step by step with numpy 6x6 operations: P = Phi P Phi' + Q, Joseph scalar updates."""
    tg, n = cfg.t_gyro_s, len(inp.gyro_t_ns)
    c = euler321_to_dcm(inp.meas_euler_BL_rad[0]) @ inp.meas_C_LI[0]
    b = np.zeros(3)
    p = np.diag([cfg.initial_sigma_attitude_rad**2] * 3 + [cfg.initial_sigma_bias_rad_s**2] * 3)
    qa = cfg.sigma_v**2 * tg + cfg.sigma_u**2 * tg**3 / 3
    qab, qb = cfg.sigma_u**2 * tg**2 / 2, cfg.sigma_u**2 * tg
    qm = np.block([[qa * np.eye(3), -qab * np.eye(3)], [-qab * np.eye(3), qb * np.eye(3)]])
    rv = np.asarray(cfg.sigma_n) ** 2 + cfg.sigma_e**2
    phi = np.eye(6)
    phi[:3, 3:] = -tg * np.eye(3)
    q = np.empty((n, 4))
    sig = np.empty((n, 6))
    m, next_due = 1, inp.meas_t_ns[0] + round(cfg.t_update_s * 1e9)
    for k in range(n):
        th = inp.gyro_dtheta_B_rad[k] - tg * b
        ci = incremental_dcm(th)
        c = ci @ c
        phi[:3, :3] = ci
        p = phi @ p @ phi.T + qm
        tk = inp.gyro_t_ns[k]
        if m < len(inp.meas_t_ns) and inp.meas_t_ns[m] == tk:
            if tk >= next_due:
                r = _residual(c, inp.meas_euler_BL_rad[m], inp.meas_C_LI[m])
                x = np.zeros(6)
                for i in range(3):
                    h = np.zeros(6)
                    h[i] = -1.0
                    s = h @ p @ h + rv[i]
                    innov = r[i] - h @ x
                    if innov**2 > cfg.nis_gate * s:
                        continue
                    kk = p @ h / s
                    x = x + kk * innov
                    a = np.eye(6) - np.outer(kk, h)
                    p = a @ p @ a.T + rv[i] * np.outer(kk, kk)
                c = (np.eye(3) + skew(x[:3])) @ c
                c = c + 0.5 * (np.eye(3) - c @ c.T) @ c
                b = b - x[3:]
                next_due += round(cfg.t_update_s * 1e9)
            m += 1
        sig[k] = np.sqrt(np.diag(p))
        q[k] = dcm_to_quat(c)


def best(fn, repeats: int) -> float:
    """Best CPU time of ``repeats`` calls: process time, so other jobs on the shared
    2-core machine do not count as ours (both sides of each ratio are timed alike)."""
    out = np.inf
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        out = min(out, time.process_time() - t0)
    return out


def peer_times(peer: str, steps: int, repeats: int) -> dict[str, float]:
    """ns/step and closed-loop us/call of the toolkit checked out at ``peer`` (child process)."""
    env = dict(os.environ, PYTHONPATH=os.path.abspath(peer), BENCH_FILTERS_CHILD="1")
    out = subprocess.run(
        [sys.executable, __file__, "--steps", str(steps), "--repeats", str(repeats)],
        env=env, capture_output=True, text=True, check=True, cwd=os.path.abspath(peer),
    )  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])


def compiled_times(
    big: FilterInputs, small: FilterInputs, cfg: FilterConfig, repeats: int
) -> dict[str, float]:
    """ns per gyro step (the whole-array call) and us per closed-loop call, per filter."""
    out: dict[str, float] = {}
    for name, run in (("SSKF", run_sskf), ("EKF", run_ekf)):
        out[name] = best(lambda run=run: run(big, cfg), repeats) / len(big.gyro_t_ns) * 1e9
        blocks = closed_loop_blocks(small)

        def closed_loop(run=run, blocks=blocks) -> None:
            st = None
            for blk in blocks:
                _, st = run(blk, cfg, st)

        out[name + "_call_us"] = best(closed_loop, repeats) / len(blocks) * 1e6
        try:  # the closed loop as toolkit.flight runs it: the state updated in place
            run(blocks[0], cfg, None, consume=True)
        except TypeError:  # a checkout without it (the peer)
            continue

        def consumed(run=run, blocks=blocks) -> None:
            st = None
            for blk in blocks:
                _, st = run(blk, cfg, st, consume=True)

        out[name + "_consume_us"] = best(consumed, repeats) / len(blocks) * 1e6
    return out


def closed_loop_blocks(small: FilterInputs) -> list[FilterInputs]:
    """200 calls of 5 gyro samples, a measurement every second call (0.5 s at 2 Hz)."""
    blocks = []
    for j in range(200):
        g = slice(5 * j, 5 * j + 5)
        mm = slice(j // 2, j // 2 + 1) if j % 2 == 1 else slice(0, 0)
        blocks.append(
            FilterInputs(
                gyro_t_ns=small.gyro_t_ns[g], gyro_dtheta_B_rad=small.gyro_dtheta_B_rad[g],
                meas_t_ns=small.meas_t_ns[mm], meas_euler_BL_rad=small.meas_euler_BL_rad[mm],
                meas_C_LI=small.meas_C_LI[mm], init_C_LI=small.init_C_LI,
            )
        )  # fmt: skip
    return blocks


def main() -> None:
    if os.environ.get("BENCH_FILTERS_CHILD"):
        return child()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--steps", type=int, default=864_000, help="gyro steps for the compiled run (one day)"
    )
    ap.add_argument("--numpy-steps", type=int, default=20_000, help="gyro steps for the numpy loop")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument(
        "--peer", help="another toolkit checkout to time side by side (e.g. the old code)"
    )
    args = ap.parse_args()
    rng = np.random.default_rng(1)
    cfg = config()
    big = make_inputs(args.steps, rng)
    small = make_inputs(args.numpy_steps, rng)
    # compile / load the cache outside the timing
    run_sskf(small, cfg)
    run_ekf(small, cfg)
    rows = []
    for name, run, ref, target in (
        ("SSKF", run_sskf, numpy_sskf, 100.0),
        ("EKF", run_ekf, numpy_ekf, 200.0),
    ):
        t_fast = best(lambda run=run: run(big, cfg), args.repeats) / args.steps * 1e9
        t_np = (
            best(lambda ref=ref: ref(small, cfg), max(1, args.repeats // 2))
            / args.numpy_steps
            * 1e9
        )
        # the closed loop: 5 gyro samples and one measurement per call, state carried along
        blocks = closed_loop_blocks(small)

        def closed_loop(run=run, blocks=blocks) -> None:
            st = None
            for blk in blocks:
                _, st = run(blk, cfg, st)

        t_call = best(closed_loop, args.repeats) / len(blocks) * 1e6
        rows.append((name, t_fast, t_np, t_np / t_fast, target, t_call))
    print(f"{'filter':6} {'compiled ns/step':>17} {'numpy ns/step':>14} {'speed-up':>9} {'target ns':>10} "
          f"{'ok':>3} {'5-step call us':>15}")  # fmt: skip
    for name, t_fast, t_np, ratio, target, t_call in rows:
        ok = "yes" if (t_fast <= target and ratio >= 50) else "NO"
        print(
            f"{name:6} {t_fast:17.1f} {t_np:14.0f} {ratio:8.0f}x {target:10.0f} {ok:>3} {t_call:15.1f}"
        )
    print(
        f"({args.steps} compiled steps, {args.numpy_steps} numpy-loop steps, best of {args.repeats})"
    )
    if args.peer:
        # interleave: this checkout, the peer, this checkout again, the peer again; best of each
        ours = [compiled_times(big, small, cfg, args.repeats)]
        theirs = [peer_times(args.peer, args.steps, args.repeats)]
        ours.append(compiled_times(big, small, cfg, args.repeats))
        theirs.append(peer_times(args.peer, args.steps, args.repeats))
        print(f"side by side with {args.peer} (best of two interleaved rounds):")
        print(f"{'':14} {'this ns/step':>13} {'peer ns/step':>13} {'ratio':>6} "
              f"{'this us/call':>13} {'peer us/call':>13} {'ratio':>6}")  # fmt: skip
        for name in ("SSKF", "EKF"):
            a = min(o[name] for o in ours)
            b = min(o[name] for o in theirs)
            ac = min(o[name + "_call_us"] for o in ours)
            bc = min(o[name + "_call_us"] for o in theirs)
            print(
                f"{name:14} {a:13.1f} {b:13.1f} {a / b:6.2f} {ac:13.1f} {bc:13.1f} {ac / bc:6.2f}"
            )
            if name + "_consume_us" in ours[0]:
                cc = min(o[name + "_consume_us"] for o in ours)
                print(f"{'':14} closed loop as toolkit.flight runs it (state in place): "
                      f"{cc:.1f} us/call, {cc / bc:.2f} x the peer's call")  # fmt: skip


def child() -> None:
    """Peer mode: time the toolkit importable here on the same seeded inputs; print JSON."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=864_000)
    ap.add_argument("--repeats", type=int, default=5)
    args, _ = ap.parse_known_args()
    rng = np.random.default_rng(1)
    cfg = config()
    big = make_inputs(args.steps, rng)
    small = make_inputs(20_000, rng)
    run_sskf(small, cfg)
    run_ekf(small, cfg)
    print(json.dumps(compiled_times(big, small, cfg, args.repeats)))


if __name__ == "__main__":
    main()
