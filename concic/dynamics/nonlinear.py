"""Nonlinear vehicle models of thesis chapter 4, as pure functions ``f(t, x, u, params)``.

* ``bicycle3``: bicycle (telescopic) 3-DOF with roll, (4.26)-(4.33);
* ``bicycle2``: the same without roll, the 2-DOF model (4.34)-(4.36);
* ``four_wheel``: every ground contact of ``Vehicle.wheels()``, with wheel spin
  inertia (4.1)-(4.21) or with it neglected (4.22)-(4.25).

All carry the world pose (X, Y, psi) and the forward speed V_u as states, so
they serve as closed-loop plants; steering may pass through a first-order lag
(``steer_lag_s > 0`` appends ``STEER_STATES``, and the first two inputs become
steering *commands*).

Conventions (``equations.md``): body frame U forward, W left, origin at the CG;
both steering angles counter-clockwise positive; roll phi > 0 toward +W.
Where the OCR'd thesis has a different sign on a rear-steer term, the sign here
is the physical one for counter-clockwise-positive rear steer.

Tyre model, shared by all models (documented assumptions):

* Slip angle (4.9)-(4.10), (4.32)-(4.33) computed in the wheel frame,
  ``beta = -atan(v_lat / max(v_long, v_floor))``: identical to
  ``delta - atan2(V_w + x Omega, V_u - y Omega)`` whenever the wheel rolls
  forward faster than ``v_floor``, and zero for a wheel at rest (no side force
  on a parked vehicle). Forward driving only.
* Lateral force ``F_y = C beta`` (4.7)-(4.8), (4.30)-(4.31), linear; the
  option ``TyreOptions.saturate_lateral`` caps it at ``mu N`` (off by default).
  ``Vehicle.tyre_model`` ``fiala`` or ``pacejka`` replaces it with the
  saturating laws of ``concic.dynamics.tyres`` (the functions the MuJoCo
  kernel calls), each tyre's longitudinal and lateral force then limited by
  the friction ellipse. Their loads depend on the forces (through a_u, and in
  the four-wheel model through lateral load transfer) and the forces on the
  loads, so the pair is solved by fixed-point iteration to round-off.
* Rolling resistance ``F_R = f_r N`` (4.11) along the wheel heading, opposing
  the rolling velocity through a smooth sign ``tanh(v_long / v_roll)``.
* Loads: static split plus longitudinal load transfer (4.12)-(4.13). The
  forward acceleration a_u that sets the transfer depends on the rolling
  resistance, which depends on the loads; the relation is affine, so it is
  solved exactly rather than lagged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from concic.core.jit import kernel
from concic.core.units import GRAVITY_MPS2
from concic.dynamics import tyres as tl
from concic.vehicles import Vehicle

POSE_STATES = ("x_m", "y_m", "yaw_rad")
STEER_STATES = ("front_steer_rad", "rear_steer_rad")
STATES_BICYCLE2 = (*POSE_STATES, "forward_speed_mps", "lateral_speed_mps", "yaw_rate_radps")
STATES_BICYCLE3 = (*STATES_BICYCLE2, "roll_rate_radps", "roll_rad")
DISTURBANCE_INPUTS = ("lateral_force_n", "yaw_moment_nm")
INPUTS_BICYCLE = (
    "front_steer_rad",
    "rear_steer_rad",
    "front_drive_force_n",
    "rear_drive_force_n",
    *DISTURBANCE_INPUTS,
)
# Index of each body state, identical for every model in this module.
I_X, I_Y, I_PSI, I_VU, I_VW, I_OMEGA, I_P, I_PHI = range(8)


@dataclass(frozen=True)
class TyreOptions:
    """Low-speed regularisation of the tyre model (see the module docstring)."""

    slip_speed_floor_mps: float = 0.05  # v_floor in the slip-angle denominator
    rolling_speed_scale_mps: float = 0.01  # v_roll of the smooth sign of rolling resistance
    # Longitudinal slip (four-wheel model with wheel inertia): F_x = C_x kappa with
    # kappa = (r omega - v_long) / sqrt(v_long^2 + v_eps^2); C_x = ratio * C_wheel.
    longitudinal_stiffness_ratio: float = 1.0
    longitudinal_slip_speed_mps: float = 0.1  # v_eps: keeps kappa finite at standstill
    # Optional friction limit |F_y| <= mu N (mu = Vehicle.tyre_friction_coefficient);
    # never the default for validation (equations.md): the thesis's tyres are linear.
    saturate_lateral: bool = False


@dataclass(frozen=True)
class BicycleParams:
    """Parameters of ``bicycle3``/``bicycle2``: the vehicle's axle values, lag, tyre options."""

    vehicle: Vehicle
    steer_lag_s: float = 0.0  # 0: steer angles are inputs; > 0: first-order lag states
    tyre: TyreOptions = field(default_factory=TyreOptions)


