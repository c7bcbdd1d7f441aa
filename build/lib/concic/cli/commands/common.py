"""Pieces the ``concic`` subcommands share: flags spelled once, values parsed once.

Each helper does one job. The ``add_*`` helpers keep a flag's name, metavar and
action the same in every command that takes it (the help text stays the
command's own where it says something command-specific). The parsers turn a bad
value into a one-line ``InputError`` instead of argparse's usage dump.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from concic.core.errors import InputError

# argparse.ArgumentParser or an argument group of one: both have add_argument
Options = argparse.ArgumentParser | argparse._ArgumentGroup

SPEED_HELP = "forward speed in m/s, > 0 (default: the vehicle's nominal)"


def add_vehicle_option(p: Options, *, required: bool = True) -> None:
    """``--vehicle NAME|FILE``: a preset name or a vehicle TOML file."""
    p.add_argument("--vehicle", required=required, metavar="NAME|FILE", help="preset or TOML file")


def add_speed_option(p: Options, help: str = SPEED_HELP) -> None:
    """``--speed V`` in m/s, kept as text for ``parse_float`` to refuse in one line."""
    p.add_argument("--speed", metavar="V", help=help)


def add_overrides_option(p: Options, help: str) -> None:
    """``--set KEY=VALUE`` (repeatable) into ``args.overrides``, a list of scenario overrides."""
    p.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help=help
    )


def add_out_option(p: Options, help: str, default: str | None = None) -> None:
    """``--out DIR``: where a command writes its files."""
    p.add_argument("--out", metavar="DIR", default=default, help=help)


def add_json_option(p: Options, help: str | None = None) -> None:
    """``--json``: print the result as JSON on stdout instead of text."""
    p.add_argument("--json", action="store_true", help=help)


def parse_float(text: str, flag: str, field: str, unit: str, low: float | None = None) -> float:
    """A finite float from a flag value, > low if given."""
    try:
        value = float(text)
    except (TypeError, ValueError):
        value = math.nan
    bound = f" > {low:g}" if low is not None else ""
    if not math.isfinite(value) or (low is not None and value <= low):
        raise InputError(flag, field, f"must be a finite number{bound} {unit}, got {text!r}")
    return value


def optional_float(
    text: str | None, flag: str, field: str, unit: str, low: float | None = None
) -> float | None:
    """``parse_float`` for a flag that may be absent: None when it was not given."""
    return None if text is None else parse_float(text, flag, field, unit, low)


def parse_speed(text: str | None) -> float | None:
    """The ``--speed`` value in m/s (> 0), None when it was not given."""
    return optional_float(text, "--speed", "speed", "m/s", low=0.0)


def output_dir(out: str | None, default: Path) -> Path:
    """The ``--out`` folder if given, else the command's default (the writers create it)."""
    return Path(out) if out else default


def print_json(data: Any) -> None:
    """The result as indented JSON on stdout; what JSON cannot hold (paths, ...) as text."""
    print(json.dumps(data, indent=2, default=str))
