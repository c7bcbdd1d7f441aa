"""The vehicle's visual geoms for the 3D view: read from the compiled MJCF, drawn in rerun.

Every visual geom of the model (group 2, and the tyre cylinders) is attached to
the recording frame that moves like the MuJoCo body carrying it:

* ``vehicle``: the base (yaw and position only, e.g. the chassis plate);
* ``body``: the sprung body on the roll hinge (the shell);
* ``carrier/<wheel>``: a steering unit or caster fork (steers or swivels);
* ``spin/<wheel>``: the wheel itself (also spins about its axle).

Poses are taken at the model's reference posture (``qpos0``: upright, unrolled,
wheels straight, no spin), where every frame is axis-aligned, so a geom's pose
in its frame is its world pose less the frame's origin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

VISUAL_GROUP = 2


@dataclass(frozen=True)
class VisualGeom:
    name: str
    frame: str  # "vehicle", "body", "carrier/<wheel>" or "spin/<wheel>"
    kind: str  # "box", "cylinder", "capsule", "sphere", "ellipsoid"
    size: tuple[float, float, float]  # MuJoCo's geom_size
    pos_m: tuple[float, float, float]  # in the frame
    quat_xyzw: tuple[float, float, float, float]
    rgba: tuple[float, float, float, float]


def frame_of_bodies(model, wheel_bodies: dict[str, int]) -> dict[int, str]:
    """The recording frame of each vehicle body (by id), from the kinematic tree."""
    import mujoco

    sprung = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "sprung")
    base = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "base")
    frames: dict[int, str] = {}
    for wheel, body in wheel_bodies.items():
        frames[body] = f"spin/{wheel}"
        parent = int(model.body_parentid[body])
        if parent not in (base, sprung):  # a steering unit or fork, not a fixed axle's body
            frames[parent] = f"carrier/{wheel}"
    for body in range(1, model.nbody):
        if body in frames:
            continue
        chain, b = [], body
        while b > 0 and b not in frames and b != sprung:
            chain.append(b)
            b = int(model.body_parentid[b])
        frame = frames.get(b, "body" if b == sprung else "vehicle")
        for c in chain:
            frames[c] = frame
        frames.setdefault(body, frame)
    if sprung >= 0:
        frames[sprung] = "body"
    return frames


def visual_geoms(model, data, origins: dict[str, np.ndarray], tyres: dict[str, int]):
    """The model's visual geoms with their poses in their frames (see the module docstring).

    ``data`` holds the kinematics at ``qpos0``; ``origins`` gives each frame's world origin
    there; ``tyres`` the tyre geom of each wheel (collision geoms, drawn as the wheel).
    """
    import mujoco

    kinds = {
        int(mujoco.mjtGeom.mjGEOM_BOX): "box",
        int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder",
        int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsule",
        int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere",
        int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoid",
    }
    wheel_bodies = {w: int(model.geom_bodyid[g]) for w, g in tyres.items()}
    frames = frame_of_bodies(model, wheel_bodies)
    tyre_ids = set(tyres.values())
    out = []
    for g in range(model.ngeom):
        if int(model.geom_group[g]) != VISUAL_GROUP and g not in tyre_ids:
            continue
        kind = kinds.get(int(model.geom_type[g]))
        body = int(model.geom_bodyid[g])
        if kind is None or body not in frames:
            continue  # meshes and planes are not drawn (the shipped models have none)
        frame = frames[body]
        quat_wxyz = np.zeros(4)
        mujoco.mju_mat2Quat(quat_wxyz, data.geom_xmat[g])
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}"
        out.append(
            VisualGeom(
                name=name,
                frame=frame,
                kind=kind,
                size=tuple(float(v) for v in model.geom_size[g]),
                pos_m=tuple(float(v) for v in data.geom_xpos[g] - origins[frame]),
                quat_xyzw=(*(float(v) for v in quat_wxyz[1:]), float(quat_wxyz[0])),
                rgba=tuple(float(v) for v in model.geom_rgba[g]),
            )
        )
    return tuple(out)


def log_visual_geom(rec, rr, entity: str, geom: VisualGeom) -> None:
    """One geom as a static rerun primitive at its pose. Translucent geoms (the shell) are
    drawn as wireframes so the wheels and units inside stay visible."""
    color = tuple(round(255 * c) for c in geom.rgba[:3])
    fill = "solid" if geom.rgba[3] >= 0.99 else "majorwireframe"
    rec.log(
        entity,
        rr.Transform3D(translation=geom.pos_m, quaternion=geom.quat_xyzw),
        static=True,
    )
    sx, sy, sz = geom.size
    if geom.kind == "box":
        shape = rr.Boxes3D(half_sizes=[(sx, sy, sz)], colors=[color], fill_mode=fill)
    elif geom.kind == "cylinder":  # MuJoCo and rerun cylinders both run along local z
        shape = rr.Cylinders3D(lengths=[2 * sy], radii=[sx], colors=[color], fill_mode=fill)
    elif geom.kind == "capsule":  # rerun's capsule starts at its origin and runs along +z
        shape = rr.Capsules3D(
            lengths=[2 * sy], radii=[sx], translations=[(0.0, 0.0, -sy)], colors=[color]
        )
    elif geom.kind == "sphere":
        shape = rr.Ellipsoids3D(half_sizes=[(sx, sx, sx)], colors=[color], fill_mode=fill)
    else:
        shape = rr.Ellipsoids3D(half_sizes=[(sx, sy, sz)], colors=[color], fill_mode=fill)
    rec.log(entity, shape, static=True)
