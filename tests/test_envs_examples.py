"""The examples run from a folder outside the checkout and do what they print."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

from concic.io.recording import read_series

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _run(tmp_path: Path, script: str, *args: str) -> str:
    # a copy in an empty folder: nothing beside it to import, no repository paths to lean on
    copy = tmp_path / script
    shutil.copy(EXAMPLES / script, copy)
    out = subprocess.run(
        [sys.executable, "-P", str(copy), *args],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=240,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout


def test_step_by_step_overrides_one_command_and_records_it(tmp_path: Path) -> None:
    from concic.core.resources import scenarios_dir
    from concic.run.runner import run_scenario
    from concic.run.scenario import load_scenario

    text = _run(tmp_path, "step_by_step.py")
    lqr, sent = map(float, re.search(r"LQR front (\S+) rad, sent (\S+) rad", text).groups())
    assert abs(sent - lqr - 0.1) < 2e-4  # as printed, to 4 decimals
    (episode,) = (tmp_path / "runs" / "step_by_step").iterdir()
    assert "recorded 201 control steps" in text and episode.name == "episode-0000"
    ours = read_series(episode / "run.rrd")
    # the same scenario run by the runner: the same until the hand-made command at t = 1 s
    overrides = ("plant=nonlinear3", "simulation.duration_s=3.0")  # 3 s of the 40 are enough
    ref = run_scenario(load_scenario(scenarios_dir() / "circle.toml", overrides))
    theirs = ref.series()
    t, cmd = ours["steering/command/front_rad"]
    t_ref, cmd_ref = theirs["steering/command/front_rad"]
    k = int(np.argmin(np.abs(t - 1.0)))
    np.testing.assert_allclose(t, t_ref[: len(t)], atol=1e-9)
    assert abs(t[k] - 1.0) < 1e-9 and len(t) == 201
    np.testing.assert_allclose(cmd[:k], cmd_ref[:k], atol=1e-12)
    assert abs(cmd[k] - sent) < 5e-5 and abs(cmd_ref[k] - lqr) < 5e-5
    assert abs(cmd[k] - cmd_ref[k] - 0.1) < 1e-12  # exactly the hand-made 0.1 rad
    # after it the vehicle is elsewhere: the offsets part (10 ms of 0.1 rad more through the
    # 0.1 s steer lag turn the wheels ~0.01 rad: a fraction of a millimetre, but real)
    t_off, off = ours["errors/offset_m"]
    n = len(t_off)
    np.testing.assert_allclose(off[: 1000 + 1], ref.offset_m[: 1000 + 1], atol=1e-12)
    assert np.max(np.abs(off[1100:n] - ref.offset_m[1100:n])) > 1e-4


def test_env_policies_prints_the_lqr_beating_a_random_policy(tmp_path: Path) -> None:
    text = _run(tmp_path, "env_policies.py", "--episodes", "1", "--duration", "4")
    found = dict(
        (name, (float(ret), int(steps), end))
        for name, ret, steps, end in re.findall(
            r"(\w+)\s+episode 0: return\s+(\S+) over (\d+) steps \((\w+)\)", text
        )
    )
    assert set(found) == {"lqr", "random"}, text
    lqr, rnd = found["lqr"], found["random"]
    assert lqr[1:] == (400, "duration")
    # the LQR starts 0.1 m off and closes in: never worse than staying 0.1 m off (offset
    # weight 1, heading and steer terms small for a converging controller)
    assert lqr[0] > -400 * 0.1**2
    assert rnd[0] < lqr[0]
