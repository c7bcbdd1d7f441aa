"""Vehicle -> MjModel: load the layout's MJCF template and write the Vehicle's numbers into it.

The MJCF files under ``models/<layout>/`` hold the structure (bodies, joints,
default classes, actuators, sensors, the ``home`` keyframe); they are composed
from the shared parts in ``models/parts/`` by ``concic.plants.mujoco.compose`` (PyMJCF)
and committed. This module rewrites every mass, inertia, position, size and
gain from the ``Vehicle`` dataclass with ``mujoco.MjSpec``, so the simulation
and the analytical models share one source of truth.
``models/concic3/README.md`` gives the mapping.

Why MjSpec and not PyMJCF for this pass: it runs for every plant, edits the
template in place and compiles it without an XML round trip, and the contact
equalisation below needs a compiled model's ``body_invweight0`` between two
edits, which MjSpec gives by compiling the same spec twice.

Mass split (thesis 4.1-4.4 treat the vehicle as a sprung body rolling about a
roll axis on an unsprung base): the sprung body carries ``sprung_mass_kg`` with
its CG ``roll_arm_m`` above the roll hinge; the base plus wheel parts carry the
rest. Both the sprung CG and the total CG sit at ``cg_height_m`` above the
ground, at the base frame's origin, so the base frame's origin *is* the
vehicle's CG at zero roll (the reference point of the analytical models).

Contact compliance: CONCIC III and the diffdrive layout stand on four
contacts, so their static loads are statically indeterminate and follow the
contacts' compliance. MuJoCo's soft contacts scale their regularisation
with each body's ``invweight0``, which would let the light caster wheels
carry a share set by their inertia (about 7 % each instead of 25 %). The
builder instead gives every tyre the same vertical compliance: constant
impedance, the tyre's ``solref`` dominating the floor's (``solmix``), and a
time constant scaled by ``sqrt(invweight0_max / invweight0)``. The loads are
then those of equal vertical springs under a rigid body (the minimum-norm
load split), the assumption ``concic.dynamics.nonlinear.FourWheelParams``
makes too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from concic.core.errors import InputError
from concic.core.resources import models_dir
from concic.vehicles import Layout, Vehicle, WheelSpec

MODELS_DIR = models_dir()

TEMPLATES: dict[Layout, str] = {
    Layout.DOUBLE_STEER: "concic3",
    Layout.TRICYCLE: "tricycle",
    Layout.DIFFDRIVE: "diffdrive",
}

# Wheel-part mass fractions of the unsprung mass, and geometry ratios; design choices of
# this model (the thesis gives none), documented in models/concic3/README.md.
_UNIT_MASS_FRACTION = 0.03  # steering motor + fork of a steer-drive unit
_WHEEL_MASS_FRACTION_MAX = 0.10  # cap on a drive wheel's mass (from 2 J / r^2, solid disc)
_CASTER_WHEEL_MASS_FRACTION = 0.02
_CASTER_FORK_MASS_FRACTION = 0.01
_TYRE_HALF_WIDTH_PER_RADIUS = 0.27
_STEER_ARMATURE_FACTOR = 10.0  # reflected steering-motor inertia, in units of the unit's own
# Bandwidth of the position servo behind the tau filter: its critically damped pair adds
# 2/omega of delay (2 ms); omega * dt <= 1 keeps the explicit stiffness term stable.
_STEER_SERVO_RAD_PER_S = 1000.0
_SWIVEL_ARMATURE_KGM2 = 0.003  # caster swivel bearing + stem: keeps the swivel mode slow
_CONTACT_TIMECONST_S = 0.005  # stiffest tyre contact (the lightest wheel body's)
_CONTACT_IMPEDANCE = 0.9  # constant, so every contact is a linear spring-damper


@dataclass(frozen=True)
class WheelParts:
    """Names of one wheel's MJCF elements (naming rule of the templates)."""

    name: str
    carrier_body: str  # body the wheel hinge hangs on: unit, fork or base
    wheel_body: str
    spin_joint: str
    steer_joint: str | None  # steering hinge of a steer unit
    swivel_joint: str | None  # caster swivel
    tyre_geom: str
    load_sensor: str
    contact_site: str

    @classmethod
    def of(cls, wheel: WheelSpec) -> WheelParts:
        n = wheel.name
        if wheel.caster:
            carrier = f"{n}_fork"
        elif wheel.steered is not None:
            carrier = f"{n}_unit"
        else:
            carrier = "base"
        return cls(
            name=n,
            carrier_body=carrier,
            wheel_body=f"{n}_wheel",
            spin_joint=f"{n}_wheel",
            steer_joint=f"{n}_steer" if wheel.steered is not None and not wheel.caster else None,
            swivel_joint=f"{n}_swivel" if wheel.caster else None,
            tyre_geom=f"{n}_tyre",
            load_sensor=f"{n}_load",
            contact_site=f"{n}_contact",
        )


