"""What lowering jax's threefry2x32 unrolled on CPU saves (mjx_env/cpu_threefry.py):
evaluations compiled and run with jax's own CPU lowering (a while_loop per
draw site, `BATCHNAV_CPU_THREEFRY=jax`) and with the unrolled one, each in a
fresh process with the persistent compile cache off, the two orders
alternating over the repeats, and the two processes' episode records
compared leaf by leaf.

  .venv/bin/python -m eval.experiments.cpu_threefry [--programs clutter_planar,clutter_mjx,barn_dwa]
      [--episodes 8] [--repeats 2] [--out docs/results]

A program is an `evaluation.run_episodes` call as `batchnav eval` makes it
(the prelude of worlds and plans, the rollout, the solvability columns):
clutter_planar (state_machine, planar), clutter_mjx (state_machine, MJX) and
barn_dwa (dwa on BARN, planar), 8 s episodes. Per program and lowering: the
XLA compile seconds jax logs, the first call (compile and run) and a second
call on new episodes (the compiled programs only), each the median over
--repeats processes. Prints the table and writes cpu_threefry.json (every
time, with versions, device and XLA_FLAGS) and cpu_threefry.md. The
children inherit XLA_FLAGS: set it as tests/conftest.py does to measure the
test suite's setting instead of XLA's default.
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np
from eval import experiments

PROGRAMS = {
    "clutter_planar": dict(scenario="clutter", policy="state_machine", sets=["env.backend=planar"]),
    "clutter_mjx": dict(scenario="clutter", policy="state_machine", sets=["env.backend=mjx"]),
    "barn_dwa": dict(scenario="barn", policy="dwa", sets=["env.backend=planar"]),
}
MODES = ("jax", "unrolled")


def _child(program: str, episodes: int, out: str) -> None:
  """In this process: compile and run `program` twice, write the timing to
  out.json and the first call's records to out.npz."""
  import jax
  jax.config.update("jax_enable_compilation_cache", False)
  xla = []

  class _Log(logging.Handler):
    def emit(self, record):
      m = re.search(r"Finished XLA compilation of \S+ in ([0-9.]+) sec", record.getMessage())
      if m:
        xla.append(float(m.group(1)))

  for name in ("jax._src.dispatch", "jax._src.interpreters.pxla", "jax._src.compiler"):
    lg = logging.getLogger(name)
    lg.addHandler(_Log())
    lg.setLevel(logging.DEBUG)
    lg.propagate = False   # jax logs every compile as a warning: keep them off stderr
  jax.config.update("jax_log_compiles", True)
  from eval.pipeline import evaluation
  from eval.pipeline import spec as spec_lib
  from mjx_env import cpu_threefry
  p = PROGRAMS[program]
  spec = spec_lib.resolve(p["scenario"], p["policy"], sets=p["sets"] + ["env.time_limit=8"])
  t = time.perf_counter()
  rec, _ = evaluation.run_episodes(spec, np.arange(episodes), 0)
  first = time.perf_counter() - t
  compiled = sum(xla)
  t = time.perf_counter()
  evaluation.run_episodes(spec, np.arange(episodes, 2 * episodes), 0)
  second = time.perf_counter() - t
  np.savez(out + ".npz", **{k: np.asarray(v) for k, v in rec.items()})
  with open(out + ".json", "w") as f:
    json.dump({"lowering": cpu_threefry.installed(), "xla_compile_s": compiled, "first_call_s": first,
               "second_call_s": second, "compiles": len(xla)}, f)


def _spawn(program: str, mode: str, episodes: int, out: str) -> dict:
  env = dict(os.environ, BATCHNAV_CPU_THREEFRY=mode)
  subprocess.run([sys.executable, "-m", "eval.experiments.cpu_threefry", "--child", program,
                  "--episodes", str(episodes), "--records", out], env=env, check=True)
  with open(out + ".json") as f:
    got = json.load(f)
  assert got["lowering"] == mode, got
  return got


