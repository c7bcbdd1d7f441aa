"""Open-loop replay of a steering signal file: no feedback, for identification runs.

The file is what ``concic excite --write-signal`` writes (and what a real vehicle's
test drive plays): a CSV with columns ``time_s``, ``steer_front_cmd_rad``,
``steer_rear_cmd_rad`` (optional, 0 when absent) and ``speed_mps`` (optional, the
scenario's speed reference when absent). A log in ``concic.io.logs``' CSV layout works
too: without ``*_cmd_rad`` columns its measured ``steer_front_rad``/``steer_rear_rad``
are played (with the plant's steering lag off, ``plant_options.steer_lag = false``, the
plant's wheels then follow the logged angles). The command at time t is the row with
the latest ``time_s <= t`` (held, as the excitation run holds it), or with
``interpolate = true`` the straight line between the rows, taken at the middle of the
control interval the command will be held for (the interval between the last two
calls), so a held command has the signal's mean over its interval and lags it by
nothing; after the last row the last one holds. Running it through ``concic run``
drives any plant, with any vehicle file (a fitted one), as the excitation drove the
logged vehicle.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path as FilePath

import numpy as np

from concic.controllers.base import Params, clip_steer, param
from concic.core.errors import InputError
from concic.core.types import Command, Observation, SteerCommand
from concic.paths.base import Path
from concic.vehicles import Vehicle


@dataclass(frozen=True)
class OpenLoopParams(Params):
    file: str = ""  # the signal CSV (relative paths: from the working folder)
    interpolate: bool = param(False, "interpolate linearly between rows (else hold each row)")


class OpenLoopController:
    """Plays ``params.file``'s steering (and speed) commands against time."""

    Params = OpenLoopParams

    def __init__(self, params: OpenLoopParams | None = None) -> None:
        self.params = params or OpenLoopParams()
        self._t = np.zeros(1)
        self._cmd = np.zeros((1, 3))
        self._vehicle: Vehicle | None = None
        self._last_t: float | None = None

    def reset(self, vehicle: Vehicle, path: Path) -> None:
        self._vehicle = vehicle
        self._t, self._cmd = read_signal(self.params.file)
        self._last_t = None

    def __call__(self, observation: Observation) -> Command:
        assert self._vehicle is not None, "reset() first"
        t = observation.time_s
        if self.params.interpolate:
            held_s = 0.0 if self._last_t is None else t - self._last_t
            self._last_t = t
            mid = t + 0.5 * held_s
            front, rear, speed = (np.interp(mid, self._t, self._cmd[:, j]) for j in range(3))
        else:
            k = max(int(np.searchsorted(self._t, t + 1e-9, side="right")) - 1, 0)
            front, rear, speed = self._cmd[k]
        return SteerCommand(
            front_steer_rad=clip_steer(float(front), self._vehicle),
            rear_steer_rad=clip_steer(float(rear), self._vehicle),
            speed_mps=observation.speed_ref_mps if math.isnan(speed) else float(speed),
        )


def read_signal(file: str) -> tuple[np.ndarray, np.ndarray]:
    """(time_s, [front, rear, speed]) from a signal CSV; speed NaN where not given."""
    source = f"controller open_loop: file {file!r}"
    if not file:
        raise InputError("controller open_loop", "file", "name the signal CSV (params.file)")
    try:
        with FilePath(file).open(newline="") as fh:
            rows = list(csv.reader(fh))
    except OSError as err:
        raise InputError(source, "file", f"cannot be read ({err.strerror or err})") from None
    if len(rows) < 2:
        raise InputError(source, "file", "needs a header and at least one row")
    header = [h.strip() for h in rows[0]]
    suffix = "_cmd_rad" if "steer_front_cmd_rad" in header else "_rad"
    for required in ("time_s", f"steer_front{suffix}"):
        if required not in header:
            raise InputError(source, required, "missing column (or steer_front_cmd_rad)")
    cols = ("time_s", f"steer_front{suffix}", f"steer_rear{suffix}", "speed_mps")
    data = np.full((len(rows) - 1, 4), np.nan)
    for k, row in enumerate(rows[1:]):
        for j, name in enumerate(cols):
            if name not in header:
                continue
            try:
                data[k, j] = float(row[header.index(name)])
            except (ValueError, IndexError):
                raise InputError(source, name, f"row {k + 2}: not a number") from None
    if cols[2] not in header:
        data[:, 2] = 0.0
    if not np.all(np.isfinite(data[:, :3])):
        raise InputError(source, "file", "NaN or infinite values")
    if np.any(np.diff(data[:, 0]) <= 0):
        raise InputError(source, "time_s", "must increase from row to row")
    return data[:, 0], data[:, 1:]
