"""The CMA-ES loop (evosax), its checkpoint and resume, the rollout objective
and the held-out check of `batchnav tune` (docs/tuning.md).

Search space: CMA-ES searches u in R^d, one coordinate per --param, and a
candidate's parameters are x = lo + (hi - lo) * clip(u, 0, 1) (then clipped
to [lo, hi] once more against rounding), so every candidate run lies inside
the bounds exactly, the bounds themselves included. The ES ranks candidates by
-objective + BOX_PENALTY * |u - clip(u, 0, 1)|^2: a sample outside the box runs
as its projection onto the box and loses ties to it, which keeps the
distribution from drifting off the box. The search starts at the
controller's parameters (after --set), clipped into the bounds, with step
size sigma (a fraction of each range, default 0.25).

Each generation g evaluates its P candidates and the distribution's current
mean (the centre: a training estimate of the controller the search would
return now), P + 1 cells x K episodes, in one call of the sweep machinery's
grid runner (envs.grid_runner), every cell on the same K worlds (common random
numbers). Worlds are fresh every generation: episode indices
TRAIN_FIRST + g * K + j (j < K) with the run's seed, in [2**30, 2**31). The
held-out check runs episodes 0 .. N-1 with the same seed, i.e. exactly the
worlds of `batchnav eval --seed S --num-episodes N`; episode keys are
fold_in(PRNGKey(seed), index), distinct for distinct indices (threefry is a
bijection for a fixed key), so no training episode is a held-out episode. CMA-ES
draws its samples from fold_in(fold_in(PRNGKey(seed), ES_STREAM), g).

A candidate that fails the controller's own checks (e.g. state_machine's
r_stop < r_safe) is not a controller: its cell runs the defaults (to keep one
compiled shape) and it gets no fitness (NaN: ranked last, never best).

Result: the final distribution mean (not the best candidate seen, which is a
maximum over noisy K-episode estimates and so biased upward); it is evaluated
on the N held-out episodes beside the defaults, both saved as ordinary eval
results directories, and compared with paired statistics. Every E generations
(--held-out-every, default 5) that generation's distribution mean also runs
on the N held-out episodes, for the progress rows only: the ES never sees
these numbers, and the result does not depend on them.

Resume: after every generation DIR/es_state.npz (the evosax state's leaves,
the generation count, the progress rows) is written atomically; the state is
passed through that same array form every generation, so a resumed run and an
uninterrupted one compute the same numbers. DIR/tune_manifest.json holds what
makes a run the same run (configs, bounds, objective, P, K, sigma, seed,
versions); a different command refuses to continue it, and --overwrite starts
over. --generations and the held-out options are not part of it: a finished
search can be extended or re-checked.
"""
from __future__ import annotations

import csv
import dataclasses
import functools
import io
import json
import math
import os
import shutil
import time
from importlib import metadata
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

import policies
from eval.output import results
from eval.pipeline import envs, evaluation, program_cache, rollout
from eval.pipeline import spec as config_lib
from eval.stats import compare
from eval.tune import objective as objective_lib
from mjx_env import scenarios
from mjx_env.struct import ConfigError

MANIFEST = "tune_manifest.json"
CHECKPOINT = "es_state.npz"
TUNE_FILES = (MANIFEST, CHECKPOINT, "progress.csv", "progress.json", "tune.json", "tuning.png")
TUNE_DIRS = ("held_out",)

TRAIN_FIRST = 2**30      # training episode indices TRAIN_FIRST + g * K + j ...
TRAIN_END = 2**31        # ... below 2**31 (episode indices reach the scenarios as int32)
HELD_OUT_END = 2**30     # held-out episode indices 0 .. N-1, below TRAIN_FIRST
ES_STREAM = 2**32 - 1    # fold_in tag of CMA-ES's own random stream
SIGMA = 0.25             # initial step size, a fraction of each parameter's range
HELD_OUT_EVERY = 5       # generations between the held-out estimates of progress (0: none)
BOX_PENALTY = 1.0        # per squared unit of normalized distance outside the box


def training_episodes(generation: int, k: int) -> np.ndarray:
  """Episode indices of generation `generation` (K fresh worlds)."""
  first = TRAIN_FIRST + int(generation) * int(k)
  return np.arange(first, first + int(k), dtype=np.int64)


def held_out_episodes(n: int) -> np.ndarray:
  """Episode indices of the held-out check: 0 .. n-1, as `batchnav eval`."""
  return np.arange(int(n), dtype=np.int64)


def es_key(seed: int, generation: int) -> jax.Array:
  """CMA-ES's key for generation `generation` (split into ask and tell)."""
  stream = jax.random.fold_in(jax.random.PRNGKey(seed), jnp.uint32(ES_STREAM))
  return jax.random.fold_in(stream, jnp.uint32(generation))


# ---------------------------------------------------------------------------- the search space


