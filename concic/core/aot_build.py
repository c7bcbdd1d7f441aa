"""Build the kernels declared with a signature into ``concic._kernels_aot`` (numba's pycc).

Run by the install (``setup.py``'s build step) as
``python -m concic.core.aot_build OUTPUT_DIR``, in a process of its own with
``CONCIC_JIT=1``, so the kernel modules import as numba dispatchers. For each
module of ``KERNEL_MODULES`` it exports every kernel that carries an
``aot_signature`` (the argument types of ``@kernel(aot=...)``; numba infers
the return type), plus ``<module>__stamp``: the module's dependency stamp, which
``concic.core.jit`` compares with the sources it runs to decide whether the
prebuilt code is theirs.

pycc compiles for the machine family (x86-64, aarch64), not the build machine's
CPU model, so the extension runs wherever the wheel's platform tag lets it install.
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

from concic.core.jit import AOT_MODULE, export_name, parse_argument, split_signature, stamp_number

# every module with @kernel(aot=...) functions (tests/test_aot.py checks the list is whole)
KERNEL_MODULES = (
    "concic.paths.kernels",
    "concic.dynamics.tyres",
    "concic.dynamics.nonlinear",
    "concic.plants.analytic.rk4",
    "concic.plants.analytic.kinematic_rk4",
    "concic.plants.analytic.linear_zoh",
    "concic.plants.mujoco.tyres",
    "concic.plants.mujoco.plant",
    "concic.controllers.scheduled_law",
    "concic.run.compiled_loop",
    "concic.run.compiled_mujoco",
)


def exported_kernels(module_name: str) -> list[tuple[str, object]]:
    """(name, dispatcher) of the kernels of ``module_name`` declared with a signature."""
    module = importlib.import_module(module_name)
    found = []
    for name, value in vars(module).items():
        signature = getattr(value, "aot_signature", None)
        py_func = getattr(value, "py_func", None)
        if signature is not None and py_func is not None and py_func.__module__ == module_name:
            found.append((name, value))
    return found


def _argument_types(signature: str, sigutils) -> tuple:
    """numba's types for ``signature``; a ``const`` array read-only, so a kernel writing into
    it fails to compile here instead of writing into a caller's read-only data."""
    parsed = [parse_argument(arg) for arg in split_signature(signature)]
    argtypes, _ = sigutils.normalize_signature(f"void({', '.join(text for text, _ in parsed)})")
    return tuple(
        t.copy(readonly=True) if const else t
        for t, (_, const) in zip(argtypes, parsed, strict=True)
    )


def build(output_dir: Path) -> Path:
    """Compile every exported kernel into ``output_dir``; returns the extension's path."""
    if os.environ.get("CONCIC_JIT") != "1":
        raise RuntimeError("run with CONCIC_JIT=1, so the kernel modules import as dispatchers")
    from numba.core import sigutils
    from numba.pycc import CC

    leaf = AOT_MODULE.rpartition(".")[2]
    cc = CC(leaf)
    cc.verbose = False
    for module_name in KERNEL_MODULES:
        value = stamp_number(module_name)
        cc.export(export_name(module_name, "stamp"), "i8()")(eval(f"lambda: {value}"))
        for name, dispatcher in exported_kernels(module_name):
            argtypes = _argument_types(dispatcher.aot_signature, sigutils)
            # the return type numba infers for these arguments, exactly as the JIT would
            dispatcher.compile(argtypes)
            signature = dispatcher.overloads[argtypes].signature
            cc.export(export_name(module_name, name), signature)(dispatcher.py_func)
    # built aside, then renamed into place: a process that has the old extension loaded keeps
    # its mapping of the old file instead of seeing it rewritten under it
    with tempfile.TemporaryDirectory(dir=output_dir) as aside:
        cc.output_dir = aside
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # pycc's pending-deprecation notice
            cc.compile()
        (built,) = [p for p in Path(aside).iterdir() if p.name.startswith(leaf + ".")]
        final = Path(output_dir) / built.name
        os.replace(built, final)
    return final


def main(argv: list[str]) -> int:
    if_stale = argv[:1] == ["--if-stale"]
    args = argv[1:] if if_stale else argv
    if if_stale and not args:
        # where this process's concic loads its extension from (a source tree's concic/)
        import concic

        args = [str(Path(concic.__file__).parent)]
    if len(args) != 1:
        print("usage: python -m concic.core.aot_build OUTPUT_DIR | --if-stale", file=sys.stderr)
        return 2
    out = Path(args[0])
    if if_stale:
        # a developer's tree after an edit: rebuild only when a module's sources moved on from
        # the extension this process loads (the check needs no numba: it is the run's own)
        from concic.core.jit import prebuilt

        stale = [m for m in KERNEL_MODULES if not prebuilt(m)]
        if not stale:
            print("kernels built ahead of time: up to date")
            return 0
        try:
            importlib.import_module(AOT_MODULE)
            why = f"{', '.join(stale)} changed since the build"
        except ImportError:
            why = "not built yet"
        print(f"kernels built ahead of time: building ({why})")
        env = {**os.environ, "CONCIC_JIT": "1"}
        command = [sys.executable, "-m", "concic.core.aot_build", str(out)]
        return subprocess.run(command, env=env, check=False).returncode
    out.mkdir(parents=True, exist_ok=True)
    print(f"built {build(out)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
