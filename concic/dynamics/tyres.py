"""Tyre force laws shared by the analytical models and the MuJoCo tyre kernel.

Scalar, pure functions compiled with numba (``njit``): the MuJoCo kernel
(``concic.plants.mujoco.tyres``) calls them inside its compiled step loop, and
Python / numpy code (``concic.dynamics.nonlinear``) calls the same compiled
functions with float arguments, so both sides evaluate one implementation.

Sign convention as the thesis's linear law (4.7)-(4.8): the lateral force is
``F_y = C beta`` for small slip, with beta the slip angle of (4.9)-(4.10)
(``beta = -atan(v_lat / v_long)`` in the wheel frame).

Models (``Vehicle.tyre_model``):

* ``linear``: ``F_y = C beta`` (4.7)-(4.8), the thesis's model and the default
  for validation.
* ``fiala``: brush model (Fiala 1954; parabolic pressure distribution) with
  cornering stiffness C and peak ``mu N``. With ``z = C |tan beta| / (3 mu N)``:
  ``F_y = sign(beta) 3 mu N (z - z^2 + z^3 / 3)`` for ``z < 1``, i.e.
  ``C tan b - C^2 |tan b| tan b / (3 mu N) + C^3 tan^3 b / (27 mu^2 N^2)``,
  and ``sign(beta) mu N`` (full sliding) beyond. Slope C at zero slip, peak
  exactly ``mu N``, reached at ``tan beta = 3 mu N / C``. The cornering
  stiffness follows the load as ``C (N / N0)^q`` about the wheel's static load
  N0 (q = 1: a constant cornering coefficient C / N, the thesis's view in 5.4;
  the brush model's force is then proportional to N at every slip, so lateral
  load transfer leaves an axle's force unchanged).
* ``pacejka``: magic formula ``F_y = D sin(S atan(B b - E (B b - atan(B b))))``
  with shape S, curvature E, ``B = C_N / (S D)`` so that the slope at zero
  slip is ``C_N``. Load sensitivity (thesis 4.1-4.2: the cornering force grows
  less than proportionally with load), by power laws about the wheel's static
  load N0: peak ``D = mu N0 (N / N0)^p`` and cornering stiffness
  ``C_N = C (N / N0)^q``, p in (0, 1], q in [0, 1]; at N = N0 the tyre has the
  vehicle's cornering stiffness and peak ``mu N0``.

The knee of the curve (thesis 3.5: "linear up to approximately 4 degrees") is
taken as the slip angle where the linear law reaches the friction limit,
``atan(mu N / C) = atan(mu / k)`` with the cornering coefficient ``k = C / N``
(thesis 5.4, fig 5.9: 5.7-11.5 N/N/rad): 4.0 deg for k = 11.5 and mu = 0.8.

Combined slip (``friction_ellipse``): the longitudinal force (drive, rolling
slip) and the lateral force share the grip, ``(F_x / F_x,max)^2 +
(F_y / F_y,max)^2 <= 1``, with ``F_y,max`` the lateral peak and ``F_x,max =
ratio * F_y,max`` (``Vehicle.tyre_longitudinal_peak_ratio``). The side force
has priority: it is the pure-slip law's, and the longitudinal force is cut to
what the ellipse leaves (a driven wheel then spins up rather than the axle
losing side grip; why: with the side force scaled down instead, a rear-driven
car at constant speed always loses the rear first, since at the limit both
axles use the same share of their grip and the rear also carries the drive).
"""

from __future__ import annotations

import math

import numpy as np

from concic.core.jit import kernel
from concic.vehicles import TYRE_MODELS, Vehicle

LINEAR, FIALA, PACEJKA = 0, 1, 2  # codes: the index in TYRE_MODELS


def model_code(name: str) -> int:
    """The integer the compiled functions take for a ``Vehicle.tyre_model`` name."""
    return TYRE_MODELS.index(name)


@kernel(aot="f8, f8, f8")
def fiala_lateral_force(beta, c_n_per_rad, peak_n):
    """Fiala brush model: slope C at zero slip, ``|F_y| <= peak`` reached at tan b = 3 peak / C."""
    if peak_n <= 0.0:
        return 0.0
    t = math.tan(beta)
    z = c_n_per_rad * abs(t) / (3.0 * peak_n)
    if z >= 1.0:
        return math.copysign(peak_n, beta)
    return math.copysign(3.0 * peak_n * (z - z * z + z * z * z / 3.0), beta)


