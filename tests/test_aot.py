"""The kernels built ahead of time (concic.core.aot_build): the same numbers as numba's JIT,
no compiler in a run's process, and a safe way back to the JIT for anything else.

The install builds ``concic._kernels_aot`` (setup.py; ``make kernels`` after an edit), so
these tests also check that the build this suite runs on is whole and fresh.
"""

from __future__ import annotations

import importlib
import pickle
import re
from pathlib import Path

import numpy as np
import pytest
from _processes import run_child

import concic
from concic.core import jit
from concic.core.aot_build import KERNEL_MODULES
from concic.core.types import Pose2D, SteerCommand
from concic.dynamics import tyres
from concic.paths import kernels
from concic.paths.shapes import circle, straight
from concic.plants import make_plant
from concic.plants.analytic import rk4
from concic.vehicles import PRESETS

PACKAGE = Path(concic.__file__).resolve().parent


def _exported(module_name: str) -> list[jit.AotKernel]:
    module = importlib.import_module(module_name)
    return [
        v
        for v in vars(module).values()
        if isinstance(v, jit.AotKernel)
        and v.prebuilt is not None
        and v.py_func.__module__ == module_name  # not one imported from another module
    ]


def _modules_matching(pattern: str) -> set[str]:
    """Names of the concic modules (the controllers, installed as concic.controllers, too)
    whose source matches ``pattern``."""
    import concic.controllers

    found = set()
    roots = ((PACKAGE, "concic"), (Path(concic.controllers.__file__).parent, "concic.controllers"))
    for root, name in roots:
        for path in root.rglob("*.py"):
            if re.search(pattern, path.read_text(), re.M):
                relative = path.relative_to(root).with_suffix("")
                found.add(".".join((name, *relative.parts)))
    return found


def test_every_module_declaring_a_signature_is_in_the_build():
    assert _modules_matching(r"^@kernel\(\s*aot=") == set(KERNEL_MODULES)


def test_every_kernel_module_is_in_the_build():
    # a kernel module outside the build compiles its kernels when it is imported: numba and
    # its compiler set-up in every run that imports it
    assert _modules_matching(r"^@kernel\b") == set(KERNEL_MODULES)


@pytest.mark.parametrize("module_name", KERNEL_MODULES)
def test_the_install_built_every_kernel_module_from_its_current_sources(module_name):
    module = importlib.import_module(module_name)
    assert jit.prebuilt(module_name), "stale or missing: run `make kernels`"
    declared = len(re.findall(r"^@kernel\(\s*aot=", Path(module.__file__).read_text(), re.M))
    assert len(_exported(module_name)) == declared


def _tables() -> list[tuple[np.ndarray, bool]]:
    from concic.paths.waypoints import spline_path

    wiggle = spline_path(np.array([[0.0, 0.0], [4.0, 1.0], [8.0, -1.0], [12.0, 2.0]]))
    return [(p._table, p.closed) for p in (circle(5.0), straight(12.0), wiggle)]


def test_prebuilt_path_kernels_give_the_jit_numbers_bit_for_bit():
    rng = np.random.default_rng(3)
    for table, closed in _tables():
        length = table[0, -1]
        for s in rng.uniform(-0.2 * length, 1.2 * length, 40):
            assert kernels.state_at.prebuilt(table, closed, s) == kernels.state_at.dispatcher(
                table, closed, s
            )
        for x, y, yaw in rng.uniform(-6.0, 12.0, (40, 3)):
            args = (table, closed, 0.5, x, y, yaw, False, 0.0, 2.0)
            ours = kernels.tracking_errors.prebuilt(*args)
            assert ours == kernels.tracking_errors.dispatcher(*args)
        s = rng.uniform(0, length, 30)
        a, b = np.empty((30, 4)), np.empty((30, 4))
        kernels.states_at.prebuilt(table, closed, s, a)
        kernels.states_at.dispatcher(table, closed, s, b)
        assert np.array_equal(a, b)
    for angle in rng.uniform(-20.0, 20.0, 200):
        assert kernels._wrap.prebuilt(angle) == kernels._wrap.dispatcher(angle)


def test_prebuilt_tyre_laws_give_the_jit_numbers_bit_for_bit():
    rng = np.random.default_rng(4)
    for model in (tyres.LINEAR, tyres.FIALA, tyres.PACEJKA):
        for beta, load in rng.uniform((-0.6, 100.0), (0.6, 3000.0), (50, 2)):
            args = (model, beta, 40000.0, 0.8, load, 1500.0, 1.3, 0.1, 1.0, 0.0)
            assert tyres.lateral_force.prebuilt(*args) == tyres.lateral_force.dispatcher(*args)


