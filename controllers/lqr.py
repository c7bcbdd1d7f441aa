"""Full-state LQR on the path-tracking error model (7.22)-(7.25), and its
steering-lag aware variant (section 7.5).

State x = [e_d, V_w, Omega, e_theta] (``concic.dynamics.tracking``), measured:
the errors from the path, V_w and Omega from the vehicle state. The law is

    delta = delta_ss(kappa) - K(V) (x - x_ss(kappa))

with K(V) the LQR gain minimising integral(x' Q x + R delta^2) for the error
model at forward speed V (7.30)-(7.36), Q = diag(q_offset, q_lateral_speed,
q_yaw_rate, q_heading): the Riccati equation is solved by scipy, as python-control does.
The feedforward (delta_ss, x_ss) is the error model's equilibrium on a path of
constant curvature kappa (7.22 with x' = 0): delta_ss = L kappa (1 + A_s V^2), the kinematic
angle plus the understeer term, and x_ss carries the steady sideslip
(e_theta_ss = -V_w,ss / V), so on a circle the vehicle settles with no offset
instead of fighting its own sideslip.

Gains are scheduled on speed: designed at reset on a grid of forward speeds
and interpolated linearly in the measured speed, clamped to the grid (the
speed is guarded, so nothing divides by a speed near zero). Forward driving
only.

``LagAwareLqrController`` designs on the lag-augmented model (the commanded
angle is the input, the actual angle delta_f an extra state with
delta_f' = (delta_cmd - delta_f) / tau), feeds back the measured steer angle
too, and leads its trim by tau (``trim_curvatures``). The lag-blind design
treats delta_cmd as if it acted at once; its loop loses damping as tau grows
(tests/test_lqr.py shows both).

The trim on a path of varying curvature is not the static map of kappa: a
front-steered CG needs the trim kappa filtered over the last b metres
(``trim_curvatures``), which is what keeps the CG on a lane change.
"""

from __future__ import annotations

import bisect
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from concic.controllers.base import (
    MIN_SPEED_MPS,
    STEERED_LAYOUTS,
    Params,
    clip_steer,
    guarded_speed,
    param,
    require_layout,
)
from concic.controllers.scheduled_law import ScheduledSteerLaw
from concic.core.types import Observation, SteerCommand, make_steer_command
from concic.dynamics.tracking import TrackingModel, steady_state, tracking_model
from concic.paths.base import Path
from concic.vehicles import Vehicle


