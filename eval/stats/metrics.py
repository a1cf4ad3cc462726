"""Per-episode records -> the summary's rates and means with intervals.

Every launched episode has exactly one outcome, so the counts add up to N.
Episodes that ended in numerical_failure carry no valid measurement: they are
reported as such and left out of the other outcomes' denominators (the
summary's `valid_episodes`), and out of every mean.
"""
from __future__ import annotations

import concurrent.futures
import os

import numpy as np

from eval.stats import statistics
from mjx_env.outcomes import NUMERICAL_FAILURE, OUTCOMES, SUCCESS

MEAN_METRICS = {
    # name: (column, which episodes)
    "time_to_goal_s": ("time_to_goal_s", "success"),
    "path_length_m": ("path_length_m", "valid"),
    "min_clearance_m": ("min_clearance_m", "valid"),
    "collisions": ("collisions", "valid"),
    "dithering_per_min": ("dithering_per_min", "valid"),
    "duration_s": ("duration_s", "valid"),
}
# Means reported where the record has the column (scenario annotations).
OPTIONAL_MEAN_METRICS = {
    "barn_score": ("barn_score", "valid"),    # BARN's score, barn worlds (mjx_env/scenarios/barn.py)
}


def outcome_counts(outcome: np.ndarray) -> dict[str, int]:
  counts = np.bincount(np.asarray(outcome), minlength=len(OUTCOMES))
  if counts.size != len(OUTCOMES) or (np.asarray(outcome) < 0).any():
    raise ValueError("an episode has no outcome (still running?)")
  return {name: int(c) for name, c in zip(OUTCOMES, counts)}


def _bootstraps(jobs: list, bootstrap: int) -> list[dict]:
  """statistics.bootstrap_mean_ci of each (values, seed), in threads where
  there are enough values for it to pay."""
  one = lambda job: statistics.bootstrap_mean_ci(job[0], seed=job[1], num_resamples=bootstrap)   # noqa: E731
  workers = min(len(jobs), os.cpu_count() or 1)
  if workers < 2 or sum(len(v) for v, _ in jobs) < 4096:
    return [one(j) for j in jobs]
  with concurrent.futures.ThreadPoolExecutor(workers, thread_name_prefix="batchnav-bootstrap") as pool:
    return list(pool.map(one, jobs))


def summarize(rec: dict, seed: int, bootstrap: int = 2000) -> dict:
  outcome = np.asarray(rec["outcome"])
  n = int(outcome.size)
  counts = outcome_counts(outcome)
  assert sum(counts.values()) == n
  valid = outcome != NUMERICAL_FAILURE
  n_valid = int(valid.sum())
  outcomes = {}
  for name, k in counts.items():
    denom = n if name == "numerical_failure" else n_valid
    outcomes[name] = {**statistics.rate_summary(k, denom), "denominator": denom}
  masks = {"valid": valid, "success": outcome == SUCCESS}
  table = dict(MEAN_METRICS, **{k: v for k, v in OPTIONAL_MEAN_METRICS.items() if v[0] in rec})
  # Each mean's bootstrap draws from its own seed, so they run side by side (numpy's draws,
  # gathers and means release the GIL) with the same results as one after another.
  jobs = [(np.asarray(rec[col], np.float64)[masks[which]], seed * 1000 + j) for j, (col, which) in
          enumerate(table.values())]
  # SPL over the solvable worlds and the escape time over the escapes join the same batch
  solv = np.asarray(rec["solvable"], bool) if "solvable" in rec else None
  if solv is not None:
    jobs.append((np.asarray(rec["spl"], np.float64)[valid & solv], seed * 1000 + 98))
  trap = np.asarray(rec.get("has_trap", np.zeros(n, bool)), bool) & valid
  esc = np.asarray(rec["escaped"], bool) & trap if trap.any() else None
  if esc is not None:
    jobs.append((np.asarray(rec["escape_time_s"], np.float64)[esc], seed * 1000 + 99))
  done = _bootstraps(jobs, bootstrap)
  metrics = {name: {"mean": b["mean"], "ci95": b["ci95"], "n": b["n"], "over": which}
             for (name, (_, which)), b in zip(table.items(), done)}
  extra = iter(done[len(table):])
  out = {"num_episodes": n, "valid_episodes": n_valid, "outcomes": outcomes, "metrics": metrics,
         "denominators": "numerical_failure over all episodes; other outcomes and all means over "
                         "valid (finite) episodes; time_to_goal_s over successes"}
  if solv is not None:
    succ = outcome == SUCCESS
    out["solvable"] = {**statistics.rate_summary(int((solv & valid).sum()), n_valid),
                       "denominator": n_valid}
    out["success_given_solvable"] = {
        **statistics.rate_summary(int((succ & solv).sum()), int((solv & valid).sum())),
        "denominator": int((solv & valid).sum())}
    b = next(extra)
    out["metrics"]["spl"] = {"mean": b["mean"], "ci95": b["ci95"], "n": b["n"], "over": "solvable"}
  if esc is not None:
    out["escape"] = {**statistics.rate_summary(int(esc.sum()), int(trap.sum())),
                     "denominator": int(trap.sum())}
    b = next(extra)
    out["metrics"]["escape_time_s"] = {"mean": b["mean"], "ci95": b["ci95"], "n": b["n"],
                                       "over": "escaped"}
  return out


def format_table(summary: dict) -> str:
  """The outcome and metric table printed after a run."""
  from eval.stats.summary import Summary
  s = Summary.from_json(summary)

  def rate_line(label, r):
    rate = "-" if r.rate is None else f"{r.rate:.3f}"
    return f"{label:<18} {r.count:>6} {rate:>7}  [{r.ci95[0]:.3f}, {r.ci95[1]:.3f}]"

  lines = [f"{'outcome':<18} {'count':>6} {'rate':>7}  95% interval"]
  lines += [rate_line(name, r) for name, r in s.outcomes.items()]
  for r, label in ((s.solvable, "solvable worlds"), (s.success_given_solvable, "success | solvable"),
                   (s.escape, "escaped (trap)")):
    if r is not None:
      lines.append(rate_line(label, r))
  lines.append("")
  lines.append(f"{'metric':<18} {'mean':>8}  {'95% interval':<20} {'n':>5}")
  for name, m in s.metrics.items():
    if m.mean is None:
      lines.append(f"{name:<18} {'-':>8}  {'-':<20} {m.n:>5}")
    else:
      ci = f"[{m.ci95[0]:.3f}, {m.ci95[1]:.3f}]"
      lines.append(f"{name:<18} {m.mean:>8.3f}  {ci:<20} {m.n:>5}")
  return "\n".join(lines)
