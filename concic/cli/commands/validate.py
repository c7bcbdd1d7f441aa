"""``concic validate DATA``: every analytical model against a measured log."""

from __future__ import annotations

import argparse
from pathlib import Path

from concic.cli.commands.common import (
    add_json_option,
    add_out_option,
    add_vehicle_option,
    optional_float,
    output_dir,
    print_json,
)
from concic.cli.commands.identify import add_log_options, load_log_from_args


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "validate",
        help="compare every analytical model against a log (compare's errors and verdict)",
        description="Replay the log's steering and speed through nonlinear4w, nonlinear3, "
        "nonlinear2, linear3 and linear2 and judge each against the log with the error "
        "measures and bounds of concic compare; figures of log vs models.",
    )
    add_log_options(p)
    add_vehicle_option(p)
    p.add_argument("--models", metavar="A,B,..", help="models to validate (default: all)")
    p.add_argument(
        "--tolerance", metavar="FRACTION", help="RMS error over the logged peak (default 0.10)"
    )
    add_out_option(p, "output folder for the figures (default runs/validate/<vehicle>)")
    add_json_option(p, "print the result as JSON")
    p.set_defaults(handler=_run)


def _run(args: argparse.Namespace) -> int:
    from concic.analysis import compare as cmp
    from concic.analysis import validate as val
    from concic.core.errors import InputError
    from concic.vehicles import resolve_vehicle

    vehicle = resolve_vehicle(args.vehicle)
    models = None
    if args.models is not None:
        models = tuple(s.strip() for s in args.models.split(",") if s.strip())
        bad = [m for m in models if m not in val.MODELS] or ([] if models else [args.models])
        if bad:
            raise InputError(
                "--models", "models", f"must be among {', '.join(val.MODELS)}, got {bad[0]!r}"
            )
    bound = optional_float(args.tolerance, "--tolerance", "tolerance", "(fraction)", 0.0)
    tolerance = cmp.Tolerance() if bound is None else cmp.Tolerance(rms_over_peak=bound)
    log = load_log_from_args(args)
    result = val.validate(vehicle, log, models, tolerance)
    out_dir = output_dir(args.out, Path("runs") / "validate" / vehicle.name)
    figures = val.write_figures(result, out_dir)
    if args.json:
        print_json({**result.to_dict(), "figures": [str(p) for p in figures]})
    else:
        print(val.format_report(result))
        print(f"  wrote {len(figures)} figures to {out_dir}/")
    return 0
