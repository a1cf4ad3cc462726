"""The figures the pages leave to a GPU, in one command, part by part:

  python -m eval.experiments.gpu_rows [--parts x2s,x1s,...] [--only NAME,...] [--budget 540]
      [--out results/gpu_rows] [--dry-run]

Each part is one or more of the commands BENCHMARKS.md and docs/ give for
their GPU rows, run as a user runs them (a fresh process each, `python -m
eval.cli` standing for `batchnav`), in the order the parts are named, each
writing its JSON (and results directories) under OUT. The budget is the
wall time in seconds the whole run may take (`--only` keeps, of the
parts named, the commands of those names, e.g. `--parts b --only
barn_bug2,barn_difficulty_bug2`): a command that would start
with less than MIN_START seconds of it left is skipped, and one that runs
past its own limit or the budget's end is stopped (SIGTERM, then SIGKILL),
so a run on a leased machine ends inside its lease with every finished
part written. After each command OUT/rows.json is rewritten atomically:
every command's argv, exit status, wall time and log file
(OUT/logs/NAME.log), the skipped ones, the device (nvidia-smi's name,
memory and driver where it exists) and the versions.

Parts (`--parts list` prints them with their commands):
  x2s  MJX rollouts at 4,096 and 32,768 worlds and `batchnav eval` of
       10,000 episodes end to end, cold and warm (issue targets: MJX
       >= 5 M control steps/s at 32k, eval <= 10 s warm / 30 s cold)
  e    the end-to-end row of x2s alone (no rollout rows), with where its
       warm start went (timing.marks), and a warm run under -X importtime
  x1s  planar rollouts to 131,072 worlds, the lidar to 262,144 worlds, the
       C MuJoCo baseline timed >= 10 s, median of 3; then the BARN-class
       lidar row (720 rays x 365 cylinders) on its own, its compile being long
  x0   part x2s again with env.contact_slots=0 (every obstacle slot, the
       default before 4 slots were)
  pl   grid planning by passes against the Jacobi sweeps at 1,024 worlds
       (BENCHMARKS.md lever 4b; the fallback is planning.relaxation("jacobi")),
       then BARN's free cells with and without the pillar windows (lever 6)
  ag   10,000 clutter episodes with 4 contact slots and with every slot, on
       the same worlds, and `batchnav compare` of the two (docs/backends.md)
  h    docs/examples/host_controller.py at 4,096 worlds (docs/your_controller.md)
  mi   the map tile index at 1,024 worlds (docs/maps.md, "The tile index")
  b    BARN's 300 worlds x 100 for vfh, state_machine, potential_field,
       bug2, subsumption(state_machine) and lidar_regions, with
       barn_difficulty (docs/barn.md; dwa's is there already)
  bk   BARN's 50 test worlds x 20 in MJX, 4 contact slots and every slot
       (docs/barn.md, "The MJX backend on BARN")
  u    docs/tuning.md's commands ("On one GPU")
  co   compile_overlap on the GPU host (docs/scaling.md, "side by side")
  lv   MJX's levers paired on the same 32,768 worlds (physics dt, solver and
       line-search iterations, the model's flags as compiled), then MJX at
       131,072 worlds (BENCHMARKS.md, "MJX's levers paired on one H100")
  ll   the lidar against the build before its levers (variant rows) in the
       planar rollout at 131,072 worlds; alone at 262,144 worlds against
       that, the CPU's layout, the levers tried and each half of the test;
       then on BARN at 4,096 (BENCHMARKS.md, "The lidar's tests by
       platform")
"""
from __future__ import annotations

import argparse
import json
import os
import shlex
import signal
import subprocess
import sys
import time
from eval import experiments

MIN_START = 20          # [s] of budget a command needs left to start
BN = ["-m", "eval.cli"]   # `batchnav`, without the console script (a checkout on PYTHONPATH does)


