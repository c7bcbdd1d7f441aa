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
        # the package as it installs (package-dir mapping: models/ is concic.models, and so on),
        # which build_py lays out
        self.run_command("build_py")
        laid_out = os.path.abspath(self.get_finalized_command("build_py").build_lib)
        env = {
            **os.environ,
            "CONCIC_JIT": "1",  # the kernel modules import as numba dispatchers, to be exported
            "PYTHONPATH": os.pathsep.join([laid_out, os.environ.get("PYTHONPATH", "")]),
            "NUMBA_CACHE_DIR": "",  # nothing from an earlier build's JIT cache
        }
        env.pop("NUMBA_DISABLE_JIT", None)
        with tempfile.TemporaryDirectory() as out:
            done = subprocess.run(
                [sys.executable, "-m", "concic.core.aot_build", out],
                cwd=out,  # not the source tree, whose concic/ is not the laid-out package
                env=env,
                capture_output=True,
                text=True,
                check=False,
            )
            if done.returncode != 0:
                raise CompileError(f"building the kernels ahead of time failed:\n{done.stderr}")
            (built,) = Path(out).glob("_kernels_aot.*")
            shutil.copyfile(built, target)


setup(
    ext_modules=[Extension("concic._kernels_aot", sources=[], optional=True)],
    cmdclass={"build_ext": BuildKernels},
)
