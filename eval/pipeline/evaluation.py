"""`evaluate`: one scenario x controller over N episodes -> records + summary.

Episodes run in batches of `batch_size` worlds (the last batch padded with
extra episode indices whose results are dropped), all through one compiled
program; episode i's result is the same whatever the batch size, because its
key is fold_in(PRNGKey(seed), i).
"""
from __future__ import annotations

import concurrent.futures
import dataclasses
import os
import sys
import threading
import time

import jax
import jax.numpy as jnp
import numpy as np

import policies
from eval.output import results
from eval.output.results import versions
from eval.pipeline import distributed, envs, marks, program_cache, rollout
from eval.pipeline import spec as config_lib
from eval.stats import metrics
from mjx_env import planning as solvability
from mjx_env import scenarios
from mjx_env.outcomes import OUTCOMES, SUCCESS

DEFAULT_BATCH = 4096          # worlds per batch on CPU
FIGURE_EPISODES = 12          # episodes the figures draw (eval/output/result_plots.py)
BYTES_PER_WORLD = 120_000     # measured peak per world of a rollout on GPU (BENCHMARKS.md), with margin
MEMORY_FRACTION = 0.5         # of the accelerator's memory a batch may take
# run_episodes' timing: where its wall goes, phase by phase (they sum to wall_s)
TIMING_PHASES = ("programs_s", "prelude_s", "rollout_s", "solvability_s", "annotate_s")


def batch_bucket(n: int) -> int:
  """The compiled batch for n worlds: at least 8, else n rounded up to one of
  8..15 times a power of two (under 12.5% padding). Runs of nearby sizes
  (2 or 7 episodes, 1,000 or 1,020) then share one compiled program, from
  the process's cache or the persistent one, instead of compiling per size;
  episode i's record does not depend on the batch it ran in."""
  n = max(int(n), 1)
  if n <= 8:
    return 8
  k = n.bit_length() - 4
  return -(-n >> k) << k


def batch_bucket_floor(n: int) -> int:
  """The largest `batch_bucket` value not above n (at least 8)."""
  n = max(int(n), 8)
  k = max(n.bit_length() - 4, 0)
  return (n >> k) << k


def device_memory_limit() -> int | None:
  """Bytes one accelerator device may allocate; None on CPU or when unknown."""
  dev = jax.local_devices()[0]
  if dev.platform == "cpu":
    return None
  try:
    return (dev.memory_stats() or {}).get("bytes_limit")
  except Exception:
    return None


def program_bytes(compiled) -> int | None:
  """Device memory a compiled program needs per device, from XLA's own
  analysis of it: temporaries, arguments and outputs (less what outputs
  alias). None where the backend does not report it."""
  try:
    m = compiled.memory_analysis()
  except Exception:
    return None
  if m is None:
    return None
  return int(m.temp_size_in_bytes + m.argument_size_in_bytes + m.output_size_in_bytes
             - getattr(m, "alias_size_in_bytes", 0))