# BARN's 300 x 100 (part b): (--policy, the files' name, extra arguments). dwa's was run before.
BARN_300X100 = (("vfh", "vfh", ()), ("state_machine", "state_machine", ()),
                ("potential_field", "potential_field", ()), ("bug2", "bug2", ()),
                ("subsumption(state_machine)", "subsumption", ()),
                ("lidar_regions", "lidar_regions", ("--set", "policy.front_ir=false")))


def _parts(out: str) -> dict[str, list[tuple[str, int, list[str]]]]:
  """name -> [(command name, its own limit [s], argv after the python executable)]."""
  o = lambda *p: os.path.join(out, *p)   # noqa: E731
  tune = ["--set", "env.backend=planar"]
  return {
      "x2s": [("bench_mjx_e2e", 480, BN + [
          "bench", "--backends", "mjx", "--batch-sizes", "4096,32768", "--lidar-batches", "4096",
          "--baseline-episodes", "0", "--e2e-episodes", "10000", "--out", o("bench_mjx_e2e.json")])],
      # The BARN-class lidar row has a command of its own: on an H100 its compile outran
      # the whole part's limit, and the C MuJoCo baseline after it was lost. 4,096 worlds:
      # its one (rays x cylinders) array is about 1 MB a world on XLA:CPU.
      "x1s": [("bench_planar_lidar", 240, BN + [
          "bench", "--backends", "planar", "--batch-sizes", "4096,32768,131072",
          "--lidar-batches", "4096,65536,262144", "--baseline-episodes", "1024",
          "--baseline-steps", "200", "--baseline-runs", "3", "--baseline-min-seconds", "10",
          "--out", o("bench_planar_lidar.json")]),
              ("bench_barn_lidar", 420, BN + [
                  "bench", "--backends", "planar", "--batch-sizes", "4096", "--lidar-batches", "4096",
                  "--barn-lidar", "--baseline-episodes", "0", "--out", o("bench_barn_lidar.json")])],
      "e": [("bench_e2e", 300, BN + [
          "bench", "--backends", "mjx", "--batch-sizes", "none", "--lidar-batches", "none",
          "--baseline-episodes", "0", "--e2e-episodes", "10000", "--out", o("bench_e2e.json")]),
            *((f"importtime_{i}", lim, ["-X", "importtime", *BN, "eval", "--num-episodes", "10000", "--no-plots",
                                      "--quiet", "--overwrite", "--set", "env.backend=mjx", "--out", o("importtime")])
              for i, lim in ((1, 120), (2, 60)))],
      "x0": [("bench_mjx_e2e_k0", 480, BN + [
          "bench", "--backends", "mjx", "--batch-sizes", "4096,32768", "--lidar-batches", "4096",
          "--baseline-episodes", "0", "--e2e-episodes", "10000", "--set", "env.contact_slots=0",
          "--out", o("bench_mjx_e2e_k0.json")])],
      "pl": [("planning_passes", 300, ["-m", "eval.experiments.planning_cost", "--worlds", "1024",
                                       "--repeats", "3", "--out", o("planning_passes_gpu.json")]),
             ("pillar_window", 300, ["-m", "eval.experiments.planning_cost", "--worlds", "1024", "--repeats", "3",
                                     "--lever", "pillar_window", "--out", o("pillar_window_gpu.json")])],
      "ag": [*((f"agree_k{k}", 240, BN + [
          "eval", "--num-episodes", "10000", "--seed", "0", "--no-plots", "--quiet", "--set", "env.backend=mjx",
          "--set", f"env.contact_slots={k}", "--out", o(f"agree_k{k}")]) for k in (4, 0)),
             ("agree_compare", 60, BN + ["compare", o("agree_k4"), o("agree_k0"), "--allow-different",
                                         "--out", o("agree_k4_k0.json")])],
      "h": [("host_policy_only", 120, ["docs/examples/host_controller.py", "--worlds", "4096", "--steps", "50",
                                       "--policy-only"]),
            ("host_loop", 180, ["docs/examples/host_controller.py", "--worlds", "4096", "--steps", "50"])],
      "mi": [("map_index", 240, ["-m", "eval.experiments.map_cost", "--index", "--worlds", "1024", "--seconds", "20",
                                 "--repeats", "3", "--backends", "planar,mjx", "--contact-slots", "4",
                                 "--out", o("map_lidar_index_gpu.json")])],
      # The first BARN compile on a machine with an empty cache takes minutes (one lidar
      # fusion, autotuned: docs/barn.md); later ones read its tuning from the cache.
      "b": [cmd for c, name, extra in BARN_300X100 for cmd in (
          (f"barn_{name}", 300, BN + [
              "eval", "--scenario", "barn", "--policy", c, *extra, "--set", "env.backend=planar",
              "--set", "env.lidar_sigma_abs=0.02", "--set", "scenario.worlds=all", "--num-episodes", "30000",
              "--no-plots", "--out", o(f"barn300x100_{name}")]),
          (f"barn_difficulty_{name}", 60, ["-m", "eval.experiments.barn_difficulty", o(f"barn300x100_{name}"),
                                           "--out", o(f"barn_difficulty_{name}_300x100")]))],
      "bk": [(f"barn_mjx_k{k}", 240, BN + [
          "eval", "--scenario", "barn", "--policy", "dwa", "--set", "env.backend=mjx",
          "--set", "env.lidar_sigma_abs=0.02", "--set", f"env.contact_slots={k}", "--num-episodes", "1000",
          "--seed", "0", "--no-plots", "--out", o(f"barn_mjx_k{k}")]) for k in (4, 0)],
      "u": [
          ("tune_clutter", 200, BN + [
              "tune", "--policy", "state_machine", "--scenario", "clutter", "--param", "r_safe=0.2:1.0",
              "--param", "beta=0:1", "--objective", "success", "--constraint", "collision<=0.01",
              "--generations", "8", "--population", "6", "--episodes-per-candidate", "12", "--held-out", "200",
              "--held-out-every", "4", "--held-out-best-seen", *tune, "--out", o("tune_clutter")]),
          ("tune_corner", 150, BN + [
              "tune", "--policy", "state_machine", "--scenario", "corner", "--param", "r_safe=0.3:1.0",
              "--param", "beta=0:1", "--objective", "success", "--generations", "6", "--population", "6",
              "--episodes-per-candidate", "12", "--held-out", "200", "--held-out-every", "3", *tune,
              "--out", o("tune_corner")]),
          ("tune_barn", 200, BN + [
              "tune", "--scenario", "barn", "--policy", "dwa", "--set", "scenario.worlds=1:300:6",
              "--held-out-set", "scenario.worlds=test", "--param", "max_vel_x=0.3:2.0",
              "--param", "occdist_scale=0.02:0.5", "--objective", "barn_score", "--generations", "3",
              "--population", "4", "--episodes-per-candidate", "5", "--held-out", "50", "--held-out-every", "0",
              *tune, "--set", "env.lidar_sigma_abs=0.02", "--out", o("tune_barn")]),
          ("tune_map", 150, BN + [
              "tune", "--scenario", "map", "--set", "scenario.map=turtlebot3_world",
              "--policy", "docs/examples/follow_the_gap.py:POLICY", "--param", "alpha=0.2:5",
              "--param", "d_free=0.3:2", "--param", "r_bubble=0.11:0.4", "--objective", "success",
              "--generations", "3", "--population", "4", "--episodes-per-candidate", "4", "--held-out", "32",
              "--held-out-every", "0", *tune, "--set", "env.time_limit=30", "--out", o("tune_map")]),
          ("tune_map_pf", 150, BN + [
              "tune", "--scenario", "map", "--set", "scenario.map=turtlebot3_world", "--policy", "potential_field",
              "--param", "k_att=0.2:5", "--param", "eta=0.00001:0.003", "--param", "rho_0=0.2:1.0",
              "--objective", "spl", "--generations", "4", "--population", "4", "--episodes-per-candidate", "8",
              "--held-out", "200", "--held-out-every", "0", *tune, "--out", o("tune_map_pf")]),
          ("tune_corner_p3k24", 150, BN + [
              "tune", "--policy", "state_machine", "--scenario", "corner", "--param", "r_safe=0.3:1.0",
              "--param", "beta=0:1", "--objective", "success", "--generations", "6", "--population", "3",
              "--episodes-per-candidate", "24", "--held-out", "200", "--held-out-every", "0", *tune,
              "--out", o("tune_corner_p3k24")])],
      "co": [("compile_overlap", 300, ["-m", "eval.experiments.compile_overlap", "--workloads",
                                       "sweep,eval,leaderboard", "--repeats", "2", "--out", out])],
      "lv": [("mjx_levers", 300, ["-m", "eval.experiments.mjx_levers", "--batch", "32768", "--repeats", "3",
                                  "--variants", "default,compiler_flags,env.physics_dt=0.05,"
                                  "env.solver_iterations=1,ls_iterations=4", "--out", o("mjx_levers.json")]),
             ("mjx_levers_dt", 240, ["-m", "eval.experiments.mjx_levers", "--batch", "32768", "--repeats", "3",
                                     "--variants", "default,env.physics_dt=0.02,env.physics_dt=0.025",
                                     "--out", o("mjx_levers_dt.json")]),
             ("mjx_levers_131k", 300, ["-m", "eval.experiments.mjx_levers", "--batch", "131072", "--repeats", "2",
                                       "--variants", "default", "--out", o("mjx_levers_131k.json")])],
      "ll": [("lidar_levers_rollout", 200, ["-m", "eval.experiments.lidar_levers", "--lidar-batch", "0",
                                            "--batch", "131072", "--repeats", "3", "--variants", "default,rows",
                                            "--out", o("lidar_levers_rollout.json")]),
             ("lidar_levers", 150, ["-m", "eval.experiments.lidar_levers", "--lidar-batch", "262144",
                                    "--batch", "0", "--repeats", "7",
                                    "--variants", "default,rows,rays_minor,fractions,barriers,no_boxes,no_pillars",
                                    "--out", o("lidar_levers.json")]),
             ("lidar_levers_barn", 240, ["-m", "eval.experiments.lidar_levers", "--lidar-batch", "0",
                                         "--batch", "0", "--barn-batch", "4096", "--repeats", "5",
                                         "--variants", "default,rows", "--out", o("lidar_levers_barn.json")])],
  }


