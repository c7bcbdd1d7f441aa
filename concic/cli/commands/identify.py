"""``concic identify DATA``: fit vehicle fields to a measured log; a fitted vehicle file."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from concic.cli.commands.common import (
    add_json_option,
    add_out_option,
    add_vehicle_option,
    optional_float,
    output_dir,
    print_json,
)


def add_log_options(p: argparse.ArgumentParser) -> None:
    """The log options ``identify`` and ``validate`` share."""
    p.add_argument("data", metavar="DATA", help="log: .csv, .rrd, .mcap or a concic run folder")
    p.add_argument("--topic-map", metavar="TOML", help="topics and fields of an MCAP log")
    p.add_argument(
        "--resample-hz", metavar="HZ", help="resample onto a uniform grid (explicit; off)"
    )
    p.add_argument(
        "--max-gap", metavar="S", help="longest gap resampling may bridge in s (default 0.1)"
    )


def load_log_from_args(args: argparse.Namespace):
    from concic.io.logs import DEFAULT_MAX_GAP_S, load_log

    rate = optional_float(args.resample_hz, "--resample-hz", "resample_hz", "Hz", 0.0)
    gap = optional_float(args.max_gap, "--max-gap", "max_gap", "s", 0.0)
    return load_log(
        args.data,
        topic_map=args.topic_map,
        resample_hz=rate,
        max_gap_s=DEFAULT_MAX_GAP_S if gap is None else gap,
    )


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "identify",
        help="fit vehicle parameters (cornering stiffness, yaw inertia, ...) to a log",
        description="Replay the log's steering and speed through a linear model and fit the "
        "named vehicle fields by least squares (Jacobian from the forward sensitivity "
        "equations). Reports estimates with standard errors, correlations, identifiability "
        "warnings and fit %, writes figures and the fitted vehicle as a TOML vehicle file.",
    )
    add_log_options(p)
    add_vehicle_option(p)
    p.add_argument("--fit", required=True, metavar="NAME,NAME,..", help="vehicle fields to fit")
    p.add_argument("--model", default="linear3", metavar="linear3|linear2|nonlinear3", help="model")
    add_out_option(p, "output folder (default runs/identify/<vehicle>)")
    add_json_option(p, "print the result as JSON")
    p.set_defaults(handler=_run)


def _run(args: argparse.Namespace) -> int:
    from concic.analysis import identify as ident
    from concic.vehicles import PRESETS, resolve_vehicle

    vehicle = resolve_vehicle(args.vehicle)
    fit = tuple(s.strip() for s in args.fit.split(",") if s.strip())
    log = load_log_from_args(args)
    result = ident.identify(vehicle, log, fit, args.model)
    out_dir = output_dir(args.out, Path("runs") / "identify" / vehicle.name)
    figures = ident.write_figures(result, out_dir)
    base = args.vehicle if args.vehicle in PRESETS else Path(args.vehicle)
    vehicle_file = ident.write_vehicle_file(result, out_dir / f"{vehicle.name}_fitted.toml", base)
    data = {**result.to_dict(), "vehicle_file": str(vehicle_file)}
    data["figures"] = [str(p) for p in figures]
    (out_dir / "identify.json").write_text(__import__("json").dumps(data, indent=2) + "\n")
    if args.json:
        print_json(data)
    else:
        print(ident.format_report(result))
        print(f"  fitted vehicle: {vehicle_file}")
        print(f"  wrote {len(figures) + 2} files to {out_dir}/", file=sys.stdout)
    return 0