@dataclasses.dataclass(frozen=True)
class Param:
  key: str        # "policy.r_safe", the dotted path below policy.
  lo: float
  hi: float
  default: float  # the controller's value (after --set)

  @property
  def name(self) -> str:
    return self.key.split(".", 1)[1] if self.key.startswith("policy.") else self.key

  @property
  def path(self) -> str:
    return self.name


@dataclasses.dataclass(frozen=True)
class Space:
  params: tuple

  @property
  def dims(self) -> int:
    return len(self.params)

  @property
  def names(self) -> list[str]:
    return [p.name for p in self.params]

  @property
  def lo(self) -> np.ndarray:
    return np.array([p.lo for p in self.params], np.float64)

  @property
  def hi(self) -> np.ndarray:
    return np.array([p.hi for p in self.params], np.float64)

  def to_params(self, u) -> np.ndarray:
    """Parameters (..., d) in [lo, hi] of search points u (..., d)."""
    u = np.asarray(u, np.float64)
    x = self.lo + (self.hi - self.lo) * np.clip(u, 0.0, 1.0)
    return np.clip(x, self.lo, self.hi)

  def normalize(self, x) -> np.ndarray:
    return (np.asarray(x, np.float64) - self.lo) / (self.hi - self.lo)

  def box_penalty(self, u) -> np.ndarray:
    u = np.asarray(u, np.float64)
    return BOX_PENALTY * np.sum((u - np.clip(u, 0.0, 1.0)) ** 2, axis=-1)

  def start(self) -> np.ndarray:
    """The search's first mean: the defaults, clipped into the box."""
    return np.clip(self.normalize([p.default for p in self.params]), 0.0, 1.0)

  def as_dict(self, x) -> dict:
    return {p.name: float(v) for p, v in zip(self.params, np.asarray(x, np.float64))}


def parse_param(text: str, base: config_lib.RunSpec) -> Param:
  """`KEY=LO:HI` -> Param; KEY resolved like --set, and it must name a traced
  float field of the controller's parameters."""
  if "=" not in text:
    raise ConfigError(f"--param {text!r}: expected KEY=LO:HI")
  key, rng = (s.strip() for s in text.split("=", 1))
  objs = {"scenario": base.scenario_config, "env": base.env_config, "policy": base.params}
  try:
    ns, path = config_lib.lookup(key, objs)
  except ConfigError as e:
    raise ConfigError(str(e).replace("--set ", "--param ", 1)) from None
  name = f"{ns}.{path}"
  if ns != "policy":
    raise ConfigError(f"--param {name}: not a controller parameter; tune searches policy.* fields "
                      f"(a {ns}.* field would change the task, not the controller)")
  owner, f = config_lib.field_of(objs[ns], path)
  if f.metadata.get("static"):
    raise ConfigError(f"--param {name}: a static field (it changes the compiled program); only traced "
                      "float parameters can be tuned")
  v = config_lib.get_path(objs[ns], path)
  if isinstance(v, (bool, np.bool_)):
    raise ConfigError(f"--param {name}: a bool field; only float parameters can be tuned")
  if isinstance(v, (int, np.integer)):
    raise ConfigError(f"--param {name}: an integer field; only float parameters can be tuned")
  if not isinstance(v, float):
    raise ConfigError(f"--param {name}: not a float field ({type(v).__name__}); only float parameters "
                      "can be tuned")
  parts = rng.split(":")
  if len(parts) != 2 or not all(s.strip() for s in parts):
    raise ConfigError(f"--param {name}={rng}: expected LO:HI")
  try:
    lo, hi = float(parts[0]), float(parts[1])
  except ValueError:
    raise ConfigError(f"--param {name}={rng}: LO and HI must be numbers") from None
  if not (math.isfinite(lo) and math.isfinite(hi)):
    raise ConfigError(f"--param {name}={rng}: LO and HI must be finite")
  if not lo < hi:
    raise ConfigError(f"--param {name}={rng}: {'empty' if lo == hi else 'inverted'} bounds, LO must be < HI")
  flo, fhi = f.metadata.get("lo"), f.metadata.get("hi")
  if (flo is not None and lo < flo) or (fhi is not None and hi > fhi):
    allowed = f"[{flo if flo is not None else '-inf'}, {fhi if fhi is not None else 'inf'}]"
    raise ConfigError(f"--param {name}={rng}: outside the field's allowed range {allowed}")
  return Param(key=name, lo=lo, hi=hi, default=float(v))


def build_space(texts, base: config_lib.RunSpec) -> Space:
  if not texts:
    raise ConfigError("--param: at least one parameter to tune is needed (KEY=LO:HI)")
  ps = [parse_param(t, base) for t in texts]
  keys = [p.key for p in ps]
  for k in keys:
    if keys.count(k) > 1:
      raise ConfigError(f"--param {k}: given twice")
  return Space(params=tuple(ps))


# ---------------------------------------------------------------------------- the ES core


