"""Which samples a replay's statistics use: the steady-state window, eclipses, recoveries.

Everything is found from the data (docs/model.md, sec. 6):

* the window starts where every filter's error has settled
  (:func:`toolkit.analysis.consistency.steady_state_window`), searched before the first
  eclipse so a dropout does not push it back, and ends with the run; without truth, or
  when no settling is found, it is the second half of the run, and :class:`Selection`
  says so (``found`` False) so no summary claims otherwise;
* eclipse epochs are left out of the statistics, and after each eclipse the time each
  axis of each filter takes to re-enter its 1-sigma band (the longest is used).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from toolkit import AXES
from toolkit.analysis import consistency
from toolkit.analysis.evaluation import FilterEvaluation, sample_index
from toolkit.telemetry import schema
from toolkit.telemetry.schema import ChannelData

#: the rule the summary states when the window was found from the data
RULE_FOUND = (
    "start found from the data before the first eclipse "
    "(toolkit.analysis.consistency.steady_state_window); statistics exclude eclipse epochs and "
    "each filter's measured recovery after them"
)
#: ... and when it was not (no truth, or no settling found)
RULE_FALLBACK_NO_TRUTH = (
    "no truth to find a steady state from: the second half of the run; statistics exclude "
    "eclipse epochs"
)
RULE_FALLBACK_NOT_SETTLED = (
    "no steady state found in the data (some filter's normalized error never settled): the "
    "second half of the run, NOT a steady state; statistics exclude eclipse epochs and each "
    "filter's measured recovery after them"
)


@dataclass(frozen=True, slots=True)
class Selection:
    """The samples of the evaluation grid the statistics use.

    window_s  (start, end) of the window (s since the start of the sensor data's clock)
    mask      (T,) True on samples inside the window, outside eclipses and recoveries
    recovery  filter -> "{axis}_after_{t}s" -> seconds back inside 1 sigma (None: never)
    found     True when the window start was found from the data
    rule      the sentence the summary states
    """

    window_s: tuple[float, float]
    mask: NDArray[np.bool_]
    recovery: dict[str, dict[str, float | None]]
    found: bool
    rule: str


def intervals(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """[start, stop) index runs where ``mask`` is True."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def eclipse_mask(channels: Mapping[str, ChannelData], t_ns: NDArray[np.int64]) -> NDArray[np.bool_]:
    """True at the times ``t_ns`` without sun for the sun sensor: the truth's flag when the
    recording has truth, else epochs with a horizon sample but no sun sample."""
    truth = channels.get(schema.TRUTH.topic)
    if truth is not None and len(truth):
        i = np.clip(sample_index(truth.t_ns, t_ns), 0, len(truth) - 1)
        return truth.col("in_eclipse")[i] > 0.5
    sun = channels.get(schema.SUN.topic)
    hor = channels.get(schema.HORIZON.topic)
    if hor is None:
        return np.zeros(len(t_ns), bool)
    has_sun = np.isin(t_ns, sun.t_ns) if sun is not None else np.zeros(len(t_ns), bool)
    return np.isin(t_ns, hor.t_ns) & ~has_sun


def select(
    evals: Mapping[str, FilterEvaluation],
    t_s: NDArray[np.float64],
    eclipse: NDArray[np.bool_],
    has_truth: bool,
) -> Selection:
    """The steady-state window, the statistics mask and the eclipse recoveries (module doc)."""
    n = len(t_s)
    if n == 0:
        return Selection((0.0, 0.0), np.zeros(0, bool), {}, False, RULE_FALLBACK_NO_TRUTH)
    t_end = float(t_s[-1])
    runs = intervals(eclipse)
    pre = runs[0][0] if runs else n
    window = None
    if has_truth:
        starts = []
        for e in evals.values():
            w = None
            if pre >= 20:
                w = consistency.steady_state_window(
                    t_s[:pre], e.err_att_rad[:pre], e.scoring_sigma_rad[:pre]
                )
            if w is None:
                w = consistency.steady_state_window(t_s, e.err_att_rad, e.scoring_sigma_rad)
            if w is not None:
                starts.append(w[0])
        if len(starts) == len(evals):
            window = (max(starts), t_end)
    found = window is not None
    if window is None:
        window = (float(t_s[0] + 0.5 * (t_end - t_s[0])), t_end)
    mask = (t_s >= window[0]) & (t_s <= window[1]) & ~eclipse
    recovery: dict[str, dict[str, float | None]] = {}
    if has_truth:
        for k, (_, b) in enumerate(runs):
            if b >= n:
                continue
            nxt = runs[k + 1][0] if k + 1 < len(runs) else n
            seg = slice(b, nxt)
            worst = 0.0
            for name, e in evals.items():
                rec = recovery.setdefault(name, {})
                for i, ax in enumerate(AXES):
                    r = consistency.transient_time(
                        t_s[seg], e.err_att_rad[seg, i], e.scoring_sigma_rad[seg, i]
                    )
                    rec[f"{ax}_after_{t_s[b]:.0f}s"] = None if r is None else float(r)
                    worst = max(worst, r if r is not None else t_s[nxt - 1] - t_s[b])
            mask &= ~((t_s >= t_s[b]) & (t_s < t_s[b] + worst))
    rule = (
        RULE_FOUND
        if found
        else (RULE_FALLBACK_NOT_SETTLED if has_truth else RULE_FALLBACK_NO_TRUTH)
    )
    return Selection(window, mask, recovery, found, rule)


__all__ = ["Selection", "eclipse_mask", "intervals", "select"]
