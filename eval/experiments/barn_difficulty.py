"""Success against world difficulty on BARN: per world, how often each
controller got through, beside measures of how hard the world is.

  .venv/bin/python -m eval.experiments.barn_difficulty RESULTS_DIR [RESULTS_DIR ...] \\
      [--out docs/results/barn_difficulty]

Each RESULTS_DIR is a `batchnav eval --scenario barn` directory (its
episodes.parquet has the `barn_world` column); several repeats of a world
(`--num-episodes` a multiple of the worlds run) make its per-world rate. Writes
OUT.json (per world: the difficulty measures, then per controller episodes,
successes, success rate with its Wilson interval and mean BARN score; per
measure and controller Spearman's rank correlation with the success rate)
and OUT.png (success rate per world against two measures, one colour per
controller, with the rate per quintile of the measure and its interval).

The measures are computed here from the worlds and BARN's reference paths
(not BARN's published per-world metrics, which the data set does not ship),
in the spirit of the BARN paper's (Perille et al. 2020) distance to closest
obstacle and tortuosity:
- closest_obstacle_m: over BARN's reference path (start, every path cell,
  goal; resampled every 0.05 m), the least distance from the path to a
  cylinder's surface: how narrow the tightest gap on the way is.
- mean_clearance_m: the mean of that distance along the path.
- path_length_m: the reference path's length (BARN's own, whose half is OT);
  10 m is a straight run from start to goal, so length / 10 is tortuosity.
- obstacles: cylinders in the world, walls included.
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

from eval.output import results
from eval.stats.statistics import wilson_interval
from mjx_env.struct import ConfigError
from eval import experiments

MEASURES = ("closest_obstacle_m", "mean_clearance_m", "path_length_m", "obstacles")
PLOTTED = ("closest_obstacle_m", "path_length_m")
STEP = 0.05    # [m] resampling of the reference path


def _resample(pts: np.ndarray, step: float = STEP) -> np.ndarray:
  seg = np.diff(pts, axis=0)
  out = [pts[:1]]
  for p, d in zip(pts[:-1], seg):
    n = max(1, int(np.ceil(np.hypot(*d) / step)))
    out.append(p + d * (np.arange(1, n + 1)[:, None] / n))
  return np.concatenate(out)


def world_difficulty() -> dict[str, np.ndarray]:
  """The measures of the module docstring for all 300 worlds, (300,) each."""
  from mjx_env.scenarios import barn
  d = barn.data()
  r = float(d["cylinder_radius"])
  out = {k: np.zeros(barn.NUM_WORLDS) for k in MEASURES}
  for i in range(barn.NUM_WORLDS):
    n = int(d["num_path_cells"][i])
    pts = np.concatenate([[barn.START[:2]], barn.path_cells_to_metres(d["path_cells"][i, :n]),
                          [barn.GOAL]])
    path = _resample(pts)
    cyl = d["cylinders"][i, :int(d["num_cylinders"][i])].astype(np.float64)
    gap = np.sqrt(((path[:, None, :] - cyl[None]) ** 2).sum(-1)).min(1) - r
    out["closest_obstacle_m"][i] = gap.min()
    out["mean_clearance_m"][i] = gap.mean()
    out["path_length_m"][i] = float(d["path_length"][i])
    out["obstacles"][i] = len(cyl)
  return out


def _spearman(x: np.ndarray, y: np.ndarray) -> float | None:
  from scipy.stats import spearmanr
  if len(x) < 3 or np.ptp(y) == 0 or np.ptp(x) == 0:
    return None
  return float(spearmanr(x, y).statistic)


def per_world(run_dir: str) -> tuple[str, dict]:
  """(controller label, {world: (episodes, successes, score sum)}) of a barn
  results directory."""
  ep_path = os.path.join(run_dir, "episodes.parquet")
  cols = results.read_parquet(ep_path)
  if "barn_world" not in cols:
    raise ConfigError(f"{ep_path}: no barn_world column; not a --scenario barn run")
  summary = results.read_json(os.path.join(run_dir, "summary.json"))
  label = str(summary.get("policy", os.path.basename(os.path.normpath(run_dir))))
  from mjx_env.outcomes import SUCCESS
  w = np.asarray(cols["barn_world"], np.int64)
  ok = np.asarray(cols["outcome"]) == SUCCESS
  score = np.asarray(cols["barn_score"], np.float64)
  stats = {}
  for k in np.unique(w):
    m = w == k
    stats[int(k)] = (int(m.sum()), int(ok[m].sum()), float(score[m].sum()))
  return label, stats


def analyse(run_dirs: list[str]) -> dict:
  """The OUT.json content of the module docstring."""
  diff = world_difficulty()
  runs = [per_world(d) for d in run_dirs]
  labels = [lab for lab, _ in runs]
  if len(set(labels)) != len(labels):
    labels = [f"{lab} ({d})" for lab, d in zip(labels, run_dirs)]
  worlds = sorted(set().union(*[set(s) for _, s in runs]))
  table = []
  for k in worlds:
    row = {"world": k, **{m: float(diff[m][k]) for m in MEASURES}, "controllers": {}}
    for lab, (_, s) in zip(labels, runs):
      if k in s:
        n, succ, ssum = s[k]
        lo, hi = wilson_interval(succ, n)
        row["controllers"][lab] = {"episodes": n, "successes": succ, "success_rate": succ / n,
                                   "success_ci": [lo, hi], "barn_score": ssum / n}
    table.append(row)
  corr = {}
  for m in MEASURES:
    corr[m] = {}
    for lab in labels:
      rows = [r for r in table if lab in r["controllers"]]
      x = np.array([r[m] for r in rows])
      y = np.array([r["controllers"][lab]["success_rate"] for r in rows])
      corr[m][lab] = _spearman(x, y)
  return {"runs": dict(zip(labels, run_dirs)), "measures": list(MEASURES),
          "spearman_success": corr, "worlds": table, "versions": results.versions()}


def plot(a: dict, path: str) -> str:
  """Success rate per world against the PLOTTED measures (OUT.png)."""
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  labels = list(a["runs"])
  fig, axes = plt.subplots(1, len(PLOTTED), figsize=(5.2 * len(PLOTTED), 4.0), squeeze=False)
  for ax, m in zip(axes[0], PLOTTED):
    for j, lab in enumerate(labels):
      rows = [r for r in a["worlds"] if lab in r["controllers"]]
      x = np.array([r[m] for r in rows])
      c = [r["controllers"][lab] for r in rows]
      y = np.array([v["success_rate"] for v in c])
      colour = f"C{j}"
      ax.scatter(x, y, s=9, alpha=0.35, color=colour, lw=0)
      edges = np.quantile(x, np.linspace(0, 1, 6))
      bins = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, 4)
      xs, ys, los, his = [], [], [], []
      for b in range(5):
        sel = bins == b
        if not sel.any():
          continue
        n = sum(v["episodes"] for v, s in zip(c, sel) if s)
        k = sum(v["successes"] for v, s in zip(c, sel) if s)
        lo, hi = wilson_interval(k, n)
        xs.append(x[sel].mean()); ys.append(k / n); los.append(k / n - lo); his.append(hi - k / n)
      rho = a["spearman_success"][m][lab]
      ax.errorbar(xs, ys, yerr=[los, his], color=colour, marker="o", ms=4, capsize=3, lw=1.5,
                  label=f"{lab} (Spearman {rho:+.2f})" if rho is not None else lab)
    ax.set_xlabel(m.replace("_m", " [m]").replace("_", " "))
    ax.set_ylabel("success rate of the world")
    ax.set_ylim(-0.03, 1.03)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
  fig.suptitle("BARN: success per world against difficulty (dots: worlds; line: quintiles, 95 % Wilson)",
               fontsize=9)
  fig.tight_layout()
  return results.write_png(path, fig)


def parser() -> argparse.ArgumentParser:
  ap = experiments.argument_parser("python -m eval.experiments.barn_difficulty", __doc__)
  ap.add_argument("runs", nargs="+", help="barn results directories (batchnav eval --scenario barn)")
  ap.add_argument("--out", default="results/barn_difficulty",
                  help="output path without extension: OUT.json and OUT.png")
  return ap


def main(argv=None) -> int:
  a = parser().parse_args(argv)
  try:
    res = analyse(a.runs)
  except ConfigError as e:
    sys.stderr.write(f"barn_difficulty: error: {e}\n")
    return 2
  os.makedirs(os.path.dirname(a.out) or ".", exist_ok=True)
  results.write_json(a.out + ".json", res)
  plot(res, a.out + ".png")
  for m in MEASURES:
    print(f"{m:20s} " + "  ".join(f"{lab}: {rho:+.2f}" if rho is not None else f"{lab}: -"
                                   for lab, rho in res["spearman_success"][m].items()))
  print(f"wrote {a.out}.json, {a.out}.png")
  return 0


if __name__ == "__main__":
  sys.exit(main())
