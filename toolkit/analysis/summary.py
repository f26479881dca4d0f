"""The replay summary as typed results: what ``--summary-json`` writes and the views read.

:class:`ReplaySummary` holds one :class:`FilterSummary` per filter and the
:class:`InputSummary` of the recording; ``to_dict()`` gives the JSON document (the
schema of ``recordings/README.md``: keys and units unchanged), ``to_json()`` its text,
with NaN and infinity written as ``null`` (a statistic that does not exist, e.g.
without truth).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from toolkit import AXES


@dataclass(frozen=True, slots=True)
class Axes3:
    """One value per axis (roll, pitch, yaw; for gyro quantities body x, y, z)."""

    roll: float | None
    pitch: float | None
    yaw: float | None

    @classmethod
    def of(cls, values: Any) -> Axes3:
        v = [None if x is None else float(x) for x in values]
        return cls(*v)

    def __getitem__(self, axis: str) -> float | None:
        return getattr(self, axis)

    def values(self) -> tuple[float | None, float | None, float | None]:
        return (self.roll, self.pitch, self.yaw)

    def to_dict(self) -> dict[str, float | None]:
        return {ax: getattr(self, ax) for ax in AXES}


@dataclass(frozen=True, slots=True, kw_only=True)
class FilterStats:
    """One filter's statistics over the samples of a window (see analysis.metrics).

    rms_error_deg, sigma_deg (RMS of the reported sigma), within_1sigma, within_3sigma
    (fractions) per axis (NaN without truth); nees_mean against nees_dof; nis_mean over
    corrections against its expectation nis_dof_mean; rejected_measurements
    (axis-measurements the gate rejected); samples in the window.
    """

    rms_error_deg: Axes3
    sigma_deg: Axes3
    within_1sigma: Axes3
    within_3sigma: Axes3
    nees_mean: float
    nees_dof: int | None
    nis_mean: float
    nis_dof_mean: float
    rejected_measurements: int
    samples: int

    def to_dict(self) -> dict[str, Any]:
        return {
            "rms_error_deg": self.rms_error_deg.to_dict(),
            "sigma_deg": self.sigma_deg.to_dict(),
            "within_1sigma": self.within_1sigma.to_dict(),
            "within_3sigma": self.within_3sigma.to_dict(),
            "nees_mean": self.nees_mean,
            "nees_dof": self.nees_dof,
            "nis_mean": self.nis_mean,
            "nis_dof_mean": self.nis_dof_mean,
            "rejected_measurements": self.rejected_measurements,
            "samples": self.samples,
        }


@dataclass(frozen=True, slots=True, kw_only=True)
class FilterSummary:
    """A filter in the replay summary: its statistics and what replay measured beside them.

    transient_s          time to enter and stay in the 1-sigma band, per axis (with truth)
    rms_bias_error_deg_s RMS gyro-bias error over the statistics samples (with truth)
    eclipse_recovery_s   per axis and eclipse: time back inside 1 sigma after the sun returns
    analytic_sigma_*_deg the SSKF's closed-form steady-state sigma, P(+) and P(-)
    """

    name: str
    label: str
    stats: FilterStats
    transient_s: Axes3 | None = None
    rms_bias_error_deg_s: Axes3 | None = None
    eclipse_recovery_s: dict[str, float | None] | None = None
    analytic_sigma_post_deg: Axes3 | None = None
    analytic_sigma_prior_deg: Axes3 | None = None
    #: what breaks its bound (analysis.health.overconfidence); empty when consistent
    overconfident: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: calibration estimate and 1 sigma at the end (calibrating filters): name (with unit) ->
    #: {"estimate", "sigma"}
    calibration: dict[str, dict[str, float]] | None = None
    #: attitude resets after the gate rejected every axis for several epochs
    resets: int = 0
    #: when the truth states its own sigma: the filter's reported sigma alone (the stats'
    #: sigma_deg then combines it with the reference's)
    reported_sigma_deg: Axes3 | None = None

    def to_dict(self) -> dict[str, Any]:
        d = self.stats.to_dict()
        d["label"] = self.label
        for key in ("transient_s", "rms_bias_error_deg_s"):
            v = getattr(self, key)
            if v is not None:
                d[key] = v.to_dict()
        if self.eclipse_recovery_s is not None:
            d["eclipse_recovery_s"] = dict(self.eclipse_recovery_s)
        for key in ("analytic_sigma_post_deg", "analytic_sigma_prior_deg"):
            v = getattr(self, key)
            if v is not None:
                d[key] = v.to_dict()
        d["overconfident"] = {k: dict(v) for k, v in self.overconfident.items()}
        if self.calibration is not None:
            d["calibration"] = {k: dict(v) for k, v in self.calibration.items()}
        d["resets"] = self.resets
        if self.reported_sigma_deg is not None:
            d["reported_sigma_deg"] = self.reported_sigma_deg.to_dict()
        return d


@dataclass(frozen=True, slots=True)
class InputSummary:
    """What the reader found in the recording: the ``input`` block of the summary.

    ``fields`` is the reader's own document (:meth:`toolkit.telemetry.reader.ReadReport.
    input_summary`: counts, losses exact or as a lower bound, kept fixes, damage), with the
    replay's notes appended to ``issues``; the properties are what the report prints.
    """

    fields: dict[str, Any]

    @property
    def messages(self) -> int:
        return int(self.fields.get("messages", 0))

    @property
    def lost_messages_exact(self) -> bool:
        return bool(self.fields.get("lost_messages_exact", True))

    @property
    def lost_messages(self) -> int:
        """Messages lost: exact when ``lost_messages_exact``, else a lower bound."""
        v = self.fields.get("lost_messages")
        return int(self.fields.get("lost_messages_min", 0) if v is None else v)

    @property
    def lost_bytes(self) -> int:
        return int(self.fields.get("lost_bytes", 0))

    @property
    def damaged(self) -> bool:
        return bool(self.fields.get("damaged", False))

    @property
    def damage(self) -> list[str]:
        return list(self.fields.get("damage", []))

    @property
    def issues(self) -> list[str]:
        return list(self.fields.get("issues", []))

    def to_dict(self) -> dict[str, Any]:
        return dict(self.fields)


@dataclass(frozen=True, slots=True, kw_only=True)
class ReplaySummary:
    """The whole summary of one replay (``toolkit replay --summary-json``)."""

    recording: str
    toolkit_version: str
    duration_s: float
    truth: bool
    steady_state_window_s: tuple[float, float] | None
    steady_state_window_rule: str
    statistics_samples: int
    t_update_s: float
    eclipse_time_s: float
    filters: dict[str, FilterSummary]
    input: InputSummary
    #: could the filters follow the data (analysis.health.gross_check); False: exit code 4
    consistency: dict[str, Any] = field(default_factory=lambda: {"ok": True, "why": ""})
    #: the recording's epoch (its t = 0) and the first sample, ISO 8601 UTC
    epoch_utc: str = "1970-01-01T00:00:00Z"
    start_utc: str | None = None
    start_s: float = 0.0
    #: the truth's own 1 sigma per axis when the recording states it: the scores (RMS/sigma,
    #: within 1 sigma, NEES) use each filter's sigma combined with it
    reference_sigma_deg: Axes3 | None = None
    #: the statistics use every k-th evaluation sample (1 unless the record is very long)
    statistics_stride: int = 1

    def to_dict(self) -> dict[str, Any]:
        w = self.steady_state_window_s
        return {
            "recording": self.recording,
            "toolkit_version": self.toolkit_version,
            "epoch_utc": self.epoch_utc,
            "start_utc": self.start_utc,
            "start_s": self.start_s,
            "duration_s": self.duration_s,
            "truth": self.truth,
            "steady_state_window_s": [float(w[0]), float(w[1])] if w else None,
            "steady_state_window_rule": self.steady_state_window_rule,
            "statistics_samples": self.statistics_samples,
            "statistics_stride": self.statistics_stride,
            "t_update_s": self.t_update_s,
            "eclipse_time_s": self.eclipse_time_s,
            "consistency": dict(self.consistency),
            "reference_sigma_deg": None
            if self.reference_sigma_deg is None
            else self.reference_sigma_deg.to_dict(),
            "filters": {n: f.to_dict() for n, f in self.filters.items()},
            "input": self.input.to_dict(),
        }

    def to_json(self) -> str:
        """The JSON document (NaN/inf as null: standard JSON), newline-terminated."""
        return json.dumps(finite(self.to_dict()), indent=2, allow_nan=False) + "\n"


def finite(o: Any) -> Any:
    """NaN/inf -> None and numpy scalars -> Python, so the JSON is standard."""
    if isinstance(o, dict):
        return {k: finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [finite(v) for v in o]
    if isinstance(o, (np.integer, np.bool_)):
        return o.item()
    if isinstance(o, (float, np.floating)):
        return float(o) if math.isfinite(float(o)) else None
    return o


__all__ = [
    "Axes3",
    "FilterStats",
    "FilterSummary",
    "InputSummary",
    "ReplaySummary",
    "finite",
]
