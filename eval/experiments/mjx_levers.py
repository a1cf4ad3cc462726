"""MJX rollout levers paired on the same worlds in one process: the bench's
clutter-24 workload (state_machine, full 60 s episodes) at one batch size,
once per variant, every program compiled first and then timed in turns
(a round of every variant, --repeats rounds), so the ratios share the
machine's drift; each variant's episodes compared column by column with the
first variant's.

  python -m eval.experiments.mjx_levers [--batch 32768] [--repeats 3]
      [--variants default,compiler_flags,env.physics_dt=0.05] [--out FILE.json]

A variant is `default` (the current build), `compiler_flags` (the model's
disable flags as MuJoCo's compiler leaves them: MJX's Euler damping pass
and passive forces on, the step before mjcf.skip_absent_passive),
`ls_iterations=N` (the solver's line-search iterations, a model option),
`warmstart=off`, or KEY=VALUE of a traced or static config field
(`env.physics_dt=0.05`, `env.solver_iterations=1`, `env.contact_slots=0`);
join several with `+`. Per variant: compile seconds, the median wall,
episode control steps/s and its ratio to the first variant, the outcome
counts, and against the first: episodes identical in every column, episodes
with the same outcome, the columns that differ (compare.agreement: in how
many episodes, by how much at most), and
the paired differences of the success, collision and stuck rates with 95%
intervals.
"""
from __future__ import annotations

import contextlib
import sys
import time

import jax
import mujoco
import numpy as np

from eval import experiments
from eval.experiments import bench
from eval.output import results
import policies
from eval.pipeline import rollout
from eval.pipeline import spec as config_lib
from eval.stats import compare, statistics
from mjx_env import NavEnv, mjcf
from mjx_env.outcomes import COLLISION, STUCK, SUCCESS

MODEL_OPTIONS = ("compiler_flags", "ls_iterations", "warmstart")


def parse_variant(text: str) -> tuple[dict, dict]:
  """'a+b=c+...' -> (config sets, model options); raises ValueError naming
  the part it cannot read."""
  sets, opts = {}, {}
  for part in text.split("+"):
    part = part.strip()
    if part == "default":
      continue
    if part == "compiler_flags":
      opts["compiler_flags"] = True
      continue
    key, eq, value = part.partition("=")
    if not eq:
      raise ValueError(f"variant {text!r}: {part!r} is neither default, compiler_flags nor KEY=VALUE")
    if key == "ls_iterations":
      if not value.isdigit() or int(value) < 1:
        raise ValueError(f"variant {text!r}: ls_iterations must be an integer >= 1, got {value!r}")
      opts["ls_iterations"] = int(value)
    elif key == "warmstart":
      if value not in ("on", "off"):
        raise ValueError(f"variant {text!r}: warmstart must be on or off, got {value!r}")
      opts["warmstart"] = value == "on"
    else:
      sets[key] = value
  return sets, opts


@contextlib.contextmanager
def model_options(opts: dict):
  """mjcf.kinematic_model with the variant's model options while the
  environment is built (the drive compiles its model once, in NavEnv)."""
  built = mjcf.kinematic_model

  def kinematic_model(*args, **kwargs):
    m = built(*args, **kwargs)
    if opts.get("compiler_flags"):
      m.opt.disableflags = 0
    if "ls_iterations" in opts:
      m.opt.ls_iterations = opts["ls_iterations"]
    if opts.get("warmstart") is False:
      m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_WARMSTART
    return m

  mjcf.kinematic_model = kinematic_model
  try:
    yield
  finally:
    mjcf.kinematic_model = built


def _program(sets: dict, opts: dict, batch: int):
  spec = bench.spec_for("clutter-24", "mjx", sets)
  with model_options(opts):
    env = NavEnv(spec.scenario, spec.scenario_config, spec.env_config)   # not env_for's cache: the model differs
  run = rollout.make_runner(env, policies.get(spec.policy))
  keys = rollout.episode_keys(0, np.arange(batch))

  def call():
    return jax.block_until_ready(run(spec.params, keys, spec.scenario_config, spec.env_config)).columns()
  return spec, call


