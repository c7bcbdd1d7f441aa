"""The compiled kernels' disk cache: loaded in a fresh process, invalidated by any file below.

Each check runs fresh interpreters (``subprocess``), since a cache only shows across
processes: within one, numba keeps what it compiled in memory.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from _processes import run_child

import concic
from concic.core.jit import dependency_files, kernel

REPO = Path(__file__).resolve().parents[1]


def _write_package(root: Path, callee_body: str, scale: str) -> None:
    """fcpkg.caller.f -> fcpkg.callee.g -> the constant fcpkg.consts.SCALE (caller never
    imports consts itself: the dependency is transitive)."""
    pkg = root / "fcpkg"
    pkg.mkdir(exist_ok=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "consts.py").write_text(f"SCALE = {scale}\n")
    (pkg / "callee.py").write_text(
        "from concic.core.jit import kernel\n"
        "from fcpkg.consts import SCALE\n\n\n"
        "@kernel\n"
        "def g(x):\n"
        f"    return {callee_body}\n"
    )
    (pkg / "caller.py").write_text(
        "from concic.core.jit import kernel\n"
        "from fcpkg import callee\n\n\n"
        "@kernel\n"
        "def f(x):\n"
        "    return callee.g(x) + 1.0\n"
    )


_PROBE = """
    import json
    from fcpkg import caller
    value = caller.f(2.0)
    print(json.dumps({"value": value, "hits": sum(caller.f.stats.cache_hits.values()),
                      "misses": sum(caller.f.stats.cache_misses.values())}))
"""


def test_an_edit_in_a_file_below_the_kernel_invalidates_its_cache(tmp_path):
    _write_package(tmp_path, "x * SCALE", "1.0")
    first = run_child(_PROBE, tmp_path, tmp_path)
    assert first == {"value": 3.0, "hits": 0, "misses": 1}  # compiled, saved
    second = run_child(_PROBE, tmp_path, tmp_path)
    assert second == {"value": 3.0, "hits": 1, "misses": 0}  # loaded from disk
    # the callee's code changes (its file only: the caller's file is untouched)
    _write_package(tmp_path, "x * SCALE * 10.0", "1.0")
    assert run_child(_PROBE, tmp_path, tmp_path)["value"] == 21.0
    # a constant two imports down changes (frozen into the caller's machine code)
    _write_package(tmp_path, "x * SCALE * 10.0", "0.5")
    third = run_child(_PROBE, tmp_path, tmp_path)
    assert third["value"] == 11.0 and third["misses"] == 1
    assert run_child(_PROBE, tmp_path, tmp_path) == {"value": 11.0, "hits": 1, "misses": 0}


def test_the_mujoco_loop_and_path_kernels_load_from_the_cache_in_a_fresh_process(tmp_path):
    """Where there is no ahead-of-time build (CONCIC_JIT=1 here), the fixed cost of a MuJoCo
    run: run_steps (and every kernel a step and a projection call) comes from the disk cache in a
    new process, nothing is compiled there."""
    probe = """
        import gc, json
        import numpy as np
        from numba.core.dispatcher import Dispatcher
        from concic.core.types import Pose2D, SteerCommand
        from concic.paths.shapes import circle
        from concic.plants.mujoco.plant import COMPILED_LOOP_AVAILABLE, MujocoPlant
        from concic.vehicles import PRESETS

        plant = MujocoPlant(PRESETS["concic3"], 0.001)
        plant.reset(Pose2D(), 1.0)
        out = np.empty((5, len(plant.signal_names)))
        plant.step(SteerCommand(0.05, speed_mps=1.0), 5, out)
        plant.step(SteerCommand(0.05, speed_mps=1.0), 5)
        path = circle(5.0)
        path.errors(Pose2D(5.1, 0.2, 1.6))
        used = [d for d in gc.get_objects() if isinstance(d, Dispatcher) and d.signatures]
        (run,) = [d for d in used if d.py_func.__qualname__ == "run_steps"]
        print(json.dumps({
            "compiled_loop": COMPILED_LOOP_AVAILABLE,
            "run_hits": sum(run.stats.cache_hits.values()),
            "used": sorted(d.py_func.__module__ + "." + d.__name__ for d in used),
            "misses": sorted(d.__name__ for d in used if d.stats.cache_misses),
        }))
    """
    # compiles and saves whatever is not cached yet
    warm = run_child(probe, tmp_path, CONCIC_JIT="1")
    assert warm["compiled_loop"]
    fresh = run_child(probe, tmp_path, CONCIC_JIT="1")
    assert fresh["run_hits"] >= 1
    assert fresh["misses"] == []
    assert "concic.plants.mujoco.plant.run_steps" in fresh["used"]
    assert any(name.startswith("concic.paths.kernels.") for name in fresh["used"])


def test_the_stamp_follows_imports_inside_the_package_only():
    import concic.plants.mujoco.plant  # noqa: F401  (the module whose stamp is looked at)

    files = dependency_files("concic.plants.mujoco.plant")
    # the tyre laws two imports down, and the constants' module (BODY_SIGNALS)
    for name in ("concic.dynamics.tyres", "concic.plants.mujoco.tyres", "concic.core.types"):
        assert name in files
    assert not any(name.startswith(("concic.run", "concic.cli")) for name in files)
    assert all(name == "concic" or name.startswith("concic.") for name in files)
    # the JIT's cache and intrinsic (jit_numba, imported from inside jit's functions) too
    assert set(dependency_files("concic.paths.kernels")) == {
        "concic.paths.kernels",
        "concic.core",
        "concic.core.jit",
        "concic.core.jit_numba",
    }


def test_no_kernel_is_cached_by_numba_alone_where_it_can_see_other_files():
    """numba's plain cache=True is sound only in a file that imports nothing of concic."""
    package = Path(concic.__file__).parent
    offenders = []
    for root in (package, REPO / "controllers"):
        for path in root.rglob("*.py"):
            text = path.read_text()
            if re.search(r"jit\s*\([^)]*\bcache\s*=\s*True", text) and re.search(
                r"^\s*(from|import)\s+concic\b", text, re.M
            ):
                offenders.append(str(path.relative_to(REPO)))
    assert offenders == []


def test_kernel_refuses_a_cache_option():
    with pytest.raises(TypeError, match="cache"):
        kernel(cache=False)
