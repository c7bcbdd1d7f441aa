"""An environment's episodes recorded as run folders that ``concic replay`` opens like a run's.

Each episode becomes ``<record_to>/episode-NNNN/`` (the first free number)
holding ``run.rrd``, ``scenario.toml`` (the resolved scenario) and
``summary.json``. The recording is made exactly as ``concic run`` makes it:
the episode is the runner's own ``ClosedLoop`` (``concic.run.runner.build_loop``),
whose run observer fills the run arrays, and those arrays are sent to a
``concic.io.recording.RunRecorder`` in the same blocks, entities and
``sim_time`` timeline (physics-rate signals and true errors, control-rate
commands, measured errors, preview points, 3D frames). Two additions, on
entities a run does not use otherwise: the measured errors of the episode's
last observation (a run records a measurement only with the command made
from it; an agent saw this one too), and ``series/episode/reward`` (the
reward of each control step at its end).

The recording is flushed as a run's is (every 15 simulated or 3 wall seconds)
and closed when the episode ends: terminated (left the path, the path's end,
diverged), truncated, or cut short by a reset or ``close()``; its summary
says which (``status``, ``reason``) with the episode's seed, return and steps.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from concic.core.errors import InputError, ParameterError
from concic.run.scenario import Scenario

EPISODE_PREFIX = "episode-"


@dataclass
class _Episode:
    index: int
    scenario: Scenario  # the environment's, with the episode's seed
    resolved: str
    run_dir: Path
    loop: Any
    run: Any
    recorder: Any
    sent_rows: int = 0
    sent_ctrl: int = 0
    reward_t: list[float] = field(default_factory=list)
    reward: list[float] = field(default_factory=list)
    sent_rewards: int = 0


class EpisodeRecorder:
    """Records every episode of one environment under ``folder`` (see the module docstring)."""

    def __init__(
        self, folder: str | Path, plant: Any, *, controller: str = "agent (concic.envs)"
    ) -> None:
        self.folder = Path(folder)
        if self.folder.exists() and not self.folder.is_dir():
            raise InputError(str(self.folder), "record_to", "is a file; give a folder")
        self.plant = plant
        self.controller = controller  # who acted, for the summary
        self.episodes: list[Path] = []  # the run folders written, in order
        self._current: _Episode | None = None
        self._revision: str | None = None
        self._geometry: Any = None

    # --- episodes -----------------------------------------------------------------------
    def start(self, scenario: Scenario, loop: Any, run: Any) -> Path:
        """Begin recording the episode of ``loop`` and ``run`` (the ``build_loop`` pair of
        ``scenario``, whose seed is the episode's), reset and possibly stepped already:
        everything since the reset is in the run arrays and goes into the recording.
        Returns the episode's folder."""
        from concic.io.provenance import git_revision
        from concic.io.recording import RunRecorder
        from concic.run.runner import record_static, vehicle_geometry

        if self._current is not None:
            self.finish("interrupted", self._cut_short("reset"))
        if self._geometry is None:  # once: the plant and its geometry outlive the episodes
            self._geometry = vehicle_geometry(scenario, self.plant)
            self._revision = git_revision()
        run_dir, index = self._new_dir()
        resolved = scenario.to_toml()
        (run_dir / "scenario.toml").write_text(resolved)
        recorder = RunRecorder(
            run_dir / "run.rrd",
            recording_name=f"{scenario.name} {run_dir.name}",
            geometry=self._geometry,
            record_3d_hz=scenario.simulation.record_3d_hz,
        )
        record_static(recorder, scenario, resolved, self._revision)
        self._current = _Episode(index, scenario, resolved, run_dir, loop, run, recorder)
        run.recording = True  # the run observer flushes from now on
        run.flush = self._flush  # the run observer's periodic flush, as in the runner
        self.episodes.append(run_dir)
        return run_dir

    def add_reward(self, time_s: float, reward: float) -> None:
        if self._current is not None:
            self._current.reward_t.append(time_s)
            self._current.reward.append(reward)

    def finish(self, status: str, reason: str) -> Path | None:
        """Send what is left, close the recording and write the episode's summary."""
        ep = self._current
        if ep is None:
            return None
        self._current = None
        ep.run.flush = _no_flush
        try:
            self._flush(ep, final=True)
        finally:
            ep.recorder.close()
        rewards = np.asarray(ep.reward, dtype=float)
        buf = ep.run.buf
        sc = ep.scenario
        summary = {
            "scenario": sc.name,
            "status": status,
            "reason": reason,
            "end_time_s": float(buf.time[buf.rows - 1]),
            "plant": sc.plant,
            "controller": self.controller,
            "scenario_controller": sc.controller.name,
            "vehicle": sc.vehicle.name,
            "episode": {
                "index": ep.index,
                "seed": sc.seed,
                "steps": int(ep.loop.step_count),
                "return": float(rewards.sum()) if len(rewards) else None,
            },
            "recording": str(ep.run_dir / "run.rrd"),
            "concic_version": _version(),
            "git_revision": self._revision,
            "resolved_scenario": sc.to_dict(),
        }
        (ep.run_dir / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
        return ep.run_dir

    def close(self) -> None:
        if self._current is not None:
            self.finish("interrupted", self._cut_short("close()"))

    # --- internals ----------------------------------------------------------------------
    def _cut_short(self, by: str) -> str:
        assert self._current is not None
        buf = self._current.run.buf
        t = float(buf.time[buf.rows - 1])
        return f"the environment's {by} ended the episode at t = {t:.3f} s, before its end"

    def _new_dir(self) -> tuple[Path, int]:
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            index = len(self.episodes)
            while True:
                candidate = self.folder / f"{EPISODE_PREFIX}{index:04d}"
                try:
                    candidate.mkdir()
                    return candidate, index
                except FileExistsError:  # an earlier session's episodes stay untouched
                    index += 1
        except OSError as err:
            raise ParameterError(
                "record_to", f"cannot create an episode folder in {self.folder}: {err.strerror}"
            ) from None

    def _flush(self, ep: _Episode | None = None, final: bool = False) -> None:
        """Send the run arrays filled since the last flush (the runner's blocks)."""
        ep = ep or self._current
        if ep is None:
            return
        buf, recorder = ep.run.buf, ep.recorder
        path = ep.loop.path
        if final:
            # a diverging step leaves no row (the loop raises before its observers run); a
            # plant that reports a non-finite row and goes on is cut there, as a run is
            c = buf.col
            rows = buf.signals[ep.sent_rows : buf.rows, : c["lateral_accel_mps2"] + 1]
            bad = np.flatnonzero(~np.all(np.isfinite(rows), axis=1))
            if len(bad):
                buf.rows = max(1, ep.sent_rows + int(bad[0]))
        ep.sent_rows, ep.sent_ctrl = buf.send(
            recorder,
            path,
            ep.loop.signal_names,
            ep.loop.preview_distances_m,
            ep.sent_rows,
            ep.sent_ctrl,
        )
        if ep.sent_rewards < len(ep.reward):
            t = np.asarray(ep.reward_t[ep.sent_rewards :])
            recorder.send_series({"episode/reward": (t, np.asarray(ep.reward[ep.sent_rewards :]))})
            ep.sent_rewards = len(ep.reward)
        if final:
            k = buf.ctrl  # the last observation the agent saw: measured, no command made from it
            if k < len(buf.c_time) and math.isfinite(buf.c_time[k]):
                tk = buf.c_time[k : k + 1]
                recorder.send_series(
                    {
                        "errors/measured/offset_m": (tk, buf.c_measured[k : k + 1, 0]),
                        "errors/measured/heading_error_rad": (tk, buf.c_measured[k : k + 1, 1]),
                    }
                )


def _no_flush() -> None:
    pass


def _version() -> str:
    import concic

    return concic.__version__