@functools.lru_cache(maxsize=8)
def _cma(population: int, dims: int):
  """One CMA_ES per shape: its jitted ask / tell are cached on the instance."""
  from evosax.algorithms import CMA_ES
  return CMA_ES(population_size=population, solution=jnp.zeros(dims, jnp.float32))


def _evosax_version() -> str | None:
  try:
    return metadata.version("evosax")
  except metadata.PackageNotFoundError:
    return None


def state_arrays(state) -> dict:
  """The ES state's leaves as numpy arrays, state_000, state_001, ..."""
  return {f"state_{i:03d}": np.asarray(leaf) for i, leaf in enumerate(jax.tree.leaves(state))}


def state_from_arrays(template, arrays: dict, where: str = "checkpoint"):
  """The state of `template`'s structure with the leaves of `arrays`."""
  leaves, treedef = jax.tree.flatten(template)
  names = sorted(k for k in arrays if k.startswith("state_"))
  if len(names) != len(leaves):
    raise ConfigError(f"{where}: {len(names)} state arrays, this CMA-ES state has {len(leaves)}")
  new = []
  for i, leaf in enumerate(leaves):
    a = np.asarray(arrays[f"state_{i:03d}"])
    ref = np.asarray(leaf)
    if a.shape != ref.shape or a.dtype != ref.dtype:
      raise ConfigError(f"{where}: state array {i} is {a.dtype}{list(a.shape)}, expected "
                        f"{ref.dtype}{list(ref.shape)}")
    new.append(jnp.asarray(a))
  return jax.tree.unflatten(treedef, new)


def _round_trip(state):
  """The state as a checkpoint gives it back: the same form whether a run
  was resumed or not."""
  return state_from_arrays(state, state_arrays(state))


def save_checkpoint(path: str, state, generation: int, meta: dict) -> None:
  arrays = state_arrays(state)
  arrays["generation"] = np.asarray(int(generation), np.int64)
  arrays["meta"] = np.asarray(json.dumps(results.jsonable(meta), sort_keys=True))

  def w(tmp):
    with open(tmp, "wb") as f:
      np.savez(f, **arrays)
  results.atomic_write(path, w)


def load_checkpoint(path: str) -> tuple[dict, int, dict]:
  try:
    with np.load(path) as z:
      arrays = {k: z[k] for k in z.files}
    return arrays, int(arrays["generation"]), json.loads(str(arrays["meta"]))
  except (OSError, ValueError, KeyError, EOFError) as e:
    raise ConfigError(f"{path}: not a complete tune checkpoint ({type(e).__name__}); "
                      "use --overwrite to start over") from None


def _jsonrow(row: dict) -> dict:
  return json.loads(json.dumps(results.jsonable(row), allow_nan=False))


def _num(v):
  return None if v is None or not np.isfinite(v) else float(v)


@dataclasses.dataclass
class Outcome:
  state: Any
  centre: np.ndarray          # the final distribution mean, as parameters in [lo, hi]
  rows: list                  # one progress row per generation (JSON form)
  best_seen: dict | None      # the best-scoring candidate over all generations
  generations: int
  resumed_from: int           # generations already done when this call started
  ran: int                    # generations run by this call