def bicycle_state_names(params: BicycleParams, roll: bool = True) -> tuple[str, ...]:
    base = STATES_BICYCLE3 if roll else STATES_BICYCLE2
    return (*base, *STEER_STATES) if params.steer_lag_s > 0 else base


def _slip_angle(v_long: float, v_lat: float, floor: float) -> float:
    return -math.atan(v_lat / max(v_long, floor))


def _bicycle_eval(x, u, p: BicycleParams, roll: bool):
    """Derivatives and the per-axle signals of the bicycle models."""
    v = p.vehicle
    tyre = p.tyre
    xs = x.tolist() if hasattr(x, "tolist") else list(x)
    us = u.tolist() if hasattr(u, "tolist") else list(u)
    _, _, psi, vu, vw, om = xs[:6]
    i_steer = 8 if roll else 6
    lag = p.steer_lag_s > 0
    if lag:
        d_f, d_r = xs[i_steer], xs[i_steer + 1]
    else:
        d_f, d_r = us[0], us[1]
    ft_f, ft_r, f_dist, n_dist = us[2], us[3], us[4], us[5]

    m = v.mass_kg
    a, b = v.cg_to_front_m, v.cg_to_rear_m
    wb = a + b
    c_f, c_r = v.cornering_stiffness_front_n_per_rad, v.cornering_stiffness_rear_n_per_rad
    f_r = v.rolling_resistance
    cf, sf = math.cos(d_f), math.sin(d_f)
    cr, sr = math.cos(d_r), math.sin(d_r)

    # Axle velocities in the wheel frames (bicycle: both axles on the centre line).
    vyf, vyr = vw + a * om, vw - b * om
    long_f, lat_f = vu * cf + vyf * sf, -vu * sf + vyf * cf
    long_r, lat_r = vu * cr + vyr * sr, -vu * sr + vyr * cr
    beta_f = _slip_angle(long_f, lat_f, tyre.slip_speed_floor_mps)
    beta_r = _slip_angle(long_r, lat_r, tyre.slip_speed_floor_mps)
    fy_f, fy_r = c_f * beta_f, c_r * beta_r
    roll_f = math.tanh(long_f / tyre.rolling_speed_scale_mps)
    roll_r = math.tanh(long_r / tyre.rolling_speed_scale_mps)

    # Loads (4.12)-(4.13): N_f = N_f0 - k a_u, N_r = N_r0 + k a_u, k = M h'/L.
    weight = m * GRAVITY_MPS2
    n_f0, n_r0 = weight * b / wb, weight * a / wb
    k_load = m * v.cg_height_m / wb
    fu0 = (
        (ft_f - f_r * n_f0 * roll_f) * cf
        - fy_f * sf
        + (ft_r - f_r * n_r0 * roll_r) * cr
        - fy_r * sr
    )
    dfu_da = f_r * k_load * (roll_f * cf - roll_r * cr)
    a_u = fu0 / (m - dfu_da)
    n_f = max(n_f0 - k_load * a_u, 0.0)
    n_r = max(n_r0 + k_load * a_u, 0.0)
    code = tl.model_code(v.tyre_model)
    if code != tl.LINEAR:
        axles = (
            (cf, sf, ft_f, beta_f, c_f, roll_f, n_f0, -k_load),
            (cr, sr, ft_r, beta_r, c_r, roll_r, n_r0, k_load),
        )
        a_u, (n_f, n_r), (ft_f, ft_r), (fy_f, fy_r) = _bicycle_nonlinear_tyres(v, code, axles)
    elif tyre.saturate_lateral:
        a_u, (n_f, n_r), (fy_f, fy_r) = _friction_limited(
            m,
            f_r,
            v.tyre_friction_coefficient,
            [
                (cf, sf, ft_f, fy_f, roll_f, n_f0, -k_load),
                (cr, sr, ft_r, fy_r, roll_r, n_r0, k_load),
            ],
            a_u,
        )
    fx_f = ft_f - f_r * n_f * roll_f
    fx_r = ft_r - f_r * n_r * roll_r

    f_u = fx_f * cf - fy_f * sf + fx_r * cr - fy_r * sr  # (4.26)
    fw_f = fx_f * sf + fy_f * cf
    fw_r = fx_r * sr + fy_r * cr
    f_w = fw_f + fw_r + f_dist  # (4.27)
    n_z = a * fw_f - b * fw_r + n_dist  # (4.28)

    vu_dot = f_u / m + vw * om
    if roll:
        pr, phi = xs[6], xs[7]
        ms_h = v.sprung_mass_kg * v.roll_arm_m
        i_x = v.roll_inertia_kgm2
        # (4.27) and (4.29): M A_w + M_s h p' = F_w;  M_s h A_w + I_x p' = R.
        r_roll = (
            -v.roll_damping_nms_per_rad * pr
            + (ms_h * GRAVITY_MPS2 - v.roll_stiffness_nm_per_rad) * phi
        )
        det = m * i_x - ms_h * ms_h
        a_w = (i_x * f_w - ms_h * r_roll) / det
        p_dot = (m * r_roll - ms_h * f_w) / det
    else:
        a_w = f_w / m
    vw_dot = a_w - vu * om
    om_dot = n_z / v.yaw_inertia_kgm2

    cpsi, spsi = math.cos(psi), math.sin(psi)
    dx = [vu * cpsi - vw * spsi, vu * spsi + vw * cpsi, om, vu_dot, vw_dot, om_dot]
    if roll:
        dx += [p_dot, pr]
    if lag:
        dx += [(us[0] - d_f) / p.steer_lag_s, (us[1] - d_r) / p.steer_lag_s]
    aux = {
        "front_steer_rad": d_f,
        "rear_steer_rad": d_r,
        "lateral_accel_mps2": a_w,
        "wheel_speed_radps": (long_f / v.wheel_radius_m, long_r / v.wheel_radius_m),
        "wheel_load_n": (n_f, n_r),
        "slip_angle_rad": (beta_f, beta_r),
        "lateral_force_n": (fy_f, fy_r),
    }
    return np.array(dx), aux


