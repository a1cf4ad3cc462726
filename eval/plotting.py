"""Plots of a results directory, re-simulating a few episodes for their
trajectories (deterministic: the same seed and episode indices give the same
worlds and paths as the evaluation)."""
from __future__ import annotations

import os

import numpy as np

import policies
from eval import config as config_lib
from eval import plots, rollout
from eval.evaluation import env_for


def spec_from_summary(summary: dict) -> config_lib.RunSpec:
  cfg = summary["config"]
  sets = {}
  for ns in ("scenario", "env", "policy"):
    for k, v in cfg[ns].items():
      if ns == "env" and k == "robot":
        continue
      sets[f"{ns}.{k}"] = str(v)
  return config_lib.resolve(summary["scenario"], summary["policy"], summary["robot"], sets)


def plot_results(out: str, summary: dict, episodes: dict, trajectories: bool = True,
                 num: int = 12) -> list[str]:
  paths = [plots.outcome_bars(os.path.join(out, "outcomes.png"), [summary])]
  if trajectories:
    spec = spec_from_summary(summary)
    env = env_for(spec)
    pol = policies.get(spec.policy)
    idx = np.asarray(episodes["episode"])[:num]
    keys = rollout.episode_keys(summary["seed"], idx)
    tr = rollout.trajectories(env, pol, spec.params, keys)
    rec = dict(tr["record"], episode=idx)
    title = f"{spec.policy} on {spec.scenario} ({spec.robot}), seed {summary['seed']}"
    paths.append(plots.trajectories(os.path.join(out, "trajectories.png"), tr["traj"], rec,
                                    tr["world"], env.robot.radius, title=title))
    paths.append(plots.animation(os.path.join(out, "episodes.gif"), tr["traj"], rec, tr["world"],
                                 env.robot.radius, env.robot.lidar.angles(), env.robot.lidar.mount,
                                 episodes=(0, 1, 2)))
  return paths
