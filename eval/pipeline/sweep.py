"""Parameter sweeps: every cell of a grid on the same worlds, one compiled
program, resumable.

A grid axis is `key=lo:hi:n` (n values from lo to hi inclusive) or
`key=v1,v2,...`; keys are resolved like --set (scenario./env./policy.). Only
traced fields can be axes: a static field (a shape, a count, the time limit)
would change the compiled program.

Cells are batched along a leading axis of the (policy params, scenario config,
env config) pytrees and vmapped inside one jitted call, all cells on the same
episode keys (common random numbers). Work is cut into calls of `cells_per_call`
cells x all episodes (the last call padded by repeating a cell), sized to a
world budget; each finished cell is written atomically to
DIR/cells/cell_NNNN/{episodes.parquet, summary.json} (summary last: it marks
the cell done). A sweep started again with the same command skips done cells;
with a different config, seed, episode count or package versions it refuses
(a config field added to batchnav after the directory was written counts as
unchanged where the command leaves it at its default).
At the end DIR/sweep.parquet (one row per cell x episode) and DIR/sweep.json
(grid, per-cell aggregates) are written from the cell files.
"""
from __future__ import annotations

import concurrent.futures
import dataclasses
import itertools
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import policies
from eval.output import results
from eval.pipeline import distributed, envs, program_cache, rollout
from eval.pipeline import spec as config_lib
from eval.pipeline.evaluation import annotate, batch_bucket, build_summary
from mjx_env import struct
from mjx_env.struct import ConfigError

MANIFEST = "sweep_manifest.json"


@dataclasses.dataclass(frozen=True)
class Axis:
  key: str            # "namespace.field"
  values: tuple


def parse_axis(text: str, base: config_lib.RunSpec) -> Axis:
  if "=" not in text:
    raise ConfigError(f"--grid {text!r}: expected key=lo:hi:n or key=v1,v2,...")
  key, spec = (s.strip() for s in text.split("=", 1))
  objs = {"scenario": base.scenario_config, "env": base.env_config, "policy": base.params}
  ns, name = config_lib.lookup(key, objs)
  owner, f = config_lib.field_of(objs[ns], name)
  if f.metadata.get("static"):
    raise ConfigError(f"--grid {ns}.{name}: a static field (it changes the compiled program); "
                      "sweep it with separate runs")
  if not spec:
    raise ConfigError(f"--grid {ns}.{name}: empty axis")
  cls, fname = type(owner), f.name
  if ":" in spec:
    parts = spec.split(":")
    if len(parts) != 3:
      raise ConfigError(f"--grid {ns}.{name}={spec}: expected lo:hi:n")
    try:
      lo, hi, n = float(parts[0]), float(parts[1]), float(parts[2])
    except ValueError:
      raise ConfigError(f"--grid {ns}.{name}={spec}: lo, hi and n must be numbers") from None
    if not n.is_integer() or n < 1:
      raise ConfigError(f"--grid {ns}.{name}={spec}: n must be a positive integer")
    vals = [float(v) for v in np.linspace(lo, hi, int(n))]
    vals = [struct.coerce(cls, fname, repr(v), prefix=f"{ns}.") for v in vals]
  else:
    items = [v.strip() for v in spec.split(",")]
    if any(not v for v in items):
      raise ConfigError(f"--grid {ns}.{name}={spec}: empty value in the list")
    vals = [struct.coerce(cls, fname, v, prefix=f"{ns}.") for v in items]
  if len(set(vals)) != len(vals):
    raise ConfigError(f"--grid {ns}.{name}={spec}: repeated values")
  return Axis(key=f"{ns}.{name}", values=tuple(vals))


@dataclasses.dataclass
class Sweep:
  base: config_lib.RunSpec
  axes: list[Axis]
  cells: list[config_lib.RunSpec]     # row-major over axes
  values: list[tuple]                 # axis values of each cell


def build(scenario, policy, robot, sets, grid) -> Sweep:
  base = config_lib.resolve(scenario, policy, robot, sets)
  axes = [parse_axis(g, base) for g in grid]
  if not axes:
    raise ConfigError("--grid: at least one axis is needed")
  keys = [a.key for a in axes]
  if len(set(keys)) != len(keys):
    raise ConfigError(f"--grid: axis {next(k for k in keys if keys.count(k) > 1)} given twice")
  pol = policies.get(base.policy)
  cells, values = [], []
  for combo in itertools.product(*[a.values for a in axes]):
    objs = {"scenario": base.scenario_config, "env": base.env_config, "policy": base.params}
    for a, v in zip(axes, combo):
      ns, path = a.key.split(".", 1)
      objs[ns] = config_lib.set_path(objs[ns], path, v)
    try:
      config_lib.check(objs["scenario"], objs["env"], pol, objs["policy"])
    except ConfigError as e:
      raise ConfigError(f"--grid cell {dict(zip(keys, combo))}: {e}") from None
    cells.append(dataclasses.replace(base, scenario_config=objs["scenario"], env_config=objs["env"],
                                     params=objs["policy"]))
    values.append(combo)
  return Sweep(base=base, axes=axes, cells=cells, values=values)


