"""Compose the layouts' MJCF files from the shared parts in ``models/parts/`` with PyMJCF.

``models/parts/`` holds one MJCF file per shared piece: ``defaults.xml`` (compiler,
option, default classes), ``chassis.xml`` (base on a free joint, roll hinge, sprung
body, IMU site and sensors), ``steer_unit.xml``, ``caster.xml``, ``drive_wheel.xml``
and ``floor.xml`` (floor, light, sky). Each opens on its own in MuJoCo.

A layout is composed from its preset's ``Vehicle.wheels()``, the list the plant and the
analytical models use: a caster part for a caster, a steer-drive unit for a steered
wheel (the steering half ``steer_unit.xml`` holding a drive wheel), a drive wheel
otherwise; a wheel that is not driven gets the ``spin`` class and no motor. Each part
is read with ``dm_control.mjcf.from_path``, placed (its root at ``(x, y, r - h')`` in
the base frame) through element attributes, and its elements are copied under the base
with the wheel's name as prefix (``front`` + ``unit`` -> ``front_unit``), the naming
rule ``concic.plants.mujoco.model.WheelParts`` encodes.

Why a copy and not ``mjcf`` ``attach``: ``attach`` scopes every name as ``part/name``
and adds an attachment-frame body per part, so the bodies, joints, actuators and
sensors would not keep the names the plant, the recording and the tests look up,
and every layout would carry extra massless bodies.

The output, ``models/<name>/<name>.xml`` (the vehicle) and ``models/<name>/scene.xml``
(floor + ``<include>`` of the vehicle), is committed so MuJoCo users can open a scene
directly (menagerie style); ``tests/test_compose.py`` fails when it differs from a
fresh composition. ``concic.plants.mujoco.model`` then rewrites the numbers for any vehicle.

    python -m concic.plants.mujoco.compose --write   # regenerate the committed files
    python -m concic.plants.mujoco.compose --check   # exit 1 when a committed file is stale
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

from concic.plants.mujoco.model import MODELS_DIR, TEMPLATES
from concic.vehicles import PRESETS, Vehicle, WheelSpec

if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    # headless: keep dm_control from probing GLFW (and warning) at import
    os.environ["MUJOCO_GL"] = "disable"

from dm_control import mjcf
from lxml import etree

PARTS_DIR = MODELS_DIR / "parts"
PART_TOP_CLASS = "vehicle"  # the parts' top default class; renamed to the layout's name
_PRECISION = 6  # significant digits written; the template numbers are rewritten anyway
# Actuators grouped by kind (steering servos, then drive motors) whatever the wheel order.
_ACTUATOR_ORDER = ("position", "motor")

_ABOUT = {
    "concic3": (
        'CONCIC III (Mehrabi, "Path Tracking Control of Automated Vehicles"), '
        "double-steering AGV:\n     fore and aft steer-drive units, two side casters."
    ),
    "tricycle": (
        "CONCIC III in tricycle form (thesis 7.2): steered fore unit, two fixed driven aft wheels."
    ),
    "diffdrive": (
        "Differential drive (CONCIC II layout, thesis 7.4): driven side wheels, fore and "
        "aft casters."
    ),
}
_GENERATED = (
    "GENERATED from models/parts/*.xml by concic.plants.mujoco.compose (write mode): edit the\n"
    "     parts or concic/plants/mujoco/compose.py and regenerate, not this file\n"
    "     (tests/test_compose.py). Template: the numbers are the {name} preset's (an ASSUMED\n"
    "     parameter set); concic.plants.mujoco.model rewrites every mass, inertia, position,\n"
    "     size and gain from the Vehicle dataclass, so this file serves any {layout} vehicle\n"
    "     file.\n"
    "     Frames: base origin at the vehicle's CG at zero roll, U = +x forward, W = +y left."
)


def layout_names() -> tuple[str, ...]:
    return tuple(TEMPLATES.values())


def _preset(name: str) -> Vehicle:
    return PRESETS[name]


def _part(file: str) -> mjcf.RootElement:
    return mjcf.from_path(str(PARTS_DIR / file))


def _prefixed(prefix: str, name: str | None) -> str | None:
    if name is None:
        return None
    return f"{prefix}_{name}" if prefix else name


def _copy(src, dst_parent, prefix: str, top_class: str, keep_childclass: bool = True):
    """Copy ``src`` (an element of a part) with its subtree under ``dst_parent``.

    Names and references to named elements get ``prefix``; default-class references
    keep their name (the layout has the same classes), the parts' top class becoming
    ``top_class``.
    """
    attrs = {}
    for key, value in src.get_attributes().items():
        if isinstance(value, mjcf.Element):
            if value.tag == "default":
                if key == "childclass" and not keep_childclass:
                    continue
                value = top_class if value.dclass == PART_TOP_CLASS else value.dclass
            else:
                value = _prefixed(prefix, value.name)
        elif key == "name":
            value = _prefixed(prefix, value)
        attrs[key] = value
    new = dst_parent.add(src.tag, **attrs)
    for child in src.all_children():
        _copy(child, new, prefix, top_class)
    return new


def _wheel_parts(w: WheelSpec, v: Vehicle) -> list[tuple[mjcf.RootElement, str | None]]:
    """The parts of one wheel, placed and configured, each with the (local) name of the
    part body it hangs in (None: the base); names still local."""
    centre = np.array([w.x_m, w.y_m, w.radius_m - v.cg_height_m])
    if w.caster:
        caster = _part("caster.xml")
        caster.find("body", "fork").pos = centre
        return [(caster, None)]
    wheel = _part("drive_wheel.xml")
    if not w.driven:
        wheel.find("joint", "wheel").dclass = "spin"
        wheel.find("actuator", "wheel").remove()
    if w.steered is None:
        wheel.find("body", "wheel").pos = centre
        return [(wheel, None)]
    unit = _part("steer_unit.xml")
    unit.find("body", "unit").pos = centre
    return [(unit, None), (wheel, "unit")]


def _body_mass_moment(body, origin: np.ndarray) -> tuple[float, np.ndarray]:
    """Mass and first moment (about the base origin) of ``body`` and its subtree."""
    for key in ("quat", "euler", "axisangle", "xyaxes", "zaxis"):
        if getattr(body, key) is not None:
            raise ValueError(f"part body {body.name!r} is rotated; the moment sum assumes not")
    here = origin + (body.pos if body.pos is not None else 0.0)
    mass, moment = 0.0, np.zeros(3)
    if body.inertial is not None:
        ipos = body.inertial.pos if body.inertial.pos is not None else np.zeros(3)
        mass = float(body.inertial.mass)
        moment = mass * (here + ipos)
    for child in body.body:
        m, mom = _body_mass_moment(child, here)
        mass += m
        moment += mom
    return mass, moment


def compose_vehicle(name: str) -> mjcf.RootElement:
    """The layout ``name`` (``concic3``, ``tricycle``, ``diffdrive``) composed from the parts."""
    if name not in layout_names():
        raise ValueError(f"no layout {name!r}; layouts: {', '.join(layout_names())}")
    v = _preset(name)
    root = _part("defaults.xml")
    root.model = name
    root.find("default", PART_TOP_CLASS).dclass = name

    chassis = _part("chassis.xml")
    for el in chassis.worldbody.all_children():
        _copy(el, root.worldbody, "", name)
    base = root.find("body", "base")
    base.pos = np.array([0.0, 0.0, v.cg_height_m])

    actuators, sensors = [], []
    for w in v.wheels():
        for part, holder in _wheel_parts(w, v):
            parent = base if holder is None else root.find("body", _prefixed(w.name, holder))
            for el in part.worldbody.all_children():
                _copy(el, parent, w.name, name, keep_childclass=False)
            actuators += [(w.name, el) for el in part.actuator.all_children()]
            sensors += [(w.name, el) for el in part.sensor.all_children()]
    sensors += [("", el) for el in chassis.sensor.all_children()]
    actuators.sort(key=lambda pe: _ACTUATOR_ORDER.index(pe[1].tag))
    for prefix, el in actuators:
        _copy(el, root.actuator, prefix, name)
    for prefix, el in sensors:
        _copy(el, root.sensor, prefix, name)

    # template base mass placed so the template's CG is the base origin, as in the builder
    parts_mass, parts_moment = 0.0, np.zeros(3)
    for child in base.body:
        m, mom = _body_mass_moment(child, np.zeros(3))
        parts_mass += m
        parts_moment += mom
    base.inertial.pos = 0.0 - parts_moment / float(base.inertial.mass)  # 0.0 - : no "-0"

    physics = mjcf.Physics.from_mjcf_model(root)
    home = root.keyframe.add("key", name="home", qpos=physics.model.qpos0.copy())
    if physics.model.na:
        home.act = np.zeros(physics.model.na)
    return root


def _tidy(tree: etree._Element) -> None:
    """PyMJCF's bookkeeping out of the written XML: the "/" root class, generated names."""
    for el in tree.iter():
        if el.get("class") == "/":
            del el.attrib["class"]
        if (el.get("name") or "").startswith("//unnamed"):
            del el.attrib["name"]
    for el in list(tree.iter("default")):
        parent = el.getparent()
        if el.get("class") is None and parent is not None and parent.tag == "default":
            index = parent.index(el)  # the "/" class: its children move up one level
            for k, child in enumerate(list(el)):
                parent.insert(index + k, child)
            parent.remove(el)
    for el in list(tree.iter("default")):
        if len(el) == 0 and not el.attrib:  # a part without classes (the scene)
            el.getparent().remove(el)