@pytest.mark.parametrize("kind", ["nonlinear3", "kinematic", "linear3"])
def test_a_prebuilt_analytical_plant_steps_as_the_jit_one(kind):
    vehicle = PRESETS["concic3"]
    rows = []
    for use_jit in (False, True):
        plant = make_plant(kind, vehicle, 0.001)
        plant.reset(Pose2D(0.0, 0.3, 0.1), 1.0)
        if use_jit:  # the same plant, its step loop compiled by numba in this process
            plant._run = plant._kernel.run_interval.dispatcher
        out = np.empty((200, rk4.N_SIGNALS))
        for k in range(5):
            plant.step(SteerCommand(0.05 * (k - 2), speed_mps=1.5), 40, out[40 * k : 40 * k + 40])
        rows.append(out)
    assert np.array_equal(rows[0], rows[1])


def test_the_prebuilt_mujoco_step_loop_steps_as_the_jit_one():
    from concic.plants.mujoco.plant import MujocoPlant, run_steps

    rows = []
    for use_jit in (False, True):
        plant = MujocoPlant(PRESETS["concic3"], 0.001)
        plant.reset(Pose2D(0.0, 0.0, 0.0), 1.0)
        if use_jit:
            plant._run_fn = run_steps.dispatcher
        out = np.empty((300, len(plant.signal_names)))
        for k in range(3):
            plant.step(SteerCommand(0.1, speed_mps=1.0), 100, out[100 * k : 100 * k + 100])
        rows.append(out)
    assert np.array_equal(rows[0], rows[1])


def test_arguments_outside_the_signature_go_to_the_jit_and_give_the_same_numbers():
    table, closed = _tables()[2]
    expected = kernels.state_at(table, closed, 3.3)
    # the prebuilt code would read these with the wrong strides or as float64 bytes
    assert kernels.state_at(np.asfortranarray(table), closed, 3.3) == expected
    np.testing.assert_allclose(
        kernels.state_at(table.astype(np.float32), closed, np.float32(3.3)), expected, rtol=1e-5
    )
    # an integer argument given as a float is not truncated: the JIT compiles a float version
    args = (1.0, 40000.0, 0.8, 900.0, 1500.0, 1.0, 0.0)
    assert tyres.load_scaled(*args) == tyres.load_scaled.dispatcher(*args)


def test_the_argument_check_follows_the_signature():
    accepts = jit.signature_checker("f8[:, ::1], i8, f8[:], b1, f8")
    c = np.zeros((3, 4))
    good = (c, 2, c[0], True, 1.0)
    assert accepts(good)
    assert accepts((c, np.int64(2), c[:, 1], 0, 1))  # '[:]' takes any strides, b1 any truth
    frozen = c.copy()
    frozen.setflags(write=False)
    for bad in (
        (frozen, 2, c[0], True, 1.0),  # the prebuilt code could write into it
        (c, 2, c[0], True, "1.0"),  # the number protocol would read a string as a number
        (c, 2, c[0], True, None),
        (c.T, 2, c[0], True, 1.0),  # not C-contiguous
        (c.astype(np.float32), 2, c[0], True, 1.0),
        (c[0], 2, c[0], True, 1.0),  # one dimension short
        (c, 2.0, c[0], True, 1.0),  # a float for an integer
        (c.tolist(), 2, c[0], True, 1.0),
        (c, 2, c[0], True),  # one argument short
    ):
        assert not accepts(bad)
    # a const array is one the kernel only reads (the build compiles it read-only)
    assert jit.signature_checker("const f8[:, ::1], f8")((frozen, 1.0))
    with pytest.raises(ValueError, match="dimensions"):
        jit.signature_checker("f8[::1, :]")
    with pytest.raises(ValueError, match="only arrays"):
        jit.signature_checker("const f8")
    with pytest.raises(TypeError, match="compiler options"):
        jit.kernel(aot="f8", fastmath=True)
    with pytest.raises(ValueError, match="use f8"):
        jit.kernel(aot="double")


def test_calls_the_prebuilt_code_cannot_take_go_to_the_jit_and_are_refused_or_answered_as_there():
    table, closed = _tables()[0]
    out = np.full((3, 4), 7.0)
    out.setflags(write=False)
    with pytest.raises(Exception, match=r"readonly|read-only"):  # numba's typing error
        kernels.states_at(table, closed, np.array([0.1, 0.2, 0.3]), out)
    assert np.all(out == 7.0)  # the prebuilt code would have written the states into it
    with pytest.raises(Exception, match=r"unicode|string|str"):
        kernels.state_at(table, closed, "3.0")
    assert kernels.state_at(table, closed, s=3.0) == kernels.state_at(table, closed, 3.0)