def _tyre(v: Vehicle, code: int, beta, c, load, nominal, fx_slip):
    """One tyre of ``concic.dynamics.tyres``: (F_x, F_y) after the friction ellipse."""
    fy, peak = tl.lateral_force(
        code,
        float(beta),
        float(c),
        v.tyre_friction_coefficient,
        float(load),
        float(nominal),
        v.tyre_pacejka_shape,
        v.tyre_pacejka_curvature,
        v.tyre_peak_load_exponent,
        v.tyre_stiffness_load_exponent,
    )
    return tl.friction_ellipse(float(fx_slip), fy, v.tyre_longitudinal_peak_ratio * peak, peak)


_FIXED_POINT_ITERATIONS = 60


def _bicycle_nonlinear_tyres(v: Vehicle, code: int, axles):
    """a_u, loads, tractive efforts and side forces of the bicycle with a saturating tyre law.

    ``axles``: per axle ``(cos d, sin d, drive force, beta, C, rolling sign, N0, dN/da_u)``.
    """
    m, f_r = v.mass_kg, v.rolling_resistance
    a_u = 0.0
    for _ in range(_FIXED_POINT_ITERATIONS):
        loads, drives, sides, f_u = [], [], [], 0.0
        for cd, sd, ft, beta, c, rs, n0, n1 in axles:
            load = max(n0 + n1 * a_u, 0.0)
            fx, fy = _tyre(v, code, beta, c, load, n0, ft)
            f_u += (fx - f_r * load * rs) * cd - fy * sd
            loads.append(load)
            drives.append(fx)
            sides.append(fy)
        a_new = f_u / m
        done = abs(a_new - a_u) <= 1e-12 * (1.0 + abs(a_u))
        a_u = a_new
        if done:
            break
    return a_u, loads, drives, sides


