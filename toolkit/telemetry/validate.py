"""Content checks of decoded channels: what the reader fixes and reports.

Each function takes arrays as read from the file (file order) and returns the
cleaned arrays plus counts; every fix becomes one line in ``ReadReport.issues``:

- rows with NaN/inf dropped (``nan``);
- physically impossible rows dropped (``impossible``): Euler angle magnitude > pi
  (pitch > pi/2), quaternion norm off by > 1e-3, navigation with r = 0 or r parallel
  to v (no LVLH frame);
- gyro increments implying a rate at or beyond the gyro's range on any axis dropped
  (``saturated``), when the recording states the range (metadata
  ``import.gyro_range_rad_s`` from an import, or the scenario's ``gyro.range_rad_s``;
  :func:`gyro_range_from_metadata`); without a range no rate is refused (a fast real
  motion is data, not damage). The hole is a gyro gap the filters bridge;
- out-of-order timestamps sorted (stable; ``out_of_order_fixed`` counts rows that
  arrived earlier than an already seen time);
- exact duplicates (same time, same values) dropped (``duplicate``); same time with
  different values: the first in file order is kept, the rest dropped (``conflict``);
- gaps longer than 1.5 nominal periods (median sample spacing) recorded.

Wrong-unit heuristics only warn (see :func:`unit_warnings`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from toolkit import NS_PER_S
from toolkit.telemetry import schema as S
from toolkit.telemetry.schema import ChannelData

#: where the gyro range (rad/s per axis) travels in a recording's metadata: (record, key)
GYRO_RANGE_KEYS: tuple[tuple[str, str], ...] = (
    ("toolkit.user", "import.gyro_range_rad_s"),
    ("toolkit.scenario", "gyro.range_rad_s"),
)
#: tolerated |norm(q) - 1| of a logged quaternion
QUAT_NORM_TOL = 1e-3
#: a spacing above this many nominal periods is a gap
GAP_FACTOR = 1.5
#: at most this many gaps are spelled out in ChannelData.notes
MAX_GAP_NOTES = 20


def _fmt_s(t_ns: int | float) -> str:
    return f"{t_ns / NS_PER_S:.3f} s"


def gyro_range_from_metadata(metadata: object) -> float | None:
    """The gyro range (rad/s) a recording states, or None (no range: nothing is saturated).

    ``metadata`` is the reader's {record name: {key: text}}; a value that is not a positive
    number counts as no range.
    """
    if not isinstance(metadata, dict):
        return None
    for rec, key in GYRO_RANGE_KEYS:
        text = metadata.get(rec, {}).get(key) if isinstance(metadata.get(rec), dict) else None
        if text is None:
            continue
        try:
            v = float(str(text))
        except ValueError:
            continue
        if math.isfinite(v) and v > 0:
            return v
    return None


def saturated_rows(
    t_ns: NDArray[np.int64], values: NDArray[np.float64], range_rad_s: float | None
) -> NDArray[np.bool_]:
    """(N,) True where a gyro increment implies a rate at or beyond ``range_rad_s`` on an axis.

    The rate is the increment over its own period: the spacing to the previous sample, or
    the median spacing for the first sample and after a gap (spacing > GAP_FACTOR periods).
    """
    n = len(t_ns)
    if range_rad_s is None or range_rad_s <= 0 or n == 0:
        return np.zeros(n, dtype=bool)
    d = np.diff(t_ns).astype(float)
    med = float(np.median(d[d > 0])) if np.any(d > 0) else 0.0
    if not med > 0:
        return np.zeros(n, dtype=bool)
    dt = np.concatenate([[med], d])
    dt = np.where((dt <= 0) | (dt > GAP_FACTOR * med), med, dt) / NS_PER_S
    rate = np.max(np.abs(values), axis=1) / dt
    # "at the range": a clipped sample equals it up to the rounding of increment / period
    return rate >= range_rad_s * (1.0 - 1e-9)


def impossible_rows(spec: S.ChannelSpec, values: NDArray[np.float64]) -> NDArray[np.bool_]:
    """(N,) True where a row is physically impossible (see module docstring)."""
    names = spec.field_names
    bad = np.zeros(len(values), dtype=bool)
    for j, nm in enumerate(names):
        if nm in ("roll_rad", "yaw_rad"):
            bad |= np.abs(values[:, j]) > math.pi
        elif nm == "pitch_rad":
            bad |= np.abs(values[:, j]) > math.pi / 2
    if "q_BI_x" in names:
        i = names.index("q_BI_x")
        q = values[:, i : i + 4]
        norm = np.sqrt(np.einsum("ij,ij->i", q, q))
        bad |= np.abs(norm - 1.0) > QUAT_NORM_TOL
    if spec is S.NAVIGATION:
        # LVLH needs r != 0 and r not parallel to v (z = -r/|r|, y = -(r x v)/|r x v|);
        # tiny values are fine (imports use r = (0,0,-1) m, v = (1,0,0) m/s)
        r, vel = values[:, 0:3], values[:, 3:6]
        bad |= ~(np.einsum("ij,ij->i", r, r) > 0)
        h = np.cross(r, vel)
        bad |= ~(np.einsum("ij,ij->i", h, h) > 0)
    return bad


def nominal_period_ns(t_ns: NDArray[np.int64]) -> float | None:
    """Median positive sample spacing (ns), or None with fewer than 3 samples."""
    if len(t_ns) < 3:
        return None
    d = np.diff(t_ns)
    d = d[d > 0]
    return float(np.median(d)) if d.size else None


def find_gaps(t_ns: NDArray[np.int64], period_ns: float | None) -> list[tuple[int, int]]:
    """(t_before_ns, t_after_ns) of every spacing > GAP_FACTOR * period (t_ns ascending)."""
    if period_ns is None or len(t_ns) < 2:
        return []
    d = np.diff(t_ns)
    k = np.flatnonzero(d > GAP_FACTOR * period_ns)
    return [(int(t_ns[i]), int(t_ns[i + 1])) for i in k]


def clean_channel(
    cd: ChannelData,
    *,
    t_gyro_s: float | None,
    dropped: dict[str, int],
    issues: list[str],
    gyro_range_rad_s: float | None = None,
) -> tuple[ChannelData, list[tuple[int, int]]]:
    """Apply every content fix to one channel; returns the cleaned channel and its gaps.

    ``dropped`` (reason -> count) and ``issues`` (one line per fix) are updated in place;
    ``gyro_range_rad_s`` (None: not stated) marks saturated gyro increments.
    """
    topic = cd.topic
    t, v = cd.t_ns, cd.values
    n0 = len(t)

    finite = np.all(np.isfinite(v), axis=1)
    if not finite.all():
        k = int((~finite).sum())
        dropped["nan"] = dropped.get("nan", 0) + k
        issues.append(f"{topic}: dropped {k} of {n0} rows with NaN/inf values")
        t, v = t[finite], v[finite]

    bad = impossible_rows(cd.spec, v)
    if bad.any():
        k = int(bad.sum())
        dropped["impossible"] = dropped.get("impossible", 0) + k
        what = {
            S.NAVIGATION.topic: "r = 0 or r parallel to v: no LVLH frame",
        }.get(topic, "|roll|,|yaw| > pi, |pitch| > pi/2 or |q| off by > 1e-3")
        issues.append(f"{topic}: dropped {k} rows with impossible values ({what})")
        t, v = t[~bad], v[~bad]

    if cd.spec is S.GYRO and gyro_range_rad_s:
        order = np.argsort(t, kind="stable")
        sat = np.zeros(len(t), dtype=bool)
        sat[order] = saturated_rows(t[order], v[order], gyro_range_rad_s)
        if sat.any():
            k = int(sat.sum())
            dropped["saturated"] = dropped.get("saturated", 0) + k
            issues.append(
                f"{topic}: dropped {k} saturated increments (rate at or beyond the gyro range "
                f"+-{gyro_range_rad_s:g} rad/s on an axis); the filters bridge the gaps"
            )
            t, v = t[~sat], v[~sat]

    if len(t) > 1 and np.any(np.diff(t) < 0):
        late = t < np.maximum.accumulate(np.concatenate(([t[0]], t[:-1])))
        k = int(late.sum())
        order = np.argsort(t, kind="stable")
        t, v = t[order], v[order]
        dropped["out_of_order_fixed"] = dropped.get("out_of_order_fixed", 0) + k
        issues.append(f"{topic}: sorted {k} out-of-order rows by log time (kept)")

    if len(t) > 1:
        same = np.concatenate(([False], t[1:] == t[:-1]))
        if same.any():
            idx = np.arange(len(t))
            first = np.maximum.accumulate(np.where(same, 0, idx))
            equal = np.all(v == v[first], axis=1)
            dup = same & equal
            conflict = same & ~equal
            for reason, mask, text in (
                ("duplicate", dup, "exact duplicate rows (same time, same values) dropped"),
                (
                    "conflict",
                    conflict,
                    "rows with a repeated time but different values dropped (first kept)",
                ),
            ):
                k = int(mask.sum())
                if k:
                    dropped[reason] = dropped.get(reason, 0) + k
                    issues.append(f"{topic}: {k} {text}")
            t, v = t[~same], v[~same]

    period = nominal_period_ns(t)
    gaps = find_gaps(t, period)
    notes = list(cd.notes)
    if gaps:
        longest = max(gaps, key=lambda g: g[1] - g[0])
        # the sun sensor is silent in eclipse by design: say so rather than flag it as damage
        why = (
            " (expected: the sun sensor is silent in eclipse or outage)"
            if topic == S.SUN.topic
            else ""
        )
        issues.append(
            f"{topic}: {len(gaps)} gap(s) > {GAP_FACTOR:g} x nominal period {_fmt_s(period or 0)} "
            f"(longest {_fmt_s(longest[1] - longest[0])} after t={_fmt_s(longest[0])}){why}"
        )
        for a, b in gaps[:MAX_GAP_NOTES]:
            notes.append(
                f"gap {_fmt_s(a)} -> {_fmt_s(b)} ({_fmt_s(b - a)}; nominal period {_fmt_s(period or 0)})"
            )
        if len(gaps) > MAX_GAP_NOTES:
            notes.append(f"... and {len(gaps) - MAX_GAP_NOTES} more gaps")
    return ChannelData(cd.spec, t, v, notes), gaps


def unit_warnings(
    channels: dict[str, ChannelData],
    *,
    t_gyro_s: float | None,
    sigma_n: tuple[float, float, float] | None,
) -> list[str]:
    """Heuristic warnings for values that look like the wrong unit (nothing is changed).

    - Gyro: an Earth-pointing spacecraft turns at about the orbital rate
      n = |r x v| / |r|^2; a mean gyro rate ~57x that suggests increments in degrees.
    - Attitude sensors: the rotation between consecutive sensor samples minus the
      gyro's rotation over the same interval is sensor noise (nu_k - nu_{k-1}) plus
      small gyro errors, whatever the motion; its robust spread far above the
      recorded sigma_n suggests degrees (or a wrong sigma).
    """
    out: list[str] = []
    g, nav = channels.get(S.GYRO.topic), channels.get(S.NAVIGATION.topic)
    if g is not None and nav is not None and len(g) > 10 and len(nav) > 2:
        r, vel = nav.values[:, :3], nav.values[:, 3:6]
        r2 = np.sum(r * r, axis=1)
        ok = r2 > 0  # clean_channel drops r = 0; unit_warnings may also see raw channels
        h = np.linalg.norm(np.cross(r[ok], vel[ok]), axis=1)
        n_orb = float(np.median(h / r2[ok])) if ok.any() else 0.0
        span_s = (g.t_ns[-1] - g.t_ns[0]) / NS_PER_S + (t_gyro_s or 0.0)
        if n_orb > 0 and span_s > 0:
            ratio = float(np.linalg.norm(g.values.sum(axis=0)) / span_s / n_orb)
            if 57.3 / 2 < ratio < 57.3 * 2:
                out.append(
                    f"{S.GYRO.topic}: mean rate is {ratio:.0f}x the orbital rate; increments look like degrees "
                    "(expected rad)"
                )
    if sigma_n is not None:
        noise = _sensor_noise_vs_gyro(channels)
        if noise is not None:
            for k, (topic, nm) in enumerate(
                (
                    (S.HORIZON.topic, "roll_rad"),
                    (S.HORIZON.topic, "pitch_rad"),
                    (S.SUN.topic, "yaw_rad"),
                )
            ):
                s, nz = sigma_n[k], noise[k]
                if s > 0 and np.isfinite(nz) and nz > 10 * s:
                    hint = " (degrees instead of rad?)" if 57.3 / 3 < nz / s < 57.3 * 3 else ""
                    out.append(
                        f"{topic}: {nm} noise {nz:.3g} rad is {nz / s:.0f}x sigma_n {s:.3g} rad{hint}"
                    )
    return out


def _sensor_noise_vs_gyro(channels: dict[str, ChannelData]) -> NDArray[np.float64] | None:
    """Per-axis noise (rad) of the attitude sensors, motion removed with the gyro; None if not computable.

    Uses epochs where horizon, sun and navigation samples share a time (the
    toolkit's own layout); the body rotation between consecutive epochs,
    ``C_BI,k C_BI,k-1^T = exp(-[phi x])``, is compared with the sum of the gyro
    increments over the interval (coning neglected: second order).
    """
    from toolkit import rotations as rot

    hor, sun = channels.get(S.HORIZON.topic), channels.get(S.SUN.topic)
    nav, g = channels.get(S.NAVIGATION.topic), channels.get(S.GYRO.topic)
    if hor is None or sun is None or nav is None or g is None or len(g) < 2:
        return None
    t = np.intersect1d(np.intersect1d(hor.t_ns, sun.t_ns), nav.t_ns)
    if len(t) < 10:
        return None
    e = np.stack(
        [
            hor.col("roll_rad")[np.searchsorted(hor.t_ns, t)],
            hor.col("pitch_rad")[np.searchsorted(hor.t_ns, t)],
            sun.col("yaw_rad")[np.searchsorted(sun.t_ns, t)],
        ],
        axis=1,
    )
    iv = np.searchsorted(nav.t_ns, t)
    c_li = rot.lvlh_dcm(nav.values[iv, :3], nav.values[iv, 3:6])
    c_bi = rot.euler321_to_dcm(e) @ c_li
    phi = rot.dcm_to_rotation_vector(c_bi[1:] @ np.swapaxes(c_bi[:-1], -1, -2))
    # gyro increments with end time in (t_{k-1}, t_k]
    cum = np.concatenate([np.zeros((1, 3)), np.cumsum(g.values[:, :3], axis=0)])
    j = np.searchsorted(g.t_ns, t, side="right")
    theta = cum[j[1:]] - cum[j[:-1]]
    # only intervals the gyro covers without a gap
    ok = (j[1:] > j[:-1]) & (t[:-1] >= g.t_ns[0])
    if ok.sum() < 10:
        return None
    d = (phi - theta)[ok]
    mad = np.median(np.abs(d - np.median(d, axis=0)), axis=0)
    return 1.4826 * mad / math.sqrt(2.0)
