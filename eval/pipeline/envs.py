"""Environments and compiled programs, built once per static configuration
and shared by every consumer (evaluation, sweep, export, plots, bench, the
C MuJoCo reference).

Caches are keyed on the configs' static structure (shapes, names, counts);
their floats reach the compiled programs as arguments, so a sweep's cells
and repeated evaluations reuse one compile.
"""
from __future__ import annotations

import collections
import concurrent.futures
import functools
import os
import threading

import jax
import jax.numpy as jnp
import numpy as np
from jax._src import config as jax_config   # trace_context: the thread's jax settings, as jit's cache keys them

import policies
from eval.pipeline import distributed, program_cache, rollout
from eval.pipeline.spec import RunSpec
from mjx_env import NavEnv, planning, world_key
from mjx_env.planning import arena_extent

SOLVER_CELL = planning.PLAN_CELL  # [m] solvability grid


_COMPILED: collections.OrderedDict = collections.OrderedDict()   # key -> Future of the program
_COMPILED_LOCK = threading.Lock()
COMPILED_KEEP = 32   # programs kept per process (a leaderboard's 8 entries ahead and the current: 27)


def compiled(fn, *args, recipe=None):
  """The jitted `fn` compiled ahead of time for `args`' shapes, dtypes and
  shardings (arrays or jax.ShapeDtypeStructs), once per process: repeated
  evaluations of one configuration share the compile, as repeated calls of
  `fn` share jit's own cache. Thread-safe: a caller asking for a program
  another thread is compiling waits for that compile instead of starting
  its own (evaluation.prepare compiles in background threads). Keyed, as
  jit's cache is, also on the calling thread's jax settings (x64, the
  default device, ...): a program compiled under other settings is not
  handed out. With a `recipe` (one of program_cache.recipes: what built
  `fn`, for a key that holds across processes) the program is exported to,
  or read from, the program cache on disk (program_cache.py), so a later
  process skips tracing it."""
  leaves, tree = jax.tree.flatten(args)
  key = (fn, tree, tuple((jax.api_util.shaped_abstractify(x), getattr(x, "sharding", None)) for x in leaves),
         jax_config.trace_context())
  with _COMPILED_LOCK:
    fut = _COMPILED.get(key)
    mine = fut is None
    if mine:
      fut = _COMPILED[key] = concurrent.futures.Future()
      while len(_COMPILED) > COMPILED_KEEP:
        _COMPILED.popitem(last=False)
    else:
      _COMPILED.move_to_end(key)
  if mine:
    try:
      prog = program_cache.compiled(fn, args, recipe) if recipe is not None else None
      fut.set_result(prog if prog is not None else fn.lower(*args).compile())
    except BaseException as e:
      with _COMPILED_LOCK:
        if _COMPILED.get(key) is fut:
          del _COMPILED[key]   # a later call tries again
      fut.set_exception(e)
  return fut.result()


def kept(fn, recipe, *args):
  """`fn` compiled for `args` through the program cache (`compiled` with
  `recipe`, one of program_cache.recipes), or `fn` itself, jitted as it is,
  where programs are not kept: for callers that otherwise call the jitted
  function (a sweep's prelude, tune's programs)."""
  if recipe is None or not program_cache.usable():
    return fn
  return compiled(fn, *args, recipe=recipe)


@functools.lru_cache(maxsize=16)
def _env(scenario: str, scenario_config, env_config) -> NavEnv:
  return NavEnv(scenario, scenario_config, env_config)


def env_for(spec: RunSpec) -> NavEnv:
  """The environment of a run (cached)."""
  return _env(spec.scenario, spec.scenario_config, spec.env_config)


@functools.lru_cache(maxsize=16)
def runner(env: NavEnv, policy_name: str):
  """rollout.make_runner for (env, policy), compiled once."""
  return rollout.make_runner(env, policies.get(policy_name))


@functools.lru_cache(maxsize=16)
def prelude(env: NavEnv):
  """rollout.make_prelude for env (worlds and plans), compiled once and
  shared by every controller run on env."""
  return rollout.make_prelude(env)


@functools.lru_cache(maxsize=16)
def grid_runner(env: NavEnv, policy_name: str):
  """rollout.make_grid_runner for (env, policy), compiled once."""
  return rollout.make_grid_runner(env, policies.get(policy_name))


@functools.lru_cache(maxsize=16)
def _world_generator(env: NavEnv):
  return jax.jit(jax.vmap(lambda k, e: env.generate_world(world_key(k), None, e)))