def _four_wheel_nonlinear_tyres(p: FourWheelParams, beta, cd, sd, fx_slip, roll_sign, phi):
    """a_u, loads, slip forces and side forces of every contact with a saturating tyre law.

    Loads add the lateral transfer of the quasi-static roll balance about the CG,
    ``sum y_i N_i = -h' F_w,ground + M_s g h phi``, to the longitudinal transfer;
    the thesis neglects it, but a load-dependent tyre cannot (MuJoCo has it).
    """
    v = p.vehicle
    gravity_moment = v.sprung_mass_kg * GRAVITY_MPS2 * v.roll_arm_m * float(phi)
    law = np.array(
        [
            v.tyre_friction_coefficient,
            v.tyre_pacejka_shape,
            v.tyre_pacejka_curvature,
            v.tyre_peak_load_exponent,
            v.tyre_stiffness_load_exponent,
            v.tyre_longitudinal_peak_ratio,
            v.mass_kg,
            v.rolling_resistance,
            v.cg_height_m,
            gravity_moment,
        ]
    )
    fx = np.zeros(len(beta))
    fy = np.zeros(len(beta))
    load = np.zeros(len(beta))
    a_u = _four_wheel_tyre_solve(
        p.tyre_code,
        np.asarray(beta, dtype=float),
        p.stiffness,
        p.load_static_n,
        p.load_per_accel,
        p.load_per_roll_moment,
        np.asarray(fx_slip, dtype=float),
        np.asarray(roll_sign, dtype=float),
        np.asarray(cd, dtype=float),
        np.asarray(sd, dtype=float),
        law,
        fx,
        fy,
        load,
    )
    return a_u, load, fx, fy


@kernel(
    aot=(
        "i8, f8[::1], f8[::1], f8[::1], f8[::1], f8[:], f8[::1], f8[::1], f8[::1], "
        "f8[::1], f8[::1], f8[::1], f8[::1], f8[::1]"
    )
)
def _four_wheel_tyre_solve(
    code, beta, stiffness, n0, n1, n_roll, fx_slip, roll_sign, cd, sd, law, fx, fy, load
):
    """Fixed point of loads <-> forces (``_four_wheel_nonlinear_tyres``); fills fx, fy, load."""
    mu, shape, curv, p_exp, q_exp, long_ratio = law[0], law[1], law[2], law[3], law[4], law[5]
    m, f_r, h_cg, gravity_moment = law[6], law[7], law[8], law[9]
    a_u = 0.0
    f_w = 0.0
    for _ in range(_FIXED_POINT_ITERATIONS):
        f_u_new = 0.0
        f_w_new = 0.0
        for i in range(beta.shape[0]):
            load[i] = max(n0[i] + n1[i] * a_u + n_roll[i] * (gravity_moment - h_cg * f_w), 0.0)
            side, peak = tl.lateral_force(
                code, beta[i], stiffness[i], mu, load[i], n0[i], shape, curv, p_exp, q_exp
            )
            fx[i], fy[i] = tl.friction_ellipse(fx_slip[i], side, long_ratio * peak, peak)
            total_x = fx[i] - f_r * load[i] * roll_sign[i]
            f_u_new += total_x * cd[i] - fy[i] * sd[i]
            f_w_new += total_x * sd[i] + fy[i] * cd[i]
        a_new = f_u_new / m
        done = abs(a_new - a_u) <= 1e-12 * (1.0 + abs(a_u)) and abs(f_w_new - f_w) <= 1e-9 * (
            1.0 + abs(f_w)
        )
        a_u = a_new
        f_w = f_w_new
        if done:
            break
    return a_u


