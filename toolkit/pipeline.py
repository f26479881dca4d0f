"""Replay block by block: recording blocks -> the filters' inputs -> the filters -> evaluation -> tables.

Memory stays bounded whatever the recording's length (DESIGN.md, issue 12): each block of
the recording (an hour by default) goes through the resumable filters (bitwise the same as
one whole run, :mod:`toolkit.estimators.engine`), is scored against truth, and leaves only

* its rows in two temporary Arrow IPC tables per filter (``eval``: the evaluation grid, the
  truth times or the sensor epochs; ``meas``: one row per sensor epoch);
* running tallies (:class:`~toolkit.analysis.health.FilterTally`, gate rejections, the
  last calibration);
* at most :data:`MAX_SAMPLES` evaluation rows per filter for the statistics and the views:
  every row of a recording that fits, every k-th row of a longer one (k stated in the
  summary), taken on the fly.

Samples that cannot be processed yet are held back to the next block: LVLH comes from
navigation by interpolation between two navigation samples, so sensor and truth samples
after the block's last navigation sample wait for the next one. The first and the last
output rows of the filters are carried, so that evaluation across block edges equals
evaluation of the whole run.
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import math
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
from numpy.typing import NDArray

from toolkit.analysis import health, windows
from toolkit.analysis.evaluation import FilterEvaluation, evaluate_filter
from toolkit.analysis.tables import filter_table
from toolkit.config import FilterConfig
from toolkit.estimators.filters import spec
from toolkit.estimators.runner import FilterState, run_filter
from toolkit.estimators.types import FilterInputs, FilterOutput
from toolkit.inputs import filter_inputs_from_channels
from toolkit.telemetry import schema
from toolkit.telemetry.schema import ChannelData

#: evaluation rows per filter kept for the statistics and the views (a 1 Hz truth fits
#: 6.9 h: the paper's four-orbit demo; longer recordings keep every k-th row). The bound on
#: the replay's memory: 25,000 rows spaced k samples apart still hold far more independent
#: samples than the errors' correlation time (hundreds of seconds) gives, so the statistics
#: do not change in kind, and the views draw at most 10,000 buckets per line anyway
MAX_SAMPLES = 25_000

#: evaluation-table columns the statistics' sample leaves out (besides the calibration's:
#: the views take it from the last row); the table parts keep them all
_NOT_SAMPLED = frozenset(
    {"filter", "t_s", "utc", "nis", "nis_dof", "correction"}
    | {f"innovation_{a}_rad" for a in ("roll", "pitch", "yaw")}
    | {f"rejected_{a}" for a in ("roll", "pitch", "yaw")}
)

#: per-sample columns of the per-measurement table (besides t_ns)
MEAS_COLUMNS = (
    "correction",
    "nis",
    "nis_dof",
    "reset",
)


def concat_channels(a: ChannelData | None, b: ChannelData | None) -> ChannelData | None:
    if a is None or len(a) == 0:
        return b
    if b is None or len(b) == 0:
        return a
    return ChannelData(a.spec, np.concatenate([a.t_ns, b.t_ns]), np.vstack([a.values, b.values]))


def split_at(cd: ChannelData, t_ns: float) -> tuple[ChannelData, ChannelData]:
    """(samples at or before ``t_ns``, samples after)."""
    k = int(np.searchsorted(cd.t_ns, t_ns, side="right")) if math.isfinite(t_ns) else len(cd)
    return (
        ChannelData(cd.spec, cd.t_ns[:k], cd.values[:k]),
        ChannelData(cd.spec, cd.t_ns[k:], cd.values[k:]),
    )


def concat_outputs(outs: list[FilterOutput]) -> FilterOutput:
    """One FilterOutput of consecutive blocks' outputs."""
    first = outs[0]
    kw: dict[str, Any] = {"name": first.name}
    for f in dataclasses.fields(FilterOutput):
        if f.name == "name":
            continue
        vals = [getattr(o, f.name) for o in outs]
        kw[f.name] = None if vals[0] is None else np.concatenate(vals)
    return FilterOutput(**kw)