def _stack(trees):
  return jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *trees)


def manifest(sw: Sweep, num_episodes: int, seed: int) -> dict:
  from policies import loading
  return {"scenario": sw.base.scenario, "policy": sw.base.policy, "robot": sw.base.robot,
          "num_episodes": num_episodes, "seed": seed, "base_config": sw.base.to_dict(),
          "grid": [{"key": a.key, "values": list(a.values)} for a in sw.axes],
          "num_cells": len(sw.cells), "versions": results.resume_versions(),
          "policy_source": loading.provenance(sw.base.policy)}


def _check_resume(out: str, man: dict, base: config_lib.RunSpec) -> None:
  """Writes the manifest, or checks this command against the one there; a
  base_config field the manifest predates matches its default in `base`'s
  scenario, controller and robot (spec.same_config)."""
  path = os.path.join(out, MANIFEST)
  if not os.path.exists(path):
    results.write_json(path, man)
    return
  old = results.read_json(path)
  new = results.jsonable(man)
  for k in ("scenario", "policy", "robot", "num_episodes", "seed", "base_config", "grid", "versions",
            "policy_source"):
    same = old.get(k) == new.get(k) or (k == "base_config" and config_lib.same_config(
        old.get(k), new.get(k), results.jsonable(config_lib.default_dict(base))))
    if not same:
      raise ConfigError(f"sweep {out}: cannot resume, its {k} differs from this command's "
                        f"(use a new --out, or delete {path} to start over)")


def cell_dir(out: str, i: int) -> str:
  return os.path.join(out, "cells", f"cell_{i:04d}")


def cell_done(out: str, i: int) -> bool:
  return os.path.isfile(os.path.join(cell_dir(out, i), "summary.json"))