def _friction_limited(m, f_r, mu, wheels, a_u):
    """Forward acceleration, loads and side forces with ``|F_y,i| <= mu N_i``.

    ``wheels``: per wheel ``(cos d, sin d, drive force, linear side force, rolling sign,
    N0, dN/da_u)``. For a fixed set of saturated tyres the forward force is affine
    in a_u (loads are, and a saturated tyre's force is ``+/- mu N``), so each pass
    solves it exactly; the set is updated until it no longer changes.
    """
    for _ in range(8):
        loads = [max(n0 + n1 * a_u, 0.0) for *_, n0, n1 in wheels]
        c0 = c1 = 0.0
        for (cd, sd, fxd, fy, rs, n0, n1), load in zip(wheels, loads, strict=True):
            c0 += (fxd - f_r * n0 * rs) * cd
            c1 -= f_r * n1 * rs * cd
            if abs(fy) > mu * load:
                sign = math.copysign(mu, fy)
                c0 -= sign * n0 * sd
                c1 -= sign * n1 * sd
            else:
                c0 -= fy * sd
        a_new = c0 / (m - c1)
        done = abs(a_new - a_u) <= 1e-12 * (1.0 + abs(a_u))
        a_u = a_new
        if done:
            break
    loads = [max(n0 + n1 * a_u, 0.0) for *_, n0, n1 in wheels]
    side = [
        math.copysign(min(abs(w[3]), mu * load), w[3])
        for w, load in zip(wheels, loads, strict=True)
    ]
    return a_u, loads, side


def bicycle3(t: float, x, u, params: BicycleParams) -> np.ndarray:
    """Bicycle 3-DOF with roll (4.26)-(4.33): x per ``bicycle_state_names``, u per INPUTS_BICYCLE.

    ``M (V_u' - V_w Omega) = F_u``; ``M (V_w' + V_u Omega) + M_s h p' = F_w``;
    ``I_z Omega' = N``; ``I_x p' + M_s h (V_w' + V_u Omega) = -D_phi p + (M_s g h - K_phi) phi``.
    Drive forces are tractive efforts along each unit's heading (wheel frame).
    """
    return _bicycle_eval(x, u, params, roll=True)[0]


def bicycle2(t: float, x, u, params: BicycleParams) -> np.ndarray:
    """Bicycle 2-DOF (4.34)-(4.36): ``bicycle3`` without the roll states and terms."""
    return _bicycle_eval(x, u, params, roll=False)[0]


def bicycle3_outputs(t: float, x, u, params: BicycleParams) -> dict:
    """Per-axle signals (order ("front", "rear")) and steer angles, lateral acceleration."""
    return _bicycle_eval(x, u, params, roll=True)[1]


def bicycle2_outputs(t: float, x, u, params: BicycleParams) -> dict:
    return _bicycle_eval(x, u, params, roll=False)[1]


# --- four-wheel model (4.1)-(4.25) ---------------------------------------------


