"""What every plant reads from a command in the same way."""

from __future__ import annotations

from collections.abc import Sequence

from concic.core.errors import InputError


def drive_torques(torques: Sequence[float], driven_names: tuple[str, ...]) -> tuple[float, ...]:
    """A command's ``drive_torque_nm`` as a tuple, one torque per driven wheel (in
    ``Vehicle.wheels()`` order); refused, naming the wheels, when the count differs."""
    values = torques if type(torques) is tuple else tuple(torques)
    if len(values) != len(driven_names):
        raise InputError(
            "command",
            "drive_torque_nm",
            f"needs {len(driven_names)} torques (driven wheels {', '.join(driven_names)}), "
            f"got {len(values)}",
        )
    return values