@dataclass(frozen=True)
class WheelDesign:
    """Mass properties the builder gave one wheel (needed by the tyre model)."""

    parts: WheelParts
    spec: WheelSpec
    wheel_mass_kg: float
    spin_inertia_kgm2: float
    carrier_mass_kg: float
    swivel_inertia_kgm2: float  # casters: inertia of fork + wheel about the swivel axis
    contact_x_m: float  # body-frame contact point at home (casters trail behind the swivel)
    contact_y_m: float


def template_path(vehicle: Vehicle) -> Path:
    if vehicle.layout not in TEMPLATES:
        raise InputError(
            f"vehicle {vehicle.name!r}",
            "layout",
            f"no MuJoCo model for layout {vehicle.layout!s}; "
            f"models exist for {', '.join(str(k) for k in TEMPLATES)}",
        )
    return MODELS_DIR / TEMPLATES[vehicle.layout] / "scene.xml"


def wheel_designs(vehicle: Vehicle) -> tuple[WheelDesign, ...]:
    """Mass split of the wheel parts, from the Vehicle (see module docstring)."""
    unsprung = vehicle.unsprung_mass_kg
    out = []
    for w in vehicle.wheels():
        parts = WheelParts.of(w)
        if w.caster:
            m_w = _CASTER_WHEEL_MASS_FRACTION * unsprung
            j = 0.5 * m_w * w.radius_m**2
            m_c = _CASTER_FORK_MASS_FRACTION * unsprung
            t = vehicle.caster_trail_m
            fork_izz = m_c * (0.5 * t) ** 2 + 1e-4 * m_c
            swivel = fork_izz + 0.5 * j + m_w * t * t + _SWIVEL_ARMATURE_KGM2
            cx = w.x_m - t
        else:
            j = vehicle.wheel_inertia_kgm2
            m_w = min(2.0 * j / w.radius_m**2, _WHEEL_MASS_FRACTION_MAX * unsprung)
            m_c = _UNIT_MASS_FRACTION * unsprung if w.steered is not None else 0.0
            swivel = 0.0
            cx = w.x_m
        out.append(WheelDesign(parts, w, m_w, j, m_c, swivel, cx, w.y_m))
    return tuple(out)


def _check(vehicle: Vehicle, ok: bool, field: str, message: str) -> None:
    if not ok:
        raise InputError(f"vehicle {vehicle.name!r}", field, message)


def _set_inertial(body, mass: float, pos, diag) -> None:
    body.explicitinertial = True
    body.mass = float(mass)
    body.ipos = np.asarray(pos, dtype=float)
    body.iquat = np.array([1.0, 0.0, 0.0, 0.0])
    body.inertia = np.asarray(diag, dtype=float)