@dataclass(frozen=True, eq=False)
class FourWheelParams:
    """Parameters of ``four_wheel``: every contact of ``Vehicle.wheels()``.

    Assumptions beyond the thesis (it models four wheels on two axles; these
    are what the other layouts need):

    * Loads: the contacts are equal vertical springs under a rigid body, so
      the loads are the minimum-norm solution of vertical force, pitch moment
      (with the longitudinal transfer ``M a_u h'`` of (4.12)-(4.13)) and roll
      moment balance. On two axles of two wheels this is exactly (4.12)-(4.13);
      it also decides how much CONCIC III's casters carry. No lateral load
      transfer, as in the thesis.
    * Casters are ideal trailing swivel wheels: massless, with a frictionless
      swivel. Moment balance about the swivel axis then forces the caster's
      side force to zero (``trail * F_y = 0``), so a caster carries load and
      rolling resistance but never a side force, and its contact never slips
      sideways. Each caster has a swivel angle state gamma (body frame); the
      contact sits ``trail`` behind the pivot along the wheel heading, and its
      lateral no-slip condition ``v_lat - trail (Omega + gamma') = 0`` gives
      ``gamma' = v_lat / trail - Omega`` (v_lat: the pivot's velocity across
      the caster heading). Driving forward the swivel aligns with the pivot's
      velocity at rate ``V / trail``; reversing it flips round, as a real caster
      does. Loads and rolling resistance are applied at the pivot: a force
      along the heading has the same moment about the CG at the pivot and at
      the contact. With zero trail the casters are taken as always aligned
      (no states). ``Vehicle.caster_cornering_stiffness_n_per_rad`` is not used
      here (a free caster's side force is zero whatever its tyre stiffness).
    * Wheel inertia (``wheel_inertia=True``, (4.14)-(4.17)): every non-caster
      wheel has a spin state, ``J omega' = T - r F_x`` with the longitudinal
      slip force ``F_x = C_x kappa``, ``kappa = (r omega - v_long) /
      sqrt(v_long^2 + v_eps^2)`` (smooth and finite at standstill); rolling
      resistance acts on the body at the contact. Without wheel inertia
      ((4.22)-(4.25)) the tractive effort is ``T / r`` directly.
    """

    vehicle: Vehicle
    wheel_inertia: bool = True
    steer_lag_s: float = 0.0
    tyre: TyreOptions = field(default_factory=TyreOptions)

    def __post_init__(self) -> None:
        wheels = self.vehicle.wheels()
        v = self.vehicle
        caster = np.array([w.caster for w in wheels])
        set_ = object.__setattr__  # derived arrays of a frozen dataclass
        set_(self, "wheel_names", tuple(w.name for w in wheels))
        set_(self, "caster_mask", caster)
        set_(self, "x_m", np.array([w.x_m for w in wheels]))
        set_(self, "y_m", np.array([w.y_m for w in wheels]))
        set_(self, "radius_m", np.array([w.radius_m for w in wheels]))
        set_(self, "stiffness", np.array([w.cornering_stiffness_n_per_rad for w in wheels]))
        set_(self, "front", np.array([w.steered == "front" for w in wheels]))
        set_(self, "rear", np.array([w.steered == "rear" for w in wheels]))
        set_(self, "driven", np.flatnonzero([w.driven for w in wheels]))
        set_(self, "spinning", np.flatnonzero(~caster) if self.wheel_inertia else np.array([], int))
        swivel = v.caster_trail_m > 0
        set_(self, "casters", np.flatnonzero(caster) if swivel else np.array([], int))
        set_(self, "aligned_casters", np.array([], int) if swivel else np.flatnonzero(caster))
        # Torque per spinning wheel: which input drives it (-1: none).
        torque_of = {int(w): k for k, w in enumerate(self.driven)}
        set_(
            self, "spin_torque_index", np.array([torque_of.get(int(w), -1) for w in self.spinning])
        )
        pinv = tl.load_split(v)
        set_(self, "load_static_n", pinv[:, 0] * v.weight_n)
        set_(self, "load_per_accel", -pinv[:, 1] * v.mass_kg * v.cg_height_m)
        set_(self, "load_per_roll_moment", pinv[:, 2])  # dN_i / d(sum y N)
        set_(self, "tyre_code", tl.model_code(v.tyre_model))


def four_wheel_state_names(p: FourWheelParams) -> tuple[str, ...]:
    names = list(STATES_BICYCLE3)
    names += [f"wheel_speed_radps/{p.wheel_names[i]}" for i in p.spinning]
    names += [f"caster_angle_rad/{p.wheel_names[i]}" for i in p.casters]
    if p.steer_lag_s > 0:
        names += STEER_STATES
    return tuple(names)


