"""Plots of a results directory, re-simulating a few episodes for their
trajectories (deterministic: the same seed and episode indices give the same
worlds and paths as the evaluation)."""
from __future__ import annotations

import os

import numpy as np

import policies
from eval.pipeline import spec as config_lib
from eval.output import figures as plots
from eval.pipeline import rollout
from eval.pipeline.envs import env_for
from eval.pipeline.evaluation import FIGURE_EPISODES


def spec_from_summary(summary: dict) -> config_lib.RunSpec:
  cfg = summary["config"]
  sets = {}

  def flat(prefix, d):
    for k, v in d.items():
      if isinstance(v, dict) and "sha256" in v or isinstance(v, list):
        continue   # arrays (a learned policy's weights) come with the policy, not from --set
      if isinstance(v, dict):
        flat(f"{prefix}{k}.", v)
      elif prefix + k != "env.robot":
        sets[prefix + k] = str(v)

  for ns in ("scenario", "env", "policy"):
    flat(f"{ns}.", cfg[ns])
  return config_lib.resolve(summary["scenario"], summary["policy"], summary["robot"], sets)


def plot_results(out: str, summary: dict, episodes: dict, trajectories: bool = True,
                 num: int = FIGURE_EPISODES, figures=None) -> list[str]:
  """outcomes.png and, with `trajectories`, trajectories.png and episodes.gif
  of the first `num` episodes. `figures`: EvalResult.figures, the
  trajectories simulated beside the evaluation in its own worlds, used
  where they are these episodes' (else the episodes are simulated again,
  their worlds generated from the seed)."""
  paths = [plots.outcome_bars(os.path.join(out, "outcomes.png"), [summary])]
  if trajectories:
    spec = spec_from_summary(summary)
    env = env_for(spec)
    pol = policies.get(spec.policy)
    idx = np.asarray(episodes["episode"])[:num]
    keys = rollout.episode_keys(summary["seed"], idx)
    tr = None
    if figures is not None:
      done, tr = figures.result()
      tr = tr if np.array_equal(done, idx) else None
    if tr is None:
      tr = rollout.trajectories(env, pol, spec.params, keys, idx)
    rec = dict(tr["record"], episode=idx)
    title = f"{spec.policy} on {spec.scenario} ({spec.robot}), seed {summary['seed']}"
    back = env.info.backdrop(spec.scenario_config) if env.info.backdrop is not None else None
    paths.append(plots.trajectories(os.path.join(out, "trajectories.png"), tr["traj"], rec,
                                    tr["world"], env.robot.radius, title=title, backdrop=back))
    paths.append(plots.animation(os.path.join(out, "episodes.gif"), tr["traj"], rec, tr["world"],
                                 env.robot.radius, env.robot.lidar.angles(), env.robot.lidar.mount,
                                 episodes=(0, 1, 2), backdrop=back))
  return paths


def plot_sweep(out: str, summary: dict) -> list[str]:
  """Heatmaps (success, collision) over the first two axes, lines over one."""
  grid = summary["grid"]
  cells = summary["cells"]
  paths = []
  if len(grid) == 1:
    xs = [float(v) for v in grid[0]["values"]]
    series = {}
    for o in ("success", "collision", "timeout", "stuck"):
      rate = np.array([c["outcomes"][o]["rate"] or 0.0 for c in cells])
      lo = np.array([c["outcomes"][o]["ci95"][0] for c in cells])
      hi = np.array([c["outcomes"][o]["ci95"][1] for c in cells])
      series[o] = (rate, lo, hi)
    title = f"{summary['policy']} on {summary['scenario']}, N = {summary['num_episodes']} per cell"
    paths.append(plots.sweep_lines(os.path.join(out, "sweep_lines.png"), xs, series, grid[0]["key"], title))
    return paths
  ax_x, ax_y = grid[1], grid[0]          # cells are row-major over grid order
  xs, ys = ax_x["values"], ax_y["values"]
  others = int(np.prod([len(g["values"]) for g in grid[2:]])) if len(grid) > 2 else 1
  for o in ("success", "collision"):
    vals = np.zeros((len(ys), len(xs)))
    lo, hi = np.zeros_like(vals), np.zeros_like(vals)
    for c in cells[:: others] if others > 1 else cells:
      i = c["index"] // others
      a, b = divmod(i, len(xs))
      vals[a, b] = c["outcomes"][o]["rate"] or 0.0
      lo[a, b], hi[a, b] = c["outcomes"][o]["ci95"]
    title = (f"{o} rate (95% interval): {summary['policy']} on {summary['scenario']}, "
             f"N = {summary['num_episodes']} per cell" + (" (first values of further axes)" if others > 1 else ""))
    paths.append(plots.sweep_heatmap(os.path.join(out, f"sweep_{o}.png"), [float(v) for v in xs],
                                     [float(v) for v in ys], vals, lo, hi, ax_x["key"], ax_y["key"], title))
  return paths
