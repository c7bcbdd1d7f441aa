"""Drive the path-tracking environment with the scenario's LQR and with a random policy.

    python examples/env_policies.py [SCENARIO] [--episodes N] [--duration S] [--set K=V]

SCENARIO is a shipped scenario's name (found among the installed ones, so the
script runs from any folder and from a wheel install with ``concic[rl]``) or a
file (default: circle, on the kinematic plant for speed). Prints each policy's
return per episode.
"""

from __future__ import annotations

import argparse

import numpy as np

from concic.envs.gym_env import PathTrackingEnv


def episode_return(env: PathTrackingEnv, policy, seed: int) -> tuple[float, int, str]:
    env.reset(seed=seed)
    total, steps = 0.0, 0
    while True:
        _, reward, terminated, truncated, info = env.step(policy())
        total += reward
        steps += 1
        if terminated or truncated:
            return total, steps, info.get("stop_reason") or info.get("diverged", "")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", default="circle")
    parser.add_argument("--episodes", type=int, default=2)
    parser.add_argument("--duration", type=float, default=10.0, help="episode length (s)")
    parser.add_argument("--set", action="append", default=["plant=kinematic"])
    args = parser.parse_args()
    overrides = (*args.set, f"simulation.duration_s={args.duration:g}")
    env = PathTrackingEnv(args.scenario, overrides)
    rng = np.random.default_rng(0)
    policies = {
        "lqr": env.policy_action,  # the scenario's own controller, as an action
        "random": lambda: rng.uniform(-1.0, 1.0, env.action_space.shape),
    }
    for name, policy in policies.items():
        for k in range(args.episodes):
            ret, steps, end = episode_return(env, policy, seed=k)
            print(f"{name:>6}  episode {k}: return {ret:10.3f} over {steps} steps ({end})")


if __name__ == "__main__":
    main()
