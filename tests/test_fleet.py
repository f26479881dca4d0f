"""Fleet and archive replay: many recordings, one table, a .rrd each; failures listed, the rest
complete; the same bits serially, in a process pool and on a Dask cluster."""

from __future__ import annotations

from pathlib import Path

import polars as pl
import pytest

from toolkit.config import load_scenario
from toolkit.fleet import expand, fleet_exit_code, fleet_table, run_fleet
from toolkit.flight import simulate_recording
from toolkit.replay import ReplayOptions


@pytest.fixture(scope="module")
def archive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("archive")
    for seed in (3, 4):
        s = load_scenario("paper", scenario={"duration_s": 600.0, "seed": seed})
        simulate_recording(s, d / f"sc{seed}.mcap")
    # a truncated copy (exit 3) and a file that is no recording at all (exit 2)
    raw = (d / "sc3.mcap").read_bytes()
    (d / "sc5_cut.mcap").write_bytes(raw[: len(raw) // 2])
    (d / "sc6_not.mcap").write_bytes(b"this is not an MCAP file")
    return d


def test_expand_takes_directories_globs_and_files(archive: Path) -> None:
    names = [p.name for p in expand([str(archive)])]
    assert names == ["sc3.mcap", "sc4.mcap", "sc5_cut.mcap", "sc6_not.mcap"]
    assert [p.name for p in expand([str(archive / "sc[34].mcap")])] == ["sc3.mcap", "sc4.mcap"]


def test_fleet_lists_failures_and_completes_the_rest(archive: Path, tmp_path: Path) -> None:
    out = run_fleet(
        expand([str(archive)]), ReplayOptions(keep_arrays=False), rrd_dir=tmp_path, workers=1,
        progress=False,
    )  # fmt: skip
    codes = {Path(o.recording).name: o.exit_code for o in out}
    assert codes == {"sc3.mcap": 0, "sc4.mcap": 0, "sc5_cut.mcap": 3, "sc6_not.mcap": 2}
    bad = {Path(o.recording).name: o.reason for o in out if o.exit_code}
    assert "sc6_not.mcap" in bad["sc6_not.mcap"]
    assert fleet_exit_code(out) == 2
    table = fleet_table(out)
    # a row per recording x filter x axis for every recording that gave a summary
    assert table.height == 3 * 2 * 3
    assert set(table["recording"].map_elements(lambda p: Path(p).name, return_dtype=pl.String)) == {
        "sc3.mcap", "sc4.mcap", "sc5_cut.mcap"
    }  # fmt: skip
    assert sorted(p.name for p in tmp_path.glob("*.rrd")) == ["sc3.rrd", "sc4.rrd", "sc5_cut.rrd"]


@pytest.mark.slow
def test_same_table_serially_in_a_pool_and_on_dask(archive: Path, tmp_path: Path) -> None:
    from distributed import Client, LocalCluster

    paths = expand([str(archive / "sc[345]*.mcap")])
    opts = ReplayOptions(keep_arrays=False)
    serial = fleet_table(run_fleet(paths, opts, write_rrd=False, workers=1, progress=False))
    pool = fleet_table(run_fleet(paths, opts, write_rrd=False, workers=2, progress=False))
    with (
        LocalCluster(n_workers=2, threads_per_worker=1, processes=True) as cluster,
        Client(cluster),
    ):
        dask = fleet_table(
            run_fleet(
                paths, opts, write_rrd=False, scheduler=cluster.scheduler_address, progress=False
            )
        )
    assert serial.equals(pool) and serial.equals(dask)


def test_cli_fleet_writes_one_table(archive: Path, tmp_path: Path, capsys) -> None:
    from toolkit.cli import main

    table = tmp_path / "fleet.parquet"
    rc = main(
        ["replay", str(archive / "sc[34].mcap"), "--no-rrd", "--summary-parquet", str(table),
         "--workers", "1", "-q"]
    )  # fmt: skip
    assert rc == 0
    df = pl.read_parquet(table)
    assert df.height == 12 and {"recording", "filter", "axis", "rms_over_sigma"} <= set(df.columns)
    rc = main(["replay", str(archive), "-o", str(tmp_path / "x.rrd"), "-q"])
    assert rc == 2 and "--out-dir" in capsys.readouterr().err
