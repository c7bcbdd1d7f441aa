"""``concic loci``: pole-zero and eigenvalue loci against speed (thesis figs 5.1-5.17)."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from concic.cli.commands.common import add_out_option, add_vehicle_option, output_dir


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "loci",
        help="pole-zero and eigenvalue loci of the 2-DOF and 3-DOF models against speed",
        description="Pole-zero loci per steer input -> output pair and eigenvalue loci with "
        "the velocity constant and yaw eigenvalue, as PNG figures and CSV.",
    )
    add_vehicle_option(p)
    p.add_argument(
        "--speeds",
        metavar="START:STOP:N",
        help="speed grid in m/s (default: 0.1 x nominal to max, or past the critical speed)",
    )
    add_out_option(p, "output directory (default runs/loci/<vehicle>)")
    # argparse takes "-1:40:20" for an option (it only lets plain negative numbers through
    # as values) and stops with its own usage error; this parser has no option spelt like a
    # number, so any "-<digit>..." is a value and reaches the concic refusal below
    if hasattr(p, "_negative_number_matcher"):
        p._negative_number_matcher = re.compile(r"^-\.?\d")
    p.set_defaults(handler=_run)


def parse_speeds(text: str):
    """``--speeds START:STOP:N``; a speed <= 0 is refused as such before the grid's rules."""
    from concic.analysis import loci
    from concic.core.errors import InputError

    head = text.split(":", 1)[0].strip()
    try:
        start = float(head)
    except ValueError:
        start = None
    if start is not None and not start > 0.0:
        raise InputError(
            "--speeds", "START", f"speeds must be > 0 m/s, got START = {head} (START:STOP:N)"
        )
    return loci.parse_speeds(text)


def _run(args: argparse.Namespace) -> int:
    from concic.analysis import loci
    from concic.vehicles import resolve_vehicle

    vehicle = resolve_vehicle(args.vehicle)
    loci.check_layout(vehicle)
    speeds = loci.default_speeds(vehicle) if args.speeds is None else parse_speeds(args.speeds)
    out_dir = output_dir(args.out, Path("runs") / "loci" / vehicle.name)
    pz = loci.pole_zero_loci(vehicle, speeds)
    eig = loci.eigen_loci(vehicle, speeds)
    written = loci.write_csv(out_dir, pz, eig) + loci.write_figures(out_dir, vehicle, pz, eig)

    print(f"{vehicle.name}: loci over {speeds[0]:g}..{speeds[-1]:g} m/s ({len(speeds)} speeds)")
    split = loci.split_speed_mps(vehicle)
    seen = loci.first_complex_speed(speeds, eig.eig_2dof)
    print(
        "  2-DOF real poles split into a complex pair at "
        + (f"{split:.3g} m/s (closed form)" if split else "no speed (closed form)")
        + (f"; first complex on the grid at {seen:.3g} m/s" if seen else "; none on the grid")
    )
    if vehicle.critical_speed_mps is not None:
        cross2 = loci.rhp_crossing_speed(speeds, eig.eig_2dof)
        cross3 = loci.rhp_crossing_speed(speeds, eig.eig_3dof)
        fmt = lambda s: f"{s:.4g} m/s" if s is not None else "not on the grid"  # noqa: E731
        print(
            f"  critical speed sqrt(-1/A_s) = {vehicle.critical_speed_mps:.4g} m/s; RHP crossing "
            f"on the grid: 2-DOF {fmt(cross2)}, 3-DOF {fmt(cross3)}"
        )
    for s in (speeds[0], speeds[-1]):
        canc = loci.roll_cancellation(vehicle, float(s))
        worst = max(d for per in canc.values() for d in per.values())
        print(
            f"  at {s:g} m/s the roll pole pair is {100 * worst:.2g} % (of its magnitude) from the "
            f"nearest zero (roll number {vehicle.roll_number:.3f})"
        )
    print(f"  wrote {len(written)} files to {out_dir}/")
    return 0
