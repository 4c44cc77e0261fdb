"""Gymnasium: a random policy and a hand-tuned one on phuav's environments.

What it shows
    * ``import phuav.gym`` registers "phuav/Hover-v0" and "phuav/WallPush-v0";
      ``gymnasium.make`` gives one vehicle, ``gymnasium.make_vec`` N vehicles
      stepped in one call of the compiled loop (no training here: the point is
      the interface and the baseline a learnt policy has to beat);
    * both action modes: ``"wrench"`` (the policy commands the body wrench and
      must hold the vehicle up itself) and ``"residual"`` (the paper's EB-PBC
      runs; the policy reshapes its gains and moves its set-point);
    * the hand-tuned policy (``phuav.bridges.gym.hand_tuned_policy``) is the
      EB-PBC itself: in wrench mode its law evaluated on the observation, in
      residual mode zero, except on the wall, where it moves the set-point so
      that the spring asks for the episode's target force.  A random policy
      loses the vehicle within a second with wrench actions; with residual
      actions the EB-PBC keeps it, so random only costs accuracy.

Output: ``returns.csv`` (one row per environment, mode and policy: mean and
spread of the returns over the episodes, episode lengths) in ``--out``, and the
table on standard output; the last line is the vector form's stepping rate.
Takes about 10 s once numba's kernels are in the cache.

    python examples/gym_policies.py --out out/gym
"""

from __future__ import annotations

import argparse
import csv
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
from _check import check  # examples/_check.py: an exception, not assert

import phuav.gym  # noqa: F401  (registers the environments)
from phuav.bridges.gym import hand_tuned_policy

EPISODES = 4


def episode(env, policy, seed):
    obs, _ = env.reset(seed=seed)
    total, n = 0.0, 0
    while True:
        obs, r, term, trunc, _ = env.step(policy(obs))
        total, n = total + r, n + 1
        if term or trunc:
            return total, n, term


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None)
    out = ap.parse_args().out or Path(tempfile.mkdtemp(prefix="phuav-gym-"))
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    head = f"{'environment':<20} {'action':<9} {'policy':<11} {'return':>15}"
    print(f"{head} {'at most':>8} {'steps':>7}")
    for env_id in phuav.gym.ENV_IDS:
        for action in ("wrench", "residual"):
            env = gym.make(env_id, action=action)
            env.action_space.seed(0)
            task = env.unwrapped.task
            best = (2 if task.target_force is None else 3) * task.episode_s  # every step perfect
            policies = {"random": lambda o, space=env.action_space: space.sample(),
                        "hand-tuned": hand_tuned_policy(env)}  # fmt: skip
            means = {}
            for name, policy in policies.items():
                runs = [episode(env, policy, seed) for seed in range(EPISODES)]
                R = np.array([r for r, _, _ in runs])
                steps = np.mean([n for _, n, _ in runs])
                means[name] = R.mean()
                rows.append({"environment": env_id, "action": action, "policy": name,
                             "return_mean": R.mean(), "return_std": R.std(),
                             "episode_steps_mean": steps, "terminated": sum(t for *_, t in runs),
                             "episodes": EPISODES, "return_max": best})  # fmt: skip
                print(f"{env_id:<20} {action:<9} {name:<11} {R.mean():8.2f} ± {R.std():4.2f}"
                      f" {best:8.0f} {steps:7.0f}")  # fmt: skip
            # the EB-PBC is the better policy in every case (the example's claim)
            check(means["hand-tuned"] > means["random"], f"{env_id} {action}: {means}")
            env.close()
    with open(out / "returns.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    # the vector form: 1000 vehicles, random wrench actions, one call per step
    envs = gym.make_vec("phuav/Hover-v0", num_envs=1000, action="wrench")
    envs.reset(seed=0)
    envs.action_space.seed(0)
    envs.step(envs.action_space.sample())  # the first step loads the compiled loop
    t0, n = time.perf_counter(), 50
    for _ in range(n):
        envs.step(envs.action_space.sample())
    rate = n * envs.num_envs / (time.perf_counter() - t0)
    envs.close()
    print(f"returns in {out / 'returns.csv'}")
    print(f"vector form: {rate / 1e3:.0f} k env-steps/s at N = 1000 (random wrench actions)")


if __name__ == "__main__":
    main()
