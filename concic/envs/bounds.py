"""Finite observation bounds of the path-tracking task, each argued from the vehicle and the task.

All bounds are symmetric (``low = -high``). With v_top the highest speed the
episode can ask for (the vehicle's ``max_speed_mps``, or the scenario's
reference or initial speed if higher), delta_b the steer bound and L the
wheelbase:

- speeds, ``v_b = (1 + e^-2) v_top``: the plants' PI speed loop on V_u puts
  both closed-loop poles at -w, so V_u = T(s) v_ref with T(s) = (2 w s + w^2) /
  (s + w)^2, whose impulse response w e^(-w t) (2 - w t) has positive area
  1 + e^-2 and negative area e^-2. Any reference in [0, v_top] therefore keeps
  V_u in [-e^-2 v_top, (1 + e^-2) v_top] (the bound is independent of w; the
  force limit and the anti-windup only slow the loop down).
- steer angles, ``delta_b = 1.05 max_steer_rad``: the analytical plants clip the
  command to max_steer_rad before its first-order lag, so the angle never
  exceeds it; the MuJoCo models' steer joints are limited to 1.05 max_steer_rad
  (``concic.plants.mujoco.model``), the servo's only room to overshoot (kept
  below pi/2, halfway from max_steer_rad, for a vehicle steering almost 90 deg).
- lateral speed, ``v_b tan(delta_b)``, and yaw rate, ``v_b (tan delta_b) n / L``
  (n steered axles): the nonholonomic constraints (4.46)-(4.51) give
  Omega = V_u (tan delta_f - tan delta_r) / L and, at the CG, V_w = V_u (b tan
  delta_f + a tan delta_r) / L. Tyre slip lets a dynamic plant exceed them (an
  oversteering car near its critical speed, a spin): such values are clipped
  and reported (below).
- offset: the true |e_d| ends the episode once it exceeds ``max_offset_m``,
  after a control step of at most ``dt |V| <= dt v_b sqrt(1 + tan^2 delta_b)``
  (the offset changes no faster than the CG moves); the measured offset adds
  the sensor's ``|offset_bias_m|`` and ``NOISE_SIGMAS`` standard deviations of
  its Gaussian noise.
- heading error: wrapped to [-pi, pi].
- preview curvature: the path's largest |kappa| (the path interpolates its
  curvature linearly between nodes and gives 0 beyond an open path's ends, so
  the largest node value is the bound, widened by 1e-9 of itself for the
  interpolation's rounding: (1 - u) k + u k can exceed k by an ulp); a straight
  path's, whose curvature is 0 throughout, 1e-6 1/m, so the box is not degenerate.

Gaussian noise and tyre slip can exceed these; the task then clips the value
to its bound and reports the unclipped one (``info["clipped"]``), so an
observation is always inside the space and never silently wrong.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from concic.run.inputs import speed_range_mps
from concic.run.scenario import Scenario

SPEED_LOOP_PEAK = 1.0 + math.exp(-2.0)  # peak of V_u / v_top for any reference in [0, v_top]
STEER_JOINT_MARGIN = 1.05  # the MuJoCo steer joints' range over max_steer_rad
CURVATURE_ROUNDING = 1e-9  # relative: linear interpolation between equal nodes may gain an ulp
NOISE_SIGMAS = 5.0  # measured offset: bias + 5 sigma (a sample beyond it: p = 5.7e-7)

BASE_OBSERVATION_NAMES = (
    "offset_m",
    "heading_error_rad",
    "forward_speed_mps",
    "lateral_speed_mps",
    "yaw_rate_radps",
    "front_steer_rad",
    "rear_steer_rad",
)


def top_speed_mps(scenario: Scenario) -> float:
    """The highest speed an episode can ask for: the vehicle's, or the scenario's if higher."""
    return max(scenario.vehicle.max_speed_mps, speed_range_mps(scenario)[1])


def observation_high(
    scenario: Scenario,
    max_offset_m: float,
    max_curvature_per_m: float,
    preview_m: Sequence[float],
) -> np.ndarray:
    """The upper bounds, in ``BASE_OBSERVATION_NAMES`` then preview order (see the module)."""
    vehicle = scenario.vehicle
    v_b = SPEED_LOOP_PEAK * top_speed_mps(scenario)
    steer_b = min(
        STEER_JOINT_MARGIN * vehicle.max_steer_rad, 0.5 * (vehicle.max_steer_rad + 0.5 * math.pi)
    )
    tan_b = math.tan(steer_b)
    n_steered = len(vehicle.steered_axles)
    dist = scenario.disturbances
    step_m = scenario.simulation.control_dt_s * v_b * math.hypot(1.0, tan_b)
    offset_b = (
        max_offset_m + step_m + abs(dist.offset_bias_m) + NOISE_SIGMAS * dist.offset_noise_std_m
    )
    head = [
        offset_b,
        math.pi,
        v_b,
        v_b * tan_b,
        v_b * tan_b * n_steered / vehicle.wheelbase_m,
        steer_b,
        steer_b,
    ]
    return np.array(head + [max_curvature_per_m] * len(preview_m), dtype=float)


# a straight path's curvature bound: any width holds its zeros, and a box of zero width is
# degenerate (gymnasium's checker warns on it)
STRAIGHT_CURVATURE_BOUND_PER_M = 1e-6


def path_max_curvature(path) -> float:
    """The largest |kappa| the path gives anywhere (its nodes: kappa is linear between them),
    plus the interpolation's rounding; ``STRAIGHT_CURVATURE_BOUND_PER_M`` for a straight
    path."""
    largest = float(np.max(np.abs(path.curvature_per_m))) * (1.0 + CURVATURE_ROUNDING)
    return max(largest, STRAIGHT_CURVATURE_BOUND_PER_M)
