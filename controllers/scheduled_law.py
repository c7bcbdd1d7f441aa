"""A gain-scheduled steering law as data, and its compiled evaluation.

The LQR family's law (7.35) with its curvature trim,

    delta = delta_ff(V) k_input - K(V) (x - x_ff(V) k_state),
    x = [e_d, V_w, Omega, e_theta (, delta_f (, delta_r))],

K, x_ff and delta_ff interpolated linearly in the guarded, grid-clamped forward speed V,
and (k_state, k_input) the trim curvatures of ``concic.controllers.lqr.trim_curvatures``,
is fully described by its design table and a handful of numbers. ``ScheduledSteerLaw``
holds them; a controller whose command is exactly this law offers one
(``compiled_law()``), and the closed loop can then evaluate the law inside its compiled
control steps (``concic.run.compiled_loop``) instead of calling the controller from
Python every control step.

``steer_angles`` repeats the Python law (``SpeedSchedule.law`` and ``trim_curvatures``)
operation for operation, in the same order, so both give the same bits
(``tests/test_compiled_loop.py`` runs whole scenarios both ways).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from concic.core.jit import kernel
from concic.paths import kernels as path_kernels

# the law's numbers in one vector (``ScheduledSteerLaw.numbers``)
(
    L_N_INPUTS,
    L_N_STATES,
    L_STEER_STATES,
    L_TRIM_LAG_M,
    L_TRIM_LEAD_S,
    L_FEEDFORWARD,
    L_MAX_STEER,
    L_STEER_OFFSET,
    L_MIN_SPEED,
) = range(9)
N_LAW = 9
TRIM_LAG_EPS_M = 1e-6  # a trim lag below this is none (``trim_curvatures``)


@dataclass(frozen=True, eq=False)
class ScheduledSteerLaw:
    """A gain-scheduled state-feedback steering law with curvature trim (module docstring).

    ``rows`` (designs x (n_inputs n_states + n_states + n_inputs)): per design speed of
    ``grid_mps``, the gain K row by row, then x_ff, then delta_ff (per unit curvature).
    ``steer_states``: measured steer angles appended to x (0, 1: front, 2: front and rear).
    ``trim_lag_m``: the trim's lag length behind s (0: none); ``trim_lead_s``: the steering
    lag the input trim leads by. ``steer_offset_rad``: a misalignment added to the front
    command after the limit (``concic.run.inputs.ScenarioController``).
    """

    grid_mps: np.ndarray
    rows: np.ndarray
    n_inputs: int
    n_states: int
    steer_states: int
    trim_lag_m: float
    trim_lead_s: float
    feedforward: bool
    max_steer_rad: float
    min_speed_mps: float
    laguerre_nodes: np.ndarray
    laguerre_weights: np.ndarray
    steer_offset_rad: float = 0.0

    def __post_init__(self) -> None:
        n_row = self.n_inputs * self.n_states + self.n_states + self.n_inputs
        if self.rows.shape != (len(self.grid_mps), n_row):
            raise ValueError(f"rows must be ({len(self.grid_mps)}, {n_row}), got {self.rows.shape}")
        if not 1 <= self.n_inputs <= 2 or self.n_states != 4 + self.steer_states:
            raise ValueError("a steer law has 1 or 2 inputs and 4 + steer_states states")

    def with_steer_offset(self, offset_rad: float) -> ScheduledSteerLaw:
        return replace(self, steer_offset_rad=float(offset_rad))

    def numbers(self) -> np.ndarray:
        """The kernel's law vector (``L_*`` layout)."""
        v = np.zeros(N_LAW)
        v[L_N_INPUTS], v[L_N_STATES], v[L_STEER_STATES] = (
            self.n_inputs,
            self.n_states,
            self.steer_states,
        )
        v[L_TRIM_LAG_M], v[L_TRIM_LEAD_S] = self.trim_lag_m, self.trim_lead_s
        v[L_FEEDFORWARD] = 1.0 if self.feedforward else 0.0
        v[L_MAX_STEER], v[L_STEER_OFFSET] = self.max_steer_rad, self.steer_offset_rad
        v[L_MIN_SPEED] = self.min_speed_mps
        return v

    def arrays(self) -> tuple[np.ndarray, ...]:
        """(grid, rows, numbers, Laguerre nodes, weights) as the kernel takes them."""
        return (
            np.ascontiguousarray(self.grid_mps, dtype=float),
            np.ascontiguousarray(self.rows, dtype=float),
            self.numbers(),
            np.ascontiguousarray(self.laguerre_nodes, dtype=float),
            np.ascontiguousarray(self.laguerre_weights, dtype=float),
        )


