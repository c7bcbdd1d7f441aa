"""Errors the user is meant to read: one line each, no traceback."""

from __future__ import annotations


class InputError(Exception):
    """Bad user input: names the source (file or flag), the field and what is allowed.

    The CLI prints ``str(error)`` on one line and exits with status 2.
    """

    def __init__(self, source: str, field: str, message: str) -> None:
        self.source = source
        self.field = field
        self.message = message
        super().__init__(f"{source}: {field}: {message}")


class SimulationError(RuntimeError):
    """A simulation that diverged or became unstable, with the time and the reason."""

    def __init__(self, time_s: float, reason: str) -> None:
        self.time_s = time_s
        self.reason = reason
        super().__init__(f"simulation diverged at t = {time_s:.4f} s: {reason}")


class ParameterError(InputError):
    """A bad argument to a library function, named by the parameter that carried it.

    Library code knows its parameters, not the command line: the CLI shows the error under
    the flag that fed the parameter (``--step-deg`` for ``step_deg``), with the same field and
    message, so a notebook user and a shell user each read the name they typed.
    """

    def __init__(self, parameter: str, message: str, field: str | None = None) -> None:
        self.parameter = parameter
        super().__init__(parameter, field or parameter, message)