def four_wheel_input_names(p: FourWheelParams) -> tuple[str, ...]:
    torques = [f"drive_torque_nm/{p.wheel_names[i]}" for i in p.driven]
    return ("front_steer_rad", "rear_steer_rad", *torques, *DISTURBANCE_INPUTS)


def _four_wheel_eval(x, u, p: FourWheelParams):
    v, tyre = p.vehicle, p.tyre
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    psi, vu, vw, om, pr, phi = x[I_PSI], x[I_VU], x[I_VW], x[I_OMEGA], x[I_P], x[I_PHI]
    n_spin, n_cast = len(p.spinning), len(p.casters)
    spin = x[8 : 8 + n_spin]
    gamma = x[8 + n_spin : 8 + n_spin + n_cast]
    lag = p.steer_lag_s > 0
    i_steer = 8 + n_spin + n_cast
    d_f, d_r = (x[i_steer], x[i_steer + 1]) if lag else (u[0], u[1])
    n_drv = len(p.driven)
    torques = u[2 : 2 + n_drv]
    f_dist, n_dist = u[2 + n_drv], u[3 + n_drv]

    vcu = vu - p.y_m * om  # contact (or pivot) velocity, body axes
    vcw = vw + p.x_m * om
    delta = np.where(p.front, d_f, np.where(p.rear, d_r, 0.0))
    delta[p.casters] = gamma
    if len(p.aligned_casters):
        delta[p.aligned_casters] = np.arctan2(vcw, vcu)[p.aligned_casters]
    cd, sd = np.cos(delta), np.sin(delta)
    v_long = vcu * cd + vcw * sd
    v_lat = -vcu * sd + vcw * cd
    beta = -np.arctan(v_lat / np.maximum(v_long, tyre.slip_speed_floor_mps))
    # A free caster's contact never slips sideways and carries no side force
    # (see FourWheelParams); its pivot's misalignment only drives gamma.
    beta[p.caster_mask] = 0.0
    fy = p.stiffness * beta
    roll_sign = np.tanh(v_long / tyre.rolling_speed_scale_mps)

    fx_drive = np.zeros(len(delta))
    if p.wheel_inertia:
        vl = v_long[p.spinning]
        kappa = (p.radius_m[p.spinning] * spin - vl) / np.sqrt(
            vl * vl + tyre.longitudinal_slip_speed_mps**2
        )
        fx_drive[p.spinning] = tyre.longitudinal_stiffness_ratio * p.stiffness[p.spinning] * kappa
    else:
        fx_drive[p.driven] = torques / p.radius_m[p.driven]

    # Loads N = N0 + N1 a_u, affine in a_u through the rolling resistance: solve exactly.
    m, f_r = v.mass_kg, v.rolling_resistance
    n0, n1 = p.load_static_n, p.load_per_accel
    fu0 = np.sum((fx_drive - f_r * n0 * roll_sign) * cd - fy * sd)
    dfu_da = -f_r * np.sum(n1 * roll_sign * cd)
    a_u = fu0 / (m - dfu_da)
    load = np.maximum(n0 + n1 * a_u, 0.0)
    if p.tyre_code != tl.LINEAR:
        a_u, load, fx_drive, fy = _four_wheel_nonlinear_tyres(
            p, beta, cd, sd, fx_drive, roll_sign, phi
        )
    elif tyre.saturate_lateral:
        wheels = list(zip(cd, sd, fx_drive, fy, roll_sign, n0, n1, strict=True))
        a_u, load_l, fy_l = _friction_limited(m, f_r, v.tyre_friction_coefficient, wheels, a_u)
        load, fy = np.array(load_l), np.array(fy_l)
    fx = fx_drive - f_r * load * roll_sign
    fu_i = fx * cd - fy * sd
    fw_i = fx * sd + fy * cd
    f_u = float(np.sum(fu_i))  # (4.1) / (4.22)
    f_w = float(np.sum(fw_i)) + f_dist  # (4.2) / (4.23)
    n_z = float(np.sum(p.x_m * fw_i - p.y_m * fu_i)) + n_dist  # (4.3) / (4.24)

    ms_h, i_x = v.sprung_mass_kg * v.roll_arm_m, v.roll_inertia_kgm2
    r_roll = (
        -v.roll_damping_nms_per_rad * pr + (ms_h * GRAVITY_MPS2 - v.roll_stiffness_nm_per_rad) * phi
    )
    det = m * i_x - ms_h * ms_h
    a_w = (i_x * f_w - ms_h * r_roll) / det  # (4.2)+(4.4) solved for V_w' + V_u Omega and p'
    p_dot = (m * r_roll - ms_h * f_w) / det

    parts = [
        np.array(
            [
                vu * math.cos(psi) - vw * math.sin(psi),
                vu * math.sin(psi) + vw * math.cos(psi),
                om,
                f_u / m + vw * om,
                a_w - vu * om,
                n_z / v.yaw_inertia_kgm2,
                p_dot,
                pr,
            ]
        )
    ]
    if n_spin:
        t_spin = np.where(
            p.spin_torque_index >= 0, torques[np.maximum(p.spin_torque_index, 0)], 0.0
        )
        parts.append(
            (t_spin - p.radius_m[p.spinning] * fx_drive[p.spinning]) / v.wheel_inertia_kgm2
        )
    if n_cast:
        parts.append(v_lat[p.casters] / v.caster_trail_m - om)
    if lag:
        parts.append(np.array([(u[0] - d_f) / p.steer_lag_s, (u[1] - d_r) / p.steer_lag_s]))
    wheel_speed = v_long / p.radius_m
    wheel_speed[p.spinning] = spin
    aux = {
        "front_steer_rad": float(d_f),
        "rear_steer_rad": float(d_r),
        "lateral_accel_mps2": a_w,
        "wheel_speed_radps": tuple(wheel_speed),
        "wheel_load_n": tuple(load),
        "slip_angle_rad": tuple(beta),
        "lateral_force_n": tuple(fy),
    }
    return np.concatenate(parts), aux