PART_NAMES = tuple(_parts("OUT"))


def parser() -> argparse.ArgumentParser:
  ap = experiments.argument_parser("python -m eval.experiments.gpu_rows", __doc__)
  ap.add_argument("--parts", default=",".join(PART_NAMES),
                  help=f"comma list of {', '.join(PART_NAMES)}, run in that order; `list` prints them")
  ap.add_argument("--only", default="", help="comma list of command names to keep of the parts named (all if empty)")
  ap.add_argument("--budget", type=float, default=3600.0, help="wall seconds for the whole run")
  ap.add_argument("--out", default="results/gpu_rows", help="directory for rows.json, the logs and every part's files")
  ap.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
  return ap


def _device() -> str | None:
  try:
    r = subprocess.run(["nvidia-smi", "--query-gpu=name,memory.total,driver_version", "--format=csv,noheader"],
                       capture_output=True, text=True, timeout=30)
    return r.stdout.strip() or None
  except (OSError, subprocess.SubprocessError):
    return None


def _versions() -> dict:
  """results.versions() from a child process, so that the device it names
  is the one the commands use and this process never opens it: JAX here
  would hold most of a GPU's memory for the whole run, leaving the
  commands (which fit their batches to the memory free) the rest."""
  code = "import json; from eval.output import results; print(json.dumps(results.versions()))"
  r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
  if r.returncode != 0 or not r.stdout.strip():
    return {"error": (r.stderr.strip().splitlines() or ["no output"])[-1]}
  return json.loads(r.stdout.strip().splitlines()[-1])