def optimize(evaluate: Callable, space: Space, population: int, generations: int, seed: int = 0,
             sigma: float = SIGMA, checkpoint: str | None = None,
             on_generation: Callable | None = None, log: Callable | None = None,
             check: Callable | None = None, check_every: int = 0) -> Outcome:
  """CMA-ES over `space`, maximizing what `evaluate` scores.

  evaluate(g, X) -> (scores, info): X is (P + 1, d) float64 parameters in the
  bounds, rows 0..P-1 generation g's candidates and row P the distribution's
  current mean; scores (P + 1,) to maximize, NaN for a candidate that is not
  one (ranked last); info a flat dict added to the generation's progress row.
  check(g, x) -> dict, every `check_every` generations (g + 1 a multiple of
  it), on that generation's distribution mean x (d,): added to the row, it
  never reaches the ES (the held-out estimate of progress).
  With `checkpoint`, the state is written there after every generation (the
  check included) and a run finding one continues from it. on_generation(g,
  rows) after each generation's checkpoint; log(line) for progress."""
  P = int(population)
  es = _cma(P, space.dims)
  es_params = es.default_params.replace(std_init=jnp.asarray(sigma, jnp.float32))
  fingerprint = results.jsonable({"population": P, "keys": [p.key for p in space.params],
                                  "lo": space.lo, "hi": space.hi, "start": space.start(),
                                  "seed": int(seed), "sigma": float(sigma),
                                  "box_penalty": BOX_PENALTY, "evosax": _evosax_version()})
  stream = jax.random.fold_in(jax.random.PRNGKey(seed), jnp.uint32(ES_STREAM))
  state = _round_trip(es.init(stream, jnp.asarray(space.start(), jnp.float32), es_params))
  done, rows, best = 0, [], None
  if checkpoint is not None and os.path.exists(checkpoint):
    arrays, done, meta = load_checkpoint(checkpoint)
    old = meta.get("fingerprint", {})
    for k in fingerprint:
      if old.get(k) != fingerprint[k]:
        raise ConfigError(f"{checkpoint}: the checkpoint of another search (its {k} differs); "
                          "use a new --out, or --overwrite to start over")
    if done > generations:
      raise ConfigError(f"--generations={generations}: {checkpoint} already holds {done} generations; "
                        f"ask for at least {done}, or use a new --out")
    state = state_from_arrays(state, arrays, checkpoint)
    rows, best = list(meta.get("rows", [])), meta.get("best_seen")
  resumed = done
  for g in range(done, generations):
    t0 = time.perf_counter()
    k_ask, k_tell = jax.random.split(es_key(seed, g))
    pop, asked = es.ask(k_ask, state, es_params)
    u = np.asarray(pop, np.float64)
    X = space.to_params(np.vstack([u, np.asarray(state.mean, np.float64)[None]]))
    scores, info = evaluate(g, X)
    scores = np.asarray(scores, np.float64)
    cand = scores[:P]
    ok = np.isfinite(cand)
    loss = np.where(ok, -np.where(ok, cand, 0.0) + space.box_penalty(u), np.nan)
    state, _ = es.tell(k_tell, pop, jnp.asarray(loss, jnp.float32), asked, es_params)
    state = _round_trip(state)
    i_best = int(np.argmax(np.where(ok, cand, -np.inf))) if ok.any() else None
    row = {"generation": g, "sigma": float(np.asarray(asked.std)), "feasible": int(ok.sum()),
           "best": _num(cand[i_best]) if i_best is not None else None,
           "mean": _num(np.mean(cand[ok])) if ok.any() else None,
           "centre": _num(scores[P]),
           **{f"centre.{n}": float(v) for n, v in zip(space.names, X[P])},
           **{f"best.{n}": (float(v) if i_best is not None else None)
              for n, v in zip(space.names, X[i_best if i_best is not None else P])},
           **(info or {})}
    if check is not None and check_every > 0 and (g + 1) % check_every == 0:
      row.update(check(g, X[P]))
    row["wall_s"] = time.perf_counter() - t0
    rows.append(_jsonrow(row))
    if i_best is not None and (best is None or cand[i_best] > best["score"]):
      best = _jsonrow({"generation": g, "index": i_best, "score": float(cand[i_best]),
                       "params": space.as_dict(X[i_best])})
    if checkpoint is not None:
      save_checkpoint(checkpoint, state, g + 1, {"fingerprint": fingerprint, "rows": rows,
                                                 "best_seen": best})
    if log is not None:
      log(format_row(rows[-1], generations, space))
    if on_generation is not None:
      on_generation(g, rows)
  centre = space.to_params(np.asarray(state.mean, np.float64))
  return Outcome(state=state, centre=centre, rows=rows, best_seen=best, generations=generations,
                 resumed_from=resumed, ran=generations - resumed)


def format_row(r: dict, generations: int, space: Space) -> str:
  f = lambda v: "-" if v is None else f"{v:.3f}"  # noqa: E731
  vals = " ".join(f"{n}={r[f'centre.{n}']:.4g}" for n in space.names)
  held = f"  held-out {f(r['held_out'])}" if "held_out" in r else ""
  return (f"generation {r['generation'] + 1}/{generations}: best {f(r['best'])}  mean {f(r['mean'])}  "
          f"centre {f(r['centre'])}{held}  sigma {r['sigma']:.3f}  centre {vals}  ({r['wall_s']:.1f} s)")


# ---------------------------------------------------------------------------- a tuning task


def default_max_worlds() -> int:
  return 4096 if jax.default_backend() == "cpu" else 1 << 17


@dataclasses.dataclass(frozen=True)
class Task:
  base: config_lib.RunSpec
  space: Space
  objective: objective_lib.Objective
  constraints: tuple
  population: int
  generations: int
  episodes: int                 # K, per candidate per generation
  held_out: int                 # N
  seed: int
  sigma: float
  held_out_spec: config_lib.RunSpec
  held_out_sets: tuple
  held_out_best_seen: bool
  held_out_every: int           # E: the distribution mean on the held-out episodes every E generations

  def candidate(self, x) -> tuple[Any, str | None]:
    """(params, None) for parameters x, or (None, why) where the controller's
    own checks refuse them."""
    params = self.base.params
    for p, v in zip(self.space.params, np.asarray(x, np.float64)):
      params = config_lib.set_path(params, p.path, float(v))
    try:
      policies.get(self.base.policy).check(params, None, "policy.")
    except ConfigError as e:
      return None, str(e)
    return params, None


