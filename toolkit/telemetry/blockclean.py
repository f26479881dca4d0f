"""The content checks of :func:`.validate.clean_channel`, applied block by block.

A streaming reader delivers a channel in blocks split at times (every row with a time
below the block's end is in it or an earlier block). :class:`ChannelCleaner` gives,
block after block, exactly the rows ``clean_channel`` gives for the whole channel, and
at the end the same counts and report lines:

- NaN/inf and impossible rows are dropped as rows arrive (they depend on the row only);
  rows that arrived earlier than an already seen time are counted then, in file order;
- inside a block the rows are sorted by time (stable, file order kept for equal times)
  and exact duplicates / conflicting repeats dropped: equal times are never split
  across blocks, so a block sees every repeat of its times;
- the gyro saturation check and gap detection need the previous row (carried from the
  block before) and the nominal period, the median spacing. The whole channel's median
  is known only at its end, so the cleaner takes it from a calibration window: the
  channel's first :data:`WINDOW_S` of rows, cleaned as ``clean_channel`` would. For a
  channel shorter than the window that is the whole channel's median (the rows, gaps
  and lines are then exactly ``clean_channel``'s); for a longer one the end check
  compares with the exact median of the whole channel (kept as a histogram of
  spacings) and says so in one line when the two differ.

One exception to exactness, stated where it matters: when saturated gyro rows are also
out of file order, the count of reordered rows may differ (the rows do not).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from toolkit import NS_PER_S
from toolkit.telemetry import schema as S
from toolkit.telemetry import validate as V
from toolkit.telemetry.schema import ChannelData

#: the calibration window of the nominal period (s of the channel's first rows)
WINDOW_S = 3600.0
#: the spacing histogram stops (and says so) beyond this many distinct spacings
MAX_DISTINCT_SPACINGS = 200_000


class _Spacings:
    """Exact histogram of positive spacings (ns): their median at the end, as np.median."""

    def __init__(self) -> None:
        self.counts: dict[int, int] = {}
        self.overflow = False

    def add(self, d: NDArray[np.int64]) -> None:
        if self.overflow:
            return
        d = d[d > 0]
        if not d.size:
            return
        vals, cnt = np.unique(d, return_counts=True)
        for v, c in zip(vals.tolist(), cnt.tolist(), strict=True):
            self.counts[v] = self.counts.get(v, 0) + c
        if len(self.counts) > MAX_DISTINCT_SPACINGS:
            self.overflow = True
            self.counts = {}

    def median(self) -> float | None:
        """The median of every spacing added (None when there is none)."""
        if self.overflow or not self.counts:
            return None
        vals = np.array(sorted(self.counts), dtype=np.int64)
        cum = np.cumsum([self.counts[v] for v in vals.tolist()])
        n = int(cum[-1])

        def at(rank: int) -> int:
            return int(vals[int(np.searchsorted(cum, rank, side="right"))])

        mid = [at(n // 2)] if n % 2 else [at(n // 2 - 1), at(n // 2)]
        return float(np.median(np.array(mid, dtype=np.int64)))


class ChannelCleaner:
    """``clean_channel`` for one channel, block by block (see the module docstring).

    Call :meth:`admit` on rows as they are read (file order), :meth:`calibrate` once with
    the admitted rows of the calibration window before the first block, :meth:`clean` on
    each block's admitted rows (file order), :meth:`report` at the end.
    """

    def __init__(self, spec: S.ChannelSpec, *, gyro_range_rad_s: float | None = None) -> None:
        self.spec = spec
        self.range = gyro_range_rad_s if spec is S.GYRO and gyro_range_rad_s else None
        self.rows_in = 0  # rows decoded (the n0 of clean_channel's NaN line)
        self.rows_out = 0  # clean rows delivered
        self.n = {"nan": 0, "impossible": 0, "saturated": 0, "late": 0, "dup": 0, "conflict": 0}
        self.t_min: int | None = None  # earliest admitted time
        self._run_max: int | None = None  # latest admitted time in file order
        self.calibrated = False
        self.period_sat: float | None = None  # median spacing before the saturation check
        self.period: float | None = None  # nominal period of the gaps (clean rows)
        self._last_pre: int | None = None  # the last admitted row's time (sorted), carried
        self._last: int | None = None  # the last clean row's time, carried
        self.gaps: list[tuple[int, int]] = []
        self._sp = _Spacings()
        self._sp_sat = _Spacings()

    @property
    def topic(self) -> str:
        return self.spec.topic

    # -- rows as they arrive
    def admit(
        self, t: NDArray[np.int64], v: NDArray[np.float64]
    ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """Drop NaN/inf and impossible rows; count rows earlier than an already seen time."""
        self.rows_in += len(t)
        finite = np.all(np.isfinite(v), axis=1)
        if not finite.all():
            self.n["nan"] += int((~finite).sum())
            t, v = t[finite], v[finite]
        bad = V.impossible_rows(self.spec, v)
        if bad.any():
            self.n["impossible"] += int(bad.sum())
            t, v = t[~bad], v[~bad]
        if len(t):
            # the latest time before each row (file order), the rows read before included
            before = np.maximum.accumulate(np.concatenate(([t[0]], t[:-1])))
            if self._run_max is not None:
                before = np.maximum(before, self._run_max)
            self.n["late"] += int((t < before).sum())
            self._run_max = max(int(before[-1]), int(t[-1]))
            lo = int(t.min())
            self.t_min = lo if self.t_min is None else min(self.t_min, lo)
        return t, v

    # -- the nominal period
    def calibrate(self, t: NDArray[np.int64], v: NDArray[np.float64]) -> ChannelData:
        """Take the nominal periods from the window's admitted rows (file order), cleaned as
        ``clean_channel`` cleans them; returns the cleaned window (for unit warnings)."""
        order = np.argsort(t, kind="stable")
        d = np.diff(t[order]).astype(float)
        self.period_sat = float(np.median(d[d > 0])) if np.any(d > 0) else None
        cd, _gaps = V.clean_channel(
            ChannelData(self.spec, t, v),
            t_gyro_s=None,
            dropped={},
            issues=[],
            gyro_range_rad_s=self.range,
        )
        self.period = V.nominal_period_ns(cd.t_ns)
        self.calibrated = True
        return cd

    # -- one block
    def clean(self, t: NDArray[np.int64], v: NDArray[np.float64]) -> ChannelData:
        """The block's clean rows (``t``, ``v``: its admitted rows in file order)."""
        assert self.calibrated, "calibrate() before the first block"
        notes: list[str] = []
        if self.range is not None and len(t):
            order = np.argsort(t, kind="stable")
            ts = t[order]
            self._sp_sat.add(np.diff(ts if self._last_pre is None else np.r_[self._last_pre, ts]))
            sat = np.zeros(len(t), dtype=bool)
            sat[order] = self._saturated(ts, v[order])
            self._last_pre = int(ts[-1])
            if sat.any():
                self.n["saturated"] += int(sat.sum())
                t, v = t[~sat], v[~sat]
        if len(t) > 1 and np.any(np.diff(t) < 0):
            order = np.argsort(t, kind="stable")
            t, v = t[order], v[order]
        if len(t) > 1:
            same = np.concatenate(([False], t[1:] == t[:-1]))
            if same.any():
                idx = np.arange(len(t))
                first = np.maximum.accumulate(np.where(same, 0, idx))
                equal = np.all(v == v[first], axis=1)
                self.n["dup"] += int((same & equal).sum())
                self.n["conflict"] += int((same & ~equal).sum())
                t, v = t[~same], v[~same]
        if len(t):
            self.rows_out += len(t)
            full = t if self._last is None else np.r_[self._last, t]
            d = np.diff(full)
            self._sp.add(d)
            if self.period is not None:
                k = np.flatnonzero(d > V.GAP_FACTOR * self.period)
                new = [(int(full[i]), int(full[i + 1])) for i in k]
                self.gaps.extend(new)
                for a, b in new[: V.MAX_GAP_NOTES]:
                    notes.append(
                        f"gap {V._fmt_s(a)} -> {V._fmt_s(b)} ({V._fmt_s(b - a)}; nominal period "
                        f"{V._fmt_s(self.period)})"
                    )
                if len(new) > V.MAX_GAP_NOTES:
                    notes.append(f"... and {len(new) - V.MAX_GAP_NOTES} more gaps")
            self._last = int(t[-1])
        return ChannelData(self.spec, t, v, notes)

    def _saturated(self, ts: NDArray[np.int64], vs: NDArray[np.float64]) -> NDArray[np.bool_]:
        """``validate.saturated_rows`` with the window's median and the carried previous row."""
        med = self.period_sat
        if med is None or not med > 0:
            return np.zeros(len(ts), dtype=bool)
        d = np.diff(ts).astype(float)
        first = float(ts[0] - self._last_pre) if self._last_pre is not None else med
        dt = np.concatenate([[first], d])
        dt = np.where((dt <= 0) | (dt > V.GAP_FACTOR * med), med, dt) / NS_PER_S
        rate = np.max(np.abs(vs), axis=1) / dt
        assert self.range is not None
        return rate >= self.range * (1.0 - 1e-9)

    # -- the end
    def report(self, dropped: dict[str, int], issues: list[str]) -> list[tuple[int, int]]:
        """Add the counts to ``dropped`` and ``clean_channel``'s lines to ``issues`` (its
        order and wording); returns the gaps."""
        topic, n = self.topic, self.n
        if n["nan"]:
            dropped["nan"] = dropped.get("nan", 0) + n["nan"]
            issues.append(f"{topic}: dropped {n['nan']} of {self.rows_in} rows with NaN/inf values")
        if n["impossible"]:
            dropped["impossible"] = dropped.get("impossible", 0) + n["impossible"]
            what = {
                S.NAVIGATION.topic: "r = 0 or r parallel to v: no LVLH frame",
            }.get(topic, "|roll|,|yaw| > pi, |pitch| > pi/2 or |q| off by > 1e-3")
            issues.append(
                f"{topic}: dropped {n['impossible']} rows with impossible values ({what})"
            )
        if n["saturated"]:
            dropped["saturated"] = dropped.get("saturated", 0) + n["saturated"]
            issues.append(
                f"{topic}: dropped {n['saturated']} saturated increments (rate at or beyond the "
                f"gyro range +-{self.range:g} rad/s on an axis); the filters bridge the gaps"
            )
        if n["late"]:
            dropped["out_of_order_fixed"] = dropped.get("out_of_order_fixed", 0) + n["late"]
            issues.append(f"{topic}: sorted {n['late']} out-of-order rows by log time (kept)")
        for reason, k, text in (
            ("duplicate", n["dup"], "exact duplicate rows (same time, same values) dropped"),
            (
                "conflict",
                n["conflict"],
                "rows with a repeated time but different values dropped (first kept)",
            ),
        ):
            if k:
                dropped[reason] = dropped.get(reason, 0) + k
                issues.append(f"{topic}: {k} {text}")
        if self.gaps:
            longest = max(self.gaps, key=lambda g: g[1] - g[0])
            why = (
                " (expected: the sun sensor is silent in eclipse or outage)"
                if topic == S.SUN.topic
                else ""
            )
            issues.append(
                f"{topic}: {len(self.gaps)} gap(s) > {V.GAP_FACTOR:g} x nominal period "
                f"{V._fmt_s(self.period or 0)} (longest {V._fmt_s(longest[1] - longest[0])} after "
                f"t={V._fmt_s(longest[0])}){why}"
            )
        self._period_check(issues)
        return list(self.gaps)

    def _period_check(self, issues: list[str]) -> None:
        """One line when the window's periods are not the whole channel's (or unknowable)."""
        # nominal_period_ns needs 3 rows; the saturation median any positive spacing
        checks = [("gaps", self.period, self._sp if self.rows_out >= 3 else _Spacings())]
        if self.range is not None:
            checks.append(("the saturation check", self.period_sat, self._sp_sat))
        for what, used, sp in checks:
            if sp.overflow:
                issues.append(
                    f"{self.topic}: {what} used the nominal period of the first "
                    f"{WINDOW_S:g} s ({V._fmt_s(used or 0)}); the spacings vary too much to "
                    "verify it against the whole recording"
                )
                continue
            whole = sp.median()
            if whole != used and not (whole is None and used is None):
                issues.append(
                    f"{self.topic}: {what} used the nominal period of the first {WINDOW_S:g} s "
                    f"({V._fmt_s(used or 0)}); the whole recording's median spacing is "
                    f"{V._fmt_s(whole or 0)} (read_recording judges with that one)"
                )