@kernel
def _clip(angle, limit):
    return max(-limit, min(limit, angle))


@kernel
def _trim(table, closed, s, lag_m, lead_m, nodes, weights):
    """(kappa_state, kappa_input): ``trim_curvatures``."""
    if lag_m <= TRIM_LAG_EPS_M:
        return (
            path_kernels.state_at(table, closed, s)[3],
            path_kernels.state_at(table, closed, s + lead_m)[3],
        )
    trim = path_kernels.weighted_curvature(table, closed, s, lag_m, nodes, weights)
    return trim, trim + (lead_m / lag_m) * (path_kernels.state_at(table, closed, s)[3] - trim)


@kernel(aot="f8[::1], f8[:, ::1], f8[::1], f8[::1], f8[::1], const f8[:, ::1], b1, f8, f8[::1]")
def steer_angles(grid, rows, law, nodes, weights, table, closed, s, state):
    """(front, rear) steer commands of the law at arc length s for the measured ``state``
    [e_d, V_w, Omega, e_theta, V_u, delta_f, delta_r]: clipped to the steer limit, the
    front one then misaligned by the law's offset."""
    n_in, n_x = int(law[L_N_INPUTS]), int(law[L_N_STATES])
    # the guarded speed clamped to the grid (guarded_speed, then SpeedSchedule.clamp)
    v = max(abs(state[4]), law[L_MIN_SPEED])
    n_grid = grid.shape[0]
    v = min(max(v, grid[0]), grid[n_grid - 1])
    k_state, k_input = 0.0, 0.0
    if law[L_FEEDFORWARD] != 0.0:
        k_state, k_input = _trim(
            table, closed, s, law[L_TRIM_LAG_M], v * law[L_TRIM_LEAD_S], nodes, weights
        )
    # SpeedSchedule._bracket
    if n_grid == 1:
        i_lo, i_hi, w = 0, 0, 0.0
    else:
        i = np.searchsorted(grid, v, side="right") - 1
        i = min(max(i, 0), n_grid - 2)
        i_lo, i_hi, w = i, i + 1, (v - grid[i]) / (grid[i + 1] - grid[i])
    lo, hi = rows[i_lo], rows[i_hi]
    stay = 1.0 - w
    n_gain = n_in * n_x
    n_state = n_gain + n_x
    x = np.empty(6)
    x[0], x[1], x[2], x[3] = state[0], state[1], state[2], state[3]
    steer_states = int(law[L_STEER_STATES])
    if steer_states > 0:
        x[4] = state[5]
    if steer_states > 1:
        x[5] = state[6]
    dx = np.empty(6)
    for j in range(n_x):
        dx[j] = x[j] - (stay * lo[n_gain + j] + w * hi[n_gain + j]) * k_state
    u = np.zeros(2)
    for i in range(n_in):
        feedback = 0.0
        base = i * n_x
        for j in range(n_x):
            feedback += (stay * lo[base + j] + w * hi[base + j]) * dx[j]
        u[i] = (stay * lo[n_state + i] + w * hi[n_state + i]) * k_input - feedback
    limit = law[L_MAX_STEER]
    front = _clip(u[0], limit)
    rear = _clip(u[1], limit) if n_in > 1 else 0.0
    offset = law[L_STEER_OFFSET]
    if offset != 0.0:
        front = front + offset
    return front, rear