def build(scenario: str = "clutter", policy: str = "state_machine", robot: str | None = None, sets=(),
          params=(), objective: str = "success", constraints=(), population: int = 16,
          generations: int = 20, episodes: int = 32, held_out: int = 1000, seed: int = 0,
          sigma: float = SIGMA, held_out_sets=(), max_worlds: int | None = None,
          held_out_best_seen: bool = False, held_out_every: int = HELD_OUT_EVERY) -> Task:
  """A checked Task: every bad input is a one-line ConfigError, before any compile."""
  if population < 2:
    raise ConfigError(f"--population={population}: CMA-ES needs at least 2 candidates per generation")
  if episodes < 1:
    raise ConfigError(f"--episodes-per-candidate={episodes}: must be >= 1")
  if generations < 1:
    raise ConfigError(f"--generations={generations}: must be >= 1")
  if held_out < 1:
    raise ConfigError(f"--held-out={held_out}: must be >= 1")
  if generations * episodes > TRAIN_END - TRAIN_FIRST:
    raise ConfigError(f"--generations x --episodes-per-candidate = {generations * episodes} training "
                      f"episodes: more than the {TRAIN_END - TRAIN_FIRST} training episode indices")
  if held_out_every < 0:
    raise ConfigError(f"--held-out-every={held_out_every}: must be >= 0 (0: only the final check)")
  if held_out > HELD_OUT_END:
    raise ConfigError(f"--held-out={held_out}: more than {HELD_OUT_END} held-out episode indices")
  if not (isinstance(sigma, (int, float)) and math.isfinite(sigma) and 0 < sigma <= 1):
    raise ConfigError(f"--sigma={sigma}: must be in (0, 1] (a fraction of each parameter's range)")
  config_lib.check_seed(seed)
  if max_worlds is not None and max_worlds < 1:
    raise ConfigError(f"--max-worlds={max_worlds}: must be >= 1")
  obj = objective_lib.parse_objective(objective)
  cons = tuple(objective_lib.parse_constraint(c) for c in constraints)
  base = config_lib.resolve(scenario, policy, robot, sets)
  objective_lib.check_available(obj, cons, base.scenario, base.scenario_config)
  space = build_space(list(params), base)
  hsets = config_lib.parse_sets(held_out_sets)
  for k, _ in hsets:
    ns, path = config_lib.lookup(k, {"scenario": base.scenario_config, "env": base.env_config,
                                     "policy": base.params})
    if ns != "scenario":
      raise ConfigError(f"--held-out-set {k}: a {ns} field; the held-out worlds may differ in scenario.* "
                        "fields only (the tuned and default controllers run the same settings)")
  hspec = base
  if hsets:
    hspec = config_lib.resolve(scenario, policy, robot, list(sets) + [f"{k}={v}" for k, v in hsets])
  limit = max_worlds if max_worlds is not None else default_max_worlds()
  if (population + 1) * episodes > limit:
    raise ConfigError(f"--population x --episodes-per-candidate: ({population} + 1 centre) x {episodes} = "
                      f"{(population + 1) * episodes} worlds in one call, more than --max-worlds={limit}")
  return Task(base=base, space=space, objective=obj, constraints=cons, population=int(population),
              generations=int(generations), episodes=int(episodes), held_out=int(held_out),
              seed=int(seed), sigma=float(sigma), held_out_spec=hspec,
              held_out_sets=tuple(f"{k}={v}" for k, v in hsets), held_out_best_seen=bool(held_out_best_seen),
              held_out_every=int(held_out_every))


def identity(task: Task) -> dict:
  """What makes another tune the same search (not --generations, not the
  held-out options: a search can be extended and re-checked)."""
  from policies import loading
  b = task.base
  return results.run_identity(
      "tune", scenario=b.scenario, policy=b.policy, robot=b.robot, seed=task.seed, config=b.to_dict(),
      params=[{"key": p.key, "lo": p.lo, "hi": p.hi} for p in task.space.params],
      objective=task.objective.name, constraints=[c.text for c in task.constraints],
      population=task.population, episodes_per_candidate=task.episodes, sigma=task.sigma,
      policy_source=loading.provenance(b.policy))


def manifest(task: Task) -> dict:
  return {**identity(task), "versions": {**results.resume_versions(), "evosax": _evosax_version()}}


def _stack(trees):
  """A leading cell axis over pytrees, built as the sweep builds its cells."""
  return jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *trees)


