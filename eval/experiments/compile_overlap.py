"""What compiling independent programs side by side saves a user: CLI
commands as a user runs them (a fresh process each, the persistent compile
cache off, so every program compiles), with the programs compiled in
background threads (the default) and one after another at first call
(BATCHNAV_COMPILE_AHEAD=0), the two settings alternating in each repeat so
the machine's drift falls on both. Every results file the two write must
be byte-identical (episodes.parquet, and the figures where drawn).

  .venv/bin/python -m eval.experiments.compile_overlap [--workloads eval,leaderboard,sweep]
      [--repeats 2] [--out docs/results]

Workloads: `eval` (the default `batchnav eval`: clutter, MJX, 64 episodes,
with its figures), `leaderboard` (4 controllers x 2 scenarios, planar, 16
episodes: each entry's programs compile while the one before runs),
`sweep` (a 4-cell grid, planar, 32 episodes: the grid program compiles
beside the prelude and shortest-path columns). Prints one row per workload
(median wall and CPU seconds of each setting, the ratio of the medians,
files equal) and writes compile_overlap.json (every run, with versions,
device and core count) and compile_overlap.md.
"""
from __future__ import annotations

import argparse
import filecmp
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

from eval.experiments import table_writer
from eval.output import results
from eval import experiments

WORKLOADS = {
    "eval": ["eval", "--scenario", "clutter", "--policy", "state_machine", "--num-episodes", "64"],
    "leaderboard": ["leaderboard", "--policies", "vfh,bug2,potential_field,dwa", "--scenarios", "clutter,corner",
                    "--num-episodes", "16", "--seed", "0", "--set", "env.backend=planar"],
    "sweep": ["sweep", "--scenario", "clutter", "--grid", "r_safe=0.3,0.4,0.5,0.6", "--num-episodes", "32",
              "--no-plots", "--set", "env.backend=planar", "--set", "env.time_limit=20"],
}
COMPARED = (".parquet", ".png", ".gif")   # results files that must not change (json holds wall times)


def _files(d: str) -> list[str]:
  return sorted(os.path.relpath(os.path.join(r, f), d) for r, _, fs in os.walk(d) for f in fs
                if f.endswith(COMPARED))


def run_once(argv: list[str], ahead: bool, out: str) -> dict:
  """One command in a fresh process: wall and CPU (user + system) seconds."""
  env = dict(os.environ, BATCHNAV_COMPILE_CACHE="off", BATCHNAV_COMPILE_AHEAD="1" if ahead else "0")
  env.pop("JAX_COMPILATION_CACHE_DIR", None)
  shutil.rmtree(out, ignore_errors=True)
  before = resource.getrusage(resource.RUSAGE_CHILDREN)
  t0 = time.perf_counter()
  subprocess.run([sys.executable, "-m", "eval.cli", *argv, "--quiet", "--out", out], env=env, check=True,
                 capture_output=True)
  wall = time.perf_counter() - t0
  after = resource.getrusage(resource.RUSAGE_CHILDREN)
  cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
  return {"wall_s": wall, "cpu_s": cpu}


def measure(name: str, repeats: int) -> dict:
  argv = WORKLOADS[name]
  tmp = tempfile.mkdtemp(prefix="batchnav_overlap_")
  row = {"workload": name, "command": "batchnav " + " ".join(argv), "ahead": [], "serial": []}
  same = True
  try:
    for i in range(repeats):
      order = ("serial", "ahead") if i % 2 == 0 else ("ahead", "serial")
      for label in order:
        row[label].append(run_once(argv, label == "ahead", os.path.join(tmp, label)))
      a, b = os.path.join(tmp, "ahead"), os.path.join(tmp, "serial")
      fa, fb = _files(a), _files(b)
      same = same and fa == fb and bool(fa) and all(
          filecmp.cmp(os.path.join(a, f), os.path.join(b, f), shallow=False) for f in fa)
  finally:
    shutil.rmtree(tmp, ignore_errors=True)
  for label in ("ahead", "serial"):
    row[f"{label}_wall_median_s"] = statistics.median(r["wall_s"] for r in row[label])
    row[f"{label}_cpu_median_s"] = statistics.median(r["cpu_s"] for r in row[label])
  row["wall_ratio"] = row["ahead_wall_median_s"] / row["serial_wall_median_s"]
  row["files_equal"] = same
  return row


def parser() -> argparse.ArgumentParser:
  ap = experiments.argument_parser("python -m eval.experiments.compile_overlap", __doc__)
  ap.add_argument("--workloads", default="eval,leaderboard,sweep", help="comma list of the commands timed: " + ", ".join(WORKLOADS))
  ap.add_argument("--repeats", type=int, default=2, help="timings of each setting, alternating (default 2)")
  ap.add_argument("--out", default="docs/results", help="directory for compile_overlap.json and .md")
  return ap


def main(argv=None) -> str:
  a = parser().parse_args(argv)
  names = [w for w in a.workloads.split(",") if w]
  bad = [w for w in names if w not in WORKLOADS]
  if bad or a.repeats < 1:
    raise SystemExit(f"compile_overlap: --workloads: unknown {bad}, known {sorted(WORKLOADS)}" if bad
                     else "compile_overlap: --repeats must be >= 1")
  rows = [measure(w, a.repeats) for w in names]
  v = results.versions()
  cores = os.cpu_count()
  lines = [f"<!-- python -m eval.experiments.compile_overlap --workloads {','.join(names)} --repeats "
           f"{a.repeats} ({v['device']}, {cores} cores, jax {v['jax']}) -->"]
  lines += table_writer.header("workload", "wall s, one after another", "side by side", "ratio",
                               "CPU s, one after another", "side by side", "files equal")
  for r in rows:
    lines.append(table_writer.row(
        r["workload"], f"{r['serial_wall_median_s']:.1f}", f"{r['ahead_wall_median_s']:.1f}",
        f"{r['wall_ratio']:.2f}", f"{r['serial_cpu_median_s']:.0f}", f"{r['ahead_cpu_median_s']:.0f}",
        "yes" if r["files_equal"] else "NO"))
  text = table_writer.write(a.out, "compile_overlap", {"rows": rows, "versions": v, "cores": cores}, lines)
  print(text, end="")
  return text


if __name__ == "__main__":
  main()