def _agreement(ref: dict, cols: dict, n: int) -> dict:
  """compare.agreement of the two runs' columns (batchnav compare's
  episode-by-episode count), the episodes with the same outcome, and the
  paired differences of the outcome rates."""
  idx = np.arange(n)
  ag = compare.agreement({**ref, "episode": idx}, {**cols, "episode": idx})
  rates = {}
  for name, code in (("success", SUCCESS), ("collision", COLLISION), ("stuck", STUCK)):
    d = statistics.paired_difference(cols["outcome"] == code, ref["outcome"] == code)
    rates[name] = {"rate": d["rate_a"], "first": d["rate_b"], "diff": d["diff"], "ci95": d["ci95"],
                   "mcnemar_p": d["mcnemar_p"]}
  return {"identical_episodes": ag["identical_episodes"],
          "same_outcome": int((ref["outcome"] == cols["outcome"]).sum()),
          "differing_columns": ag["differing"], "rates_vs_first": rates}


def run(batch: int, repeats: int, variants: list[str]) -> list[dict]:
  parsed = [parse_variant(v) for v in variants]   # every variant read before any compile
  progs, rows = [], []
  for v, (sets, opts) in zip(variants, parsed):
    spec, call = _program(sets, opts, batch)
    t0 = time.perf_counter()
    cols = {k: np.asarray(x) for k, x in call().items()}
    progs.append((spec, call, cols, time.perf_counter() - t0))
    print(f"{v}: compiled and ran once in {progs[-1][3]:.1f} s", file=sys.stderr, flush=True)
  walls = [[] for _ in variants]
  for _ in range(repeats):
    for i, (_, call, _, _) in enumerate(progs):
      t0 = time.perf_counter()
      call()
      walls[i].append(time.perf_counter() - t0)
  ref = progs[0][2]
  for i, (v, (spec, _, cols, first)) in enumerate(zip(variants, progs)):
    wall = float(np.median(walls[i]))
    useful = float(cols["duration_s"].sum() / spec.env_config.control_period)
    row = {"variant": v, "batch": batch, "compile_s": first - wall, "walls_s": walls[i], "wall_s": wall,
           "episode_control_steps_per_s": useful / wall,
           "outcomes": np.bincount(cols["outcome"], minlength=5).tolist()}
    row["vs_first"] = float(np.median(walls[0]) / wall)
    if i:
      row.update(_agreement(ref, cols, batch))
    rows.append(row)
    print(f"{v:40s} {row['episode_control_steps_per_s']:14,.0f} ctrl steps/s  {row['vs_first']:5.2f}x"
          + (f"  identical {row['identical_episodes']}/{batch}, same outcome {row['same_outcome']}/{batch}, "
             f"success {row['rates_vs_first']['success']['diff']:+.4f} "
             f"[{row['rates_vs_first']['success']['ci95'][0]:+.4f}, {row['rates_vs_first']['success']['ci95'][1]:+.4f}]"
             if i else ""), flush=True)
  return rows


def parser():
  ap = experiments.argument_parser("python -m eval.experiments.mjx_levers", __doc__)
  ap.add_argument("--batch", type=int, default=64, help="worlds per rollout (default 64; 32768 is the target's row)")
  ap.add_argument("--repeats", type=int, default=3, help="timed rounds after the compiles; medians reported (default 3)")
  ap.add_argument("--variants", default="default,compiler_flags",
                  help="comma list of variants, the first the reference (default: default,compiler_flags)")
  ap.add_argument("--out", default=None, help="JSON file for the rows, with versions, device and XLA_FLAGS")
  return ap


def main(argv=None) -> int:
  import os
  a = parser().parse_args(argv)
  variants = [v for v in a.variants.split(",") if v]
  try:
    if a.batch < 1 or a.repeats < 1:
      raise ValueError("--batch and --repeats must be >= 1")
    if not variants:
      raise ValueError("--variants: name at least one")
    for v in variants:
      sets, _ = parse_variant(v)
      bench.spec_for("clutter-24", "mjx", sets)   # a bad field fails here, before any compile
  except (ValueError, config_lib.ConfigError) as e:
    print(f"error: {e}", file=sys.stderr)
    return 2
  rows = run(a.batch, a.repeats, variants)
  if a.out:
    results.write_json(a.out, {"rows": rows, "device": str(jax.devices()[0]),
                               "device_kind": getattr(jax.devices()[0], "device_kind", ""),
                               "xla_flags": os.environ.get("XLA_FLAGS", ""), "versions": results.versions()})
  return 0


if __name__ == "__main__":
  sys.exit(main())