def rollout_evaluator(task: Task) -> Callable:
  """evaluate(g, X) for `optimize`: the P + 1 parameter rows of generation g
  on its K training worlds, one grid-runner call; scores are the penalized
  objective (objective.score), NaN for rows the controller refuses."""
  base = task.base
  env = envs.env_for(base)
  grid_run = envs.grid_runner(env, base.policy)
  prelude = envs.prelude(env)
  rc = program_cache.recipes(base)   # once: a user's map is read for its digest
  n = task.population + 1
  sc_b = _stack([base.scenario_config] * n)
  env_b = _stack([base.env_config] * n)
  metrics = objective_lib.metrics_needed(task.objective, task.constraints)
  solvability = "spl" in metrics

  def evaluate(g, X):
    eps = training_episodes(g, task.episodes)
    keys = rollout.episode_keys(task.seed, eps)
    cands = [task.candidate(x) for x in X]
    run = [p if p is not None else base.params for p, _ in cands]
    eps_j = jnp.asarray(eps, jnp.int32)
    # one world set for every row; both programs read from the program cache where it keeps them
    pre = (keys, eps_j, base.scenario_config)
    worlds, plans = envs.kept(prelude, rc["prelude"], *pre)(*pre)
    args = (_stack(run), keys, sc_b, env_b, worlds, eps_j, plans)
    recs = envs.kept(grid_run, rc["grid"], *args)(*args).columns()
    extra = (envs.solvability_columns(env, keys, base.scenario_config, eps, worlds)
             if solvability else None)
    if extra is not None:
      extra = {k: np.asarray(v) for k, v in extra.items()}
    values = {m: np.zeros(n) for m in metrics}
    for j in range(n):
      rec = {k: v[j] for k, v in recs.items()}
      if extra is not None:
        rec.update(extra)
      rec = evaluation.annotate(rec, eps, base)
      for m in metrics:
        values[m][j] = objective_lib.value(rec, m)
    obj, pen, viol = objective_lib.score(task.objective, task.constraints, values)
    feasible = np.array([p is not None for p, _ in cands])
    pen = np.where(feasible, pen, np.nan)
    info = {"episodes_first": int(eps[0]), "episodes_last": int(eps[-1]),
            "refused": int((~feasible[:-1]).sum())}
    if task.constraints:
      info["violating"] = int(((viol > 0) & feasible)[:-1].sum())
    for m in metrics:
      info[f"centre_{m}"] = float(values[m][-1]) if feasible[-1] else None
    return pen, info

  return evaluate


def held_out_checker(task: Task) -> Callable:
  """check(g, x) for `optimize`: parameters x on the N held-out episodes
  (the compiled program of the final check), as the penalized objective
  (`held_out`, the scale of the training columns) and each metric it is made
  of (`held_out_METRIC`)."""
  metrics = objective_lib.metrics_needed(task.objective, task.constraints)
  episodes = held_out_episodes(task.held_out)

  def check(g, x):
    params, _ = task.candidate(x)
    if params is None:
      return {"held_out": None}
    spec = dataclasses.replace(task.held_out_spec, params=params)
    rec, _ = evaluation.run_episodes(spec, episodes, task.seed, solvable="spl" in metrics)
    values = {m: np.array([objective_lib.value(rec, m)]) for m in metrics}
    _, pen, _ = objective_lib.score(task.objective, task.constraints, values)
    return {"held_out": float(pen[0]), **{f"held_out_{m}": float(values[m][0]) for m in metrics}}

  return check


# ---------------------------------------------------------------------------- running it


def _prepare(out: str, task: Task, overwrite: bool) -> None:
  """The same search resumes; another one is refused; with `overwrite` the
  search starts over (this run's files and those of another run deleted)."""
  ident = identity(task)
  man = manifest(task)
  path = os.path.join(out, MANIFEST)
  if os.path.isfile(path) and not overwrite:
    old = results.read_json(path)
    new = results.jsonable(man)
    differs = next((k for k in new if old.get(k) != new[k]), None)
    if differs is not None:
      raise ConfigError(f"tune {out}: cannot resume, its {differs} differs from this command's "
                        "(use a new --out, or --overwrite to start over)")
  results.prepare_out_dir(out, ident, overwrite)
  if overwrite:
    for f in TUNE_FILES:
      if os.path.exists(os.path.join(out, f)):
        os.unlink(os.path.join(out, f))
    for d in TUNE_DIRS:
      if os.path.isdir(os.path.join(out, d)):
        shutil.rmtree(os.path.join(out, d))
  if not os.path.isfile(path):
    results.write_json(path, man)


def done_generations(out: str) -> int:
  """Generations a tune directory's checkpoint holds (0 without one)."""
  path = os.path.join(out, CHECKPOINT)
  return load_checkpoint(path)[1] if os.path.isfile(path) else 0


def write_progress(out: str, rows: list, task: Task) -> None:
  cols = list(dict.fromkeys(k for r in rows for k in r))
  buf = io.StringIO()
  w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
  w.writeheader()
  for r in rows:
    w.writerow({c: ("" if r.get(c) is None else r.get(c)) for c in cols})
  results.write_text(os.path.join(out, "progress.csv"), buf.getvalue())
  results.write_json(os.path.join(out, "progress.json"), {
      "objective": task.objective.name, "constraints": [c.text for c in task.constraints],
      "columns": {"best": "the best candidate's penalized objective on the generation's K worlds",
                  "mean": "the mean over the generation's candidates the controller accepts",
                  "centre": "the distribution mean's (the would-be result's) on the same worlds",
                  "sigma": "CMA-ES step size, normalized units (fraction of each range)",
                  "feasible": "candidates the controller accepts (the others get no score)"},
      "rows": rows})