def concat_inputs(parts: list[FilterInputs]) -> FilterInputs:
    q = [p.meas_q_BI for p in parts]
    have_q = any(x is not None for x in q)
    return FilterInputs(
        gyro_t_ns=np.concatenate([p.gyro_t_ns for p in parts]),
        gyro_dtheta_B_rad=np.vstack([p.gyro_dtheta_B_rad for p in parts]),
        meas_t_ns=np.concatenate([p.meas_t_ns for p in parts]),
        meas_euler_BL_rad=np.vstack([p.meas_euler_BL_rad for p in parts]),
        meas_C_LI=np.concatenate([p.meas_C_LI for p in parts]),
        init_C_LI=parts[0].init_C_LI,
        meas_q_BI=np.vstack(
            [
                x if x is not None else np.full((len(p.meas_t_ns), 4), np.nan)
                for x, p in zip(q, parts, strict=True)
            ]
        )
        if have_q
        else None,
    )


def evaluation_of(df: pl.DataFrame, name: str, has_truth: bool) -> FilterEvaluation:
    """A FilterEvaluation from rows of an ``eval`` table (the statistics' sample)."""

    def cols(fmt: str) -> NDArray[np.float64]:
        return np.column_stack([df[fmt.format(a)].to_numpy() for a in ("roll", "pitch", "yaw")])

    def xyz(fmt: str) -> NDArray[np.float64]:
        return np.column_stack([df[fmt.format(a)].to_numpy() for a in "xyz"])

    t_ns = df["t_ns"].to_numpy()
    nees_t = None
    nees = nees_att = None
    if has_truth and "nees" in df.columns:
        ok = df["nees_epoch"].to_numpy().astype(bool)
        nees_t = t_ns[ok]
        nees = df["nees"].to_numpy()[ok].astype(np.float64)
        nees_att = df["nees_att"].to_numpy()[ok].astype(np.float64)
    score = cols("score_sigma_{}_rad") if "score_sigma_roll_rad" in df.columns else None
    return FilterEvaluation(
        name=name,
        t_ns=t_ns,
        sigma_att_rad=cols("sigma_{}_rad"),
        sigma_bias_rad_s=xyz("sigma_bias_{}_rad_s"),
        bias_B_rad_s=xyz("bias_{}_rad_s"),
        q_BI=np.column_stack([df[f"q_BI_{c}"].to_numpy() for c in "xyzw"]),
        est_euler_BL_rad=cols("est_{}_rad"),
        err_att_rad=cols("err_{}_rad") if has_truth else None,
        err_angle_rad=df["err_angle_rad"].to_numpy() if has_truth else None,
        err_bias_rad_s=xyz("err_bias_{}_rad_s") if has_truth else None,
        nees_t_ns=nees_t,
        nees=nees,
        nees_att=nees_att,
        score_sigma_att_rad=score,
    )


@dataclass(slots=True)
class FilterRun:
    """One filter's side of the replay: its state, tallies and temporary tables."""

    name: str
    state: FilterState | None = None
    last_row: FilterOutput | None = None  # the last gyro row, for evaluation across blocks
    tally: health.FilterTally = field(default_factory=health.FilterTally.new)
    rejected: int = 0
    calibration_last: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
    eval_parts: list[Path] = field(default_factory=list)
    meas_parts: list[Path] = field(default_factory=list)
    sample: list[pl.DataFrame] = field(default_factory=list)
    meas_sample: list[pl.DataFrame] = field(default_factory=list)  # every stride-th row
    meas_rows: int = 0
    outputs: list[FilterOutput] = field(default_factory=list)
    evaluations: list[pl.DataFrame] = field(default_factory=list)


