"""Where the files shipped inside the package live: MJCF models and scenarios.

Read through ``importlib.resources`` so a wheel, an sdist install and an editable
checkout all resolve the same way (``models/`` and ``scenarios/`` at the repository
top level are mapped to ``concic.models`` and ``concic.scenarios``).
"""

from __future__ import annotations

from importlib.resources import as_file, files
from pathlib import Path


def _package_dir(package: str) -> Path:
    # concic is installed unzipped (pip never zips a wheel), so the traversable is a real
    # folder; as_file keeps this honest should that ever change
    with as_file(files(package)) as path:
        return Path(path)


def models_dir() -> Path:
    """The folder holding one sub-folder per MJCF model (``concic3/scene.xml``, ...)."""
    return _package_dir("concic.models")


def scenarios_dir() -> Path:
    """The folder of shipped scenario files (``circle.toml``, ``g_sweep/g0.6.toml``, ...)."""
    return _package_dir("concic.scenarios")
