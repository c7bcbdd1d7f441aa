"""The ``concic`` command: one subcommand module per job under ``concic.cli.commands``.

Each command module exposes ``register(subparsers)``, which adds its parser and
sets ``handler``; heavy imports (MuJoCo, rerun) happen inside handlers so that
``concic --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from concic import __version__
from concic.core.errors import InputError, ParameterError, SimulationError

COMMAND_MODULES = (
    "concic.cli.commands.vehicles",
    "concic.cli.commands.characterize",
    "concic.cli.commands.loci",
    "concic.cli.commands.sensitivity",
    "concic.cli.commands.scenarios",
    "concic.cli.commands.run",
    "concic.cli.commands.demo",
    "concic.cli.commands.batch",
    "concic.cli.commands.replay",
    "concic.cli.commands.compare",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="concic",
        description="Path-tracking testbed for automated vehicles (MuJoCo + analytical models).",
    )
    parser.add_argument("--version", action="version", version=f"concic {__version__}")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module_name in COMMAND_MODULES:
        importlib.import_module(module_name).register(subparsers)
    return parser


def as_flag_error(err: InputError) -> InputError:
    """A library's ParameterError shown under the flag that fed the parameter.

    Every command names its flags after the library parameter they fill (``--step-deg`` fills
    ``step_deg``), so the mapping is the spelling.
    """
    if isinstance(err, ParameterError):
        return InputError("--" + err.parameter.replace("_", "-"), err.field, err.message)
    return err


def main(argv: list[str] | None = None) -> int:
    # concic's matrices are at most a few dozen wide: OpenBLAS worker threads only burn CPU
    # (about 0.13 s a run) and compete with rerun's writer for the second core. Set before
    # numpy loads (no command imports it at parser time); a user's own setting wins.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.handler(args) or 0)
    except InputError as err:
        print(f"concic: error: {as_flag_error(err)}", file=sys.stderr)
        return 2
    except SimulationError as err:
        print(f"concic: {err}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print("concic: interrupted", file=sys.stderr)
        return 130