@kernel(aot="f8, f8, f8, f8, f8")
def pacejka_lateral_force(beta, c_n_per_rad, peak_n, shape, curvature):
    """Magic formula with slope C at zero slip and peak D = ``peak_n`` (for shape >= 1)."""
    if peak_n <= 0.0:
        return 0.0
    x = c_n_per_rad / (shape * peak_n) * beta
    return peak_n * math.sin(shape * math.atan(x - curvature * (x - math.atan(x))))


@kernel(aot="i8, f8, f8, f8, f8, f8, f8")
def load_scaled(model, c_n_per_rad, mu, load_n, nominal_load_n, peak_exponent, stiffness_exponent):
    """(cornering stiffness, lateral peak) of one tyre at load N (module docstring)."""
    if load_n <= 0.0:
        return c_n_per_rad, 0.0
    if model == LINEAR or nominal_load_n <= 0.0:
        return c_n_per_rad, mu * load_n
    ratio = load_n / nominal_load_n
    c = c_n_per_rad * ratio**stiffness_exponent
    if model == PACEJKA:
        return c, mu * nominal_load_n * ratio**peak_exponent
    return c, mu * load_n


@kernel(aot="i8, f8, f8, f8, f8, f8, f8, f8, f8, f8")
def lateral_force(
    model, beta, c_n_per_rad, mu, load_n, nominal_load_n, shape, curvature, p_exp, q_exp
):
    """Pure-slip lateral force of one tyre; returns (F_y, lateral peak)."""
    c, peak = load_scaled(model, c_n_per_rad, mu, load_n, nominal_load_n, p_exp, q_exp)
    if model == FIALA:
        return fiala_lateral_force(beta, c, peak), peak
    if model == PACEJKA:
        return pacejka_lateral_force(beta, c, peak, shape, curvature), peak
    return c * beta, peak


@kernel(aot="f8, f8, f8, f8")
def friction_ellipse(fx, fy, fx_max, fy_max):
    """(F_x, F_y) inside the ellipse (F_x/F_x,max)^2 + (F_y/F_y,max)^2 <= 1, side force first.

    The pure-slip side force (already within F_y,max) is kept; the longitudinal force is
    limited to what the ellipse leaves, ``F_x,max sqrt(1 - (F_y/F_y,max)^2)``.
    """
    if fx_max <= 0.0 or fy_max <= 0.0:
        return 0.0, 0.0
    if abs(fy) > fy_max:
        fy = math.copysign(fy_max, fy)
    w = fy / fy_max
    room = fx_max * math.sqrt(max(1.0 - w * w, 0.0))
    if abs(fx) > room:
        fx = math.copysign(room, fx)
    return fx, fy


def knee_slip_rad(c_n_per_rad: float, mu: float, load_n: float) -> float:
    """Slip angle at which the linear law reaches ``mu N`` (the knee, module docstring)."""
    return math.atan(mu * load_n / c_n_per_rad)


def nominal_loads_n(vehicle: Vehicle) -> np.ndarray:
    """Static load of every contact of ``Vehicle.wheels()``: equal vertical springs under a
    rigid body (minimum-norm split of weight, pitch and roll balance), as
    ``concic.dynamics.nonlinear.FourWheelParams`` assumes."""
    return load_split(vehicle)[:, 0] * vehicle.weight_n


def load_split(vehicle: Vehicle) -> np.ndarray:
    """Map (sum N, sum x N, sum y N) to the contacts' loads, shape (n, 3).

    The loads of vertical springs of stiffness k_i under a rigid body: the solution
    minimising ``sum N_i^2 / k_i``, ``K G^T (G K G^T)^-1``; the pseudo-inverse of G
    when the springs are equal (``Vehicle.contact_stiffness_weights``).
    """
    wheels = vehicle.wheels()
    g = np.vstack([np.ones(len(wheels)), [w.x_m for w in wheels], [w.y_m for w in wheels]])
    k = np.asarray(vehicle.contact_stiffness_weights())
    if np.all(k == 1.0):
        return np.linalg.pinv(g)
    gk = g * k
    return gk.T @ np.linalg.pinv(gk @ g.T)
