"""Command line: parse flags, build configs, call one library function, print its summary.

No logic lives here. Every command is a library call first (see each handler's
import). Exit codes: 0 done, 2 unusable input/flags, 3 damaged input
(partial result written), 1 a bug.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from toolkit import __version__
from toolkit.errors import EXIT_BUG, EXIT_USAGE, ToolkitError


def _scenario(args: argparse.Namespace):
    from toolkit.config import load_scenario

    over: dict = {}
    if getattr(args, "duration", None) is not None:
        over.setdefault("scenario", {})["duration_s"] = float(args.duration)
    if getattr(args, "seed", None) is not None:
        over.setdefault("scenario", {})["seed"] = int(args.seed)
    if getattr(args, "onboard", None) is not None:
        over.setdefault("estimator", {})["onboard"] = args.onboard
    return load_scenario(args.scenario, **over)


def _outputs(*flag_paths: tuple[str, str | None]) -> None:
    """Refuse unusable output paths before any work (the writers check again when writing)."""
    from toolkit.atomic import check_output

    for flag, path in flag_paths:
        if path is not None:
            check_output(path, flag=flag)


def _cmd_simulate(args: argparse.Namespace) -> int:
    from toolkit.flight import print_sim_summary, simulate_recording

    _outputs(("-o", args.output))
    summary = simulate_recording(_scenario(args), Path(args.output), progress=not args.quiet)
    print_sim_summary(summary)
    return 0


def _window(text: str | None) -> tuple[float, float] | None:
    from toolkit.errors import ConfigError

    if text is None:
        return None
    try:
        t0, t1 = (float(x) for x in text.split(":"))
    except ValueError:
        raise ConfigError(f"--window {text}: give T0:T1 in seconds, e.g. 3600:7200") from None
    if not (t1 > t0 >= 0):
        raise ConfigError(f"--window {text}: need 0 <= T0 < T1 (s)")
    return t0, t1


def _cmd_replay(args: argparse.Namespace) -> int:
    from toolkit.errors import ConfigError
    from toolkit.fleet import expand
    from toolkit.replay import ReplayOptions, print_summary, replay_recording

    paths = expand(args.recording)
    single = len(paths) == 1 and len(args.recording) == 1 and not Path(args.recording[0]).is_dir()
    filters = tuple(f.strip() for f in args.filters.split(",") if f.strip())
    opts = ReplayOptions(
        filters=filters,
        t_update_s=args.t_update,
        progress=not args.quiet,
        keep_arrays=False,  # memory bounded whatever the recording's length
        rrd_budget_mb=args.rrd_budget_mb,
        rrd_window_s=_window(args.window),
    )
    if not single:
        from toolkit.fleet import fleet_exit_code, fleet_table, print_fleet, run_fleet

        for flag, v in (
            ("-o", args.output),
            ("--parquet", args.parquet),
            ("--summary-json", args.summary_json),
        ):
            if v:
                raise ConfigError(
                    f"{flag}: one file cannot hold {len(paths)} recordings; use --out-dir for "
                    "the .rrd files and --summary-parquet for the table"
                )
        if args.estimates_mcap:
            raise ConfigError(
                f"--estimates-mcap: one file holds one recording's estimates, not {len(paths)}; "
                "replay each recording on its own with --estimates-mcap"
            )
        if args.summary_parquet:
            from toolkit.atomic import check_output

            check_output(args.summary_parquet, flag="--summary-parquet")
        outcomes = run_fleet(
            paths,
            opts,
            rrd_dir=Path(args.out_dir) if args.out_dir else None,
            write_rrd=not args.no_rrd,
            workers=args.workers,
            scheduler=args.scheduler,
            progress=not args.quiet,
        )
        if args.summary_parquet:
            from toolkit import atomic

            with atomic.atomic_path(Path(args.summary_parquet), flag="--summary-parquet") as tmp:
                fleet_table(outcomes).write_parquet(tmp)
        print_fleet(outcomes)
        return fleet_exit_code(outcomes)
    rec = paths[0]
    opts = ReplayOptions(
        **{
            **{f: getattr(opts, f) for f in opts.__dataclass_fields__},
            "rrd_path": None
            if args.no_rrd
            else Path(args.output)
            if args.output
            else (
                Path(args.out_dir) / rec.with_suffix(".rrd").name
                if args.out_dir
                else rec.with_suffix(".rrd")
            ),
            "parquet_path": Path(args.parquet) if args.parquet else None,
            "summary_json_path": Path(args.summary_json) if args.summary_json else None,
            "estimates_mcap_path": Path(args.estimates_mcap) if args.estimates_mcap else None,
        }
    )
    if args.summary_parquet:
        from toolkit.atomic import check_output

        check_output(args.summary_parquet, flag="--summary-parquet")
    result = replay_recording(rec, opts)
    if args.summary_parquet:
        from toolkit import atomic
        from toolkit.fleet import Outcome, fleet_table, summary_rows

        rows = summary_rows(str(rec), result.summary, result.exit_code)
        with atomic.atomic_path(Path(args.summary_parquet), flag="--summary-parquet") as tmp:
            fleet_table([Outcome(str(rec), result.exit_code, "", rows)]).write_parquet(tmp)
    print_summary(result, stderr=args.summary_json == "-")
    return result.exit_code


def _cmd_demo(args: argparse.Namespace) -> int:
    from toolkit.demo import run_demo

    return run_demo(
        out_dir=Path(args.out_dir),
        duration_s=args.duration,
        seed=args.seed,
        progress=not args.quiet,
    )


def _cmd_view(args: argparse.Namespace) -> int:
    from toolkit.viz.view import view

    return view(
        Path(args.file),
        web=args.web,
        bind=args.bind,
        port=args.port,
        open_browser=not args.no_browser,
    )


def _cmd_info(args: argparse.Namespace) -> int:
    from toolkit.telemetry.info import run_info

    return run_info(Path(args.file), as_json=args.json)


def _cmd_import(args: argparse.Namespace) -> int:
    from toolkit.telemetry.importer import run_import

    _outputs(("-o", args.output))
    return run_import(
        Path(args.input),
        Path(args.output),
        mapping=Path(args.mapping) if args.mapping else None,
        seed=args.seed,
    )


def _cmd_covariance(args: argparse.Namespace) -> int:
    from toolkit.analysis.covariance import run_covariance_study

    _outputs(("--json", args.json), ("--rrd", args.rrd))
    return run_covariance_study(
        _scenario(args),
        t_update_s=args.t_update,
        required_deg=args.required_deg,
        json_path=Path(args.json) if args.json else None,
        rrd_path=Path(args.rrd) if args.rrd else None,
        monte_carlo_runs=args.mc_runs,
    )


def _cmd_montecarlo(args: argparse.Namespace) -> int:
    from toolkit.analysis.montecarlo import run_montecarlo_cli

    _outputs(("-o", args.output), ("--rrd", args.rrd))
    return run_montecarlo_cli(
        _scenario(args),
        runs=args.runs,
        workers=args.workers,
        scheduler=args.scheduler,
        output=Path(args.output),
        rrd_path=Path(args.rrd) if args.rrd else None,
        progress=not args.quiet,
        filters=tuple(f.strip() for f in args.filters.split(",") if f.strip()),
    )


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="toolkit",
        description="Simulate, replay and analyse spacecraft attitude estimation (steady-state KF vs EKF).",
    )
    p.add_argument("--version", action="version", version=f"toolkit {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def scenario_flags(sp: argparse.ArgumentParser) -> None:
        sp.add_argument(
            "--scenario", default="paper", help="scenario name or TOML file (default: paper)"
        )
        sp.add_argument("--duration", type=float, default=None, help="override duration (s)")
        sp.add_argument("--seed", type=int, default=None, help="override the random seed")

    sp = sub.add_parser("simulate", help="simulate a scenario and write an MCAP recording")
    scenario_flags(sp)
    sp.add_argument(
        "--onboard", choices=("ideal", "sskf"), default=None, help="estimator closing the loop"
    )
    sp.add_argument("-o", "--output", required=True, help="output .mcap")
    sp.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    sp.set_defaults(func=_cmd_simulate)

    sp = sub.add_parser(
        "replay", help="replay recordings through the SSKF, the EKF (and ekf-cal) into Rerun"
    )
    sp.add_argument(
        "recording",
        nargs="+",
        help="input .mcap, or many: files, directories (their *.mcap) and glob patterns",
    )
    sp.add_argument("-o", "--output", default=None, help="output .rrd (default: beside the input)")
    sp.add_argument("--out-dir", default=None, help="where the .rrd files go (many recordings)")
    sp.add_argument("--no-rrd", action="store_true", help="write no .rrd")
    sp.add_argument(
        "--summary-parquet",
        default=None,
        help="one table, a row per recording x filter x axis (Parquet)",
    )
    sp.add_argument(
        "--rrd-budget-mb",
        type=float,
        default=None,
        help="size budget of each .rrd (MB; default 150): the time buckets are chosen to meet it",
    )
    sp.add_argument(
        "--window",
        default=None,
        help="T0:T1 (s): a full-resolution .rrd of that interval only, to drill down",
    )
    sp.add_argument(
        "--workers", type=int, default=None, help="local worker processes (default: cores)"
    )
    sp.add_argument("--scheduler", default=None, help="Dask scheduler address (tcp://host:port)")
    sp.add_argument(
        "--filters",
        default="sskf,ekf",
        help="comma-separated: sskf, ekf, ekf-cal (the calibrating EKF); default sskf,ekf",
    )
    sp.add_argument("--t-update", type=float, default=None, help="correction interval T_up (s)")
    sp.add_argument("--parquet", default=None, help="write the per-filter table (Parquet)")
    sp.add_argument("--summary-json", default=None, help="write the summary (JSON)")
    sp.add_argument(
        "--estimates-mcap",
        default=None,
        help="write each filter's estimated attitude as foxglove.FrameTransform "
        "/estimate/<filter>/frame, with the truth's /truth/frame, to this MCAP "
        "(Foxglove's 3D panel, rerun mcap convert; one recording only)",
    )
    sp.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    sp.set_defaults(func=_cmd_replay)

    sp = sub.add_parser(
        "demo", help="simulate the paper's scenario, replay it, write recordings/demo.rrd"
    )
    sp.add_argument("--out-dir", default="recordings", help="where demo.mcap and demo.rrd go")
    sp.add_argument(
        "--duration", type=float, default=None, help="duration (s; default three orbits)"
    )
    sp.add_argument("--seed", type=int, default=None, help="random seed")
    sp.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    sp.set_defaults(func=_cmd_demo)

    sp = sub.add_parser(
        "view", help="open a .rrd or .mcap in the Rerun viewer (web viewer when headless)"
    )
    sp.add_argument("file")
    sp.add_argument(
        "--web", action="store_true", help="serve the web viewer instead of the native one"
    )
    sp.add_argument("--bind", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    sp.add_argument("--port", type=int, default=9090, help="web viewer port (default 9090)")
    sp.add_argument("--no-browser", action="store_true", help="do not try to open a browser")
    sp.set_defaults(func=_cmd_view)

    sp = sub.add_parser("info", help="channels, rates, time span, gaps and damage of a recording")
    sp.add_argument("file")
    sp.add_argument("--json", action="store_true", help="machine-readable output")
    sp.set_defaults(func=_cmd_info)

    sp = sub.add_parser(
        "import", help="convert foreign telemetry (CSV/Parquet table, ROS 2 MCAP) to a recording"
    )
    sp.add_argument("input")
    sp.add_argument("-o", "--output", required=True, help="output .mcap")
    sp.add_argument("--mapping", default=None, help="mapping TOML (required for tables)")
    sp.add_argument(
        "--seed", type=int, default=0, help="seed for synthesized attitude-sensor noise"
    )
    sp.set_defaults(func=_cmd_import)

    sp = sub.add_parser(
        "covariance", help="steady-state covariance against the update interval (Figs. 1-2)"
    )
    scenario_flags(sp)
    sp.add_argument(
        "--t-update", default="1:60:60", help="T_up values: start:stop:count or a,b,c (s)"
    )
    sp.add_argument(
        "--required-deg", type=float, default=0.01, help="required 1-sigma accuracy (deg)"
    )
    sp.add_argument("--json", default=None, help="write one record per T_up and axis")
    sp.add_argument("--rrd", default=None, help="write the curves to a .rrd")
    sp.add_argument(
        "--mc-runs", type=int, default=0, help="Monte Carlo points on top (runs per T_up)"
    )
    sp.set_defaults(func=_cmd_covariance)

    sp = sub.add_parser("montecarlo", help="seeded Monte Carlo campaign (process pool or Dask)")
    scenario_flags(sp)
    sp.add_argument("--runs", type=int, required=True)
    sp.add_argument(
        "--workers", type=int, default=None, help="local worker processes (default: cores)"
    )
    sp.add_argument("--scheduler", default=None, help="Dask scheduler address (tcp://host:port)")
    sp.add_argument(
        "--filters",
        default="sskf,ekf",
        help="comma-separated: sskf, ekf, ekf-cal (default sskf,ekf)",
    )
    sp.add_argument("-o", "--output", required=True, help="per-run metrics (Parquet)")
    sp.add_argument("--rrd", default=None, help="ensemble RMS vs mean sigma to a .rrd")
    sp.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    sp.set_defaults(func=_cmd_montecarlo)
    return p


def _interrupted() -> str:
    """What an interrupt left behind: the output set is renamed at the very end, or never."""
    from toolkit import atomic

    s = atomic.last_set()
    if s is not None and s.renamed:
        done = ", ".join(str(p) for p in s.renamed)
        return (
            f"toolkit: interrupted while putting the outputs in place; complete: {done}; "
            "the others were not written (no file is ever half-written under its name)"
        )
    return (
        "toolkit: interrupted; none of this command's outputs was written (temporary files removed)"
    )


def _sigterm(signum: int, frame: object) -> None:
    raise KeyboardInterrupt  # the same clean-up as Ctrl-C (temporary files removed)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``toolkit`` console script.

    Every output of one command belongs to one set (``toolkit.atomic.output_set``):
    they appear together when the command returns, or none does when it fails.
    """
    import signal

    from toolkit import atomic

    args = build_parser().parse_args(argv)
    old = signal.getsignal(signal.SIGTERM)
    try:
        signal.signal(signal.SIGTERM, _sigterm)
    except ValueError:  # not the main thread (tests): keep the default
        old = None
    try:
        with atomic.output_set():
            return int(args.func(args))
    except ToolkitError as err:
        print(f"toolkit: error: {err}", file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:
        print(_interrupted(), file=sys.stderr)
        return 130
    except MemoryError as err:  # the input asked for more than the machine has
        print(
            f"toolkit: error: not enough memory for this command ({err or 'MemoryError'}); "
            "ask for less (a shorter --duration, a smaller input)",
            file=sys.stderr,
        )
        return EXIT_USAGE
    except BrokenPipeError:
        return 0
    except Exception as err:  # a bug: one line plus where to report, traceback only on request
        import os
        import traceback

        if os.environ.get("TOOLKIT_DEBUG"):
            traceback.print_exc()
        print(
            f"toolkit: internal error ({type(err).__name__}: {err}); rerun with TOOLKIT_DEBUG=1 "
            "for the traceback and report it",
            file=sys.stderr,
        )
        return EXIT_BUG
    finally:
        if old is not None:
            signal.signal(signal.SIGTERM, old)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