class BlockReplay:
    """Feed recording blocks (:meth:`push`), then :meth:`finish`; see the module docstring.

    ``has_truth``: whether the recording has truth at all (a block without truth samples
    then scores nothing, rather than falling back to the sensor epochs). ``expected_eval``:
    the number of evaluation rows the recording will give (truth samples), when known,
    to choose the sampling stride before the first block; ``keep``: keep every filter's
    outputs and the inputs in memory (library callers that want arrays).
    """

    def __init__(
        self,
        filters: tuple[str, ...],
        cfg: FilterConfig,
        *,
        has_truth: bool,
        reference_sigma_rad: NDArray[np.float64] | None,
        epoch_ns: int,
        expected_eval: int | None,
        keep: bool,
        workdir: Path,
        truth_parts: bool = False,
    ) -> None:
        self.cfg = cfg
        self.has_truth = has_truth
        self.ref_sigma = reference_sigma_rad
        self.epoch_ns = epoch_ns
        self.keep = keep
        self.workdir = Path(workdir)
        self.keep_truth = truth_parts
        #: the truth's t_ns and Euler angles per block (Arrow IPC), when ``truth_parts``
        self.truth_parts: list[Path] = []
        self.runs = {n: FilterRun(n) for n in filters}
        self.specs = {n: spec(n) for n in filters}
        self.stride = max(1, math.ceil(expected_eval / MAX_SAMPLES)) if expected_eval else 1
        self._row = 0  # evaluation rows so far (for the stride)
        self.carry: dict[str, ChannelData] = {}
        self.nav_tail: ChannelData | None = None
        self.init_C_LI: NDArray[np.float64] | None = None
        self.inputs_parts: list[FilterInputs] = []
        self.first_inputs: FilterInputs | None = None
        self.counts: dict[str, int] = {}
        self.gyro_t0: int | None = None
        self.gyro_t1: int | None = None
        self.context: dict[str, list[ChannelData]] = {}
        self.blocks = 0
        self._tail_used = False
        self._sample_evals: dict[str, FilterEvaluation] | None = None

    # --- one block ---------------------------------------------------------------------------

    def push(self, block: Mapping[str, ChannelData], *, final: bool = False) -> None:
        merged = {
            t: concat_channels(self.carry.get(t), block.get(t))
            for t in set(self.carry) | set(block)
        }
        merged = {t: c for t, c in merged.items() if c is not None}
        nav = merged.get(schema.NAVIGATION.topic)
        # everything after the last navigation sample waits: its LVLH needs the next one
        t_ready = math.inf if final or nav is None or len(nav) == 0 else float(nav.t_ns[-1])
        ready, self.carry = {}, {}
        for t, cd in merged.items():
            a, b = split_at(cd, t_ready)
            ready[t] = a
            if len(b):
                self.carry[t] = b
        if nav is not None and len(nav) and self.init_C_LI is None:
            from toolkit import rotations as rot

            r0 = nav.cols("r_x_m", "r_y_m", "r_z_m")[0]
            v0 = nav.cols("v_x_m_s", "v_y_m_s", "v_z_m_s")[0]
            self.init_C_LI = rot.lvlh_dcm(r0, v0)
        # the previous navigation sample brackets the epochs before this block's first (and,
        # once navigation has ended, ends the span the epochs after it are refused against)
        tail_used = self.nav_tail is not None
        ready_nav = concat_channels(self.nav_tail, ready.get(schema.NAVIGATION.topic))
        if ready_nav is not None:
            ready[schema.NAVIGATION.topic] = ready_nav
            if len(ready_nav):
                self.nav_tail = ChannelData(
                    ready_nav.spec, ready_nav.t_ns[-1:], ready_nav.values[-1:]
                )
        self._tail_used = tail_used
        gyro = ready.get(schema.GYRO.topic)
        if gyro is None or (len(gyro) == 0 and not any(len(c) for c in ready.values())):
            return
        self.blocks += 1
        inputs = filter_inputs_from_channels(
            ready, notes=None, counts=self.counts, init_C_LI=self.init_C_LI
        )
        if len(inputs.gyro_t_ns):
            if self.gyro_t0 is None:
                self.gyro_t0 = int(inputs.gyro_t_ns[0])
            self.gyro_t1 = int(inputs.gyro_t_ns[-1])
        if self.first_inputs is None and len(inputs.meas_t_ns):
            self.first_inputs = inputs
        if self.keep:
            self.inputs_parts.append(inputs)
        eclipse_block: NDArray[np.bool_] | None = None
        for name, run in self.runs.items():
            out, run.state = run_filter(self.specs[name], inputs, self.cfg, run.state)
            run.tally.add(out)
            run.rejected += int(np.count_nonzero(out.rejected))
            cal_before = run.calibration_last
            if out.calibration is not None and len(out.calibration):
                run.calibration_last = (
                    out.calibration[-1].copy(),
                    out.calibration_sigma[-1].copy(),
                )
            if self.keep:
                run.outputs.append(out)
            # evaluation sees the previous block's last gyro row too (truth before this
            # block's first gyro sample is scored against it, as in one whole run)
            ev_out = out if run.last_row is None else _prepend_row(run.last_row, out)
            e = evaluate_filter(ev_out, ready, inputs, self.ref_sigma, truth_grid=self.has_truth)
            if len(out.t_ns):
                run.last_row = _last_row(out)
            if eclipse_block is None:
                eclipse_block = windows.eclipse_mask(ready, e.t_ns)
            df = filter_table(name, e, out, inputs, self.epoch_ns, cal_before)
            df = df.with_columns(
                pl.Series("in_eclipse", eclipse_block),
                *(
                    pl.Series(f"score_sigma_{a}_rad", e.scoring_sigma_rad[:, i])
                    for i, a in enumerate(("roll", "pitch", "yaw"))
                ),
                pl.Series(
                    "nees_epoch",
                    np.isin(e.t_ns, e.nees_t_ns)
                    if e.nees_t_ns is not None
                    else np.zeros(len(e.t_ns), bool),
                ),
            )
            self._write(run, df, self._meas_table(inputs, out))
            if self.keep:
                run.evaluations.append(df)
        assert eclipse_block is not None
        self._row += len(eclipse_block)
        truth = ready.get(schema.TRUTH.topic)
        if self.keep_truth and truth is not None and len(truth):
            from toolkit.telemetry.estimates import TRUTH_FIELDS

            cols = {"t_ns": truth.t_ns, **{c: truth.col(c) for c in TRUTH_FIELDS}}
            pt = self.workdir / f"truth.{len(self.truth_parts):06d}.arrow"
            pl.DataFrame(cols).write_ipc(pt, compression="lz4")
            self.truth_parts.append(pt)
        self._keep_context(ready)

    def _meas_table(self, inputs: FilterInputs, o: FilterOutput) -> pl.DataFrame:
        cols: dict[str, Any] = {
            "t_ns": inputs.meas_t_ns,
            "correction": o.meas_used,
            "nis": o.nis,
            "nis_dof": o.nis_dof.astype(np.int64),
            "reset": o.reset if o.reset is not None else np.zeros(len(o.nis), bool),
        }
        for i, a in enumerate(("roll", "pitch", "yaw")):
            cols[f"innovation_{a}_rad"] = o.innovation_rad[:, i]
            cols[f"innovation_sigma_{a}_rad"] = o.innovation_sigma_rad[:, i]
            cols[f"rejected_{a}"] = o.rejected[:, i]
        return pl.DataFrame(cols)

    def _write(self, run: FilterRun, ev: pl.DataFrame, meas: pl.DataFrame) -> None:
        k = len(run.eval_parts)
        # Arrow IPC parts: a third of Parquet's cost per block (they are temporary; the
        # --parquet table is written from them once, at the end)
        pe = self.workdir / f"{run.name}.eval.{k:06d}.arrow"
        pm = self.workdir / f"{run.name}.meas.{k:06d}.arrow"
        ev.write_ipc(pe, compression="lz4")
        meas.write_ipc(pm, compression="lz4")
        run.eval_parts.append(pe)
        run.meas_parts.append(pm)
        # the statistics' sample: every stride-th row of the whole run's grid, only the
        # columns the statistics and the views read (evaluation_of)
        keep = [c for c in ev.columns if c not in _NOT_SAMPLED and not c.startswith("cal_")]
        ev = ev.select(keep)
        if self.stride == 1:
            run.sample.append(ev)
            run.meas_sample.append(meas)
        else:
            idx = np.arange(len(ev)) + self._row
            run.sample.append(ev.filter(pl.Series(idx % self.stride == 0)))
            im = np.arange(len(meas)) + run.meas_rows
            run.meas_sample.append(meas.filter(pl.Series(im % self.stride == 0)))
        run.meas_rows += len(meas)

    def _keep_context(self, ready: Mapping[str, ChannelData]) -> None:
        """The channels the views draw besides the filters (truth, actuators, sensors),
        every stride-th sample of a long recording."""
        for t in (
            schema.TRUTH.topic,
            schema.ACTUATORS.topic,
            schema.NAVIGATION.topic,
            schema.HORIZON.topic,
            schema.SUN.topic,
            schema.STAR_TRACKER.topic,
        ):
            cd = ready.get(t)
            if cd is None or len(cd) == 0:
                continue
            if t == schema.NAVIGATION.topic and self._tail_used:
                cd = ChannelData(cd.spec, cd.t_ns[1:], cd.values[1:])  # the tail was kept already
            # copies: a slice would keep the whole block's arrays alive (memory would grow
            # with the record's length)
            k = self.stride
            cd = ChannelData(cd.spec, cd.t_ns[::k].copy(), cd.values[::k].copy())
            self.context.setdefault(t, []).append(cd)

    # --- the end -----------------------------------------------------------------------------

    def finish(self) -> None:
        """Process what was held back (the samples after the last navigation sample)."""
        if self.carry:
            self.push({}, final=True)

    def sample_evaluations(self) -> dict[str, FilterEvaluation]:
        """Each filter's evaluation sample (joined once; the statistics and the views share it)."""
        if self._sample_evals is None:
            self._sample_evals = {}
            for n, r in self.runs.items():
                df = pl.concat(r.sample, how="diagonal_relaxed")
                r.sample = [df]
                self._sample_evals[n] = evaluation_of(df, n, self.has_truth)
        return self._sample_evals

    def window_evaluations(self, t0_s: float, t1_s: float) -> dict[str, FilterEvaluation]:
        """Every evaluation row with t0 <= t <= t1 (s), read from the table parts."""
        out = {}
        for n, r in self.runs.items():
            df = (
                pl.scan_ipc(r.eval_parts)
                .filter((pl.col("t_s") >= t0_s) & (pl.col("t_s") <= t1_s))
                .collect()
            )
            out[n] = evaluation_of(df, n, self.has_truth)
        return out

    def sample_eclipse(self) -> NDArray[np.bool_]:
        r = next(iter(self.runs.values()))
        return pl.concat(r.sample, how="diagonal_relaxed")["in_eclipse"].to_numpy().astype(bool)

    def nis_stats(self, name: str, w0_s: float, w1_s: float) -> health.NisStats:
        """NIS aggregates of ``name``'s corrections with times in [w0, w1] (s), from its
        per-measurement table (streamed, whatever its length)."""
        lf = pl.scan_ipc(self.runs[name].meas_parts).filter(
            (pl.col("t_ns") >= round(w0_s * 1e9) - 1)
            & (pl.col("t_ns") * 1e-9 >= w0_s)
            & (pl.col("t_ns") * 1e-9 <= w1_s)
            & pl.col("nis").is_not_nan()
            & pl.col("nis").is_not_null()
            & (pl.col("nis_dof") > 0)
        )
        agg = lf.select(
            pl.col("nis").mean().alias("mean"),
            pl.col("nis_dof").cast(pl.Float64).mean().alias("dof_mean"),
            pl.len().alias("count"),
            pl.col("nis_dof").cast(pl.Float64).sum().alias("total"),
        ).collect()
        n = int(agg["count"][0])
        if n == 0:
            return health.NisStats(math.nan, math.nan, 0, 0.0)
        return health.NisStats(
            float(agg["mean"][0]), float(agg["dof_mean"][0]), n, float(agg["total"][0])
        )

    def context_channels(self) -> dict[str, ChannelData]:
        return {
            t: ChannelData(
                parts[0].spec,
                np.concatenate([p.t_ns for p in parts]),
                np.concatenate([p.values for p in parts]),
            )
            for t, parts in self.context.items()
        }

    def full_evaluations(self) -> dict[str, FilterEvaluation]:
        """Every evaluation row (kept runs)."""
        return {
            n: evaluation_of(pl.concat(r.evaluations, how="diagonal_relaxed"), n, self.has_truth)
            for n, r in self.runs.items()
            if r.evaluations
        }

    def kept_tables(self) -> dict[str, pl.DataFrame]:
        """Each filter's user-facing table (kept runs)."""
        drop = ["in_eclipse", "nees_epoch", "score_sigma_roll_rad", "score_sigma_pitch_rad",
                "score_sigma_yaw_rad"]  # fmt: skip
        return {
            n: pl.concat(r.evaluations, how="diagonal_relaxed").drop(drop)
            for n, r in self.runs.items()
            if r.evaluations
        }

    def for_views(
        self, result: Any, rec: Any, window_s: tuple[float, float] | None = None
    ) -> tuple[Any, Any]:
        """(result, data) for :func:`toolkit.views.build_products`: the kept arrays, or the
        evaluation sample with the per-sensor-epoch rows and the channels to match it.

        ``window_s`` (t0, t1 in s since the epoch, a drill-down): every evaluation and
        sensor-epoch row inside it, read back from the table parts at full resolution
        whatever the record's length (the other channels stay as kept)."""
        import types

        if window_s is not None and not result.evaluations:
            evals = self.window_evaluations(*window_s)
            outputs = {n: self._meas_output(n, window_s) for n in self.runs}
            ctx = self.context_channels()
            inputs = self._view_inputs(ctx, window_s)
        else:
            evals = result.evaluations or self.sample_evaluations()
            outputs = result.outputs or {n: self._meas_output(n) for n in self.runs}
            ctx = self.context_channels()
            inputs = result.inputs if result.inputs is not None else self._view_inputs(ctx)
        view_result = types.SimpleNamespace(
            path=result.path,
            summary=result.summary,
            filter_config=result.filter_config,
            outputs=outputs,
            evaluations=evals,
            inputs=inputs,
        )
        view_data = types.SimpleNamespace(
            channels=ctx,
            metadata=rec.metadata,
            scenario_toml=rec.scenario_toml,
            epoch_ns=rec.epoch_ns,
        )
        return view_result, view_data

    def _meas_scan(self, name: str, window_s: tuple[float, float] | None) -> pl.LazyFrame:
        """``name``'s per-measurement rows: every stride-th, or all of those in the window."""
        if window_s is not None:
            t0, t1 = window_s
            return pl.scan_ipc(self.runs[name].meas_parts).filter(
                (pl.col("t_ns") * 1e-9 >= t0) & (pl.col("t_ns") * 1e-9 <= t1)
            )
        # kept while the blocks were read: gather_every over the parts would load them all
        return pl.concat(self.runs[name].meas_sample, how="diagonal_relaxed").lazy()

    def _view_inputs(
        self, ctx: Mapping[str, ChannelData], window_s: tuple[float, float] | None = None
    ) -> FilterInputs:
        """The sensor epochs of the per-measurement tables (every stride-th of a long record)
        with the sensor angles the views compare with truth (NaN where not kept)."""
        name = next(iter(self.runs))
        lf = self._meas_scan(name, window_s).select("t_ns")
        t = lf.collect()["t_ns"].to_numpy()
        eul = np.full((len(t), 3), np.nan)
        for topic, cols, idx in (
            (schema.HORIZON.topic, ("roll_rad", "pitch_rad"), (0, 1)),
            (schema.SUN.topic, ("yaw_rad",), (2,)),
        ):
            cd = ctx.get(topic)
            if cd is None or len(cd) == 0:
                continue
            j = np.clip(np.searchsorted(cd.t_ns, t), 0, len(cd) - 1)
            hit = cd.t_ns[j] == t
            for c, i in zip(cols, idx, strict=True):
                eul[hit, i] = cd.col(c)[j[hit]]
        return FilterInputs(
            gyro_t_ns=np.zeros(0, np.int64),
            gyro_dtheta_B_rad=np.zeros((0, 3)),
            meas_t_ns=t,
            meas_euler_BL_rad=eul,
            meas_C_LI=np.full((len(t), 3, 3), np.nan),
            init_C_LI=self.init_C_LI if self.init_C_LI is not None else np.eye(3),
        )

    def _meas_output(self, name: str, window_s: tuple[float, float] | None = None) -> FilterOutput:
        """The per-sensor-epoch rows of ``name`` (every stride-th of a long record, or all
        in ``window_s``) as a FilterOutput without gyro rows: what the views draw of it."""
        df = self._meas_scan(name, window_s).collect()
        m = df.height
        ax = ("roll", "pitch", "yaw")
        r = self.runs[name]
        cal = cal_sig = None
        if r.calibration_last is not None:
            cal = np.tile(r.calibration_last[0], (m, 1))
            cal_sig = np.tile(r.calibration_last[1], (m, 1))
        return FilterOutput(
            name=name,
            t_ns=np.zeros(0, np.int64),
            q_BI=np.zeros((0, 4)),
            bias_B_rad_s=np.zeros((0, 3)),
            sigma_att_rad=np.zeros((0, 3)),
            sigma_bias_rad_s=np.zeros((0, 3)),
            rate_BI_B_rad_s=np.zeros((0, 3)),
            meas_used=df["correction"].to_numpy().astype(bool),
            innovation_rad=np.column_stack([df[f"innovation_{a}_rad"].to_numpy() for a in ax]),
            innovation_sigma_rad=np.column_stack(
                [df[f"innovation_sigma_{a}_rad"].to_numpy() for a in ax]
            ),
            nis=df["nis"].to_numpy().astype(np.float64),
            nis_dof=df["nis_dof"].to_numpy().astype(np.int64),
            rejected=np.column_stack([df[f"rejected_{a}"].to_numpy() for a in ax]).astype(bool),
            cov_post=np.zeros((m, 6, 6)),
            reset=df["reset"].to_numpy().astype(bool),
            calibration=cal,
            calibration_sigma=cal_sig,
        )

    def kept_outputs(self) -> dict[str, FilterOutput]:
        return {n: concat_outputs(r.outputs) for n, r in self.runs.items() if r.outputs}

    def kept_inputs(self) -> FilterInputs | None:
        return concat_inputs(self.inputs_parts) if self.inputs_parts else None

    def table(self) -> pl.LazyFrame:
        """The user-facing table: every filter's evaluation rows with its sensor-epoch
        columns joined on time (analysis.tables), one lazy frame over the parts."""
        frames = []
        for r in self.runs.values():
            ev = pl.scan_ipc(r.eval_parts).drop(
                ["in_eclipse", "nees_epoch", "score_sigma_roll_rad", "score_sigma_pitch_rad",
                 "score_sigma_yaw_rad"]
            )  # fmt: skip
            frames.append(ev)
        return pl.concat(frames, how="diagonal_relaxed")