def worlds_of(env: NavEnv, keys: jax.Array, episodes=None):
  """The worlds of a batch of episode keys (n, 2) and their episode
  indices (needed by episode-indexed scenarios, default 0..n-1), with the
  env's scenario config, as the rollout builds them."""
  episodes = np.arange(len(keys)) if episodes is None else episodes
  return _world_generator(env)(keys, jnp.asarray(episodes, jnp.int32))


@functools.lru_cache(maxsize=16)
def solver(env: NavEnv, length: float | None = None, width: float | None = None,
           cell: float = SOLVER_CELL):
  """(keys, episodes, scenario_config -> (solvable, shortest path [m]) of the
  keys' worlds; worlds, scenario_config -> the same of given worlds), both
  jitted and vmapped: on the centred length x width arena
  (mjx_env/planning.py), or the scenario's own planner where it has one."""
  own = env.info.shortest_path
  if own is None:
    nx, ny = planning.grid_shape(length, width, cell)

  def one(w, sc):
    if own is not None:
      return own(sc, w, env.robot.radius)
    return planning.shortest_path(w, env.robot.radius, nx, ny, cell)

  def of_keys(key, episode, sc):
    return one(env.generate_world(world_key(key), sc, episode), sc)

  return jax.jit(jax.vmap(of_keys, in_axes=(0, 0, None))), jax.jit(jax.vmap(one, in_axes=(0, None)))


def solver_for(env: NavEnv, scenario_config):
  """`solver`'s pair for env's worlds: the scenario's own planner, the
  centred arena's grid, or None where there is neither."""
  if env.info.shortest_path is not None:
    return solver(env)
  extent = arena_extent(scenario_config)
  return None if extent is None else solver(env, *extent)


def solvability_columns(env: NavEnv, keys: jax.Array, scenario_config, episodes,
                        worlds=None, of_worlds=None) -> dict | None:
  """{solvable, shortest_path_m} of the keys' worlds (or of `worlds`, the
  same worlds already generated: `prelude`'s), or None where the scenario
  has neither a centred arena nor a planner of its own. `of_worlds`: a
  program compiled for these worlds' shapes (run_episodes' fitted one) in
  place of `solver`'s jitted one."""
  fns = solver_for(env, scenario_config)
  if fns is None:
    return None
  of_keys, of_worlds = fns[0], of_worlds or fns[1]
  if worlds is not None:
    ok, shortest = of_worlds(worlds, scenario_config)
  else:
    ok, shortest = of_keys(keys, jnp.asarray(episodes, jnp.int32), scenario_config)
  return {"solvable": ok, "shortest_path_m": shortest}


def single_device() -> bool:
  """One device in one process: programs may be compiled ahead of time
  from shapes alone (compiled), with no sharding to match."""
  return jax.device_count() == 1 and not distributed.is_multiprocess()


def compile_beside() -> bool:
  """Whether independent programs compile in background threads, side by
  side (evaluation.run_episodes, prepare and FigureRun; the sweep's grid):
  on, unless $BATCHNAV_COMPILE_AHEAD is 0 / off / false, which compiles
  each program when it is first called, one after another (the results are
  the same; eval/experiments/compile_overlap.py measures the two). Off,
  too, inside a thread-local jax context (`with jax.default_device(cpu)`,
  `jax.enable_x64`, a mesh): other threads do not see it, so their programs
  would be compiled for other devices or dtypes than the caller's."""
  v = os.environ.get("BATCHNAV_COMPILE_AHEAD", "1").strip().lower()
  return v not in ("0", "off", "false", "no") and jax_config.trace_context() == _new_thread_context()


def _new_thread_context():
  """trace_context() as a new thread sees it: the process's global jax
  settings without the calling thread's context managers."""
  out = []
  t = threading.Thread(target=lambda: out.append(jax_config.trace_context()), name="batchnav-context")
  t.start()
  t.join()
  return out[0]


def shard_worlds(x: jax.Array, devices=None) -> jax.Array:
  """Splits the leading (world) axis over `devices` (default: every local
  device), so one command uses all GPUs of a host; the jitted rollout is
  partitioned along it (each world's computation is independent; only the
  all-done test of the while_loop reduces across devices). A single device:
  unchanged. In a multi-process run (eval/pipeline/distributed.py) the
  default is the global mesh: `x` is the whole batch, the same on every
  process, and each process places its share of the rows on its devices."""
  if devices is None and distributed.is_multiprocess():
    return distributed.shard(x)
  devs = jax.local_devices() if devices is None else list(devices)
  if len(devs) == 1:
    return x
  mesh = jax.sharding.Mesh(np.asarray(devs), ("worlds",))
  return jax.device_put(x, jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("worlds")))