def default_cells_per_call(num_cells: int, num_episodes: int, max_worlds: int) -> int:
  return max(1, min(num_cells, max_worlds // max(1, num_episodes)))


def run(sw: Sweep, num_episodes: int, seed: int, out: str, max_worlds: int | None = None,
        progress: bool = True) -> dict | None:
  """Runs the cells not done yet, then writes sweep.parquet / sweep.json;
  returns the sweep summary.

  Every call's episodes are split over every device (envs.shard_worlds). In
  a multi-process run (eval/pipeline/distributed.py) every process calls
  this with the same arguments: process 0 checks the directory and decides
  which cells are left (broadcast to the others), the episodes are split
  over the global mesh, and process 0 alone writes cells and the summary;
  the others return None."""
  man = manifest(sw, num_episodes, seed)

  def done_cells():
    results.prepare_out_dir(out)
    _check_resume(out, man, sw.base)
    return [cell_done(out, i) for i in range(len(sw.cells))]

  done = distributed.coordinator_first(done_cells, len(sw.cells))
  todo = [i for i in range(len(sw.cells)) if not done[i]]
  lead = distributed.is_coordinator()
  if max_worlds is None:
    max_worlds = 4096 if jax.default_backend() == "cpu" else 1 << 17
  if num_episodes > max_worlds:
    raise ConfigError(f"--num-episodes={num_episodes}: more than --max-worlds={max_worlds} "
                      "worlds in one cell; raise --max-worlds")
  # The episodes, padded to the batch bucket (evaluation.batch_bucket: nearby episode counts
  # share one compiled program) and to whole worlds per device, split over every device (of
  # every process in a multi-process run). The padding is dropped.
  ndev = jax.device_count()
  n_pad = max(num_episodes, min(batch_bucket(num_episodes), max_worlds))
  pad = np.arange(-(-n_pad // ndev) * ndev)
  per_call = default_cells_per_call(len(sw.cells), len(pad), max_worlds)
  env = envs.env_for(sw.base)
  grid_run = envs.grid_runner(env, sw.base.policy)
  keys = envs.shard_worlds(rollout.episode_keys(seed, pad))
  episodes = envs.shard_worlds(jnp.asarray(pad, jnp.int32))
  # No scenario axis: every cell has the same worlds, so they and their plans are built once
  # (envs.prelude, the program evaluations share) and the grid program does not compile them.
  shared = _same_scenario(sw)
  rc = program_cache.recipes(sw.base)
  worlds = plans = shared_extra = None
  program = grid_run
  pool = None
  if shared and todo and envs.single_device() and envs.compile_beside():
    # the grid program compiles in a thread from the prelude's output shapes while the prelude
    # and the shortest-path columns compile and run here
    cs = [sw.cells[todo[0]]] * per_call
    pre = (keys, episodes, sw.base.scenario_config)
    shapes = program_cache.output_shapes(pre, rc["prelude"])   # kept: not traced
    shapes = shapes if shapes is not None else jax.eval_shape(envs.prelude(env), *pre)
    pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="batchnav-compile")
    program = pool.submit(envs.compiled, grid_run, _stack([c.params for c in cs]), keys,
                          _stack([c.scenario_config for c in cs]), _stack([c.env_config for c in cs]),
                          shapes[0], episodes, shapes[1], recipe=rc["grid"])
  if shared and todo:
    # the programs the evaluation keeps, read from the program cache where they are kept
    pre = (keys, episodes, sw.base.scenario_config)
    worlds, plans = envs.kept(envs.prelude(env), rc["prelude"], *pre)(*pre)
    fns = envs.solver_for(env, sw.base.scenario_config)
    of_worlds = envs.kept(fns[1], rc["solver"], worlds, sw.base.scenario_config) if fns is not None else None
    shared_extra = envs.solvability_columns(env, keys, sw.base.scenario_config, episodes, worlds, of_worlds)
    if shared_extra is not None:
      shared_extra = distributed.gather(shared_extra)
  bar = None
  if progress and todo and lead:
    from tqdm import tqdm
    bar = tqdm(total=len(sw.cells), initial=len(sw.cells) - len(todo), unit="cell",
               file=sys.stderr, desc="cells", leave=False)
  t0 = time.perf_counter()
  if pool is not None:   # the first call's compile, in the wall time as before
    program = program.result()
    pool.shutdown()
  for start in range(0, len(todo), per_call):
    chunk = todo[start:start + per_call]
    padded = chunk + [chunk[-1]] * (per_call - len(chunk))
    cs = [sw.cells[i] for i in padded]
    recs = program(_stack([c.params for c in cs]), keys, _stack([c.scenario_config for c in cs]),
                    _stack([c.env_config for c in cs]), worlds, episodes, plans)
    recs = distributed.gather(recs).columns()
    for j, i in enumerate(chunk):
      rec = {k: v[j][:num_episodes] for k, v in recs.items()}
      cell = sw.cells[i]
      if shared:
        extra = shared_extra
      else:
        extra = envs.solvability_columns(env, keys, cell.scenario_config, episodes)
        extra = None if extra is None else distributed.gather(extra)
      if extra is not None:
        rec.update({k: v[:num_episodes] for k, v in extra.items()})
      if not lead:
        continue
      rec = annotate(rec, np.arange(num_episodes), cell)
      d = cell_dir(out, i)
      os.makedirs(d, exist_ok=True)
      results.write_parquet(os.path.join(d, "episodes.parquet"), rec)
      s = build_summary(cell, rec, seed)
      s["cell"] = {"index": i, "values": dict(zip([a.key for a in sw.axes], sw.values[i]))}
      results.write_json(os.path.join(d, "summary.json"), s)
      if bar is not None:
        bar.update(1)
  if bar is not None:
    bar.close()
  wall = time.perf_counter() - t0
  if not lead:
    return None
  return finalize(sw, num_episodes, seed, out, wall, len(todo))


def _same_scenario(sw: Sweep) -> bool:
  """Whether every cell has the base's scenario config (no scenario. axis)."""
  return all(c.scenario_config == sw.base.scenario_config for c in sw.cells)


def finalize(sw: Sweep, num_episodes: int, seed: int, out: str, wall: float, ran: int) -> dict:
  rows: dict[str, list] = {}
  cells = []
  names = [a.key for a in sw.axes]
  for i in range(len(sw.cells)):
    d = cell_dir(out, i)
    rec = results.read_parquet(os.path.join(d, "episodes.parquet"))
    s = results.read_json(os.path.join(d, "summary.json"))
    n = len(rec["episode"])
    rec = {"cell": np.full(n, i), **{k: np.full(n, v) for k, v in zip(names, sw.values[i])}, **rec}
    for k, v in rec.items():
      rows.setdefault(k, []).append(np.asarray(v))
    cells.append({"index": i, "values": dict(zip(names, sw.values[i])), "outcomes": s["outcomes"],
                  "metrics": s["metrics"], **({"escape": s["escape"]} if "escape" in s else {}),
                  **({"success_given_solvable": s["success_given_solvable"]}
                     if "success_given_solvable" in s else {})})
  table = {k: np.concatenate(v) for k, v in rows.items()}
  results.write_parquet(os.path.join(out, "sweep.parquet"), table)
  summary = {**manifest(sw, num_episodes, seed), "versions": results.versions(),
             "rows": "sweep.parquet: one row per cell x episode", "cells": cells,
             "timing": {"wall_s": wall, "cells_run": ran}}
  results.write_json(os.path.join(out, "sweep.json"), summary)
  return summary


def format_table(summary: dict) -> str:
  names = [g["key"] for g in summary["grid"]]
  head = " ".join(f"{n:>18}" for n in names)
  lines = [f"{head} {'success':>22} {'collision':>22} {'timeout':>7} {'stuck':>7}"]
  for c in summary["cells"]:
    vals = " ".join(f"{c['values'][n]:>18g}" if isinstance(c['values'][n], float)
                    else f"{str(c['values'][n]):>18}" for n in names)
    def rate(o):
      x = c["outcomes"][o]
      return f"{x['rate']:.3f} [{x['ci95'][0]:.2f},{x['ci95'][1]:.2f}]" if x["rate"] is not None else "-"
    lines.append(f"{vals} {rate('success'):>22} {rate('collision'):>22} "
                 f"{c['outcomes']['timeout']['rate'] or 0:>7.3f} {c['outcomes']['stuck']['rate'] or 0:>7.3f}")
  return "\n".join(lines)
