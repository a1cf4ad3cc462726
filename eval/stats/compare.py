"""Paired comparison of two result directories run on identical worlds.

Worlds are identical when the scenario, its config, the robot, the seed and
the episode indices agree (episode i's world is a function of those alone);
otherwise the comparison is refused. So is one whose environment settings
differ (time limit, control period, noise, drive, backend, ...: anything that
can change an outcome other than the controller), unless asked for with
allow_different, and then the differences head the table. For each outcome
and the trap escape: the difference in rate (A - B) with Newcombe's paired
95% interval and an exact McNemar test; for time to goal, path length,
clearance, SPL, escape time and dithering: the mean paired difference with a
seeded bootstrap interval over episodes where both have a value. And how
far the two agree episode by episode: how many episodes have every column
both record the same (NaN the same as NaN), and, for each column that
differs, in how many episodes and by how much at most, so that a change
meant to keep results (a faster build, a setting believed neutral) can be
checked on the same worlds.
"""
from __future__ import annotations

import os

import numpy as np

from eval.output import results
from eval.stats import statistics
from mjx_env.outcomes import NUMERICAL_FAILURE, OUTCOMES
from mjx_env.struct import ConfigError


def load(d: str) -> tuple[dict, dict]:
  s, e = os.path.join(d, "summary.json"), os.path.join(d, "episodes.parquet")
  if not (os.path.isfile(s) and os.path.isfile(e)):
    raise ConfigError(f"compare {d}: not a results directory (summary.json and episodes.parquet)")
  return results.read_json(s), results.read_parquet(e)


def same_worlds(sa: dict, sb: dict, ea: dict, eb: dict) -> str | None:
  """None when both ran the same worlds, else what differs."""
  if sa["scenario"] != sb["scenario"]:
    return f"scenario {sa['scenario']} vs {sb['scenario']}"
  if sa["config"]["scenario"] != sb["config"]["scenario"]:
    diff = [k for k in sa["config"]["scenario"] if sa["config"]["scenario"][k] != sb["config"]["scenario"].get(k)]
    return f"scenario config ({', '.join(diff)})"
  if sa["robot"] != sb["robot"]:
    return f"robot {sa['robot']} vs {sb['robot']}"
  if sa["seed"] != sb["seed"]:
    return f"seed {sa['seed']} vs {sb['seed']}"
  if not np.array_equal(np.asarray(ea["episode"]), np.asarray(eb["episode"])):
    return "episode indices"
  for k in ("start_x", "start_y", "goal_x", "goal_y"):
    if k in ea and k in eb and not np.array_equal(ea[k], eb[k]):
      return f"worlds ({k})"
  return None


def setting_differences(sa: dict, sb: dict) -> list[str]:
  """Every environment setting that can change an outcome (time limit,
  control period, noise, drive, backend, robot, physics, stuck rule ...),
  as "env.KEY: A vs B", where the two runs differ. The controller's own
  parameters are what a comparison compares, so they are not listed."""
  ea, eb = sa["config"]["env"], sb["config"]["env"]
  return [f"env.{k}: {ea.get(k)!r} vs {eb.get(k)!r}" for k in sorted(set(ea) | set(eb))
          if ea.get(k) != eb.get(k)]


def label(d: str, s: dict) -> str:
  """A run's name in a table: its policy, and a sweep cell's parameter values."""
  cell = s.get("cell")
  if cell:
    vals = ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in cell["values"].items())
    return f"{s['policy']} [{vals}]"
  return s["policy"]


METRICS = ("time_to_goal_s", "path_length_m", "min_clearance_m", "spl", "escape_time_s",
           "dithering_per_min")


def agreement(ea: dict, eb: dict) -> dict:
  """Episode by episode, over the columns both tables hold: the number of
  episodes equal in every one (NaN equal to NaN), and per differing column
  the episodes where it differs and, for a numeric one, the largest absolute
  difference where both are finite."""
  n = len(np.asarray(ea["episode"]))
  same_all = np.ones(n, bool)
  differing = {}
  for k in sorted(set(ea) & set(eb)):
    a, b = np.asarray(ea[k]), np.asarray(eb[k])
    if a.dtype.kind in "fc" or b.dtype.kind in "fc":
      a, b = a.astype(float), b.astype(float)
      same = (a == b) | (np.isnan(a) & np.isnan(b))
    else:
      same = a == b
    same_all &= same
    if not same.all():
      d = {"episodes": int((~same).sum())}
      if a.dtype.kind in "biufc" and b.dtype.kind in "biufc":
        both = ~same & np.isfinite(a.astype(float)) & np.isfinite(b.astype(float))
        d["max_abs_difference"] = float(np.abs(a[both].astype(float) - b[both].astype(float)).max()) \
            if both.any() else None
      differing[k] = d
  return {"identical_episodes": int(same_all.sum()), "columns": len(set(ea) & set(eb)),
          "differing": differing}


