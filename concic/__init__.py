"""concic: a MuJoCo testbed for path-tracking control of automated vehicles.

After M. G. Mehrabi, "Path Tracking Control of Automated Vehicles: Theory and
Experiment" (the CONCIC III prototype).
"""

from __future__ import annotations


def __getattr__(name: str) -> str:
    # looked up on first use: importlib.metadata costs tens of milliseconds to import, which
    # `import concic` (every run, every CLI command) would otherwise pay up front
    if name != "__version__":
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    from importlib.metadata import PackageNotFoundError, version

    try:
        value = version("concic")
    except PackageNotFoundError:  # running from a source tree that is not installed
        value = "0.0.0+unknown"
    globals()["__version__"] = value
    return value
