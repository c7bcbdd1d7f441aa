"""``concic sweep SWEEP.toml``: many runs of one scenario on Dask, one Parquet table.

Every generated scenario is validated before anything runs (a bad sweep file is
refused in one line, exit 2, nothing written). Rows are appended to
``DIR/results.parquet`` as runs finish; rerunning the same command skips the
runs already in the table. Exit status 0 when every run has a row (failed runs
are rows too), 130 when interrupted (the finished rows are kept: rerun to resume).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from concic.cli.commands.common import (
    add_executor_options,
    add_json_option,
    add_out_option,
    add_overrides_option,
    executor_settings,
    print_json,
)


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "sweep",
        help="run a sweep or Monte Carlo study of a scenario on Dask (Parquet results)",
        description="Run every scenario a sweep file generates on a local Dask cluster (or "
        "--scheduler); one row per run in DIR/results.parquet, resumable.",
    )
    p.add_argument("sweep", metavar="SWEEP", help="sweep file (scenarios/sweeps/*.toml)")
    add_out_option(p, "results folder (default: runs/sweeps/<sweep name>)")
    add_executor_options(p)
    add_overrides_option(p, "override a field of the base scenario (repeatable)")
    p.add_argument("--record", action="store_true", help="write a .rrd recording per run")
    add_json_option(p, "print runs_total, runs_done, runs_skipped, runs_failed, results")
    p.set_defaults(handler=_run)


def _run(args: argparse.Namespace) -> int:
    from concic.run.sweep import load_sweep
    from concic.run.sweep_run import run_sweep

    settings = executor_settings(args)
    sweep = load_sweep(args.sweep, args.overrides)
    out = Path(args.out) if args.out else Path("runs") / "sweeps" / sweep.name

    def started(executor) -> None:
        link = executor.dashboard_link
        where = args.scheduler or f"{executor.workers} local workers"
        print(f"concic sweep: {sweep.name} on {where}; dashboard {link}", file=sys.stderr)

    try:
        report = run_sweep(
            sweep, out, record=args.record, progress=True, on_start=started, **settings
        )
    except KeyboardInterrupt:
        print(f"concic: interrupted; the finished runs are in {out}/", file=sys.stderr)
        return 130
    if args.json:
        print_json(report)
    else:
        print(
            f"{report['runs_total']} runs: {report['runs_done']} run now "
            f"({report['runs_failed']} failed), {report['runs_skipped']} already in the table"
        )
        print(f"  results: {report['results']}")
        print(f"  report:  concic sweep-report {out}")
    return 0
