"""``concic sensitivity``: which vehicle parameters the motion is sensitive to (thesis ch. 6).

Two modes. ``--vehicle``: trajectory sensitivities of the sixth-order model to a steering
step (6.9)-(6.16), as in the thesis. ``--scenario``: beyond the thesis, the change of a
closed-loop run's tracking metrics when the plant's parameters are perturbed under the
scenario's unchanged controller.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from concic.cli.commands.common import (
    add_json_option,
    add_out_option,
    add_overrides_option,
    add_speed_option,
    add_vehicle_option,
    parse_float,
    parse_speed,
    print_json,
)
from concic.core.errors import InputError

_OPEN_LOOP_ONLY = ("speed", "horizon", "step_deg", "steer_mode")


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "sensitivity",
        help="rank vehicle parameters by their effect on the motion (chapter 6) or on tracking",
        description="Trajectory sensitivity of the sixth-order model to each vehicle parameter "
        "(--vehicle), or the change of a scenario's tracking metrics when each plant parameter "
        "is perturbed under the same controller (--scenario).",
    )
    src = p.add_mutually_exclusive_group(required=True)
    add_vehicle_option(src, required=False)
    src.add_argument("--scenario", metavar="SCENARIO", help="scenario TOML file (closed loop)")
    add_speed_option(p)
    p.add_argument(
        "--perturb",
        metavar="FRACTION",
        default="0.2",
        help="relative parameter change, > 0 and <= 1 (default 0.2, the thesis's +20 %%)",
    )
    p.add_argument("--horizon", metavar="S", help="simulated time in s (default 2)")
    p.add_argument("--step-deg", metavar="DEG", help="steering step in degrees (default 10)")
    p.add_argument(
        "--steer-mode",
        metavar="MODE",
        help="front | rear | both | counter (default: counter on double-steer vehicles, "
        "else front)",
    )
    add_overrides_option(p, "scenario override, as for concic run (with --scenario; repeatable)")
    p.add_argument(
        "--parameters",
        metavar="P1,P2,...",
        help="with --scenario: only these plant parameters (default all: M, M_s, I_x, I_z, "
        "C_f, C_r, K_phi, D_phi, a, b, h, tau), e.g. a,b,tau for a slow MuJoCo scenario",
    )
    add_out_option(p, "write CSV tables and PNG figures to DIR")
    add_json_option(p, "print the full result as JSON")
    p.set_defaults(handler=_run)


def _run(args: argparse.Namespace) -> int:
    if args.scenario is not None:
        return _run_scenario(args)
    if args.overrides:
        raise InputError("--set", "set", "only applies with --scenario")
    if args.parameters is not None:
        raise InputError("--parameters", "parameters", "only applies with --scenario")
    from concic.analysis import sensitivity
    from concic.vehicles import resolve_vehicle

    vehicle = resolve_vehicle(args.vehicle)
    study = sensitivity.run_study(
        vehicle,
        speed_mps=parse_speed(args.speed),
        perturb=parse_float(args.perturb, "--perturb", "perturb", "(a fraction)", low=0.0),
        horizon_s=parse_float(
            "2" if args.horizon is None else args.horizon, "--horizon", "horizon", "s", low=0.0
        ),
        step_deg=parse_float(
            "10" if args.step_deg is None else args.step_deg,
            "--step-deg",
            "step_deg",
            "deg",
            low=0.0,
        ),
        steer_mode=args.steer_mode,
    )
    written = _write(study, args.out, (sensitivity.write_csv, sensitivity.write_figures))
    _print(args, study, written, sensitivity.format_report)
    return 0


def _run_scenario(args: argparse.Namespace) -> int:
    from concic.analysis import sensitivity

    for name in _OPEN_LOOP_ONLY:
        if getattr(args, name) is not None:
            flag = "--" + name.replace("_", "-")
            raise InputError(flag, name, "only applies with --vehicle (the scenario sets it)")
    study = sensitivity.run_closed_loop_study(
        args.scenario,
        perturb=parse_float(args.perturb, "--perturb", "perturb", "(a fraction)", low=0.0),
        overrides=tuple(args.overrides),
        parameters=None if args.parameters is None else _parameter_list(args.parameters),
    )
    written = _write(
        study, args.out, (sensitivity.write_closed_loop_csv, sensitivity.write_closed_loop_figure)
    )
    _print(args, study, written, sensitivity.format_closed_loop_report)
    return 0


def _write(study: Any, out: str | None, writers: Sequence[Callable[..., list[Path]]]) -> list[Path]:
    """The files each writer makes of ``study`` in ``out``; none without ``--out``."""
    if not out:
        return []
    return [path for write in writers for path in write(study, Path(out))]


def _print(args: argparse.Namespace, study: Any, written: list[Path], report: Callable) -> None:
    """Either study mode's result: JSON with the files written, or the report and a count."""
    if args.json:
        data = study.to_dict()
        data["written"] = [str(p) for p in written]
        print_json(data)
    else:
        print(report(study))
        if written:
            print(f"\nwrote {len(written)} files to {args.out}/")


def _parameter_list(text: str) -> tuple[str, ...]:
    from concic.analysis.sensitivity import CLOSED_LOOP_PARAMETERS

    names = tuple(n.strip() for n in text.split(","))
    allowed = ", ".join(CLOSED_LOOP_PARAMETERS)
    for name in names:
        if name not in CLOSED_LOOP_PARAMETERS:
            raise InputError(
                "--parameters", "parameters", f"unknown parameter {name!r}; allowed: {allowed}"
            )
    if len(set(names)) != len(names):
        raise InputError("--parameters", "parameters", f"lists a parameter twice: {text!r}")
    return names
