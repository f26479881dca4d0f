"""Can a replay's numbers be trusted? Gross inconsistency, overconfidence, and the likely cause.

Three questions, each answered from the data (docs/model.md, sec. 6.3):

Could the filters follow the data at all? (:func:`gross_check`, exit code 4)
    A filter whose mean NIS over its first 100 corrections exceeds 20 times its dof, or
    whose gate rejected most of its axis-measurements, did not track the data: frames,
    units or time are likely wrong. :func:`diagnose` then compares what the gyro says the
    body turned between two sensor epochs with what the attitude sensor says, which points
    at the cause (a rate in deg read as rad is 57 times off; an attitude relative to a
    rotating frame barely turns while the gyro sees the orbit; swapped axes disagree in
    direction).
Is a filter overconfident? (:func:`overconfidence`)
    Its RMS error over its reported sigma, per axis over the statistics window, above the
    chi-square bound for the number of independent samples the window holds (its length
    over twice the normalized error's correlation time), or above 1.5; or its mean NIS
    above the chi-square bound for the number of axis-corrections (innovations of a
    consistent filter are white). An excess under 5 % in RMS/sigma or 10 % in NIS is not
    flagged, however significant (:data:`MIN_RMS_RATIO_EXCESS`, :data:`MIN_NIS_EXCESS`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import special

from toolkit import AXES, DEG
from toolkit import rotations as rot
from toolkit.analysis import consistency
from toolkit.estimators.types import FilterInputs, FilterOutput

#: the whole-run limit on RMS/sigma, whatever the number of samples
RMS_RATIO_LIMIT = 1.5
#: corrections of the early-NIS test, and its factor on the dof
EARLY_CORRECTIONS = 100
EARLY_NIS_FACTOR = 20.0
#: a gate rejecting more than this fraction of axis-measurements lost the data
GATED_LIMIT = 0.5
#: two-sided 95 %: the upper bound is the 97.5 % quantile
QUANTILE = 0.975
#: excesses below these are not called overconfidence, however many samples make them
#: significant: a real noise model matches to a few per cent at best (a Basilisk run of
#: 17,600 corrections has a mean NIS 1.3 % above its dof and RMS/sigma 0.96-1.06)
MIN_RMS_RATIO_EXCESS = 1.05
MIN_NIS_EXCESS = 1.10


@dataclass(frozen=True, slots=True)
class Verdict:
    """``ok`` False when the filters could not follow the data; ``why`` says how and a likely cause."""

    ok: bool
    why: str

    def to_dict(self) -> dict[str, object]:
        return {"ok": self.ok, "why": self.why}


@dataclass(slots=True)
class FilterTally:
    """What the exit-4 test needs of one filter's run, accumulated block by block.

    early_nis, early_dof: NIS and dof of its first :data:`EARLY_CORRECTIONS` corrections;
    measured, gated: axis-measurements seen and rejected; resets: attitude resets.
    """

    early_nis: list[float]
    early_dof: list[int]
    measured: int = 0
    gated: int = 0
    resets: int = 0

    @classmethod
    def new(cls) -> FilterTally:
        return cls([], [])

    def add(self, o: FilterOutput) -> None:
        """Count one block of ``o`` (its per-sample rows)."""
        room = EARLY_CORRECTIONS - len(self.early_nis)
        if room > 0:
            used = np.flatnonzero(o.meas_used & np.isfinite(o.nis))[:room]
            self.early_nis += o.nis[used].tolist()
            self.early_dof += o.nis_dof[used].tolist()
        self.measured += int(np.count_nonzero(np.isfinite(o.innovation_rad)))
        self.gated += int(np.count_nonzero(o.rejected))
        if o.reset is not None:
            self.resets += int(np.count_nonzero(o.reset))


def gross_check(outputs: Mapping[str, FilterOutput], inputs: FilterInputs) -> Verdict:
    """The exit-4 test (module docstring) on whole runs; see :func:`gross_check_tallies`."""
    tallies = {}
    for name, o in outputs.items():
        t = FilterTally.new()
        t.add(o)
        tallies[name] = t
    return gross_check_tallies(tallies, inputs)


def gross_check_tallies(tallies: Mapping[str, FilterTally], inputs: FilterInputs) -> Verdict:
    """The exit-4 test over every filter's tally; ``why`` names filter and numbers and, when
    it fails, the likely cause found from ``inputs`` (any stretch of the run that moves)."""
    problems = []
    for name, t in tallies.items():
        if len(t.early_nis) >= 10:
            dof = float(np.mean(t.early_dof))
            mean = float(np.mean(t.early_nis))
            if dof > 0 and mean > EARLY_NIS_FACTOR * dof:
                problems.append(
                    f"{name}: mean NIS over its first {len(t.early_nis)} corrections is "
                    f"{mean:,.0f} against {dof:.3g} dof"
                )
        if t.measured >= 20 and t.gated > GATED_LIMIT * t.measured:
            problems.append(
                f"{name}: the gate rejected {t.gated:,} of {t.measured:,} axis-measurements"
            )
        if t.resets > 3:
            problems.append(
                f"{name}: lost the data {t.resets} times (attitude reset after every axis was "
                "gated)"
            )
    if not problems:
        return Verdict(True, "")
    return Verdict(False, "; ".join(problems) + ". Likely cause: " + diagnose(inputs))


def _measured_attitudes(inputs: FilterInputs) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """C_att,I at the epochs where a full attitude was measured (three Euler angles or a quaternion)."""
    eul = inputs.meas_euler_BL_rad
    full_e = np.all(np.isfinite(eul), axis=1) & np.all(
        np.isfinite(inputs.meas_C_LI.reshape(len(eul), 9)), axis=1
    )
    c = np.full((len(eul), 3, 3), np.nan)
    if full_e.any():
        c[full_e] = rot.euler321_to_dcm(eul[full_e]) @ inputs.meas_C_LI[full_e]
    if inputs.meas_q_BI is not None:
        q = inputs.meas_q_BI
        full_q = np.all(np.isfinite(q), axis=1)
        if full_q.any():
            c[full_q] = rot.quat_to_dcm(q[full_q])
    ok = np.all(np.isfinite(c.reshape(len(c), 9)), axis=1)
    return inputs.meas_t_ns[ok], c[ok]


def diagnose(inputs: FilterInputs, max_pairs: int = 2000) -> str:
    """A likely cause of gross inconsistency, from the gyro's and the attitude sensor's rotations.

    Between sensor epochs a lag apart (long enough that the sensor's rotation stands out of
    its noise), the gyro's integrated increments and the measured attitudes each give the
    body's rotation vector; their magnitude ratio and direction agreement name the cause.
    """
    t_m, c = _measured_attitudes(inputs)
    if len(t_m) < 3 or len(inputs.gyro_t_ns) < 3:
        return "too few full attitude measurements to tell; check frames, units and time."
    cum = np.vstack([np.zeros(3), np.cumsum(inputs.gyro_dtheta_B_rad, axis=0)])
    t_g = np.concatenate([[inputs.gyro_t_ns[0] - 1], inputs.gyro_t_ns])
    for lag in (1, 2, 5, 10, 30, 100):
        if lag >= len(t_m):
            break
        idx = np.linspace(0, len(t_m) - 1 - lag, min(max_pairs, len(t_m) - lag)).astype(int)
        a, b = idx, idx + lag
        # measured rotation over (t_a, t_b] in body axes: C_b C_a^T = exp(-[theta x])
        th_m = rot.dcm_to_rotation_vector(c[b] @ np.swapaxes(c[a], -1, -2))
        ia = np.searchsorted(t_g, t_m[a], side="right") - 1
        ib = np.searchsorted(t_g, t_m[b], side="right") - 1
        inside = (ia >= 0) & (t_m[a] >= inputs.gyro_t_ns[0]) & (t_m[b] <= inputs.gyro_t_ns[-1])
        th_m, ia, ib = th_m[inside], ia[inside], ib[inside]
        th_g = cum[ib] - cum[ia]  # small steps: the sum of increments is the rotation vector
        nm = np.linalg.norm(th_m, axis=1)
        ng = np.linalg.norm(th_g, axis=1)
        # pairs over which the sensor saw the body turn (its scale is trusted; a gyro bias in
        # a wrong unit would make every pair look like motion)
        moving = nm > 1.0 * DEG
        if np.count_nonzero(moving) >= 10:
            break
    else:
        moving = ng > 1.0 * DEG
        if np.count_nonzero(moving) < 10:
            return (
                "the body hardly turns in this record, so frames and units cannot be told "
                "apart from the data; check the time column's unit and the attitude's frame."
            )
    nm, ng, th_m, th_g = nm[moving], ng[moving], th_m[moving], th_g[moving]
    # the motion that varies between pairs carries the comparison (a gyro bias over the lag is
    # a constant and drops out with the mean); where the motion is steady (a constant turn,
    # e.g. with the orbit) the whole rotation is compared
    dm = th_m - th_m.mean(axis=0)
    dg = th_g - th_g.mean(axis=0)
    if np.sqrt(np.mean(np.sum(dm * dm, axis=1))) < 0.5 * DEG:
        dm, dg = th_m, th_g
    var_m, var_g, cov = float(np.sum(dm * dm)), float(np.sum(dg * dg)), float(np.sum(dm * dg))
    cosang = cov / math.sqrt(var_m * var_g) if var_m * var_g > 0 else 0.0
    # the scale: var_g / cov is unbiased by the sensor's noise (which only the sensor side
    # carries, and which would shrink cov / var_m); with the axes unrelated, the RMS ratio
    ratio = var_g / abs(cov) if abs(cosang) >= 0.5 else math.sqrt(var_g / max(var_m, 1e-300))
    rate_g = float(np.median(ng)) / (lag * _median_dt(t_m)) / DEG
    rate_m = float(np.median(nm)) / (lag * _median_dt(t_m)) / DEG
    seen = f"(the gyro turns {rate_g:.3g} deg/s, the attitude sensor {rate_m:.3g} deg/s)"
    for factor, what in (
        (180.0 / math.pi, "the gyro is in deg but read as rad ([gyro].unit)"),
        (math.pi / 180.0, "the gyro is in rad but read as deg ([gyro].unit)"),
        (1000.0, "the time column's unit is 1000x too large ([time].unit: ms read as s?)"),
        (1e-3, "the time column's unit is 1000x too small ([time].unit: s read as ms?)"),
    ):
        if abs(math.log(ratio / factor)) < math.log(1.3):
            return f"{what} {seen}."
    # the sensor holds still while the gyro turns at an orbit's (or the Earth's) rate
    if rate_m < 0.2 * rate_g and 0.002 < rate_g < 0.2:
        return (
            f"the measured attitude hardly turns while the gyro does {seen}: the attitude is "
            "probably relative to a rotating frame (LVLH) that the navigation does not "
            "describe; add the orbit ([navigation] r, v or a TLE) or check the attitude frame."
        )
    if abs(math.log(max(ratio, 1e-12))) < math.log(1.3):
        if cosang < 0.5:
            return (
                f"the gyro and the attitude sensor turn at the same rate but about different "
                f"axes (correlation {cosang:.2f}) {seen}: an axis order, a sign or a frame "
                "differs between them (quaternion order wxyz/xyzw, the body axes, or "
                "quaternion_frame reference_rel_body vs body_rel_reference)."
            )
        return (
            f"the gyro and the attitude sensor agree in rate and axis {seen}; check the time "
            "alignment of the channels and the sensor noise settings ([filter] sigma_*)."
        )
    return (
        f"the gyro and the attitude sensor disagree by a factor {ratio:.3g} in rotation {seen}; "
        "check the gyro's unit and scale ([gyro].unit) and the time column's unit ([time].unit)."
    )


def _median_dt(t_ns: NDArray[np.int64]) -> float:
    return float(np.median(np.diff(t_ns))) * 1e-9 if len(t_ns) > 1 else 1.0


def rms_ratio_bound(t_s: NDArray[np.float64], z: NDArray[np.float64]) -> tuple[float, float]:
    """(upper bound of RMS/sigma, independent samples) for the normalized errors ``z`` on ``t_s``:
    the chi-square 97.5 % quantile of their mean square for the window's independent samples
    (its length over twice the correlation time), never above :data:`RMS_RATIO_LIMIT`."""
    ok = np.isfinite(z)
    if np.count_nonzero(ok) < 10:
        return RMS_RATIO_LIMIT, 0.0
    t, zz = t_s[ok], z[ok]
    tau = consistency.correlation_time(t, zz)
    span = float(t[-1] - t[0])
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    n_eff = max(1.0, min(len(t), span / max(2.0 * tau, dt)))
    upper = math.sqrt(special.chdtri(n_eff, 1.0 - QUANTILE) / n_eff)
    return min(upper, RMS_RATIO_LIMIT), n_eff


@dataclass(frozen=True, slots=True)
class NisStats:
    """The NIS of a filter's corrections in a window: mean, mean dof, count, total dof."""

    mean: float
    dof_mean: float
    count: int
    total_dof: float

    @classmethod
    def of(cls, nis: NDArray[np.float64], nis_dof: NDArray[np.int64]) -> NisStats:
        ok = np.isfinite(nis) & (np.asarray(nis_dof) > 0)
        n = int(np.count_nonzero(ok))
        if n == 0:
            return cls(math.nan, math.nan, 0, 0.0)
        d = np.asarray(nis_dof, dtype=np.float64)[ok]
        return cls(float(np.mean(nis[ok])), float(np.mean(d)), n, float(np.sum(d)))