def measure(program: str, episodes: int, repeats: int, tmp: str) -> dict:
  runs = {m: [] for m in MODES}
  for r in range(repeats):
    for mode in (MODES if r % 2 == 0 else MODES[::-1]):
      runs[mode].append(_spawn(program, mode, episodes, os.path.join(tmp, f"{program}_{mode}_{r}")))
  recs = {m: np.load(os.path.join(tmp, f"{program}_{m}_0.npz")) for m in MODES}
  differ = [k for k in recs["jax"].files
            if not np.array_equal(recs["jax"][k], recs["unrolled"][k], equal_nan=recs["jax"][k].dtype.kind == "f")]
  med = {m: {k: statistics.median(x[k] for x in runs[m]) for k in ("xla_compile_s", "first_call_s", "second_call_s")}
         for m in MODES}
  return {"program": program, "episodes": episodes, **PROGRAMS[program], "runs": runs, "median": med,
          "xla_compile_ratio": med["unrolled"]["xla_compile_s"] / med["jax"]["xla_compile_s"],
          "first_call_ratio": med["unrolled"]["first_call_s"] / med["jax"]["first_call_s"],
          "second_call_ratio": med["unrolled"]["second_call_s"] / med["jax"]["second_call_s"],
          "records_bitwise_equal": not differ, "columns_not_equal": differ}


def parser() -> argparse.ArgumentParser:
  ap = experiments.argument_parser("python -m eval.experiments.cpu_threefry", __doc__)
  ap.add_argument("--programs", default=",".join(PROGRAMS), help="comma list of the evaluations compiled: " + ", ".join(PROGRAMS))
  ap.add_argument("--episodes", type=int, default=8, help="episodes per evaluation (default 8)")
  ap.add_argument("--repeats", type=int, default=2, help="pairs of processes per program, orders alternating (default 2)")
  ap.add_argument("--out", default="docs/results", help="directory for cpu_threefry.json and .md")
  ap.add_argument("--child", choices=sorted(PROGRAMS), help=argparse.SUPPRESS)
  ap.add_argument("--records", help=argparse.SUPPRESS)
  return ap


def main(argv=None) -> str:
  a = parser().parse_args(argv)
  if a.child:
    _child(a.child, a.episodes, a.records)
    return ""
  programs = a.programs.split(",")
  unknown = [p for p in programs if p not in PROGRAMS]
  if unknown:
    raise SystemExit(f"--programs: unknown {', '.join(unknown)}; one of {', '.join(PROGRAMS)}")
  from eval.experiments import table_writer
  from eval.output import results
  os.makedirs(a.out, exist_ok=True)
  with tempfile.TemporaryDirectory() as tmp:
    rows = [measure(p, a.episodes, a.repeats, tmp) for p in programs]
  v = results.versions()
  flags = os.environ.get("XLA_FLAGS", "")
  lines = [f"<!-- {'XLA_FLAGS=' + repr(flags) + ' ' if flags else ''}python -m eval.experiments.cpu_threefry "
           f"--programs {a.programs} --episodes {a.episodes} --repeats {a.repeats} ({v['device']}, jax {v['jax']}) -->"]
  lines += table_writer.header("program", "XLA compile s, jax's lowering", "unrolled", "ratio",
                               "first call s, jax's", "unrolled", "second call s, jax's", "unrolled",
                               "records bitwise equal")
  for r in rows:
    j, u = r["median"]["jax"], r["median"]["unrolled"]
    lines.append(table_writer.row(
        r["program"], f"{j['xla_compile_s']:.1f}", f"{u['xla_compile_s']:.1f}", f"{r['xla_compile_ratio']:.2f}",
        f"{j['first_call_s']:.1f}", f"{u['first_call_s']:.1f}", f"{j['second_call_s']:.2f}",
        f"{u['second_call_s']:.2f}", "yes" if r["records_bitwise_equal"] else "NO: " + ", ".join(r["columns_not_equal"])))
  text = table_writer.write(a.out, "cpu_threefry", {"rows": rows, "xla_flags": flags, "versions": v}, lines)
  print(text, end="")
  return text


if __name__ == "__main__":
  main()
