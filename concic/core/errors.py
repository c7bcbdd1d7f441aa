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