def test_plants_refuse_an_output_array_the_prebuilt_loop_could_not_write_safely():
    from concic.core.errors import InputError

    for kind in ("nonlinear3", "mujoco"):
        plant = make_plant(kind, PRESETS["concic3"], 0.001)
        plant.reset(Pose2D(), 1.0)
        width = len(plant.signal_names) if kind == "mujoco" else rk4.N_SIGNALS
        frozen = np.zeros((3, width))
        frozen.setflags(write=False)
        with pytest.raises(InputError, match="out"):
            plant.step(SteerCommand(0.0, speed_mps=1.0), 3, frozen)
        assert not frozen.any()
        with pytest.raises(InputError, match="n_steps"):
            plant.step(SteerCommand(0.0, speed_mps=1.0), 2.7)


def test_a_pickled_mujoco_plant_steps_its_own_data_as_the_original_does():
    from concic.plants.mujoco.plant import MujocoPlant

    plant = MujocoPlant(PRESETS["concic3"], 0.001)
    plant.reset(Pose2D(0.0, 0.2, 0.0), 1.0)
    plant.step(SteerCommand(0.1, speed_mps=1.0), 50)
    twin = pickle.loads(pickle.dumps(plant))
    rows = []
    for p in (plant, twin):
        out = np.empty((100, len(p.signal_names)))
        p.step(SteerCommand(-0.05, speed_mps=1.2), 100, out)
        rows.append(out)
    assert np.array_equal(rows[0], rows[1])
    assert twin.data is not plant.data and twin._run_args[3] != plant._run_args[3]


def test_a_prebuilt_kernel_pickles_by_reference_and_says_what_it_is():
    assert pickle.loads(pickle.dumps(kernels.state_at)) is kernels.state_at
    assert "prebuilt" in repr(kernels.state_at)
    assert "JIT" in repr(kernels._remainder)  # no signature: compiled on first use


def test_a_run_in_a_fresh_process_loads_no_compiler(tmp_path):
    seen = run_child(
        """
        import json, sys
        from concic.core.resources import scenarios_dir
        from concic.run.runner import run_scenario
        offsets = []
        for plant in ("kinematic", "nonlinear3", "mujoco"):
            result = run_scenario(scenarios_dir() / "circle.toml",
                                  overrides=(f"plant={plant}", "simulation.duration_s=0.3"),
                                  record=False, figures=False)
            offsets.append(float(abs(result.summary["max_abs_offset_m"])))
        loaded = sorted(m for m in sys.modules if m.split(".")[0] in ("numba", "llvmlite"))
        print(json.dumps({"loaded": loaded, "offsets": offsets}))
        """,
        tmp_path,
    )
    assert seen["loaded"] == []
    assert all(0.0 <= v < 0.5 for v in seen["offsets"])


def test_a_module_edited_since_the_build_compiles_its_source_and_calls_the_prebuilt_rest(tmp_path):
    """The MuJoCo plant's module looks edited (its stamp no longer matches): its kernels come
    from numba and call the tyre kernels, which are still prebuilt, with the same numbers."""
    probe = """
        import json
        import numpy as np
        from concic.core import jit
        real = jit.stamp_number
        jit.stamp_number = lambda m: real(m) + (m == "concic.plants.mujoco.plant")
        from concic.core.types import Pose2D, SteerCommand
        from concic.plants.mujoco import plant as mp, tyres
        from concic.vehicles import PRESETS
        plant = mp.MujocoPlant(PRESETS["concic3"], 0.001)
        plant.reset(Pose2D(), 1.0)
        out = np.empty((50, len(plant.signal_names)))
        plant.step(SteerCommand(0.1, speed_mps=1.0), 50, out)
        print(json.dumps({"run": type(mp.run_steps).__name__,
                          "tyres": type(tyres.wheel_forces).__name__,
                          "rows": out.tolist()}))
    """
    seen = run_child(probe, tmp_path)
    assert seen["run"] == "CPUDispatcher" and seen["tyres"] == "AotKernel"
    from concic.plants.mujoco.plant import MujocoPlant

    plant = MujocoPlant(PRESETS["concic3"], 0.001)
    plant.reset(Pose2D(), 1.0)
    out = np.empty((50, len(plant.signal_names)))
    plant.step(SteerCommand(0.1, speed_mps=1.0), 50, out)
    assert np.array_equal(np.array(seen["rows"]), out)
