"""Monte Carlo campaigns: seeding independent of backend, dispersions, ensemble statistics."""

from __future__ import annotations

import math
import time

import numpy as np
import polars as pl
import pytest

from toolkit.analysis.montecarlo import (
    disperse,
    ensemble_path,
    run_campaign,
    run_montecarlo_cli,
    toy_run,
)
from toolkit.config import load_scenario
from toolkit.errors import ConfigError


def _have_filters() -> bool:
    try:
        import toolkit.estimators.ekf  # noqa: F401
        import toolkit.estimators.sskf  # noqa: F401
        import toolkit.sim.closed_loop  # noqa: F401
    except ImportError:
        return False
    return True


needs_filters = pytest.mark.skipif(
    not _have_filters(), reason="simulator or filters not landed yet"
)


@pytest.fixture(scope="module")
def short():
    return load_scenario("paper", scenario={"duration_s": 600.0})


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cl:
        yield cl


# --- dispersions ---------------------------------------------------------------------------------


def test_disperse_statistics_and_determinism(short):
    d = short.dispersions
    draws = [
        disperse(short, np.random.default_rng(np.random.SeedSequence([5, i])))[1]
        for i in range(400)
    ]
    e = np.array([r["euler0_deg_roll"] for r in draws]) - short.initial.euler_deg[0]
    b = np.array([r["bias0_deg_s_yaw"] for r in draws]) - short.gyro.bias_initial_deg_s[2]
    w = (
        np.array([r["omega0_orbit_rates_pitch"] for r in draws])
        - short.initial.omega_BI_B_orbit_rates[1]
    )
    # sample std of 400 Gaussian draws is within ~4 % (1 sigma) of the true one: allow 15 %
    assert np.std(e) == pytest.approx(d.euler_deg, rel=0.15)
    assert np.std(b) == pytest.approx(d.bias_initial_deg_s, rel=0.15)
    assert np.std(w) == pytest.approx(d.omega_orbit_rates, rel=0.15)
    s1, r1 = disperse(short, np.random.default_rng(1))
    s2, r2 = disperse(short, np.random.default_rng(1))
    assert s1 == s2 and r1 == r2
    assert s1.initial.euler_deg[0] == r1["euler0_deg_roll"]
    # sensor sigma is not dispersed in the paper's table (fraction 0), so it stays nominal
    assert s1.attitude_sensors == short.attitude_sensors


def test_disperse_zero_dispersion_is_identity(short):
    z = short.replace(
        dispersions={
            "euler_deg": 0.0,
            "omega_orbit_rates": 0.0,
            "bias_initial_deg_s": 0.0,
            "sensor_sigma_fraction": 0.0,
        }
    )
    s, _ = disperse(z, np.random.default_rng(3))
    assert s.initial == z.initial and s.gyro == z.gyro and s.attitude_sensors == z.attitude_sensors
    f = short.replace(dispersions={"sensor_sigma_fraction": 0.2})
    s, _ = disperse(f, np.random.default_rng(3))
    assert s.attitude_sensors.sigma_roll_deg != short.attitude_sensors.sigma_roll_deg
    assert s.estimator == short.estimator  # the filters keep the nominal model


# --- backends and seeding (toy run function: the backend machinery alone) -------------------------


def test_toy_campaign_same_table_serial_pool_and_dask(short, cluster):
    a = run_campaign(short, 4, workers=1, run_fn=toy_run)
    b = run_campaign(short, 4, workers=2, run_fn=toy_run)
    c = run_campaign(short, 4, scheduler=cluster.scheduler_address, run_fn=toy_run)
    assert a.metrics.height == 8 and a.metrics["run"].to_list() == [0, 0, 1, 1, 2, 2, 3, 3]
    assert a.metrics.equals(b.metrics) and a.ensemble.equals(b.ensemble)
    assert a.metrics.equals(c.metrics) and a.ensemble.equals(c.ensemble)
    d = run_campaign(short, 4, workers=1, run_fn=toy_run, base_seed=short.scenario.seed + 1)
    assert not a.metrics.equals(d.metrics)
    # run i depends on (base_seed, i) only: a 2-run campaign is the first half of a 4-run one
    e = run_campaign(short, 2, workers=1, run_fn=toy_run)
    assert e.metrics.equals(a.metrics.filter(pl.col("run") < 2))


