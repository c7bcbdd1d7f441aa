"""The install's one build step: the compiled kernels, ahead of time (``concic.core.aot_build``).

Everything else about the package is declared in pyproject.toml. The extension
``concic._kernels_aot`` is optional: where it cannot be built (no C compiler),
the install goes on and the kernels compile with numba on first use instead,
the way they did before there was an ahead-of-time build.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext
from setuptools.errors import CompileError


class BuildKernels(build_ext):
    """Builds the kernels with numba's pycc in a fresh interpreter, from this source tree."""

    def build_extension(self, ext: Extension) -> None:
        target = Path(self.get_ext_fullpath(ext.name))
        target.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory() as laid_out, tempfile.TemporaryDirectory() as out:
            self._lay_out(Path(laid_out))
            self._build_into(Path(laid_out), Path(out), target)

    def _lay_out(self, root: Path) -> None:
        """The package as it installs (the package-dir mapping: models/ is concic.models, and
        so on), from the source tree: an editable build's build_py copies no modules."""
        mapping = self.distribution.package_dir or {}
        for package in sorted(mapping, key=lambda name: name.count(".")):
            shutil.copytree(
                Path(mapping[package]),
                root.joinpath(*package.split(".")),
                dirs_exist_ok=True,
                ignore=shutil.ignore_patterns("__pycache__", "*.so", "*.pyd"),
            )

    def _build_into(self, laid_out: Path, out: Path, target: Path) -> None:
        env = {
            **os.environ,
            "CONCIC_JIT": "1",  # the kernel modules import as numba dispatchers, to be exported
            "PYTHONPATH": os.pathsep.join([str(laid_out), os.environ.get("PYTHONPATH", "")]),
            "NUMBA_CACHE_DIR": "",  # nothing from an earlier build's JIT cache
        }
        env.pop("NUMBA_DISABLE_JIT", None)
        done = subprocess.run(
            [sys.executable, "-m", "concic.core.aot_build", str(out)],
            cwd=out,  # not the source tree, whose concic/ is not the laid-out package
            env=env,
            capture_output=True,
            text=True,
            check=False,
        )
        if done.returncode != 0:
            raise CompileError(f"building the kernels ahead of time failed:\n{done.stderr}")
        built = list(out.glob("_kernels_aot.*"))
        if len(built) != 1:
            raise CompileError(f"the kernel build left {len(built)} extensions, not one: {built}")
        shutil.copyfile(built[0], target)


setup(
    ext_modules=[Extension("concic._kernels_aot", sources=[], optional=True)],
    cmdclass={"build_ext": BuildKernels},
)
