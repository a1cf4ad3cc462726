"""What `batchnav tune` maximizes: an objective over a candidate's episodes,
optionally subject to constraints, computed in numpy from the episode columns
(EpisodeRecord plus evaluation.annotate's: spl, barn_score).

Per-episode values (an episode that ended in numerical_failure counts as a
failure everywhere: no success, SPL 0, score 0, and as a collision):
  success     1[outcome == success]
  collision   1[outcome == collision or numerical_failure]
  timeout     1[outcome == timeout]
  stuck       1[outcome == stuck]
  spl         the episode's SPL, over solvable worlds only (needs the
              scenario's solvability: a centred arena or its own planner)
  barn_score  BARN's score (scenario barn)
A candidate's value is the mean over its episodes (spl: over its solvable
ones; 0 where it has none).

Objectives: success, spl, barn_score (maximized) and -collision (minus the
collision rate: collisions minimized). A constraint is `METRIC<=BOUND` or
`METRIC>=BOUND` over the metrics above. The penalized objective (RULE): a
candidate that meets every constraint scores its objective; one that does not
scores LO - v, LO the objective's lowest possible value and v the summed
violation (e.g. collision rate - 0.01 for collision<=0.01), so it ranks below
every feasible candidate, and among infeasible ones the closer ranks higher.
"""
from __future__ import annotations

import dataclasses
import math
import re

import numpy as np

from eval.stats import statistics
from mjx_env import planning, scenarios
from mjx_env.outcomes import COLLISION, NUMERICAL_FAILURE, STUCK, SUCCESS, TIMEOUT
from mjx_env.struct import ConfigError

OBJECTIVES = ("success", "spl", "barn_score", "-collision")
METRICS = ("success", "collision", "timeout", "stuck", "spl", "barn_score")
RANGES = {"success": (0.0, 1.0), "collision": (0.0, 1.0), "timeout": (0.0, 1.0), "stuck": (0.0, 1.0),
          "spl": (0.0, 1.0), "barn_score": (0.0, 0.5)}
RATES = ("success", "collision", "timeout", "stuck")
_CODES = {"success": SUCCESS, "timeout": TIMEOUT, "stuck": STUCK}
_DESCRIBE = {"success": "the success rate", "collision": "the collision rate",
             "timeout": "the timeout rate", "stuck": "the stuck rate",
             "spl": "the mean SPL over solvable worlds", "barn_score": "the mean BARN score"}

RULE = ("a candidate meeting every constraint scores its objective; one violating them scores "
        "LO - v (LO: the objective's lowest possible value, v: the summed violation, each constraint's "
        "metric beyond its bound), so it ranks below every feasible candidate and the closer ranks higher; "
        "constraints are estimated on the same training episodes as the objective")


@dataclasses.dataclass(frozen=True)
class Objective:
  name: str       # one of OBJECTIVES
  metric: str     # one of METRICS
  sign: float     # +1 maximize the metric, -1 minimize it

  @property
  def low(self) -> float:
    """The lowest value the objective can take."""
    lo, hi = RANGES[self.metric]
    return lo if self.sign > 0 else -hi

  def statement(self) -> str:
    if self.sign > 0:
      return f"maximize {_DESCRIBE[self.metric]}"
    return f"maximize minus {_DESCRIBE[self.metric]} (minimize {self.metric})"


@dataclasses.dataclass(frozen=True)
class Constraint:
  metric: str
  op: str         # "<=" or ">="
  bound: float

  @property
  def text(self) -> str:
    return f"{self.metric}{self.op}{self.bound:g}"

  def violation(self, value):
    """How far beyond the bound (0 where met); value may be an array."""
    value = np.asarray(value, np.float64)
    return np.maximum(0.0, value - self.bound) if self.op == "<=" else np.maximum(0.0, self.bound - value)


def parse_objective(text: str) -> Objective:
  t = (text or "").strip()
  if t not in OBJECTIVES:
    raise ConfigError(f"--objective={text!r}: unknown objective, one of {', '.join(OBJECTIVES)} "
                      "(write --objective=-collision)")
  if t.startswith("-"):
    return Objective(name=t, metric=t[1:], sign=-1.0)
  return Objective(name=t, metric=t, sign=1.0)


_CONSTRAINT = re.compile(r"\s*([A-Za-z_]+)\s*(<=|>=)\s*(\S+)\s*")


def parse_constraint(text: str) -> Constraint:
  m = _CONSTRAINT.fullmatch(text or "")
  if m is None:
    raise ConfigError(f"--constraint {text!r}: expected METRIC<=BOUND or METRIC>=BOUND, METRIC one of "
                      f"{', '.join(METRICS)}")
  metric, op, bound = m.groups()
  if metric not in METRICS:
    raise ConfigError(f"--constraint {text!r}: unknown metric {metric!r}, one of {', '.join(METRICS)}")
  try:
    b = float(bound)
  except ValueError:
    raise ConfigError(f"--constraint {text!r}: the bound {bound!r} is not a number") from None
  lo, hi = RANGES[metric]
  if not (math.isfinite(b) and lo <= b <= hi):
    raise ConfigError(f"--constraint {text!r}: the bound must be in [{lo:g}, {hi:g}] ({metric}'s range)")
  return Constraint(metric=metric, op=op, bound=b)


def metrics_needed(objective: Objective, constraints=()) -> tuple[str, ...]:
  names = [objective.metric] + [c.metric for c in constraints]
  return tuple(dict.fromkeys(names))


