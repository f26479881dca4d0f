"""The arithmetic behind the views: decimation, the size budget, moving-window chi-square
statistics, readable axis ranges, the magnified attitude - each against an independent
reference (brute-force loops, scipy)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats
from scipy.spatial.transform import Rotation

from toolkit import NS_PER_S
from toolkit.viz.blueprint import MAX_WIDEN, MIN_LABEL_PX, readable_range
from toolkit.viz.decimation import (
    BUCKET_LADDER_S,
    DOT_BUCKETS,
    Resolution,
    _minmax_indices_1d,
    choose_bucket,
    estimate_bytes,
    minmax_indices,
    sample_rows,
    seconds_text,
)
from toolkit.viz.series import (
    euler_to_q_BL,
    intervals_ns,
    magnified_q_BL,
    nees_window,
    windowed_chi2_mean,
)

# ----------------------------------------------------------------------------- decimation


def _reference_minmax(t_ns, y, bucket_ns):
    """Independent numpy reference: per bucket, the first argmin and first argmax of finite y."""
    b = (t_ns - t_ns[0]) // bucket_ns
    keep = []
    for u in np.unique(b):
        idx = np.flatnonzero(b == u)
        v = y[idx]
        fin = np.isfinite(v)
        if not fin.any():
            keep.append(idx[0])
            continue
        keep.append(idx[np.argmin(np.where(fin, v, np.inf))])
        keep.append(idx[np.argmax(np.where(fin, v, -np.inf))])
    return np.unique(keep)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_minmax_decimation_matches_reference_and_py_func(seed):
    rng = np.random.default_rng(seed)
    n = 5000
    t = np.cumsum(rng.integers(50_000_000, 150_000_000, n)).astype(np.int64)
    y = rng.standard_normal(n)
    y[rng.random(n) < 0.05] = np.nan
    y[1000:1030] = np.nan  # whole buckets of NaN keep a gap marker
    bucket = NS_PER_S
    ref = _reference_minmax(t, y, bucket)
    np.testing.assert_array_equal(minmax_indices(t, y, bucket), ref)
    np.testing.assert_array_equal(_minmax_indices_1d.py_func(t, y, bucket), ref)
    # the envelope survives: per bucket, the same min and max
    keep = minmax_indices(t, y, bucket)
    b_all, b_keep = (t - t[0]) // bucket, (t[keep] - t[0]) // bucket
    for u in np.unique(b_all)[::37]:
        v = y[b_all == u]
        if np.isfinite(v).any():
            w = y[keep][b_keep == u]
            assert np.nanmax(w) == np.nanmax(v) and np.nanmin(w) == np.nanmin(v)


def test_dots_are_a_regular_subsample_that_keeps_their_distribution():
    rng = np.random.default_rng(3)
    n = 50_000
    t = np.arange(n, dtype=np.int64) * NS_PER_S
    x = rng.standard_normal(n)
    res = Resolution(None, int(t[-1] - t[0]))
    rows = res.rows("dots", t, x)
    kept = x[rows]
    assert len(kept) <= 2 * DOT_BUCKETS + 1
    # a 1-in-k subsample: the share inside +-1 sigma stays 68 %, which min/max would not
    assert abs(np.mean(np.abs(kept) <= 1.0) - 0.6827) < 0.03
    mm = x[minmax_indices(t, x, int(res.span_ns / DOT_BUCKETS))]
    assert np.mean(np.abs(mm) <= 1.0) < 0.4
    assert res.note("dots", t) == f" · 1 in {res.dots_stride(n, float(NS_PER_S))} dots shown"
    # never more than one dot per line bucket
    coarse = Resolution(int(60 * NS_PER_S), int(t[-1] - t[0]))
    assert coarse.dots_stride(n, float(NS_PER_S)) >= 60


def test_sample_rows_take_one_row_per_step_and_the_last():
    t = np.arange(0, 10_001, 100, dtype=np.int64) * 1_000_000  # 0.1 s steps to 10 s
    rows = sample_rows(t, NS_PER_S)
    np.testing.assert_array_equal(t[rows][:-1], np.arange(0, 10, 1) * NS_PER_S)
    assert rows[-1] == len(t) - 1


def test_the_chosen_bucket_fits_the_budget_and_is_the_finest_that_does():
    series = [("minmax", 864_001, 86_400 * NS_PER_S, float(NS_PER_S / 10), 1)] * 100
    span = 86_400 * NS_PER_S
    for budget in (1e6, 1e7, 1e8, 1e9, 1e11):
        i, res = choose_bucket(series, span, budget)
        assert estimate_bytes(series, res) <= 0.9 * budget or i == len(BUCKET_LADDER_S)
        if i > 0:  # one step finer would not fit
            finer = Resolution(
                None if i == 1 else int(round(BUCKET_LADDER_S[i - 2] * NS_PER_S)), span
            )
            assert estimate_bytes(series, finer) > 0.9 * budget
    # a floor: no finer than asked, unless every series is already that slow
    _, res = choose_bucket(series, span, None, min_bucket_ns=3 * NS_PER_S)
    assert res.bucket_ns == 5 * NS_PER_S
    slow = [("minmax", 8_641, span, 10.0 * NS_PER_S, 1)]
    _, res = choose_bucket(slow, span, None, min_bucket_ns=3 * NS_PER_S)
    assert res.bucket_ns is None


def test_bucket_words():
    assert seconds_text(0.5) == "0.5 s" and seconds_text(15) == "15 s"
    assert seconds_text(120) == "2 min" and seconds_text(3600) == "1 h"


# ----------------------------------------------------------------------------- chi-square


def _brute_windowed(x, dof, w, per, p=0.95):
    n = len(x)
    mean, lo, hi = np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        a, b = max(0, i - w // 2), min(n, i - w // 2 + w)
        seg, dseg = x[a:b], dof[a:b]
        mean[i] = seg.mean()
        n_eff = max(len(seg) * per, 1.0)
        k = dseg.mean() * n_eff
        lo[i] = stats.chi2.ppf((1 - p) / 2, k) / n_eff
        hi[i] = stats.chi2.ppf((1 + p) / 2, k) / n_eff
    return mean, lo, hi


@pytest.mark.parametrize("per", [1.0, 0.1])
def test_windowed_chi2_mean_against_a_loop(per):
    rng = np.random.default_rng(4)
    n = 400
    dof = np.where(np.arange(n) % 50 < 10, 2, 3).astype(float)  # an "eclipse" every 50
    x = rng.chisquare(dof)
    x[::17] = np.nan  # no correction there
    t = np.arange(n, dtype=np.int64) * 3 * NS_PER_S
    w = windowed_chi2_mean(t, x, dof, 40, n_eff_per_sample=per)
    ok = np.isfinite(x)
    np.testing.assert_array_equal(w.t_ns, t[ok])
    m, lo, hi = _brute_windowed(x[ok], dof[ok], 40, per)
    np.testing.assert_allclose(w.mean, m, rtol=1e-12)
    np.testing.assert_allclose(w.lo, lo, rtol=1e-10)
    np.testing.assert_allclose(w.hi, hi, rtol=1e-10)
    assert w.window_s == pytest.approx(40 * 3.0)


def test_windowed_bounds_hold_95_percent_of_a_consistent_filter():
    """Seeded: independent chi-square(3) NIS fall outside their window bounds about 5 % of
    the non-overlapping windows."""
    rng = np.random.default_rng(5)
    n, wlen = 200_000, 100
    x = rng.chisquare(3, n)
    w = windowed_chi2_mean(np.arange(n, dtype=np.int64), x, 3.0, wlen)
    centres = np.arange(wlen // 2, n - wlen // 2, wlen)  # disjoint windows
    inside = (w.mean[centres] >= w.lo[centres]) & (w.mean[centres] <= w.hi[centres])
    assert abs(inside.mean() - 0.95) < 0.015


def test_nees_window_spans_ten_correlation_times():
    t = np.arange(10_000, dtype=np.int64) * NS_PER_S
    w, per = nees_window(t, 50.0)
    assert w == 500 and per == pytest.approx(0.01)
    assert w * per == pytest.approx(5.0)  # n_eff = W / (2 tau)


def test_intervals_run_from_the_first_dark_sample_to_the_first_lit_one():
    t = np.arange(10, dtype=np.int64) * 10
    f = np.array([0, 1, 1, 0, 0, 1, 0, 0, 1, 1], bool)
    assert intervals_ns(t, f) == [(10, 30), (50, 60), (80, 90)]


# ----------------------------------------------------------------------------- attitude


def test_magnified_attitude_against_scipy():
    rng = np.random.default_rng(6)
    q_true = Rotation.random(50, random_state=7).as_quat()
    e = 1e-4 * rng.standard_normal((50, 3))
    got = magnified_q_BL(q_true, e, 1000.0)
    # C_est = exp(-[k e x]) C_true (passive): the active rotation k e applied in body axes
    want = (Rotation.from_quat(q_true) * Rotation.from_rotvec(1000.0 * e)).as_quat()
    np.testing.assert_allclose(np.abs(np.sum(got * want, axis=1)), 1.0, atol=1e-12)
    # factor 1: the angle between truth and estimate is |e|
    ang = (
        Rotation.from_quat(q_true).inv() * Rotation.from_quat(magnified_q_BL(q_true, e, 1.0))
    ).magnitude()
    np.testing.assert_allclose(ang, np.linalg.norm(e, axis=1), rtol=1e-6)


def test_euler_to_quaternion_against_scipy():
    e = np.deg2rad([[10.0, -20.0, 30.0], [0.1, 0.2, -0.3]])
    got = euler_to_q_BL(e)
    # 3-2-1 (yaw, pitch, roll) about the rotating axes; passive C_BL = R(q)^T in scipy's active sense
    want = Rotation.from_euler("ZYX", e[:, ::-1]).as_quat()
    np.testing.assert_allclose(np.abs(np.sum(got * want, axis=1)), 1.0, atol=1e-12)


# ----------------------------------------------------------------------------- axis ranges


def _labelled_ticks(lo: float, hi: float, height_px: float) -> int:
    """Independent re-statement of the viewer's rule: multiples of the finest power of ten
    spaced at least MIN_LABEL_PX apart, inside the range."""
    for k in range(-15, 16):
        step = 10.0**k
        if step * height_px / (hi - lo) >= MIN_LABEL_PX:
            return int(np.floor(hi / step + 1e-9) - np.ceil(lo / step - 1e-9) + 1)
    return 0


@settings(max_examples=300, deadline=None)
@given(
    lo=st.floats(-1e6, 1e6, allow_nan=False),
    width=st.floats(1e-9, 1e6, allow_nan=False),
    height=st.floats(60.0, 600.0),
    symmetric=st.booleans(),
)
def test_readable_range_contains_the_data_and_two_labels(lo, width, height, symmetric):
    y = (-width, width) if symmetric else (lo, lo + width)
    a, b = readable_range(y, height)
    assert a <= y[0] and b >= y[1]
    # two labelled ticks, or the range as asked when that would take more than MAX_WIDEN
    assert _labelled_ticks(a, b, height) >= 2 or (a, b) == y
    if symmetric:
        assert a == -b
    assert (b - a) <= MAX_WIDEN * (y[1] - y[0]) * (1 + 1e-12)


def test_readable_range_fixes_the_torque_axis_of_issue_14():
    # ±93 on a 190 px plot: ticks every 100 would leave "0" alone
    assert _labelled_ticks(-93, 93, 190) == 1
    a, b = readable_range((-93.0, 93.0), 190)
    assert _labelled_ticks(a, b, 190) >= 3 and b == pytest.approx(106.0)
    # a range that already reads well is left alone
    assert readable_range((-0.03, 0.03), 190) == (-0.03, 0.03)


def test_magnification_shows_the_typical_error_as_about_ten_degrees():
    import dataclasses

    from viz_examples import example_products

    from toolkit import DEG
    from toolkit.viz.series import magnification

    p = example_products(np.random.default_rng(1), duration_s=300.0)
    assert magnification(p) == 1000.0  # the paper's 0.01 deg steady state
    big = [dataclasses.replace(f, err_angle_rad=np.full(len(f.t_ns), 0.3 * DEG)) for f in p.filters]
    assert magnification(dataclasses.replace(p, filters=big)) == 100.0  # a bench's 0.3 deg
    huge = [dataclasses.replace(f, err_angle_rad=np.full(len(f.t_ns), 30 * DEG)) for f in big]
    assert magnification(dataclasses.replace(p, filters=huge)) == 1.0


def test_lines_break_at_gaps_and_nowhere_else():
    from toolkit.viz.rerun_log import break_gaps

    t = np.r_[np.arange(10), np.arange(200, 210)].astype(np.int64)
    v = np.stack([np.arange(20.0), -np.arange(20.0)], axis=1)
    tb, vb = break_gaps(t, v)
    np.testing.assert_array_equal(tb, np.r_[np.arange(10), 10, np.arange(200, 210)])
    assert np.isnan(vb[10]).all()
    np.testing.assert_array_equal(np.delete(vb, 10, axis=0), v)
    same_t, same_v = break_gaps(np.arange(20, dtype=np.int64), v)
    assert same_v is v and len(same_t) == 20
