"""Reinforcement-learning environments over the closed loop (a layer above ``concic.run``).

``PathTrackingEnv`` (gymnasium, the ``concic[rl]`` extra) and
``DmPathTrackingEnv`` (dm_env) share ``concic.envs.task.PathTrackingTask``.
Importing this package registers ``concic/PathTracking-v0`` with gymnasium when
gymnasium is installed.
"""

from __future__ import annotations

from typing import Any

ENV_ID = "concic/PathTracking-v0"


def register() -> None:
    """Register ``concic/PathTracking-v0`` with gymnasium (idempotent)."""
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="concic.envs.gym_env:PathTrackingEnv")


try:
    register()
except ImportError:  # gymnasium is an extra: the dm_env environment works without it
    pass


def __getattr__(name: str) -> Any:
    # the classes import gymnasium or dm_env: only when asked for
    if name == "PathTrackingEnv":
        from concic.envs.gym_env import PathTrackingEnv

        return PathTrackingEnv
    if name == "DmPathTrackingEnv":
        from concic.envs.dm_env_env import DmPathTrackingEnv

        return DmPathTrackingEnv
    raise AttributeError(name)


__all__ = ["ENV_ID", "DmPathTrackingEnv", "PathTrackingEnv", "register"]
