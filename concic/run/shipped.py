"""The scenarios shipped inside the package, found by name (``circle``, ``g_sweep/g0.6``).

A shipped scenario's name is its file's path under ``concic.scenarios`` without ``.toml``,
with ``/`` between folders on every platform: what ``concic scenarios`` lists and what
``concic run NAME`` takes. A path that exists always wins over a name, so a file of the user's
is never shadowed by a shipped one.
"""

from __future__ import annotations

from pathlib import Path

from concic.core.errors import InputError
from concic.core.resources import scenarios_dir

SUFFIX = ".toml"
SWEEPS = "sweeps"
"""The folder of shipped sweep files (``concic sweep``): not scenarios."""


def shipped_scenarios() -> dict[str, Path]:
    """Name -> file of every shipped scenario, sorted by name."""
    root = scenarios_dir()
    files = sorted(f for f in root.rglob(f"*{SUFFIX}") if f.relative_to(root).parts[0] != SWEEPS)
    return {path.relative_to(root).with_suffix("").as_posix(): path for path in files}


def resolve_scenario(ref: str | Path) -> Path:
    """The scenario file ``ref`` names: an existing path, else a shipped scenario's name.

    A shipped name may carry ``.toml``. Neither: the one-line refusal, naming ``ref``.
    """
    path = Path(ref)
    if path.exists():
        return path
    name = str(ref).replace("\\", "/")
    name = name.removesuffix(SUFFIX)
    shipped = shipped_scenarios()
    if name in shipped:
        return shipped[name]
    raise InputError(
        str(ref),
        "file",
        "no such scenario file, nor a shipped scenario of that name "
        "(`concic scenarios` lists them)",
    )