def _text(tree: etree._Element, comment: str) -> str:
    if "--" in comment:
        raise ValueError("an XML comment cannot hold a double hyphen")
    _tidy(tree)
    etree.indent(tree, space="  ")
    body = etree.tostring(tree, pretty_print=True, encoding="unicode")
    return f"<!-- {comment} -->\n{body}"


def compose_files(name: str) -> dict[str, str]:
    """File name -> text of ``models/<name>/``: the vehicle file and its scene."""
    v = _preset(name)
    vehicle = compose_vehicle(name)
    header = _ABOUT[name] + "\n\n     " + _GENERATED.format(name=name, layout=v.layout)
    vehicle_text = _text(vehicle.to_xml(precision=_PRECISION), header)

    scene = _part("floor.xml")
    scene.model = f"{name} scene"
    tree = scene.to_xml(precision=_PRECISION)
    tree.insert(0, etree.Element("include", file=f"{name}.xml"))
    scene_text = _text(
        tree,
        f"{name} scene (open this in the MuJoCo viewer). GENERATED from\n"
        "     models/parts/floor.xml by concic.plants.mujoco.compose (write mode).",
    )
    return {f"{name}.xml": vehicle_text, "scene.xml": scene_text}


def _canonical(text: str) -> tuple:
    """An MJCF text as nested (tag, sorted attributes, children), numbers parsed.

    Comments, attribute order and number spelling (``1e+06`` / ``1000000``) are the
    writer's (a dm_control or lxml version may change them); everything else counts.
    """

    def value(raw: str) -> tuple:
        tokens = raw.split()
        try:
            return tuple(float(t) for t in tokens)
        except ValueError:
            return tuple(tokens)

    def walk(el: etree._Element) -> tuple:
        attrs = tuple(sorted((k, value(v)) for k, v in el.attrib.items()))
        children = tuple(walk(c) for c in el if isinstance(c.tag, str))
        return el.tag, attrs, children

    return walk(etree.fromstring(text.encode()))


def stale_files(models_dir: Path = MODELS_DIR) -> list[Path]:
    """Committed files whose model differs from a fresh composition (or are missing)."""
    out = []
    for name in layout_names():
        for file, text in compose_files(name).items():
            path = models_dir / name / file
            if not path.exists() or _canonical(path.read_text()) != _canonical(text):
                out.append(path)
    return out


def write_all(models_dir: Path = MODELS_DIR) -> list[Path]:
    written = []
    for name in layout_names():
        (models_dir / name).mkdir(parents=True, exist_ok=True)
        for file, text in compose_files(name).items():
            path = models_dir / name / file
            path.write_text(text)
            written.append(path)
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m concic.plants.mujoco.compose", description=__doc__
    )
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--write", action="store_true", help="regenerate models/<layout>/*.xml")
    group.add_argument("--check", action="store_true", help="exit 1 if a committed file is stale")
    args = parser.parse_args(argv)
    if args.write:
        for path in write_all():
            print(path.relative_to(MODELS_DIR.parent))
        return 0
    stale = stale_files()
    for path in stale:
        print(f"stale: {path.relative_to(MODELS_DIR.parent)}", file=sys.stderr)
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