def overconfidence(
    t_s: NDArray[np.float64],
    err_att_rad: NDArray[np.float64] | None,
    sigma_att_rad: NDArray[np.float64],
    nis: NDArray[np.float64] | NisStats,
    nis_dof: NDArray[np.int64] | None = None,
) -> dict[str, dict[str, float | str]]:
    """What breaks its bound (module docstring): ``{axis: {rms_over_sigma, bound, rule}}`` and
    ``{"nis": {mean, bound, dof, rule}}``; empty when the filter is consistent. The samples
    are the statistics window's; ``nis`` its corrections' NIS (with ``nis_dof``) or their
    :class:`NisStats`."""
    out: dict[str, dict[str, float | str]] = {}
    if err_att_rad is not None and len(t_s) >= 10:
        for i, ax in enumerate(AXES):
            z = err_att_rad[:, i] / sigma_att_rad[:, i]
            zf = z[np.isfinite(z)]
            if zf.size < 10:
                continue
            r = float(np.sqrt(np.mean(zf**2)))
            bound, n_eff = rms_ratio_bound(t_s, z)
            bound = max(bound, MIN_RMS_RATIO_EXCESS)
            if r > bound:
                rule = (
                    f"RMS/sigma above {RMS_RATIO_LIMIT} over the window"
                    if bound >= RMS_RATIO_LIMIT
                    else f"chi-square 97.5 % bound for {n_eff:.0f} independent samples"
                )
                out[ax] = {"rms_over_sigma": r, "bound": bound, "rule": rule}
    ns = nis if isinstance(nis, NisStats) else NisStats.of(np.asarray(nis), np.asarray(nis_dof))
    if ns.count >= 10:
        # sum of NIS ~ chi-square(sum of dof): the bound on the mean per correction
        bound = float(special.chdtri(ns.total_dof, 1.0 - QUANTILE)) / ns.count
        bound = max(bound, MIN_NIS_EXCESS * ns.dof_mean)
        if ns.mean > bound:
            out["nis"] = {
                "mean": ns.mean,
                "bound": bound,
                "dof": ns.dof_mean,
                "rule": f"chi-square 97.5 % bound for {ns.total_dof:.0f} axis-corrections",
            }
    return out


__all__ = [
    "FilterTally",
    "NisStats",
    "Verdict",
    "gross_check_tallies",
    "diagnose",
    "gross_check",
    "overconfidence",
    "rms_ratio_bound",
]
