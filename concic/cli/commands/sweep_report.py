"""``concic sweep-report DIR``: figures and global sensitivity indices of a sweep's table."""

from __future__ import annotations

import argparse

from concic.cli.commands.common import add_json_option, print_json


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "sweep-report",
        help="figures and SALib sensitivity indices of a sweep's results",
        description="Read DIR/results.parquet (finished or partial) and write DIR/report/: "
        "each metric against each swept parameter, histograms, a map of failed runs and, "
        "for random / Latin hypercube / Sobol sampling, global sensitivity indices.",
    )
    p.add_argument("dir", metavar="DIR", help="the sweep's results folder (concic sweep --out)")
    add_json_option(p, "print the report as JSON")
    p.set_defaults(handler=_run)


def _run(args: argparse.Namespace) -> int:
    from concic.analysis.sweep_report import format_report, write_report
    from concic.core.errors import InputError, ParameterError

    try:
        report = write_report(args.dir)
    except ParameterError as err:
        raise InputError(args.dir, "DIR", err.message) from None
    if args.json:
        print_json(report.to_dict())
    else:
        print(format_report(report))
        print(f"  wrote {len(report.written)} files to {args.dir}/report/")
    return 0
