"""Flight composition: the simulator closed by an on-board estimator, written to MCAP.

``sim`` and ``estimators`` never import each other; this module joins them the
way a flight computer does: the on-board steady-state filter sees only the
gyro increments, the attitude-sensor angles and navigation that the simulator
emits, block by block at the control rate.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from toolkit import rotations as rot
from toolkit.config import FilterConfig, Scenario, filter_config
from toolkit.estimators.types import FilterInputs
from toolkit.sim.onboard import OnboardEstimate


class SskfOnboard:
    """The steady-state KF (eqs. 6-28) with the LPF of eqs. 29-32 as the on-board estimator.

    Called at every control tick with the samples since the previous tick; it
    runs the same resumable kernel that replay runs over the whole recording,
    so replaying a recording reproduces the logged estimate.
    """

    def __init__(
        self, cfg: FilterConfig, *, lpf_enabled: bool, omega_LI_L: NDArray[np.float64]
    ) -> None:
        self.cfg = cfg
        self.lpf_enabled = lpf_enabled
        self._state = None
        self._lpf_state = None
        self._omega_LI_L = np.asarray(omega_LI_L, dtype=float)
        self._last_rate: NDArray[np.float64] | None = None

    def step(
        self,
        *,
        t_now_ns: int,
        C_LI_now: NDArray[np.float64],
        gyro_t_ns: NDArray[np.int64],
        gyro_dtheta_B_rad: NDArray[np.float64],
        meas_t_ns: NDArray[np.int64],
        meas_euler_BL_rad: NDArray[np.float64],
        meas_C_LI: NDArray[np.float64],
    ) -> OnboardEstimate:
        from toolkit.estimators.lpf import lowpass
        from toolkit.estimators.sskf import run_sskf

        inputs = FilterInputs(
            gyro_t_ns=np.asarray(gyro_t_ns, dtype=np.int64),
            gyro_dtheta_B_rad=np.asarray(gyro_dtheta_B_rad, dtype=float).reshape(-1, 3),
            meas_t_ns=np.asarray(meas_t_ns, dtype=np.int64),
            meas_euler_BL_rad=np.asarray(meas_euler_BL_rad, dtype=float).reshape(-1, 3),
            meas_C_LI=np.asarray(meas_C_LI, dtype=float).reshape(-1, 3, 3),
            init_C_LI=np.asarray(C_LI_now, dtype=float),
        )
        # the loop never goes back to an old state: update it in place (no copy per tick)
        out, self._state = run_sskf(inputs, self.cfg, self._state, consume=True)
        # the filter's DCM is its state: reading it avoids a quaternion round trip per tick
        C_BI = self._state.C_BI
        C_BL = C_BI @ np.asarray(C_LI_now).T
        if len(out.t_ns):
            rate = out.rate_BI_B_rad_s
            if self.lpf_enabled:
                rate, self._lpf_state = lowpass(
                    rate, self.cfg.t_gyro_s, self.cfg.lpf_cutoff_hz, self._lpf_state
                )
            self._last_rate = rate[-1].copy()
            q_BI = out.q_BI[-1].copy()
        else:
            q_BI = rot.dcm_to_quat(C_BI)
        if self._last_rate is None:
            # before the first gyro sample: the LVLH rate is the best rate estimate
            self._last_rate = C_BL @ self._omega_LI_L
        euler = rot.dcm_to_euler321(C_BL)  # 3-2-1 Euler angles of B relative to L
        return OnboardEstimate(
            q_BI=q_BI,
            euler_BL_rad=euler,
            bias_B_rad_s=self._state.bias_B_rad_s,
            omega_BI_B_rad_s=self._last_rate,
        )


def make_onboard(scenario: Scenario) -> SskfOnboard | None:
    """The on-board estimator the scenario asks for (``None`` = the simulator's ideal one)."""
    if scenario.estimator.onboard == "ideal":
        return None
    n = scenario.orbit.mean_motion_rad_s
    return SskfOnboard(
        filter_config(scenario),
        lpf_enabled=scenario.control.lpf_enabled,
        omega_LI_L=np.array([0.0, -n, 0.0]),
    )


@dataclass(frozen=True, slots=True)
class SimSummary:
    path: Path
    scenario: str
    duration_s: float
    seed: int
    onboard: str
    messages_per_topic: dict[str, int]
    eclipse_time_s: float
    bytes: int


def simulate_recording(scenario: Scenario, out_path: Path, *, progress: bool = False) -> SimSummary:
    """Simulate ``scenario`` and write every stream, navigation and truth to ``out_path`` (MCAP)."""
    from toolkit.sim.closed_loop import simulate
    from toolkit.telemetry.writer import Event, write_recording

    sim = simulate(scenario, onboard=make_onboard(scenario), progress=progress)
    out_path = Path(out_path)  # the writer creates a missing directory (toolkit.atomic)
    ws = write_recording(
        out_path,
        sim.channels,
        scenario_toml=scenario.source_toml,
        filter_config=filter_config(scenario),
        metadata={"onboard_estimator": scenario.estimator.onboard, "producer": "toolkit simulate"},
        events=[Event(t_ns=e.t_ns, level=e.level, text=e.text) for e in sim.events],
        pose_t_ns=sim.pose_t_ns,
        pose_q_BL=sim.pose_q_BL,
        epoch_ns=scenario.scenario.epoch_ns,  # [scenario].epoch_utc: log_time = epoch + t
    )
    return SimSummary(
        path=out_path,
        scenario=scenario.scenario.name,
        duration_s=scenario.scenario.duration_s,
        seed=scenario.scenario.seed,
        onboard=scenario.estimator.onboard,
        messages_per_topic=dict(ws.messages_per_topic),
        eclipse_time_s=sim.eclipse_time_s,
        bytes=ws.bytes,
    )


def print_sim_summary(s: SimSummary) -> None:
    """A short table a person can read: duration, messages per channel, eclipse time."""
    from rich.console import Console
    from rich.table import Table

    t = Table(title=f"{s.path}  ({s.bytes / 1e6:.1f} MB)", show_edge=False)
    t.add_column("channel")
    t.add_column("messages", justify="right")
    for topic, n in s.messages_per_topic.items():
        t.add_row(topic, f"{n:,}")
    c = Console()
    c.print(
        f"scenario [bold]{s.scenario}[/]  duration {s.duration_s:,.0f} s  seed {s.seed}  "
        f"on-board estimator {s.onboard}  eclipse {s.eclipse_time_s:,.0f} s"
    )
    c.print(t)