def test_ensemble_is_rms_over_runs_and_mean_sigma(short):
    res = run_campaign(short, 3, workers=1, run_fn=toy_run)
    runs = [toy_run(short, i, short.scenario.seed) for i in range(3)]
    g = res.ensemble.filter(pl.col("filter") == "ekf").sort("t_s")
    ref = np.sqrt(np.mean([r.err_rad["ekf"][:, 1] ** 2 for r in runs], axis=0))
    np.testing.assert_allclose(g["rms_error_rad_pitch"].to_numpy(), ref, rtol=1e-12)
    np.testing.assert_allclose(g["mean_sigma_rad_pitch"].to_numpy(), 1e-4, rtol=1e-12)
    assert (g["runs"] == 3).all()


def test_toy_campaign_recovers_its_known_sigma_and_transient_order():
    s = load_scenario("paper", scenario={"duration_s": 6000.0})
    res = run_campaign(s, 6, workers=1, run_fn=toy_run)
    for f in ("sskf", "ekf"):
        for v in res.pooled(f).values():
            # 6 runs x ~5,000 s / 60 s correlation time ~ 500 independent samples: ~3 % spread
            assert v["ratio"] == pytest.approx(1.0, abs=0.12)
    assert (
        res.pooled("ekf")["roll"]["transient_mean_s"]
        < res.pooled("sskf")["roll"]["transient_mean_s"]
    )


def test_bad_arguments(short):
    with pytest.raises(ConfigError, match="--runs"):
        run_campaign(short, 0)
    with pytest.raises(ConfigError, match="--workers"):
        run_campaign(short, 2, workers=0)


# --- the real run function ------------------------------------------------------------------------


@needs_filters
def test_real_campaign_dask_equals_serial_bit_for_bit(short, cluster):
    a = run_campaign(short, 4, workers=1)
    c = run_campaign(short, 4, scheduler=cluster.scheduler_address)
    assert a.metrics.equals(c.metrics) and a.ensemble.equals(c.ensemble)
    assert set(a.metrics["filter"]) == {"sskf", "ekf"}


@needs_filters
def test_montecarlo_cli_writes_parquet_and_rrd(tmp_path, short):
    out, rrd = tmp_path / "mc.parquet", tmp_path / "mc.rrd"
    rc = run_montecarlo_cli(
        short, runs=2, workers=1, scheduler=None, output=out, rrd_path=rrd, progress=False
    )
    assert rc == 0
    df = pl.read_parquet(out)
    assert df.height == 4 and {"rms_error_deg_roll", "transient_s_yaw", "nees_mean"} <= set(
        df.columns
    )
    ens = pl.read_parquet(ensemble_path(out))
    assert set(ens["filter"]) == {"sskf", "ekf"} and ens["runs"].max() == 2
    assert rrd.stat().st_size > 0 and not list(tmp_path.glob(".*.tmp"))


@needs_filters
@pytest.mark.slow
def test_ensemble_rms_matches_reported_sigma_one_orbit():
    """Issue 5: 100 seeded one-orbit runs; ensemble RMS per axis within 10 % of the reported sigma.

    Attitude errors decorrelate over ~T_up / (1 - zeta^-2) ~ 100-400 s, so 100
    runs x ~4,000 s of steady state give thousands of independent samples per
    axis: the pooled RMS estimate spreads by ~1-2 % (1 sigma), well inside 10 %.
    About 20 s on 2 cores.
    """
    s = load_scenario("paper", scenario={"duration_s": 5700.0})
    t0 = time.perf_counter()
    res = run_campaign(s, 100, base_seed=2024)
    wall = time.perf_counter() - t0
    for f in ("sskf", "ekf"):
        for ax, v in res.pooled(f).items():
            assert math.isfinite(v["ratio"]), (f, ax)
            assert v["ratio"] == pytest.approx(1.0, abs=0.10), (f, ax, v)
    print(f"100 one-orbit runs: {wall:.1f} s wall")


def test_ensemble_quantiles_equal_numpy_nanquantile() -> None:
    """The vectorised spread quantiles are NumPy's nanquantile (linear), bit for bit, with
    NaNs anywhere (all-NaN columns give NaN)."""
    import warnings

    from toolkit.analysis.montecarlo import nanquantile0

    rng = np.random.default_rng(3)
    for _ in range(100):
        x = rng.normal(size=(int(rng.integers(1, 30)), 40, 3))
        x[rng.random(x.shape) < rng.random() * 0.6] = np.nan
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            want = np.nanquantile(x, (0.05, 0.95), axis=0)
        got = nanquantile0(x, (0.05, 0.95))
        np.testing.assert_array_equal(got, want)