def compare(dir_a: str, dir_b: str, seed: int = 0, allow_different: bool = False) -> dict:
  sa, ea = load(dir_a)
  sb, eb = load(dir_b)
  why = same_worlds(sa, sb, ea, eb)
  if why is not None:
    raise ConfigError(f"compare: the two runs are not on identical worlds ({why})")
  diffs = setting_differences(sa, sb)
  if diffs and not allow_different:
    raise ConfigError(f"compare: the runs' outcome-changing settings differ ({'; '.join(diffs)}); "
                      "pass --allow-different to compare them anyway")
  oa, ob = np.asarray(ea["outcome"]), np.asarray(eb["outcome"])
  valid = (oa != NUMERICAL_FAILURE) & (ob != NUMERICAL_FAILURE)
  out = {"a": {"dir": dir_a, "policy": sa["policy"], "label": label(dir_a, sa), "config": sa["config"]},
         "b": {"dir": dir_b, "policy": sb["policy"], "label": label(dir_b, sb), "config": sb["config"]},
         "setting_differences": diffs,
         "num_episodes": int(len(oa)), "paired_episodes": int(valid.sum()), "agreement": agreement(ea, eb),
         "outcomes": {}, "metrics": {}}
  for code, name in enumerate(OUTCOMES):
    if name == "numerical_failure":
      continue
    out["outcomes"][name] = statistics.paired_difference(oa[valid] == code, ob[valid] == code)
  trap = np.asarray(ea.get("has_trap", np.zeros(len(oa), bool)), bool) & valid
  if trap.any():
    out["escape"] = statistics.paired_difference(np.asarray(ea["escaped"], bool)[trap],
                                                 np.asarray(eb["escaped"], bool)[trap])
  for j, m in enumerate(METRICS):
    if m not in ea or m not in eb:
      continue
    a, b = np.asarray(ea[m], float), np.asarray(eb[m], float)
    ok = valid & np.isfinite(a) & np.isfinite(b)
    d = statistics.bootstrap_mean_ci(a[ok] - b[ok], seed=seed * 100 + j)
    out["metrics"][m] = {"mean_difference": d["mean"], "ci95": d["ci95"], "n": d["n"]}
  return out


def format_table(c: dict) -> str:
  lines = [f"A = {c['a']['dir']} ({c['a'].get('label', c['a']['policy'])}), "
           f"B = {c['b']['dir']} ({c['b'].get('label', c['b']['policy'])}); "
           f"{c['paired_episodes']} paired episodes"]
  if c.get("setting_differences"):
    lines.append("settings differ (--allow-different): " + "; ".join(c["setting_differences"]))
  ag = c.get("agreement")
  if ag:
    line = (f"identical in all {ag['columns']} columns: {ag['identical_episodes']:,} of "
            f"{c['num_episodes']:,} episodes")
    if ag["differing"]:
      line += "; differing: " + ", ".join(
          f"{k} ({d['episodes']:,}" + (f", up to {d['max_abs_difference']:.3g}" if d.get("max_abs_difference")
                                       is not None else "") + ")" for k, d in ag["differing"].items())
    lines.append(line)
  lines.append(f"{'outcome':<10} {'rate A':>7} {'rate B':>7} {'A - B':>7}  {'95% interval':<18} "
               f"{'A only':>6} {'B only':>6} {'McNemar p':>10}")
  rows = dict(c["outcomes"], **({"escaped": c["escape"]} if "escape" in c else {}))
  for name, d in rows.items():
    if d["diff"] is None:
      continue
    lines.append(f"{name:<10} {d['rate_a']:>7.3f} {d['rate_b']:>7.3f} {d['diff']:>+7.3f}  "
                 f"[{d['ci95'][0]:+.3f}, {d['ci95'][1]:+.3f}]   {d['only_a']:>6} {d['only_b']:>6} "
                 f"{d['mcnemar_p']:>10.3g}")
  for name, d in c["metrics"].items():
    if d["mean_difference"] is not None:
      lines.append(f"{name:<18} mean A - B {d['mean_difference']:+.3f} "
                   f"[{d['ci95'][0]:+.3f}, {d['ci95'][1]:+.3f}] over {d['n']} episodes")
  return "\n".join(lines)