SPACE_TEXT = ("CMA-ES in normalized coordinates u; parameters x = lo + (hi - lo) * clip(u, 0, 1), "
              f"then clipped to [lo, hi]; ranking by -objective + {BOX_PENALTY:g} * |u - clip(u, 0, 1)|^2")
SELECTION_TEXT = ("the final CMA-ES distribution mean (not the best candidate seen: a maximum over "
                  "noisy K-episode estimates, biased upward)")


def _select(task: Task, res: Outcome) -> tuple[np.ndarray, Any, str]:
  params, why = task.candidate(res.centre)
  if why is None:
    return res.centre, params, "final distribution mean"
  if res.best_seen is not None:
    x = np.array([res.best_seen["params"][n] for n in task.space.names])
    p, _ = task.candidate(x)
    return x, p, f"best candidate seen (the final distribution mean is refused by the controller: {why})"
  return (np.array([p.default for p in task.space.params]), task.base.params,
          f"defaults (no candidate was accepted by the controller: {why})")


def _held_out(task: Task, runs: dict, out: str, progress: bool) -> tuple[dict, dict]:
  """Evaluates each (name -> params) on the N held-out episodes, saves
  DIR/held_out/NAME/ as an eval results directory; returns (records, summaries)."""
  recs, sums = {}, {}
  for name, params in runs.items():
    spec = dataclasses.replace(task.held_out_spec, params=params)
    r = evaluation.evaluate(spec=spec, num_episodes=task.held_out, seed=task.seed, progress=progress)
    r.save(os.path.join(out, "held_out", name), overwrite=True)
    recs[name], sums[name] = r.episodes, r.summary
  return recs, sums