def build_spec(vehicle: Vehicle, physics_dt_s: float = 0.001) -> tuple[mujoco.MjSpec, tuple]:
    """The layout's template with every number taken from ``vehicle``."""
    spec = mujoco.MjSpec.from_file(str(template_path(vehicle)))
    spec.option.timestep = physics_dt_s
    v = vehicle
    h_cg, h_roll = v.cg_height_m, v.roll_arm_m
    m_s = v.sprung_mass_kg
    designs = wheel_designs(v)

    # --- wheel parts: positions in the base frame (origin at the CG, h_cg above ground) -------
    parts_mass = 0.0
    parts_moment = np.zeros(3)
    parts_izz = 0.0  # about the vertical axis through the CG, steering straight
    for wd in designs:
        w, p = wd.spec, wd.parts
        r = w.radius_m
        centre_z = r - h_cg
        tyre = spec.geom(p.tyre_geom)
        tyre.size = np.array([r, _TYRE_HALF_WIDTH_PER_RADIUS * r, 0.0])
        spec.site(p.contact_site).size = np.array([1.3 * r, 0.0, 0.0])
        wheel = spec.body(p.wheel_body)
        j_side = 0.5 * wd.spin_inertia_kgm2
        _set_inertial(wheel, wd.wheel_mass_kg, (0, 0, 0), (j_side, wd.spin_inertia_kgm2, j_side))
        if w.caster:
            t = v.caster_trail_m
            fork = spec.body(p.carrier_body)
            fork.pos = np.array([w.x_m, w.y_m, centre_z])
            wheel.pos = np.array([-t, 0.0, 0.0])
            m_c = wd.carrier_mass_kg
            _set_inertial(fork, m_c, (-0.5 * t, 0, 0.5 * r), (1e-4 * m_c,) * 3)
            spec.joint(p.swivel_joint).armature = _SWIVEL_ARMATURE_KGM2
            stem = spec.geom(f"{w.name}_stem")
            stem.fromto = np.array([0.0, 0.0, 1.2 * r, -t, 0.0, 0.0])
            pieces = [(m_c, (w.x_m - 0.5 * t, w.y_m, centre_z + 0.5 * r), 1e-4 * m_c)]
            pieces.append((wd.wheel_mass_kg, (w.x_m - t, w.y_m, centre_z), j_side))
        elif w.steered is not None:
            unit = spec.body(p.carrier_body)
            unit.pos = np.array([w.x_m, w.y_m, centre_z])
            m_c = wd.carrier_mass_kg
            unit_i = m_c * (0.6 * r) ** 2
            _set_inertial(unit, m_c, (0, 0, 0.8 * r), (unit_i,) * 3)
            motor = spec.geom(f"{w.name}_motor")
            motor.size = np.array([0.4 * r, 0.5 * r, 0.0])
            motor.pos = np.array([0.0, 0.0, 1.6 * r])
            steer_own = unit_i + j_side
            armature = _STEER_ARMATURE_FACTOR * steer_own
            joint = spec.joint(p.steer_joint)
            joint.armature = armature
            joint.range = np.array([-1.05 * v.max_steer_rad, 1.05 * v.max_steer_rad])
            pieces = [(m_c, (w.x_m, w.y_m, centre_z + 0.8 * r), unit_i)]
            pieces.append((wd.wheel_mass_kg, (w.x_m, w.y_m, centre_z), j_side))
            _set_steer_actuator(spec.actuator(p.steer_joint), v, steer_own + armature, physics_dt_s)
        else:
            wheel.pos = np.array([w.x_m, w.y_m, centre_z])
            pieces = [(wd.wheel_mass_kg, (w.x_m, w.y_m, centre_z), j_side)]
        for mass, pos, izz in pieces:
            parts_mass += mass
            parts_moment += mass * np.asarray(pos)
            parts_izz += izz + mass * (pos[0] ** 2 + pos[1] ** 2)
        if w.driven:
            _set_drive_actuator(spec.actuator(p.spin_joint), v)

    # --- base (unsprung frame) and sprung body ----------------------------------------------
    m_base = v.mass_kg - m_s - parts_mass
    _check(
        v,
        m_base > 0.05 * max(v.unsprung_mass_kg, 1e-9),
        "sprung_mass_kg",
        f"leaves {v.unsprung_mass_kg:g} kg unsprung, too little for the wheel parts "
        f"({parts_mass:.3g} kg); must be < {v.mass_kg - 1.06 * parts_mass:.4g}",
    )
    base_com = -parts_moment / m_base  # total CG at the base origin
    remaining_izz = v.yaw_inertia_kgm2 - parts_izz - m_base * (base_com[0] ** 2 + base_com[1] ** 2)
    _check(
        v,
        remaining_izz > 0.0,
        "yaw_inertia_kgm2",
        f"must exceed the wheel parts' share {v.yaw_inertia_kgm2 - remaining_izz:.4g} kg m^2",
    )
    izz_sprung = remaining_izz * m_s / (m_s + m_base)
    izz_base = remaining_izz - izz_sprung
    ixx_sprung = v.roll_inertia_kgm2 - m_s * h_roll**2  # I_x is about the roll axis (4.4)
    _check(
        v,
        ixx_sprung > 0.0,
        "roll_inertia_kgm2",
        f"must exceed M_s h^2 = {m_s * h_roll**2:.4g} kg m^2 (inertia about the roll axis)",
    )
    base = spec.body("base")
    base.pos = np.array([0.0, 0.0, h_cg])
    _set_inertial(base, m_base, base_com, (izz_base,) * 3)
    chassis = spec.geom("chassis")
    chassis.size = np.array([0.45 * v.body_length_m, 0.43 * v.body_width_m, 0.01])
    chassis.pos = np.array([0.0, 0.0, -h_roll])
    sprung = spec.body("sprung")
    sprung.pos = np.array([0.0, 0.0, -h_roll])
    iyy_sprung = max(ixx_sprung, izz_sprung)  # keeps the triangle inequality for any input
    _set_inertial(sprung, m_s, (0, 0, h_roll), (ixx_sprung, iyy_sprung, izz_sprung))
    roll = spec.joint("roll")
    roll.stiffness[0] = v.roll_stiffness_nm_per_rad
    roll.damping[0] = v.roll_damping_nms_per_rad
    half = np.array([0.5 * v.body_length_m, 0.5 * v.body_width_m, 0.5 * v.body_height_m])
    for name in ("shell", "shell_collision"):
        g = spec.geom(name)
        g.size = half
        # shell centred at the CG height: it reaches the floor only if the body rolls over
        g.pos = np.array([0.0, 0.0, h_roll])
    _equalise_contact_compliance(spec, designs)
    return spec, designs


