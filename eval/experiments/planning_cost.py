"""Wall time of the grid planning programs (solvability's shortest path and
the worlds-and-plans prelude, whose global plan path-following controllers
use) in two forms of the relaxation (planning.RELAXATIONS), on the same
worlds in the same run, with every output compared bitwise: by default the
Gauss-Seidel passes ("sweeps", the current form) against the Jacobi sweeps
stopped at the target ("jacobi", the form before them); `--baseline roll
--against jacobi` is the comparison of the form before 8d6d6bf (Jacobi to
convergence, shifts by roll and overwrite) with the Jacobi stop.
`--lever pillar_window` compares instead the free-cell test of every cell
against every pillar (the baseline) with the pillar windows (BARN's
solvability: each cylinder against the cells within its reach), both
relaxing by --against.

  .venv/bin/python -m eval.experiments.planning_cost [--worlds 16] [--repeats 3]
      [--baseline jacobi] [--against sweeps] [--lever relaxation|pillar_window]
      [--out FILE.json]

One row per (scenario, program): milliseconds per batch of --worlds worlds
(median of --repeats timed calls after a compile-and-warm-up call) for both
forms (ms_previous: the baseline, ms_current: the form against it), their
ratio, and whether every output is bitwise the same.
"""
from __future__ import annotations

import argparse
import contextlib
import hashlib
import statistics
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from eval.output import results
from eval.pipeline import envs, rollout
from eval.pipeline import spec as config_lib
from mjx_env import planning
from eval import experiments

# (label, scenario, controller, --set overrides, programs); dwa follows a
# grid plan on clutter and corner (BARN's plan is its reference path, a
# map's its own hook: no grid there)
BOTH = ("solvability", "worlds and plans")
CASES = (("clutter", "clutter", "dwa", (), BOTH), ("corner", "corner", "dwa", (), BOTH),
         ("barn", "barn", "state_machine", (), ("solvability",)),
         ("map turtlebot3_world", "map", "state_machine", ("scenario.map=turtlebot3_world",), ("solvability",)),
         ("map depot", "map", "state_machine", ("scenario.map=depot",), ("solvability",)))


def _programs(spec):
  """{name: fn(worlds, keys, eps)} of the case's planning programs."""
  env = envs.env_for(spec)
  out = {}
  fns = envs.solver_for(env, spec.scenario_config)
  if fns is not None:
    of_worlds = fns[1]
    out["solvability"] = lambda worlds, keys, eps: of_worlds(worlds, spec.scenario_config)
  prelude = envs.prelude(env)
  out["worlds and plans"] = lambda worlds, keys, eps: prelude(keys, eps, spec.scenario_config)
  return out


def _fingerprint(tree) -> str:
  return hashlib.sha1(b"".join(np.asarray(x).tobytes() for x in jax.tree.leaves(tree))).hexdigest()


def _time(fn, args, repeats: int):
  out = jax.block_until_ready(fn(*args))          # compile + warm-up
  times = []
  for _ in range(repeats):
    t = time.perf_counter()
    jax.block_until_ready(fn(*args))
    times.append(time.perf_counter() - t)
  return 1e3 * statistics.median(times), _fingerprint(out)


def _forms(lever: str, baseline: str, against: str):
  """{form: context manager factory} of the two forms timed."""
  if lever == "pillar_window":
    def form(on):
      @contextlib.contextmanager
      def both():
        with planning.relaxation(against), planning.pillar_windows(on):
          yield
      return both
    return {"previous": form(False), "current": form(True)}
  return {"previous": lambda: planning.relaxation(baseline), "current": lambda: planning.relaxation(against)}


def run(worlds: int, repeats: int, baseline: str = "jacobi", against: str = "sweeps",
        lever: str = "relaxation") -> list[dict]:
  rows = []
  forms = _forms(lever, baseline, against)
  for label, scenario, policy, sets, names in CASES:
    spec = config_lib.resolve(scenario, policy, None, list(sets) + ["env.backend=planar"])
    eps = np.arange(worlds)
    keys = rollout.episode_keys(0, eps)
    eps_j = jnp.asarray(eps, jnp.int32)
    w, _ = envs.prelude(envs.env_for(spec))(keys, eps_j, spec.scenario_config)
    timed = {}
    for form in ("previous", "current"):
      jax.clear_caches()            # each form traces (and compiles) its own programs
      progs = _programs(spec)
      with forms[form]():
        for name in names:
          fn = progs[name]
          timed[(name, form)] = _time(jax.jit(fn), (w, keys, eps_j), repeats)
    for name in dict.fromkeys(n for n, _ in timed):
      full, fast = timed[(name, "previous")], timed[(name, "current")]
      rows.append({"case": label, "program": name, "worlds": worlds, "lever": lever,
                   "baseline": "every pillar" if lever == "pillar_window" else baseline,
                   "against": "pillar windows" if lever == "pillar_window" else against, "ms_previous": full[0],
                   "ms_current": fast[0], "speedup": full[0] / fast[0], "bitwise_same": full[1] == fast[1]})
      r = rows[-1]
      print(f"{label:22s} {name:17s} {r['ms_previous']:9.1f} ms {r['ms_current']:9.1f} ms "
            f"{r['speedup']:5.2f}x  same: {r['bitwise_same']}", flush=True)
  return rows


def parser() -> argparse.ArgumentParser:
  ap = experiments.argument_parser("python -m eval.experiments.planning_cost", __doc__)
  ap.add_argument("--worlds", type=int, default=16, help="worlds per program (default 16)")
  ap.add_argument("--repeats", type=int, default=3, help="timed calls after a warm-up; the median is reported (default 3)")
  ap.add_argument("--baseline", default="jacobi", choices=planning.RELAXATIONS,
                  help="the relaxation timed first (default jacobi, the form before the passes)")
  ap.add_argument("--against", default="sweeps", choices=planning.RELAXATIONS,
                  help="the relaxation timed against it (default sweeps, the current form)")
  ap.add_argument("--lever", default="relaxation", choices=("relaxation", "pillar_window"),
                  help="what differs between the two forms: the relaxation (default), or the free-cell "
                       "test without and with the pillar windows")
  ap.add_argument("--out", default=None, help="JSON file for the rows, with versions and device")
  return ap


def main(argv=None) -> int:
  a = parser().parse_args(argv)
  if a.worlds < 1 or a.repeats < 1:
    print("error: --worlds and --repeats must be >= 1", file=sys.stderr)
    return 2
  names = ("every pillar", "windows") if a.lever == "pillar_window" else (a.baseline, a.against)
  print(f"{'case':22s} {'program':17s} {names[0]:>12s} {names[1]:>12s} speedup", flush=True)
  rows = run(a.worlds, a.repeats, a.baseline, a.against, a.lever)
  if a.out:
    results.write_json(a.out, {"rows": rows, "device": str(jax.devices()[0]), "versions": results.versions()})
  return 0 if all(r["bitwise_same"] for r in rows) else 1


if __name__ == "__main__":
  sys.exit(main())