def scaled_batch(bs: int, need: int, budget: float, ndev: int = 1) -> int:
  """The batch that a program needing `need` bytes at `bs` worlds scales to
  within `budget`: a bucket of whole worlds per device, at least 8 each."""
  return batch_bucket_floor(max(int(bs * budget / need) // ndev, 8)) * ndev


def fit_batch(compile_at, bs: int, limit: int, ndev: int = 1, tries: int = 4,
              measure=None, most: int | None = None):
  """The batch a default-sized run uses on an accelerator: the program
  compiled at `bs` worlds (`compile_at(bs)`), and while XLA's analysis of it
  (`measure(compiled)`, default program_bytes) asks for more than
  MEMORY_FRACTION of one device's `limit`, compiled again at a
  proportionally smaller batch (a bucket, whole worlds per device, at least
  8 per device). Where it fits with room to spare and `most` (the batch the
  run would take were memory no limit) is larger, compiled once more at the
  batch the measured bytes allow, at most `most`: the first guess
  (BYTES_PER_WORLD, a fixed clutter figure) neither caps a run whose worlds
  need less nor overfills one whose worlds need more (BARN's 365
  cylinders). Scaling from a smaller batch counts the program's fixed bytes
  as per-world ones, so a grown batch errs small. Returns (batch, compiled
  program)."""
  measure = program_bytes if measure is None else measure
  budget = limit * MEMORY_FRACTION
  compiled = compile_at(bs)
  need = None
  for _ in range(tries):
    need = measure(compiled)
    if need is None or need <= budget or bs <= 8 * ndev:
      break
    new = scaled_batch(bs, need, budget, ndev)
    if new >= bs:
      break
    bs = new
    compiled = compile_at(bs)
  else:
    need = measure(compiled)
  if most and need is not None and need <= budget and bs < most:
    grown = min(scaled_batch(bs, need, budget, ndev), most)
    if grown > bs:
      bigger = compile_at(grown)
      more = measure(bigger)
      if more is not None and more <= budget:
        return grown, bigger
  return bs, compiled


def default_batch_size(n: int) -> int:
  """Worlds per compiled batch when none is asked for, a first guess: all n
  episodes at once where the accelerator's memory holds them (MEMORY_FRACTION
  of it at BYTES_PER_WORLD each), else as many as fit; DEFAULT_BATCH on CPU.
  Rounded up to `batch_bucket` where that stays within the cap. On an
  accelerator run_episodes then measures the compiled program (fit_batch)."""
  limit = device_memory_limit()
  if not limit:
    cap = DEFAULT_BATCH
  else:
    cap = max(1, int(limit * MEMORY_FRACTION / BYTES_PER_WORLD) * jax.device_count())  # every process's devices
  return min(batch_bucket(min(n, cap)), cap)


@dataclasses.dataclass
class EvalResult:
  spec: config_lib.RunSpec
  episodes: dict           # column -> (N,) numpy array, one row per episode
  summary: dict
  timing: dict
  # The figures' trajectories of the first episodes (evaluate(figures=k)),
  # simulated beside the evaluation in its own worlds; None without figures
  # or in a multi-process run.
  figures: "FigureRun | None" = dataclasses.field(default=None, repr=False, compare=False)

  def identity(self) -> dict:
    """What makes another run the same run (results.prepare_out_dir)."""
    return run_identity(self.spec, self.summary["seed"], self.summary["num_episodes"])

  def save(self, out: str, overwrite: bool = False) -> tuple[str, str]:
    """Writes episodes.parquet and summary.json (and run.json) into `out`,
    as `batchnav eval` does; refuses a directory holding another run unless
    `overwrite`. Returns the two paths."""
    results.prepare_out_dir(out, self.identity(), overwrite)
    n = len(self.episodes["outcome"])
    cols = {**self.episodes, "policy": np.full(n, self.spec.policy), "scenario": np.full(n, self.spec.scenario)}
    ident = {**self.identity(), "config_sha256": config_hash(self.spec), "versions": self.summary["versions"]}
    ep, su = os.path.join(out, "episodes.parquet"), os.path.join(out, "summary.json")
    with concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="batchnav-write") as pool:
      js = pool.submit(results.write_json, su, self.summary)   # the two files' disk flushes at once
      results.write_parquet(ep, cols, metadata=ident)
      js.result()
    return ep, su


class FigureRun:
  """`rollout.trajectories` of an evaluation's first `num` episodes, in the
  worlds and plans its prelude made, simulated in a background thread from
  the moment the first batch's worlds exist: the figure program compiles
  (and runs) beside the rollout instead of after it, on another core, and
  compiles no world generation. `result()` waits for it and returns
  (episode indices, trajectories), or raises what the thread raised."""

  def __init__(self, env, policy, params, num: int, recipe=None):
    self.env, self.policy, self.params, self.num = env, policy, params, num
    self.recipe = recipe   # program_cache's, where the figure program is kept
    self.episodes = None
    self._thread = None
    self._out = None

  def start(self, idx, keys, eps, worlds, plans) -> None:
    k = min(self.num, len(idx))
    cut = lambda t: jax.tree.map(lambda x: x[:k], t)
    self.episodes = np.asarray(idx[:k])
    self._args = (keys[:k], eps[:k], cut(worlds), cut(plans))
    if envs.compile_beside():   # else result() simulates them, after the evaluation
      self._thread = threading.Thread(target=self._run, args=self._args, name="batchnav-figures", daemon=True)
      self._thread.start()

  def _run(self, keys, eps, worlds, plans) -> None:
    try:
      program = rollout.trajectory_program(self.env, self.policy, True)
      if self.recipe is not None:   # read from the program cache, not traced, on a warm start
        program = envs.compiled(program, self.params, keys, eps, worlds, plans, recipe=self.recipe)
      self._out = (True, rollout.trajectories(self.env, self.policy, self.params, keys, eps,
                                              worlds=worlds, plans=plans, program=program))
    except BaseException as e:   # noqa: BLE001 - handed to result()
      self._out = (False, e)

  def result(self) -> tuple[np.ndarray, dict]:
    if self.episodes is None:
      raise RuntimeError("the figures' episodes were never started (no batch ran)")
    if self._thread is not None:
      self._thread.join()
    elif self._out is None:
      self._run(*self._args)
    ok, out = self._out
    if not ok:
      raise out
    return self.episodes, out


def run_identity(spec: config_lib.RunSpec, seed: int, num_episodes: int) -> dict:
  return results.run_identity("eval", scenario=spec.scenario, policy=spec.policy, robot=spec.robot,
                              seed=int(seed), num_episodes=int(num_episodes), config=spec.to_dict())


def config_hash(spec: config_lib.RunSpec) -> str:
  """sha256 of the run's full config (scenario, env, policy), canonical JSON."""
  import hashlib
  import json
  return hashlib.sha256(json.dumps(results.jsonable(spec.to_dict()), sort_keys=True).encode()).hexdigest()


def _padded(idx, size):
  return np.concatenate([idx, idx[-1] + 1 + np.arange(size - len(idx))]) if len(idx) < size else idx


def first_batch_size(n: int, batch_size: int | None = None) -> int:
  """The batch run_episodes compiles first for n episodes: the user's, else
  default_batch_size's guess; whole worlds per device."""
  bs = int(min(n, batch_size)) if batch_size else default_batch_size(n)
  ndev = jax.device_count()           # of every process in a multi-process run
  return -(-bs // ndev) * ndev        # the padding is dropped


def _programs(spec: config_lib.RunSpec, solvable: bool):
  """(env, the rollout, the prelude, the solver pair or None, the program
  cache's recipes of them: program_cache.recipes)."""
  env = envs.env_for(spec)
  fns = envs.solver_for(env, spec.scenario_config) if solvable else None
  # worlds and plans: one prelude per env, whatever the controller
  return env, envs.runner(env, spec.policy), envs.prelude(env), fns, program_cache.recipes(spec)


def _submit(pool, spec, seed, idx, size, run, prelude, fns, rc):
  """Futures of the prelude's, the rollout's and the solvability columns'
  (or None) programs for the batch of episodes `idx` padded to `size`,
  compiled (envs.compiled, with the recipes `rc`) in `pool`, the latter two
  from the prelude's output shapes."""
  pad = _padded(idx, size)
  keys, eps = rollout.episode_keys(seed, pad), jnp.asarray(pad, jnp.int32)
  pre = (keys, eps, spec.scenario_config)
  shapes = program_cache.output_shapes(pre, rc["prelude"])   # a warm start traces nothing
  worlds, plans = shapes if shapes is not None else jax.eval_shape(prelude, *pre)
  shaped = (spec.params, keys, spec.scenario_config, spec.env_config, worlds, eps, plans)
  p = pool.submit(envs.compiled, prelude, *pre, recipe=rc["prelude"])
  r = pool.submit(envs.compiled, run, *shaped, recipe=rc["runner"])
  c = (pool.submit(envs.compiled, fns[1], worlds, spec.scenario_config, recipe=rc["solver"])
       if fns is not None else None)
  return p, r, c



# Half the host's cores, at most 8: a leaderboard prepares this many entries ahead, and their
# programs (3 each) stay within envs.COMPILED_KEEP beside the running one's.
AHEAD_WORKERS = min(8, max(1, (os.cpu_count() or 2) // 2))
_AHEAD = concurrent.futures.ThreadPoolExecutor(AHEAD_WORKERS, thread_name_prefix="batchnav-ahead")


def prepare(spec: config_lib.RunSpec, num_episodes: int, seed: int, batch_size: int | None = None,
            solvable: bool = True) -> list | None:
  """Starts compiling, in background threads (AHEAD_WORKERS of them, half
  the host's cores, at most 8), the programs `run_episodes(spec, arange(num_episodes),
  seed, batch_size, solvable=solvable)` will ask for first, so that a run
  of several evaluations (a leaderboard's entries) compiles the next ones
  while this one runs. Returns the futures (None where nothing is compiled
  ahead: several devices or processes). Errors surface in run_episodes."""
  if not (envs.single_device() and envs.compile_beside()):
    return None
  _, run, prelude, fns, rc = _programs(spec, solvable)
  size = first_batch_size(num_episodes, batch_size)
  futs = [f for f in _submit(_AHEAD, spec, seed, np.arange(min(size, num_episodes)), size, run, prelude, fns, rc)
          if f is not None]
  return futs


def run_episodes(spec: config_lib.RunSpec, episodes: np.ndarray, seed: int,
                 batch_size: int | None = None, progress: bool = False,
                 solvable: bool = True, first_worlds=None) -> tuple[dict, dict]:
  """Runs the given episode indices; returns (records, timing). With
  `solvable`, each world's solvability and shortest path are added (see
  eval/solvability.py) where the scenario has a concrete arena.
  `first_worlds` (one process only): called once with the first batch's
  (episode indices, keys, episode array, worlds, plans) as soon as its
  prelude made them, before the rollout compiles (FigureRun.start).

  In a multi-process run (eval/pipeline/distributed.py) every process calls
  this with the same arguments: each batch is split over the global mesh,
  each process runs its share, and every process returns the records of all
  the episodes (gathered at the end of each batch)."""
  marks.mark("run_episodes_at_s")
  t_setup = time.perf_counter()
  env, run, prelude, fns, rc = _programs(spec, solvable)
  episodes = np.asarray(episodes, np.int64)
  n = len(episodes)
  bs = first_batch_size(n, batch_size)
  ndev = jax.device_count()           # of every process in a multi-process run
  hook = [first_worlds] if first_worlds is not None and not distributed.is_multiprocess() else []
  made = {}   # the last batch inputs() made, reused by the batch that asks for the same episodes
  # Where the wall goes (timing): the programs (compiled or read from the cache, before the
  # first batch), the worlds and plans, the rollouts, the solvability columns, the annotation.
  phases = dict.fromkeys(TIMING_PHASES, 0.0)
  beside = envs.single_device() and envs.compile_beside()

  def inputs(idx, size):
    if made.get("key") == (int(idx[0]), len(idx), size):
      return made["args"]
    pad = _padded(idx, size)
    keys = envs.shard_worlds(rollout.episode_keys(seed, pad))
    eps = envs.shard_worlds(jnp.asarray(pad, jnp.int32))
    make = envs.compiled(prelude, keys, eps, spec.scenario_config, recipe=rc["prelude"]) if beside else prelude
    t = time.perf_counter()
    worlds, plans = jax.block_until_ready(make(keys, eps, spec.scenario_config))
    phases["prelude_s"] += time.perf_counter() - t
    if hook:   # the first call is the first batch's episodes (or a prefix of them: fit_batch's guess)
      hook.pop()(idx, keys, eps, worlds, plans)
    args = (spec.params, keys, spec.scenario_config, spec.env_config, worlds, eps, plans)
    made.update(key=(int(idx[0]), len(idx), size), args=args)
    return args

  def compile_at(size):
    """The rollout's and the solvability columns' programs at `size` worlds.
    On one device the prelude and the rollout (from the prelude's output
    shapes) compile in two threads at once, then the solvability columns
    beside the rollout, instead of one after another, while this thread
    waits to run the prelude for the first batch (and nothing compiles
    where `prepare` compiled them already)."""
    idx = episodes[:size]
    if not beside:
      args = inputs(idx, size)
      return (envs.compiled(run, *args, recipe=rc["runner"]),
              envs.compiled(fns[1], args[4], spec.scenario_config, recipe=rc["solver"]) if fns is not None else None)
    with concurrent.futures.ThreadPoolExecutor(2, thread_name_prefix="batchnav-compile") as pool:
      r, c = _submit(pool, spec, seed, idx, size, run, prelude, fns, rc)[1:]
      inputs(idx, size)
      return r.result(), c.result() if c is not None else None

  t0 = time.perf_counter()
  setup = t0 - t_setup   # the environment (MJX's model on the device) and its functions, before any program
  marks.mark("programs_at_s")
  limit = device_memory_limit()
  if limit and not batch_size:   # the default batch, measured against the device's memory before it runs
    # the solvability columns run at the same batch, after the rollout: the larger of the two programs counts
    def larger(progs):
      sizes = [program_bytes(p) for p in progs if p is not None]
      return None if None in sizes else max(sizes)
    bs, (program, solver_program) = fit_batch(compile_at, bs, limit, ndev, measure=larger,
                                              most=-(-batch_bucket(n) // ndev) * ndev)
  else:   # (several devices on a CPU host: the jitted programs, compiled at their first call)
    program, solver_program = compile_at(bs) if beside or limit else (run, None)
    need = program_bytes(program) if limit else None
    if need and need > limit:   # the user's batch: one line instead of the allocator's failure
      fit = scaled_batch(bs, need, limit * MEMORY_FRACTION, ndev)
      raise config_lib.ConfigError(
          f"--batch-size={batch_size}: its program needs {need / 2**30:.1f} GiB per device and the device "
          f"has {limit / 2**30:.1f} GiB; about {fit} worlds fit, or leave --batch-size out to have it chosen")
  num_batches = -(-n // bs)
  phases["programs_s"] = time.perf_counter() - t0 - phases["prelude_s"]
  # Episodes that run one world (barn's repeats) share its solvability columns: a batch whose
  # worlds all ran in earlier batches reads them instead of running the solver again.
  ids = env.info.world_id(spec.scenario_config, episodes) if solvable and env.info.world_id else None
  known: dict[int, tuple] = {}
  out: dict[str, list] = {}
  t_compile = None
  bar = None
  if progress and distributed.is_coordinator():
    from tqdm import tqdm
    bar = tqdm(total=n, unit="ep", file=sys.stderr, desc="episodes", leave=False)
  for b in range(num_batches):
    idx = episodes[b * bs:(b + 1) * bs]
    tb = t0 if b == 0 else time.perf_counter()
    args = inputs(idx, bs)
    keys, worlds, eps = args[1], args[4], args[5]
    tr = time.perf_counter()
    if b == 0:
      first_rollout_at = marks.process_age_s()
      marks.mark("first_rollout_at_s")
    rec = jax.block_until_ready(program(*args))
    rec = distributed.gather(rec).columns()   # every process's rows, on every process
    phases["rollout_s"] += time.perf_counter() - tr
    if t_compile is None:
      t_compile = time.perf_counter() - tb
    ts = time.perf_counter()
    bid = ids[b * bs:(b + 1) * bs] if ids is not None else None
    if bid is not None and all(int(i) in known for i in bid):
      ok, sp = zip(*(known[int(i)] for i in bid))
      rec = dict(rec, solvable=np.asarray(ok), shortest_path_m=np.asarray(sp))
    elif solvable:
      extra = envs.solvability_columns(env, keys, spec.scenario_config, eps, worlds, solver_program)
      if extra is not None:
        extra = distributed.gather(extra)   # numpy arrays, every process's rows
        rec = dict(rec, **extra)
        if bid is not None:
          known.update((int(i), (extra["solvable"][j], extra["shortest_path_m"][j])) for j, i in enumerate(bid))
    phases["solvability_s"] += time.perf_counter() - ts
    for k, v in rec.items():
      out.setdefault(k, []).append(np.asarray(v)[: len(idx)])
    if bar is not None:
      bar.update(len(idx))
  if bar is not None:
    bar.close()
  ta = time.perf_counter()
  rec = {k: np.concatenate(v) for k, v in out.items()}
  rec = annotate(rec, episodes, spec)
  phases["annotate_s"] = time.perf_counter() - ta
  wall = time.perf_counter() - t0
  timing = {"wall_s": wall, "first_batch_s": t_compile, "batch_size": bs, "num_batches": num_batches,
            **phases, "first_rollout_at_s": first_rollout_at, "setup_s": setup,
            "marks": marks.ordered()}
  return rec, timing


def annotate(rec: dict, episodes: np.ndarray, spec: config_lib.RunSpec) -> dict:
  """The record columns that follow from the others: the episode index, the
  outcome's name, SPL where the world's solvability is known, and the
  scenario's own (barn: world index, optimal time, BARN score)."""
  own = scenarios.info(spec.scenario).annotate
  if own is not None:
    rec = dict(rec, **own(spec.scenario_config, np.asarray(episodes), rec))
  if "shortest_path_m" in rec:
    rec = dict(rec, spl=solvability.spl(rec["outcome"] == SUCCESS, rec["path_length_m"],
                                         rec["shortest_path_m"], rec["solvable"]))
  return {"episode": np.asarray(episodes), **rec, "outcome_name": np.asarray(OUTCOMES)[rec["outcome"]]}


def evaluate(scenario: str = "clutter", policy: str = "state_machine", robot: str | None = None,
             num_episodes: int = 64, seed: int = 0, sets=(), batch_size: int | None = None,
             progress: bool = False, spec: config_lib.RunSpec | None = None,
             figures: int = 0) -> EvalResult:
  """Evaluates one controller on one scenario. `sets` are --set style overrides
  (a list of "key=value" or a dict). Bad input raises ConfigError before any
  compile. `figures` > 0: the trajectories of the first `figures` episodes
  are simulated beside the evaluation (EvalResult.figures, a FigureRun; what
  `batchnav eval` draws)."""
  if spec is None:
    spec = config_lib.resolve(scenario, policy, robot, sets)
  config_lib.check_run_size(num_episodes, batch_size)
  fig = None
  if figures > 0 and not distributed.is_multiprocess():
    fig = FigureRun(envs.env_for(spec), policies.get(spec.policy), spec.params, figures,
                    recipe=program_cache.recipes(spec)["trajectories"])
  rec, timing = run_episodes(spec, np.arange(num_episodes), seed, batch_size, progress,
                             first_worlds=None if fig is None else fig.start)
  summary = build_summary(spec, rec, seed, timing)
  return EvalResult(spec=spec, episodes=rec, summary=summary, timing=timing, figures=fig)


def warnings(spec: config_lib.RunSpec, rec: dict) -> list[str]:
  """Settings that leave the experiment empty or meaningless, one line each
  (also printed by the CLI)."""
  out = []
  robot = envs.env_for(spec).robot
  d = np.hypot(np.asarray(rec["goal_x"]) - np.asarray(rec["start_x"]),
               np.asarray(rec["goal_y"]) - np.asarray(rec["start_y"]))
  late = d / robot.v_max > spec.env_config.time_limit
  if late.any():
    out.append(f"env.time_limit={spec.env_config.time_limit} s is shorter than the straight-line time to "
               f"the goal point at full speed ({robot.v_max} m/s) in {int(late.sum())} of {len(d)} episodes")
  if (spec.scenario != "open" and solvability.arena_extent(spec.scenario_config) is not None
      and int(np.max(rec["num_obstacles"])) <= 4):
    out.append(f"no world of scenario {spec.scenario} has an obstacle besides the 4 arena walls "
               "(check scenario.keep_clear and the obstacle counts)")
  pol = policies.get(spec.policy)
  if pol.trace_check:   # a controller of the user's (the shipped ones are tested at batch 8 and 64)
    line = policies.checks.order_dependent_sums(pol, spec.params, robot)
    if line:
      out.append(line)
  return out


def build_summary(spec: config_lib.RunSpec, rec: dict, seed: int, timing: dict | None = None) -> dict:
  env_cfg = spec.env_config
  s = {"scenario": spec.scenario, "policy": spec.policy, "robot": spec.robot,
       "num_episodes": int(len(rec["outcome"])), "seed": int(seed)}
  s.update(metrics.summarize(rec, seed))
  s["config"] = spec.to_dict()
  s["episode_keys"] = "fold_in(PRNGKey(seed), episode_index)"
  s["versions"] = versions()
  s["warnings"] = warnings(spec, rec)
  from policies import loading
  prov = loading.provenance(spec.policy)
  if prov is not None:
    s["policy_source"] = prov
  if timing is not None:
    steps = float(np.sum(rec["duration_s"])) / env_cfg.control_period
    s["timing"] = {**timing, "episode_control_steps": steps,
                   "control_steps_per_s": steps / timing["wall_s"],
                   "episodes_per_s": len(rec["outcome"]) / timing["wall_s"]}
  return s