def _last_row(o: FilterOutput) -> FilterOutput:
    """The last gyro row of ``o`` (no sensor rows)."""
    return dataclasses.replace(
        o,
        t_ns=o.t_ns[-1:],
        q_BI=o.q_BI[-1:],
        bias_B_rad_s=o.bias_B_rad_s[-1:],
        sigma_att_rad=o.sigma_att_rad[-1:],
        sigma_bias_rad_s=o.sigma_bias_rad_s[-1:],
        rate_BI_B_rad_s=o.rate_BI_B_rad_s[-1:],
    )


def _prepend_row(row: FilterOutput, o: FilterOutput) -> FilterOutput:
    """``o`` with the previous block's last gyro row in front (sensor rows unchanged)."""
    return dataclasses.replace(
        o,
        t_ns=np.concatenate([row.t_ns, o.t_ns]),
        q_BI=np.vstack([row.q_BI, o.q_BI]),
        bias_B_rad_s=np.vstack([row.bias_B_rad_s, o.bias_B_rad_s]),
        sigma_att_rad=np.vstack([row.sigma_att_rad, o.sigma_att_rad]),
        sigma_bias_rad_s=np.vstack([row.sigma_bias_rad_s, o.sigma_bias_rad_s]),
        rate_BI_B_rad_s=np.vstack([row.rate_BI_B_rad_s, o.rate_BI_B_rad_s]),
    )


