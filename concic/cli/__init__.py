"""The ``concic`` command: one subcommand module per job under ``concic.cli.commands``.

Each command module exposes ``register(subparsers)``, which adds its parser and
sets ``handler``; heavy imports (MuJoCo, rerun) happen inside handlers so that
``concic --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import threading

import concic
from concic.core.errors import InputError, ParameterError, SimulationError, Terminated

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
    "concic.cli.commands.view",
    "concic.cli.commands.compare",
    "concic.cli.commands.excite",
    "concic.cli.commands.identify",
    "concic.cli.commands.validate",
    "concic.cli.commands.schema",
    "concic.cli.commands.controllers",
    "concic.cli.commands.sweep",
    "concic.cli.commands.sweep_report",
)


class _VersionAction(argparse.Action):
    """``--version``, looked up only when asked for (importlib.metadata costs ~30 ms)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, **kwargs) -> None:
        super().__init__(
            option_strings, dest, default=argparse.SUPPRESS, nargs=0, help="show the version"
        )

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        print(f"concic {concic.__version__}")
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="concic",
        description="Path-tracking testbed for automated vehicles (MuJoCo + analytical models).",
    )
    parser.add_argument("--version", action=_VersionAction)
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
        flag = FLAG_ALIASES.get(err.parameter, "--" + err.parameter.replace("_", "-"))
        return InputError(flag, err.field, err.message)
    return err


FLAG_ALIASES = {"out_dir": "--out"}
"""Parameters whose flag is not their spelling."""


def main(argv: list[str] | None = None) -> int:
    # concic's matrices are at most a few dozen wide: OpenBLAS worker threads only burn CPU
    # (about 0.13 s a run) and compete with rerun's writer for the second core. Set before
    # numpy loads (no command imports it at parser time); a user's own setting wins.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    parser = build_parser()
    args = parser.parse_args(argv)
    previous = _terminate_like_ctrl_c()
    try:
        return int(args.handler(args) or 0)
    except InputError as err:
        print(f"concic: error: {as_flag_error(err)}", file=sys.stderr)
        return 2
    except SimulationError as err:
        print(f"concic: {err}", file=sys.stderr)
        return 3
    except Terminated as err:
        print(f"concic: terminated by {err.by}", file=sys.stderr)
        return 128 + getattr(signal, err.by).value
    except KeyboardInterrupt:
        print("concic: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # `concic vehicles --json | head`: the reader left; say nothing more to it
        _silence_stdout()
        return 141
    except RuntimeError as err:
        # mujoco refuses a MUJOCO_GL it does not know when it is first imported, deep in
        # whatever module needs it: an input like any other, so one line and exit 2
        if "MUJOCO_GL" not in str(err):
            raise
        value = os.environ.get("MUJOCO_GL", "")
        print(
            f"concic: error: environment: MUJOCO_GL: mujoco refuses {value!r} "
            "(use egl or osmesa headless, glfw with a display, or leave it unset)",
            file=sys.stderr,
        )
        return 2
    finally:
        _restore(previous)


def _raise_terminated(signum: int, _frame: object) -> None:
    raise Terminated(signal.Signals(signum).name)


def _terminate_like_ctrl_c() -> dict[int, object]:
    """SIGTERM and SIGHUP end a command as Ctrl-C does (summary, readable recording), in the
    main thread only (a worker process or thread keeps what it was given)."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    previous = {}
    for sig in (signal.SIGTERM, signal.SIGHUP):
        previous[sig] = signal.signal(sig, _raise_terminated)
    return previous


def _restore(previous: dict[int, object]) -> None:
    for sig, handler in previous.items():
        signal.signal(sig, handler)


def _silence_stdout() -> None:
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass
