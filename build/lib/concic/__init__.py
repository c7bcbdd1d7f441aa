"""concic: a MuJoCo testbed for path-tracking control of automated vehicles.

After M. G. Mehrabi, "Path Tracking Control of Automated Vehicles: Theory and
Experiment" (the CONCIC III prototype).
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("concic")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"