# --- the recording side ----------------------------------------------------------------------


def split_blocks(
    channels: Mapping[str, ChannelData], block_s: float
) -> Iterator[dict[str, ChannelData]]:
    """The channels in consecutive blocks of ``block_s`` seconds, split at times (every sample
    at or before a block's end in that block or an earlier one)."""
    t_lo = min((int(c.t_ns[0]) for c in channels.values() if len(c)), default=0)
    t_hi = max((int(c.t_ns[-1]) for c in channels.values() if len(c)), default=0)
    step = max(1, round(block_s * 1e9))
    edge = t_lo - 1
    while True:
        nxt = edge + step
        block = {}
        for t, c in channels.items():
            i0 = int(np.searchsorted(c.t_ns, edge, side="right"))
            i1 = int(np.searchsorted(c.t_ns, nxt, side="right"))
            block[t] = ChannelData(c.spec, c.t_ns[i0:i1], c.values[i0:i1])
        yield block
        if nxt >= t_hi:
            return
        edge = nxt


class ReplaySource:
    """A recording as a replay reads it, streamed (:class:`~toolkit.telemetry.reader.
    RecordingStream`): its header (settings, metadata, epoch) when opened, its channels in
    time blocks, and the reader's report once the blocks are read.

    The first two blocks are read ahead: a recording that fits in them (every recording up to
    a block long) is then read whole before the replay's channel checks, which see its final
    report, as a whole-file read would. A longer one is checked on its first block (a channel
    that only starts later is refused), and sized from the summary's statistics and indexes.
    """

    def __init__(self, path: Path) -> None:
        from toolkit.telemetry.reader import open_recording

        self.path = Path(path)
        self._rs = open_recording(self.path, viewer_times=False)  # a replay counts them only
        rs = self._rs
        self.scenario_toml = rs.scenario_toml
        self.filter_config = rs.filter_config
        self.metadata = rs.metadata
        self.epoch_ns = int(rs.epoch_ns or 0)
        self._ahead: dict[str, ChannelData] = {}
        self._whole = False  # the recording ended within the blocks read ahead

    @property
    def report(self) -> Any:
        return self._rs.report

    @property
    def total_messages(self) -> int:
        return self._rs.total_messages

    def blocks(self, block_s: float) -> Iterator[dict[str, ChannelData]]:
        it = self._rs.blocks(block_s)
        head: list[dict[str, ChannelData]] = []
        for _ in range(2):
            blk = next(it, None)
            if blk is None:
                self._whole = True
                break
            head.append(blk)
        merged: dict[str, ChannelData] = {}
        for blk in head:
            for t, c in blk.items():
                m = concat_channels(merged.get(t), c)
                if m is not None:
                    merged[t] = m
        self._ahead = merged
        return itertools.chain(head, it)

    def head_channels(self) -> dict[str, ChannelData]:
        """The channels of the blocks read ahead (the whole recording when it fitted in them:
        at least one whole block of it otherwise, as the first block may be cut by the
        epoch's block edges)."""
        return self._ahead

    def _seen(self) -> dict[str, ChannelData]:
        return self._ahead

    def later_topics(self) -> set[str]:
        """Channels the summary lists with messages that have no row in the blocks read ahead
        (they start later): listed, but not checked on the head."""
        mc = self._rs.message_counts
        if self._whole or not mc:
            return set()
        return {t for t, n in mc.items() if n > 0 and len(self._ahead.get(t, ())) == 0}

    def head_data(self) -> Any:
        """What the reader's channel checks read: the channels read ahead and the report so
        far (final when the recording ended within the blocks read ahead)."""
        import types

        later = self.later_topics()
        chans = {t: c for t, c in self._ahead.items() if t not in later}
        return types.SimpleNamespace(path=self.path, channels=chans, report=self._rs.report)

    def listed_channels(self) -> Mapping[str, Any]:
        """The channels read ahead, and those that start later as their listed counts."""
        mc = self._rs.message_counts or {}
        out: dict[str, Any] = dict(self._ahead)
        for t in self.later_topics():
            out[t] = range(mc[t])  # only its length is read (inputs.replay_channels)
        return out

    def _count(self, topic: str) -> int | None:
        """Rows of ``topic``: exact for a recording read whole, else the summary's count."""
        if self._whole:
            c = self._seen().get(topic)
            return 0 if c is None else len(c)
        mc = self._rs.message_counts
        if mc is not None:
            return int(mc.get(topic, 0))
        return None

    def has_truth(self) -> bool:
        n = self._count(schema.TRUTH.topic)
        if n is None:
            c = self._seen().get(schema.TRUTH.topic)
            return c is not None and len(c) > 0
        return n > 0

    def expected_eval_rows(self) -> int | None:
        n = self._count(schema.TRUTH.topic)
        return n if n else None

    def sensor_span_s(self) -> float | None:
        if self._whole:
            ts = [
                c.t_ns
                for t, c in self._seen().items()
                if t in (schema.HORIZON.topic, schema.SUN.topic, schema.STAR_TRACKER.topic)
                and len(c)
            ]
            if not ts:
                return None
            return float(max(int(t[-1]) for t in ts) - min(int(t[0]) for t in ts)) * 1e-9
        span = self._rs.time_span_ns
        return None if span is None else float(span[1] - span[0]) * 1e-9

    def close(self) -> None:
        self._rs.close()