def four_wheel(t: float, x, u, params: FourWheelParams) -> np.ndarray:
    """Four-wheel (every contact) 3-DOF model with roll, (4.1)-(4.21) or (4.22)-(4.25).

    x per ``four_wheel_state_names(params)``, u per ``four_wheel_input_names``.
    ``params.wheel_inertia`` selects the model with wheel spin inertia
    (4.1)-(4.21) or without it (4.22)-(4.25). Body equations as ``bicycle3``,
    with each contact's forces resolved through its own steer angle and its
    own position, slip angle ``beta_i = delta_i - atan2(V_w + x_i Omega,
    V_u - y_i Omega)`` (4.9)-(4.10), (4.20)-(4.21).
    """
    return _four_wheel_eval(x, u, params)[0]


def four_wheel_outputs(t: float, x, u, params: FourWheelParams) -> dict:
    """Per-contact signals in ``Vehicle.wheels()`` order, steer angles, lateral acceleration."""
    return _four_wheel_eval(x, u, params)[1]


# --- python-control views --------------------------------------------------------


def bicycle_iosystem(params: BicycleParams, roll: bool = True):
    """``bicycle3`` (or ``bicycle2``) as a python-control ``NonlinearIOSystem``.

    Outputs are the states, so ``control.linearize`` gives (A, B) directly.
    """
    import control  # the pure functions above do not need python-control

    f = bicycle3 if roll else bicycle2
    states = list(bicycle_state_names(params, roll))
    return control.nlsys(
        lambda t, x, u, _: f(t, x, u, params),
        None,
        states=states,
        inputs=list(INPUTS_BICYCLE),
        outputs=states,
        name="bicycle3" if roll else "bicycle2",
    )


def four_wheel_iosystem(params: FourWheelParams):
    """``four_wheel`` as a python-control ``NonlinearIOSystem`` (outputs = states)."""
    import control

    states = list(four_wheel_state_names(params))
    return control.nlsys(
        lambda t, x, u, _: four_wheel(t, x, u, params),
        None,
        states=states,
        inputs=list(four_wheel_input_names(params)),
        outputs=states,
        name="four_wheel",
    )
