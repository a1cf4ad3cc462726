"""What skipping MJX's forward at the reset saves: the compile of one MJX
rollout program (eval/pipeline/rollout.py make_runner) with the reset's
mjx.forward and without it (the rollouts' default, Drive.init(forward=False)),
compiled back to back in this process, and how the two programs' episode
records compare. The physics is the same (tests/test_env.py and
tests/test_wheeled.py: one compiled step from a state with its derived
quantities and from the state alone, bit for bit), but XLA compiles the two
programs differently, so a record may differ in its last bits: the columns
that differ and the largest difference are reported.

  .venv/bin/python -m eval.experiments.reset_forward [--drives kinematic,wheeled]
      [--episodes 8] [--repeats 2] [--out docs/results]

Prints one row per drive (compile seconds, each the median of --repeats
compiles that bypass the persistent compile cache; the ratio; outcomes
equal; the columns not bitwise equal and their largest difference) and
writes reset_forward.json (every time, with versions and device) and
reset_forward.md.
"""
from __future__ import annotations

import argparse
import statistics
import time

import jax
import numpy as np

import mjx_env
import policies
from eval.experiments import table_writer
from eval.output import results
from eval.pipeline import rollout
from eval import experiments


def _compile(run, args):
  t = time.perf_counter()
  low = run.lower(*args)
  t_low = time.perf_counter() - t
  t = time.perf_counter()
  comp = low.compile()
  return comp, t_low, time.perf_counter() - t


def measure(drive: str, episodes: int, repeats: int) -> dict:
  env = mjx_env.NavEnv("clutter", None, mjx_env.EnvConfig(backend="mjx", drive=drive, time_limit=5.0))
  pol = policies.get("state_machine")
  params = pol.default_params(env.robot)
  keys = rollout.episode_keys(0, np.arange(episodes))
  args = (params, keys, None, env.config)
  row = {"drive": drive, "episodes": episodes}
  records = {}
  for forward in (True, False):
    lows, comps = [], []
    for _ in range(repeats):   # a new jit each time: nothing reused from the last
      run = rollout.make_runner(env, pol, reset_forward=forward)
      comp, t_low, t_comp = _compile(run, args)
      lows.append(t_low)
      comps.append(t_comp)
    rec = jax.device_get(comp(*args))
    records[forward] = rec.columns()
    key = "with_forward" if forward else "without_forward"
    row[key] = {"lower_s": lows, "compile_s": comps}
  med = {k: statistics.median(row[k]["compile_s"]) for k in ("with_forward", "without_forward")}
  row["compile_ratio"] = med["without_forward"] / med["with_forward"]
  a, b = records[True], records[False]
  differ = [c for c in a if not np.array_equal(a[c], b[c], equal_nan=True)]
  row["outcomes_equal"] = bool(np.array_equal(a["outcome"], b["outcome"]))
  row["columns_not_bitwise_equal"] = differ
  row["largest_difference"] = {c: float(np.nanmax(np.abs(a[c].astype(np.float64) - b[c]))) for c in differ}
  return row


def parser() -> argparse.ArgumentParser:
  ap = experiments.argument_parser("python -m eval.experiments.reset_forward", __doc__)
  ap.add_argument("--drives", default="kinematic,wheeled", help="comma list of drives whose rollout is compiled (default kinematic,wheeled)")
  ap.add_argument("--episodes", type=int, default=8, help="episodes per rollout (default 8)")
  ap.add_argument("--repeats", type=int, default=2, help="compiles of each program; the median is reported (default 2)")
  ap.add_argument("--out", default="docs/results", help="directory for reset_forward.json and .md")
  return ap


def main(argv=None) -> str:
  a = parser().parse_args(argv)
  jax.config.update("jax_enable_compilation_cache", False)   # every compile is a compile
  rows = [measure(d, a.episodes, a.repeats) for d in a.drives.split(",")]
  v = results.versions()
  lines = [f"<!-- python -m eval.experiments.reset_forward --drives {a.drives} --episodes {a.episodes} "
           f"--repeats {a.repeats} ({v['device']}, jax {v['jax']}) -->"]
  lines += table_writer.header("drive", "compile s, reset with forward", "compile s, without",
                               "ratio", "outcomes equal", "records not bitwise equal")
  for r in rows:
    diff = ", ".join(f"{c} (by {d:.1e})" for c, d in r["largest_difference"].items()) or "none"
    lines.append(table_writer.row(
        r["drive"], f"{statistics.median(r['with_forward']['compile_s']):.2f}",
        f"{statistics.median(r['without_forward']['compile_s']):.2f}", f"{r['compile_ratio']:.2f}",
        "yes" if r["outcomes_equal"] else "NO", diff))
  text = table_writer.write(a.out, "reset_forward", {"rows": rows, "versions": v}, lines)
  print(text, end="")
  return text


if __name__ == "__main__":
  main()
