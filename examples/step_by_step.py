# %% [markdown]
# # A shipped scenario, one control step at a time
#
# Each `# %%` is a notebook cell (Jupyter, VS Code and PyCharm open this file as one; or run
# it whole: `python examples/step_by_step.py`). The loop is the one `concic run` uses,
# `concic.run.closed_loop.ClosedLoop`, built by the runner with everything the scenario adds
# around it (speed reference, sensor, disturbances). Nothing here reads the repository: the
# scenario is found by name among the installed ones, and the recording goes to
# `runs/step_by_step/` under the current folder.

# %%
import math

from concic.core.resources import scenarios_dir
from concic.core.types import SteerCommand
from concic.envs.episode_recording import EpisodeRecorder
from concic.run.runner import build_loop
from concic.run.scenario import load_scenario

# the shipped circle (CONCIC III, LQR, 0.1 m outside a 3 m circle); the analytical bicycle
# plant keeps the cells quick; drop the override for the MuJoCo plant
scenario = load_scenario(scenarios_dir() / "circle.toml", ("plant=nonlinear3",))
loop, run = build_loop(scenario)  # the loop and the observer filling the run's arrays

# %% reset: the observation the controller sees at t = 0
obs = loop.reset()
print(
    f"t = {obs.time_s:.2f} s: measured offset {obs.errors.offset_m:+.4f} m, "
    f"heading error {math.degrees(obs.errors.heading_error_rad):+.2f} deg, "
    f"speed reference {obs.speed_ref_mps:.2f} m/s"
)

# %% start recording: everything since the reset goes into the run folder
recorder = EpisodeRecorder("runs/step_by_step", loop.plant, controller="notebook")
folder = recorder.start(scenario, loop, run)

# %% a second of the scenario's own controller (the LQR)
for _ in range(100):
    result = loop.step()  # no command: the controller acts on the current observation
e = result.errors  # the true errors; result.observation.errors is what the sensor said
print(
    f"t = {result.observation.time_s:.2f} s: offset {e.offset_m:+.4f} m, "
    f"heading error {math.degrees(e.heading_error_rad):+.2f} deg"
)

# %% override one command by hand: what the LQR wants, then 0.1 rad more to the left
wanted = loop.controller_command()
mine = SteerCommand(wanted.front_steer_rad + 0.1, wanted.rear_steer_rad, wanted.speed_mps)
result = loop.step(mine)
print(
    f"LQR front {wanted.front_steer_rad:+.4f} rad, sent {result.command.front_steer_rad:+.4f}"
    f" rad; offset now {result.errors.offset_m:+.4f} m"
)

# %% and let the controller recover for another second
offsets = []
for _ in range(100):
    offsets.append(loop.step().errors.offset_m)
print(
    f"largest |offset| while recovering {max(abs(o) for o in offsets):.4f} m; "
    f"now {offsets[-1]:+.4f} m"
)

# %% the state and the preview are there too
s, ahead = loop.state, loop.observation.preview
print(
    f"V_u {s.forward_speed_mps:.3f} m/s, Omega {s.yaw_rate_radps:.3f} rad/s, front steer "
    f"{s.front_steer_rad:+.4f} rad; preview curvature "
    + ", ".join(f"{p.curvature_per_m:.3f} 1/m at {p.distance_m:g} m" for p in ahead)
)

# %% close the recording: `concic replay runs/step_by_step/episode-0000` opens it
recorder.finish("completed", f"stepped by hand to t = {loop.time_s:.2f} s")
print(f"recorded {loop.step_count} control steps to {folder}")