def open_for_replay(path: Path) -> ReplaySource:
    return ReplaySource(path)


@contextlib.contextmanager
def progress_bar(enabled: bool, rec: Any, path: Path) -> Iterator[Callable[[Any], None]]:
    """``advance(block)`` per block read, drawn as a rich progress bar over the record's span."""
    span = rec.sensor_span_s() or 0.0
    if not enabled or span <= 0:
        yield lambda block: None
        return
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    prog = Progress(
        TextColumn(f"replaying {Path(path).name}"),
        BarColumn(),
        TextColumn("{task.percentage:>3.0f}%"),
        TimeRemainingColumn(),
        transient=True,
    )
    task = prog.add_task("replay", total=span)
    t0: list[int] = []

    def advance(block: Mapping[str, ChannelData]) -> None:
        ends = [int(c.t_ns[-1]) for c in block.values() if len(c)]
        starts = [int(c.t_ns[0]) for c in block.values() if len(c)]
        if not ends:
            return
        if not t0:
            t0.append(min(starts))
        prog.update(task, completed=min(span, (max(ends) - t0[0]) * 1e-9))

    with prog:
        yield advance


__all__ = [
    "MAX_SAMPLES",
    "BlockReplay",
    "ReplaySource",
    "evaluation_of",
    "open_for_replay",
    "progress_bar",
    "split_blocks",
]