def _annotation_columns(scenario: str, scenario_config) -> set:
  """The columns the scenario's own annotate adds, found by calling it on a
  one-episode record (numpy only, nothing compiles)."""
  own = scenarios.info(scenario).annotate
  if own is None:
    return set()
  rec = {"outcome": np.zeros(1, np.int32), "time_to_goal_s": np.full(1, np.nan),
         "reached_goal_s": np.full(1, np.nan), "path_length_m": np.zeros(1), "duration_s": np.zeros(1)}
  try:
    return set(own(scenario_config, np.zeros(1, np.int64), rec))
  except Exception:   # an annotate needing more columns: assume it adds nothing we need
    return set()


def has_solvability(scenario: str, scenario_config) -> bool:
  """Whether episodes of the scenario get solvable / shortest_path_m (and so
  spl): envs.solvability_columns' rule."""
  return (scenarios.info(scenario).shortest_path is not None
          or planning.arena_extent(scenario_config) is not None)


def check_available(objective: Objective, constraints, scenario: str, scenario_config) -> None:
  """A ConfigError naming the objective or constraint the scenario cannot
  provide (spl without solvability, barn_score off barn)."""
  what = [("--objective", objective.name, objective.metric)] + \
         [("--constraint", c.text, c.metric) for c in constraints]
  annotations = None
  for flag, text, metric in what:
    if metric == "spl" and not has_solvability(scenario, scenario_config):
      raise ConfigError(f"{flag} {text}: scenario {scenario} has no shortest path (no centred arena, "
                        "no planner of its own), so no SPL")
    if metric == "barn_score":
      if annotations is None:
        annotations = _annotation_columns(scenario, scenario_config)
      if "barn_score" not in annotations:
        raise ConfigError(f"{flag} {text}: scenario {scenario} has no barn_score (scenario barn has)")


def per_episode(rec: dict, metric: str) -> np.ndarray:
  """One value per episode, float64; NaN where the metric does not apply
  (spl on an unsolvable world)."""
  outcome = np.asarray(rec["outcome"])
  if metric == "collision":
    return ((outcome == COLLISION) | (outcome == NUMERICAL_FAILURE)).astype(np.float64)
  if metric in _CODES:
    return (outcome == _CODES[metric]).astype(np.float64)
  if metric == "spl":
    spl = np.nan_to_num(np.asarray(rec["spl"], np.float64), nan=0.0)
    spl = np.where(outcome == NUMERICAL_FAILURE, 0.0, spl)
    return np.where(np.asarray(rec["solvable"], bool), spl, np.nan)
  if metric == "barn_score":
    s = np.nan_to_num(np.asarray(rec["barn_score"], np.float64), nan=0.0)
    return np.where(outcome == NUMERICAL_FAILURE, 0.0, s)
  raise KeyError(metric)


def value(rec: dict, metric: str) -> float:
  """The candidate's value of `metric` over its episodes (0 where none applies)."""
  v = per_episode(rec, metric)
  v = v[np.isfinite(v)]
  return float(v.mean()) if v.size else 0.0


def score(objective: Objective, constraints, values: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
  """(objective, penalized objective, total violation), arrays over
  candidates, from values {metric: (n,) array}."""
  obj = objective.sign * np.asarray(values[objective.metric], np.float64)
  viol = np.zeros_like(obj)
  for c in constraints:
    viol = viol + c.violation(values[c.metric])
  pen = np.where(viol > 0, objective.low - viol, obj)
  return obj, pen, viol


def estimate(rec: dict, metric: str, seed: int, sign: float = 1.0) -> dict:
  """sign * metric on a set of episodes with a 95% interval: Wilson for a
  rate, percentile bootstrap for a mean."""
  v = per_episode(rec, metric)
  if metric in RATES:
    k, n = int(np.sum(v == 1.0)), int(v.size)
    r = statistics.rate_summary(k, n)
    val, ci = r["rate"], r["ci95"]
    out = {"count": k, "n": n}
  else:
    b = statistics.bootstrap_mean_ci(v, seed=seed)
    val, ci = b["mean"], b["ci95"]
    out = {"n": b["n"]}
  if val is not None and sign < 0:
    val, ci = -val, [-ci[1], -ci[0]]
  return {"value": val, "ci95": ci, **out,
          "interval": "Wilson 95%" if metric in RATES else "bootstrap 95% (percentile)"}


def paired(rec_a: dict, rec_b: dict, metric: str, seed: int, sign: float = 1.0) -> dict:
  """sign * (A - B) of metric on the same episodes: Newcombe's paired interval
  and exact McNemar for a rate, a bootstrap over paired per-episode
  differences for a mean."""
  a, b = per_episode(rec_a, metric), per_episode(rec_b, metric)
  if metric in RATES:
    d = statistics.paired_difference(a == 1.0, b == 1.0)
    diff, ci = d["diff"], d["ci95"]
    out = {"n": d["n"], "only_a": d["only_a"], "only_b": d["only_b"], "mcnemar_p": d["mcnemar_p"],
           "interval": f"Newcombe paired 95%, exact McNemar p; only_a / only_b: episodes with {metric} "
                       "in A only / B only"}
  else:
    ok = np.isfinite(a) & np.isfinite(b)
    d = statistics.bootstrap_mean_ci(a[ok] - b[ok], seed=seed)
    diff, ci = d["mean"], d["ci95"]
    out = {"n": d["n"], "interval": "bootstrap 95% of the paired differences"}
  if diff is not None and sign < 0:
    diff, ci = -diff, [-ci[1], -ci[0]]
  return {"difference": diff, "ci95": ci, **out}