def lqr_gain(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """State-feedback gain K of (7.35)-(7.36), u = -K x: K = R^-1 B^T X, X the stabilising
    solution of the continuous algebraic Riccati equation.

    The arithmetic of python-control's ``lqr`` (without slycot it calls this very scipy
    solver, then the same ``solve``), without importing python-control into every run;
    ``tests/test_lqr.py`` checks the gains against ``control.lqr``.
    """
    from scipy.linalg import solve_continuous_are

    a_mat = np.array(a, dtype=float, ndmin=2)
    b_mat = np.array(b, dtype=float, ndmin=2)
    q_mat = np.array(q, dtype=float, ndmin=2)
    r_mat = np.array(np.atleast_2d(r), dtype=float, ndmin=2)
    x = solve_continuous_are(a_mat, b_mat, q_mat, r_mat)
    return np.asarray(np.linalg.solve(r_mat, b_mat.T @ x), dtype=float)


@dataclass(frozen=True)
class GainPoint:
    """A design at one speed: u = u_ff kappa - K (x - x_ff kappa)."""

    speed_mps: float
    gain: np.ndarray  # m x n
    x_ff: np.ndarray  # (n,) equilibrium state per unit curvature
    u_ff: np.ndarray  # (m,) equilibrium input per unit curvature


class SpeedSchedule:
    """Designs on a speed grid, linearly interpolated and clamped to the grid's ends."""

    def __init__(self, speeds_mps: np.ndarray, design: Callable[[float], GainPoint]) -> None:
        self.speeds_mps = np.asarray(speeds_mps, dtype=float)
        self.points = [design(float(v)) for v in self.speeds_mps]
        # every point's gain, x_ff and u_ff in one row: one interpolation per call
        self._stack = np.array(
            [np.concatenate([p.gain.ravel(), p.x_ff, p.u_ff]) for p in self.points]
        )
        g = self.points[0].gain
        self._cuts = (g.size, g.size + self.points[0].x_ff.size, g.shape)
        self._grid = self.speeds_mps.tolist()
        # the same rows as Python floats: the control law below runs every control step, and
        # on a handful of numbers float arithmetic costs a fraction of numpy's per-call overhead
        self._rows = self._stack.tolist()

    @property
    def shape(self) -> tuple[int, int]:
        """(inputs, states) of the gain."""
        return self._cuts[2]

    def design_table(self) -> tuple[np.ndarray, np.ndarray]:
        """(speed grid, rows): each design's gain row by row, x_ff and u_ff in one row."""
        return self.speeds_mps.copy(), self._stack.copy()

    def clamp(self, speed_mps: float) -> float:
        """The speed clamped to the design grid (the speed a design is read at)."""
        return min(max(float(speed_mps), self._grid[0]), self._grid[-1])

    def _bracket(self, speed_mps: float) -> tuple[float, list[float], list[float], float]:
        """The clamped speed, the design rows either side of it and its weight w on the upper
        one (a single design: that row twice, w = 0)."""
        grid = self._grid
        v = self.clamp(speed_mps)
        if len(grid) == 1:
            return v, self._rows[0], self._rows[0], 0.0
        i = bisect.bisect_right(grid, v) - 1
        i = min(max(i, 0), len(grid) - 2)
        return v, self._rows[i], self._rows[i + 1], (v - grid[i]) / (grid[i + 1] - grid[i])

    def _row(self, speed_mps: float) -> tuple[float, list[float]]:
        """The clamped speed and the design row interpolated at it."""
        v, lo, hi, w = self._bracket(speed_mps)
        if lo is hi:
            return v, lo
        stay = 1.0 - w
        return v, [stay * a + w * b for a, b in zip(lo, hi)]  # noqa: B905 (rows of one table)

    def at(self, speed_mps: float) -> GainPoint:
        v, row = self._row(speed_mps)
        values = np.array(row)
        n_gain, n_state, shape = self._cuts
        return GainPoint(
            v, values[:n_gain].reshape(shape), values[n_gain:n_state], values[n_state:]
        )

    def law(self, speed_mps: float, x: list[float], k_state: float, k_input: float) -> list[float]:
        """u = u_ff k_input - K (x - x_ff k_state) at the design interpolated at speed_mps:
        ``at`` and the law (7.35) in one pass over floats, each design value interpolated
        where it is used (``_row``'s expression, so the same numbers for finite designs)."""
        _, lo, hi, w = self._bracket(speed_mps)
        stay = 1.0 - w
        n_gain, n_state, (n_in, n_x) = self._cuts
        dx = [xj - (stay * lo[n_gain + j] + w * hi[n_gain + j]) * k_state for j, xj in enumerate(x)]
        u = []
        for i in range(n_in):
            feedback = 0.0
            base = i * n_x
            for j in range(n_x):
                feedback += (stay * lo[base + j] + w * hi[base + j]) * dx[j]
            u.append((stay * lo[n_state + i] + w * hi[n_state + i]) * k_input - feedback)
        return u


def schedule_speeds(
    vehicle: Vehicle, min_speed_mps: float, points: int, top_speed_mps: float | None = None
) -> np.ndarray:
    """The design grid: from min_speed_mps to the run's top speed (the vehicle's when unknown).

    A grid over the vehicle's whole range would put a car's 1 m/s run between designs tens of
    m/s apart, and linear interpolation of gains that vary like 1/V is then far off.
    """
    top = vehicle.max_speed_mps if top_speed_mps is None else top_speed_mps
    top = max(top, min_speed_mps)
    return np.linspace(min_speed_mps, top, int(points)) if top > min_speed_mps else np.array([top])


# The gain-schedule fields every scheduled controller's Params declares, defined once so
# their meaning and range cannot drift apart (each call is a fresh dataclass field).
def schedule_min_speed_param():
    return param(
        0.2, "lowest design speed of the gain schedule (m/s)", low=0.0, low_inclusive=False
    )


def schedule_points_param():
    return param(10, "design speeds in the gain schedule", low=1, high=200)


def speed_schedule(
    vehicle: Vehicle,
    params: Any,
    design: Callable[[Vehicle, float], GainPoint],
    top_speed_mps: float | None = None,
) -> SpeedSchedule:
    """``design`` on the grid of ``params.schedule_min_speed_mps`` / ``schedule_points`` up to
    ``top_speed_mps`` (any Params declaring the two schedule fields)."""
    speeds = schedule_speeds(
        vehicle, params.schedule_min_speed_mps, params.schedule_points, top_speed_mps
    )
    return SpeedSchedule(speeds, lambda v: design(vehicle, v))


def tracking_state(observation: Observation) -> np.ndarray:
    """The measured error-model state x = [e_d, V_w, Omega, e_theta] (``STATES_TRACKING``)."""
    return np.array(tracking_values(observation))


def tracking_values(observation: Observation) -> list[float]:
    """``tracking_state`` as a list of floats."""
    st, e = observation.state, observation.errors
    return [e.offset_m, st.lateral_speed_mps, st.yaw_rate_radps, e.heading_error_rad]


def feedforward_point(model: TrackingModel, gain: np.ndarray) -> GainPoint:
    x_ff, u_ff = steady_state(model, 1.0)
    return GainPoint(model.speed_mps, gain, x_ff, u_ff)


_LAGUERRE_X, _LAGUERRE_W = np.polynomial.laguerre.laggauss(10)


def trim_curvatures(path: Path, s_m: float, lag_m: float, lead_m: float = 0.0):
    """(kappa_state, kappa_input): the curvatures that scale the trim's state x_ff and
    input u_ff at arc length s on a path whose curvature varies.

    Front steer, kinematically: the CG's sideslip is beta = b delta / L and its path
    curvature (Omega + beta') / V, so holding the CG on the path needs
    delta + (b / V) delta' = L kappa, i.e. in arc length d delta/ds = (L kappa - delta)/b:
    the trim follows kappa through a first-order lag of length ``lag_m`` = b. Its
    solution, the exponentially weighted curvature behind s (a Gauss-Laguerre sum, so
    the controller keeps no state), scales the whole trim. A double-steer trim has
    beta = 0 and no lag (``lag_m`` = 0). A steering lag tau makes the input lead its
    trim: delta_cmd = delta + tau delta', with ``lead_m`` = V tau (read V tau ahead
    when the trim has no lag of its own).
    """
    if lag_m <= 1e-6:
        return path.curvature(s_m), path.curvature(s_m + lead_m)
    weighted = getattr(path, "weighted_curvature", None)
    if weighted is not None:  # compiled: the same sum, in the same order
        trim = float(weighted(s_m, lag_m, _LAGUERRE_X, _LAGUERRE_W))
    else:
        nodes = zip(_LAGUERRE_X, _LAGUERRE_W, strict=True)
        trim = float(sum(w * path.curvature(s_m - lag_m * x) for x, w in nodes))
    return trim, trim + (lead_m / lag_m) * (path.curvature(s_m) - trim)


@dataclass(frozen=True)
class LqrParams(Params):
    q_offset: float = param(1.0, "weight q_1 on e_d^2 (1/m^2)", low=0.0, low_inclusive=False)
    q_heading: float = param(1.0, "weight q_2 on e_theta^2 (1/rad^2)", low=0.0)
    q_lateral_speed: float = param(0.0, "weight on V_w^2 (s^2/m^2)", low=0.0)
    q_yaw_rate: float = param(0.0, "weight on Omega^2 (s^2/rad^2)", low=0.0)
    r_steer: float = param(1.0, "weight R on delta_f^2 (1/rad^2)", low=0.0, low_inclusive=False)
    feedforward: bool = param(True, "curvature feedforward with the understeer term")
    schedule_min_speed_mps: float = schedule_min_speed_param()
    schedule_points: int = schedule_points_param()


class LqrController:
    """Full-state LQR with curvature feedforward, gains scheduled on speed (module docstring)."""

    Params = LqrParams
    name = "lqr"
    double_steer = False

    def __init__(self, params: LqrParams | None = None) -> None:
        self.params = params or self.Params()

    # --- design ---------------------------------------------------------------
    def design_lag_s(self, vehicle: Vehicle) -> float | None:
        """The steering lag the design assumes (none for the lag-blind design)."""
        return None

    def weights(self) -> tuple[np.ndarray, np.ndarray]:
        p = self.params
        q = np.diag([p.q_offset, p.q_lateral_speed, p.q_yaw_rate, p.q_heading])
        return q, np.array([[p.r_steer]])

    def model(self, vehicle: Vehicle, speed_mps: float) -> TrackingModel:
        return tracking_model(
            vehicle,
            speed_mps,
            double_steer=self.double_steer,
            steer_lag_s=self.design_lag_s(vehicle),
        )

    def design(self, vehicle: Vehicle, speed_mps: float) -> GainPoint:
        """Gain and feedforward at one speed (the Riccati solution of (7.36))."""
        model = self.model(vehicle, speed_mps)
        q, r = self.weights()
        n = model.a.shape[0]
        if n > q.shape[0]:  # lag states: not weighted, the input weight covers them
            q_full = np.zeros((n, n))
            q_full[: q.shape[0], : q.shape[0]] = q
            q = q_full
        return feedforward_point(model, lqr_gain(model.a, model.b, q, r))

    top_speed_mps: float | None = None  # set by plan_speeds; None: the vehicle's top speed

    def plan_speeds(self, low_mps: float, high_mps: float) -> None:
        """The speeds the coming run asks for (the runner calls this before ``reset``): the
        gain schedule spans them rather than the vehicle's whole speed range."""
        self.top_speed_mps = float(high_mps)

    def check_fit(self, vehicle: Vehicle, path: Path) -> None:
        """``reset``'s refusal (a layout it cannot steer) without designing the schedule."""
        require_layout(vehicle, self.name, self._layouts())

    def reset(self, vehicle: Vehicle, path: Path) -> None:
        self.check_fit(vehicle, path)
        self.vehicle = vehicle
        self.schedule = speed_schedule(vehicle, self.params, self.design, self.top_speed_mps)
        self.lag_states = self.design_lag_s(vehicle) is not None
        self.path = path
        self.lead_s = self.design_lag_s(vehicle) or 0.0

    def _layouts(self):
        return STEERED_LAYOUTS

    # --- control --------------------------------------------------------------
    def measured_state(self, observation: Observation) -> np.ndarray:
        return np.array(self.measured_values(observation))

    def measured_values(self, observation: Observation) -> list[float]:
        """The design model's measured state as floats (``measured_state``)."""
        x = tracking_values(observation)
        if self.lag_states:
            # the lag-augmented model's extra states: the actual steer angles
            st = observation.state
            x.append(st.front_steer_rad)
            if self.double_steer:
                x.append(st.rear_steer_rad)
        return x

    def feedforward_curvatures(self, observation: Observation, speed_mps: float):
        """(kappa_state, kappa_input) of the trim; see ``trim_curvatures``."""
        if not self.params.feedforward:
            return 0.0, 0.0
        return trim_curvatures(
            self.path, observation.errors.s_m, self._trim_lag_m(), speed_mps * self.lead_s
        )

    def _trim_lag_m(self) -> float:
        """The trim's lag length behind s: b for a front-steered CG, none for double steer
        (``trim_curvatures``)."""
        return 0.0 if self.double_steer else self.vehicle.cg_to_rear_m

    def steer(self, observation: Observation) -> np.ndarray:
        """Unclipped steer angles [delta_f(, delta_r)]."""
        return np.array(self._steer(observation))

    def _steer(self, observation: Observation) -> list[float]:
        v = self.schedule.clamp(guarded_speed(observation.state.forward_speed_mps))
        k_state, k_input = self.feedforward_curvatures(observation, v)
        return self.schedule.law(v, self.measured_values(observation), k_state, k_input)

    def compiled_law(self) -> ScheduledSteerLaw | None:
        """This controller's command as data (``concic.controllers.scheduled_law``), for the
        closed loop's compiled control steps; None where a subclass changed how the command
        is formed (its own law, state or trim), or before ``reset``."""
        base = LqrController
        kind = type(self)
        overridden = any(
            getattr(kind, name) is not getattr(base, name)
            for name in ("__call__", "steer", "_steer", "measured_values", "feedforward_curvatures")
        )
        if overridden or getattr(self, "schedule", None) is None:
            return None
        grid, rows = self.schedule.design_table()
        n_in, n_x = self.schedule.shape
        steer_states = (2 if self.double_steer else 1) if self.lag_states else 0
        return ScheduledSteerLaw(
            grid_mps=grid,
            rows=rows,
            n_inputs=n_in,
            n_states=n_x,
            steer_states=steer_states,
            trim_lag_m=self._trim_lag_m(),
            trim_lead_s=self.lead_s,
            feedforward=self.params.feedforward,
            max_steer_rad=self.vehicle.max_steer_rad,
            min_speed_mps=MIN_SPEED_MPS,
            laguerre_nodes=_LAGUERRE_X,
            laguerre_weights=_LAGUERRE_W,
        )

    def __call__(self, observation: Observation) -> SteerCommand:
        # a subclass's own ``steer`` (the documented unclipped angles) is the law it asks for
        own = type(self).steer is not LqrController.steer
        u = list(self.steer(observation)) if own else self._steer(observation)
        rear = u[1] if self.double_steer else 0.0
        vehicle = self.vehicle
        return make_steer_command(
            clip_steer(u[0], vehicle), clip_steer(rear, vehicle), observation.speed_ref_mps, None
        )


@dataclass(frozen=True)
class LagAwareLqrParams(LqrParams):
    steer_lag_s: float | None = param(
        None,
        "steering lag tau the design assumes (s); None: the vehicle's steer_lag_s",
        low=0.0,
        low_inclusive=False,
    )


class LagAwareLqrController(LqrController):
    """LQR designed on the lag-augmented error model (section 7.5, 6.24-style lag)."""

    Params = LagAwareLqrParams
    name = "lqr_lag"

    def design_lag_s(self, vehicle: Vehicle) -> float | None:
        tau = self.params.steer_lag_s
        tau = vehicle.steer_lag_s if tau is None else tau
        return tau if tau > 0.0 else None