def run(task: Task, out: str, overwrite: bool = False, progress: bool = False,
        log: Callable | None = None, on_generation: Callable | None = None, plots: bool = True) -> dict:
  """The search, then the held-out check; writes every file of docs/tuning.md
  into `out` and returns the tune.json summary."""
  t_all = time.perf_counter()
  _prepare(out, task, overwrite)
  evaluate = rollout_evaluator(task)
  # the held-out programs compile in a background thread while the first generations run
  prepared = evaluation.prepare(task.held_out_spec, task.held_out, task.seed) or []

  def each(g, rows):
    write_progress(out, rows, task)
    if on_generation is not None:
      on_generation(g, rows)

  t0 = time.perf_counter()
  try:
    res = optimize(evaluate, task.space, task.population, task.generations, task.seed, task.sigma,
                   checkpoint=os.path.join(out, CHECKPOINT), on_generation=each, log=log,
                   check=held_out_checker(task), check_every=task.held_out_every)
  except BaseException:   # an interrupted search does not wait for compiles not yet started
    for f in prepared:
      f.cancel()
    raise
  search_wall = time.perf_counter() - t0
  write_progress(out, res.rows, task)
  x_tuned, p_tuned, selection = _select(task, res)
  runs = {"tuned": p_tuned, "default": task.base.params}
  if task.held_out_best_seen and res.best_seen is not None:
    xb = np.array([res.best_seen["params"][n] for n in task.space.names])
    pb, _ = task.candidate(xb)
    if pb is not None:
      runs["best_seen"] = pb
  t1 = time.perf_counter()
  if log is not None:
    log(f"held-out check: {', '.join(runs)} on {task.held_out} episodes (indices 0..{task.held_out - 1})")
  recs, sums = _held_out(task, runs, out, progress)
  held_wall = time.perf_counter() - t1
  ob, seed = task.objective, task.seed
  dirs = {n: os.path.join(out, "held_out", n) for n in runs}
  held = {"num_episodes": task.held_out, "seed": seed, "episodes": f"0..{task.held_out - 1}",
          "worlds": "those of `batchnav eval --seed S --num-episodes N`"
                    + (f" with {', '.join(task.held_out_sets)}" if task.held_out_sets else ""),
          "scenario_overrides": list(task.held_out_sets), "dirs": dirs,
          "objective": {n: objective_lib.estimate(recs[n], ob.metric, seed, ob.sign) for n in runs}}
  held["objective"]["difference"] = objective_lib.paired(recs["tuned"], recs["default"], ob.metric, seed,
                                                         ob.sign)
  if "best_seen" in runs:
    held["objective"]["best_seen_minus_default"] = objective_lib.paired(
        recs["best_seen"], recs["default"], ob.metric, seed, ob.sign)
  held["constraints"] = []
  for c in task.constraints:
    entry = {"constraint": c.text}
    for n in ("tuned", "default"):
      e = objective_lib.estimate(recs[n], c.metric, seed)
      entry[n] = {**e, "met": bool(c.violation(e["value"]) == 0) if e["value"] is not None else None,
                  "met_by_interval": bool(c.violation(e["ci95"][1] if c.op == "<=" else e["ci95"][0]) == 0)
                  if e["ci95"] is not None else None}
    held["constraints"].append(entry)
  held["compare"] = compare.compare(dirs["tuned"], dirs["default"], seed=seed)
  warnings = []
  if scenarios.info(task.base.scenario).episode_indexed and \
     task.held_out_spec.scenario_config == task.base.scenario_config:
    warnings.append(f"scenario {task.base.scenario} selects its worlds by episode index, so the held-out "
                    "episodes run the same worlds as training (only what the key draws differs); pass "
                    "--held-out-set for worlds the search has not seen (e.g. scenario.worlds=...)")
  last = res.rows[-max(1, len(res.rows) // 4):]
  centres = [r["centre"] for r in last if r["centre"] is not None]
  checks = [{"generation": r["generation"], "training": r["centre"], "held_out": r["held_out"]}
            for r in res.rows if r.get("held_out") is not None and r["centre"] is not None]
  summary = {
      "kind": "tune", "scenario": task.base.scenario, "policy": task.base.policy, "robot": task.base.robot,
      "seed": seed,
      "objective": {"name": ob.name, "statement": ob.statement()
                    + (" subject to " + " and ".join(c.text for c in task.constraints) if task.constraints
                       else ""),
                    "constraints": [c.text for c in task.constraints],
                    "rule": objective_lib.RULE if task.constraints else None,
                    "per_episode": "numerical_failure counts as a failure (no success, SPL 0, score 0, "
                                   "a collision); eval/tune/objective.py"},
      "search": {"algorithm": "CMA-ES", "library": f"evosax {_evosax_version()}",
                 "population": task.population, "generations": task.generations,
                 "episodes_per_candidate": task.episodes,
                 "worlds_per_generation": (task.population + 1) * task.episodes,
                 "held_out_every": task.held_out_every,
                 "sigma_init": task.sigma, "space": SPACE_TEXT,
                 "start": "the controller's parameters (after --set), clipped into the bounds",
                 "selection": SELECTION_TEXT,
                 "training_episodes": f"seed {seed}, episode indices {TRAIN_FIRST} + g * K + j: fresh worlds "
                                      "every generation, every cell of a generation on the same worlds",
                 "held_out_episodes": f"seed {seed}, episode indices 0..{task.held_out - 1}",
                 "es_keys": "fold_in(fold_in(PRNGKey(seed), 2**32 - 1), g), split into ask and tell"},
      "params": [{"key": p.key, "lo": p.lo, "hi": p.hi, "default": p.default,
                  "start": float(task.space.to_params(task.space.start())[i]),
                  "tuned": float(x_tuned[i]),
                  "best_seen": res.best_seen["params"][p.name] if res.best_seen else None}
                 for i, p in enumerate(task.space.params)],
      "tuned": task.space.as_dict(x_tuned),
      "default": {p.name: p.default for p in task.space.params},
      "selection": {"rule": SELECTION_TEXT, "used": selection},
      "training": {"final_centre": res.rows[-1]["centre"],
                   "centre_last_generations": {"generations": len(last),
                                               "mean": float(np.mean(centres)) if centres else None},
                   "best_seen": res.best_seen,
                   "held_out_checks": checks,
                   "training_minus_held_out": (float(np.mean([c["training"] - c["held_out"] for c in checks]))
                                               if checks else None),
                   "note": "penalized objective on each generation's K fresh training worlds; "
                           "held_out_checks: the same generation's distribution mean on the N held-out "
                           f"episodes, every {task.held_out_every} generations (never seen by the ES)"},
      "held_out": held,
      "warnings": warnings,
      "timing": {"search_wall_s": search_wall, "generations_run": res.ran, "resumed_from": res.resumed_from,
                 "first_generation_s": (res.rows[res.resumed_from]["wall_s"] if res.ran else None),
                 "generation_wall_s_median": (float(np.median([r["wall_s"] for r in res.rows[res.resumed_from:]]))
                                              if res.ran else None),
                 "held_out_wall_s": held_wall, "total_wall_s": time.perf_counter() - t_all},
      "versions": {**results.versions(), "evosax": _evosax_version()},
      "files": {"progress": "progress.csv, progress.json", "checkpoint": f"{CHECKPOINT}, {MANIFEST}",
                "held_out": "held_out/{" + ",".join(runs) + "}/ (eval results directories)",
                "plot": "tuning.png" if plots else None},
  }
  summary["timing"]["total_wall_s"] = time.perf_counter() - t_all
  results.write_json(os.path.join(out, "tune.json"), summary)
  if plots:
    from eval.tune import plots as tune_plots
    tune_plots.plot_tuning(os.path.join(out, "tuning.png"), summary, res.rows)
  return summary