def _equalise_contact_compliance(spec: mujoco.MjSpec, designs: tuple[WheelDesign, ...]) -> None:
    """Same vertical compliance at every tyre (module docstring): solref ~ sqrt(invweight0)."""
    probe = spec.compile()
    invweight = np.array(
        [probe.body_invweight0[probe.body(wd.parts.wheel_body).id][0] for wd in designs]
    )
    imp = _CONTACT_IMPEDANCE
    for wd, inv_w in zip(designs, invweight, strict=True):
        tyre = spec.geom(wd.parts.tyre_geom)
        tyre.solref = np.array([_CONTACT_TIMECONST_S * math.sqrt(invweight.max() / inv_w), 1.0])
        tyre.solimp = np.array([imp, imp, 0.001, 0.5, 2.0])
        tyre.solmix = 1e6  # the tyre's parameters, not the floor's, define the contact


def _set_steer_actuator(act, v: Vehicle, inertia_kgm2: float, dt_s: float) -> None:
    """Position servo behind MuJoCo's exact first-order filter: delta follows tau (6.24)."""
    omega = min(_STEER_SERVO_RAD_PER_S, 1.0 / dt_s)
    kp = inertia_kgm2 * omega**2
    kv = 2.0 * inertia_kgm2 * omega
    act.gainprm[0] = kp
    act.biasprm[0:3] = [0.0, -kp, -kv]
    act.ctrlrange = np.array([-v.max_steer_rad, v.max_steer_rad])
    act.ctrllimited = True
    if v.steer_lag_s > 0.0:
        act.dyntype = mujoco.mjtDyn.mjDYN_FILTEREXACT
        act.dynprm[0] = v.steer_lag_s
    else:
        act.dyntype = mujoco.mjtDyn.mjDYN_NONE


def max_drive_torque_nm(v: Vehicle) -> float:
    """Motor limit: enough to spin a wheel carrying the whole weight at friction mu."""
    return v.tyre_friction_coefficient * v.weight_n * v.wheel_radius_m


def _set_drive_actuator(act, v: Vehicle) -> None:
    t_max = max_drive_torque_nm(v)
    act.ctrlrange = np.array([-t_max, t_max])
    act.forcerange = np.array([-t_max, t_max])
    act.ctrllimited = True
    act.forcelimited = True


def compile_model(vehicle: Vehicle, physics_dt_s: float = 0.001):
    """Compile the vehicle's model and settle it on the ground into the ``home`` keyframe.

    Returns ``(model, designs)``. Settling (1 s, frictionless, no tyre forces) finds the
    static sinkage so that a reset starts without a vertical bounce.
    """
    if not (physics_dt_s > 0.0 and math.isfinite(physics_dt_s) and physics_dt_s <= 0.01):
        raise InputError("plant", "physics_dt_s", f"must be in (0, 0.01] s, got {physics_dt_s!r}")
    spec, designs = build_spec(vehicle, physics_dt_s)
    model = spec.compile()
    key = model.key("home").id
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, key)
    data.qpos[2] = vehicle.cg_height_m
    n_settle = round(1.0 / physics_dt_s)
    mujoco.mj_step(model, data, nstep=n_settle)
    settled = data.qpos.copy()
    settled[0:2] = 0.0
    # keep the settled height, pitch and roll; drop any yaw and drift
    model.key_qpos[key] = settled
    return model, designs