def _run(argv: list[str], log: str, limit: float) -> tuple[int | None, float]:
  """argv in its own process group, output to log; (exit status or None if stopped, wall)."""
  t0 = time.monotonic()
  with open(log, "w") as f:
    p = subprocess.Popen(argv, stdout=f, stderr=subprocess.STDOUT, start_new_session=True,
                         env=dict(os.environ, PYTHONUNBUFFERED="1"))
    try:
      rc = p.wait(timeout=limit)
    except subprocess.TimeoutExpired:
      os.killpg(p.pid, signal.SIGTERM)
      try:
        p.wait(timeout=10)
      except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()
      rc = None
  return rc, time.monotonic() - t0


def main(argv=None) -> int:
  a = parser().parse_args(argv)
  if a.parts == "list":
    for name, cmds in _parts(a.out).items():
      print(name)
      for cname, lim, args in cmds:
        print(f"  {cname} (<= {lim} s): python {shlex.join(args)}")
    return 0
  names = [p for p in a.parts.split(",") if p]
  bad = [p for p in names if p not in PART_NAMES]
  if bad or not names:
    print(f"gpu_rows: error: --parts: unknown part {bad[0] if bad else '(none)'!r}; "
          f"choose from {', '.join(PART_NAMES)}", file=sys.stderr)
    return 2
  if a.budget <= 0:
    print(f"gpu_rows: error: --budget must be > 0 seconds, got {a.budget:g}", file=sys.stderr)
    return 2
  parts = _parts(a.out)
  only = [c for c in a.only.split(",") if c]
  if only:
    known = {cname for n in names for cname, _, _ in parts[n]}
    unknown = [c for c in only if c not in known]
    if unknown:
      print(f"gpu_rows: error: --only: {unknown[0]!r} is no command of the parts named; "
            f"choose from {', '.join(sorted(known))}", file=sys.stderr)
      return 2
    parts = {n: [cmd for cmd in parts[n] if cmd[0] in only] for n in names}
  if a.dry_run:
    for n in names:
      for cname, lim, args in parts[n]:
        print(f"{n}/{cname} (<= {lim} s): python {shlex.join(args)}")
    return 0
  from eval.output import results
  os.makedirs(os.path.join(a.out, "logs"), exist_ok=True)
  manifest = {"budget_s": a.budget, "parts": names, "device": _device(), "versions": _versions(),
              "commands": [], "skipped": []}
  path = os.path.join(a.out, "rows.json")
  end = time.monotonic() + a.budget
  for n in names:
    for cname, lim, args in parts[n]:
      left = end - time.monotonic()
      if left < MIN_START:
        manifest["skipped"].append({"part": n, "name": cname, "left_s": round(left, 1)})
        continue
      log = os.path.join(a.out, "logs", cname + ".log")
      print(f"gpu_rows: {n}/{cname} (<= {min(lim, left):.0f} s)", file=sys.stderr, flush=True)
      rc, wall = _run([sys.executable, *args], log, min(lim, left))
      manifest["commands"].append({"part": n, "name": cname, "argv": ["python", *args], "rc": rc,
                                   "stopped": rc is None, "wall_s": round(wall, 2), "limit_s": lim,
                                   "log": os.path.relpath(log, a.out)})
      results.write_json(path, manifest)
  results.write_json(path, manifest)
  print(json.dumps({c["name"]: c["rc"] for c in manifest["commands"]}))
  return 0 if all(c["rc"] == 0 for c in manifest["commands"]) and not manifest["skipped"] else 1


if __name__ == "__main__":
  raise SystemExit(main())
