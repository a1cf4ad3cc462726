"""Traced programs kept on disk, so that a second identical command skips
tracing as JAX's persistent compilation cache lets it skip compiling.

A warm `batchnav eval` used to spend most of its start tracing: the MJX
rollout's Python runs again in every process before JAX can even look up
the compiled executable in its cache (BENCHMARKS.md, "Warm starts"). Here
each program the evaluation compiles is exported once (`jax.export`, as
StableHLO, with its arguments and results flattened to arrays) and written
beside the compilation cache; a later process with the same program
deserializes it, lowers the small wrapper that calls it and compiles that,
which the compilation cache answers. Cold and warm runs both compile the
exported module, so their results are the same bits.

A program is looked up by a key that holds everything its trace depends on:
- the caller's recipe: what built the jitted function (the program's kind,
  the scenario, the full scenario and env configs, the controller's name);
- the argument tree (with the configs' static fields) and every leaf's
  shape, dtype and weak type;
- jax's trace settings, the platform and device kind, the versions of jax,
  jaxlib, mujoco, mujoco-mjx and numpy, the environment's BATCHNAV_ settings;
- a digest of batchnav's own sources and assets (mjx_env, policies, eval,
  assets), so an edited checkout never reads a stale program.

Only what batchnav can fingerprint is kept: controllers of the registry
(and subsumption() of them), not a controller from a file or a saved PPO
directory outside the package (its imports are not ours to follow); a
config may name a ROS map of the user's (its YAML and image bytes join the
key) but no other file outside the package (a robot MJCF may include
others); one process on one device. Anything
else is traced as before. A file that cannot be read or deserialized is
traced again and replaced. `BATCHNAV_COMPILE_CACHE=off` turns this off with
the compilation cache.

A `batchnav` process also lists, under `hints/`, the kept programs each
command compiled (keyed on its arguments, working directory, BATCHNAV_
settings and the sources' digest); the next identical command reads that
list before importing the rest of batchnav and compiles those programs in
the thread that starts the device (read_hint, preload; eval/launch.py).
"""
from __future__ import annotations

import concurrent.futures
import functools
import hashlib
import json
import os
import pickle
import re
import threading

import jax

FORMAT = 2          # bump when the file layout changes (2: the result tree pickled apart)
_DIR: list[str | None] = [None]
_PACKAGES = ("mjx_env", "policies", "eval")


def set_dir(path: str | None) -> None:
  """Where programs are kept (None: nowhere, every program is traced)."""
  _DIR[0] = path


def directory() -> str | None:
  return _DIR[0]


def _root() -> str:
  """The directory holding batchnav's packages (mjx_env, policies, eval and
  assets are installed side by side), found without importing them."""
  return os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@functools.lru_cache(maxsize=1)
def source_digest() -> str:
  """sha256 over batchnav's Python sources and its assets, path and bytes."""
  root = _root()
  h = hashlib.sha256()
  for top in (*_PACKAGES, "assets"):
    base = os.path.join(root, top)
    for d, dirs, files in os.walk(base):
      dirs[:] = sorted(x for x in dirs if x != "__pycache__")
      for f in sorted(files):
        if top != "assets" and not f.endswith(".py"):
          continue
        p = os.path.join(d, f)
        h.update(os.path.relpath(p, root).encode() + b"\0")
        with open(p, "rb") as fh:
          h.update(hashlib.sha256(fh.read()).digest())
  return h.hexdigest()


def cacheable_policy(name: str) -> bool:
  """A controller whose code is batchnav's: a registered built-in, or
  subsumption() of one, or a PPO directory inside the package's assets."""
  import policies
  name = name.strip()
  if name.startswith("subsumption(") and name.endswith(")"):
    return cacheable_policy(name[len("subsumption("):-1])
  if name.startswith("ppo:"):
    return _inside(name[len("ppo:"):])
  if name not in policies.names():
    return False
  mod = getattr(policies.get(name).act, "__module__", "") or ""
  return mod.split(".")[0] == "policies"


def outside_files(tree) -> list[str]:
  """Every string in `tree` (a config dict) that names an existing file or
  directory outside the package: their content is not in the source digest."""
  if isinstance(tree, dict):
    return [p for v in tree.values() for p in outside_files(v)]
  if isinstance(tree, (list, tuple)):
    return [p for v in tree for p in outside_files(v)]
  if isinstance(tree, str) and tree and (os.sep in tree or "." in tree) and os.path.exists(tree):
    return [] if _inside(tree) else [tree]
  return []


def _content(path: str) -> str | None:
  """The digest of a user's file the key can hold: a ROS map (its YAML and
  image, mjx_env.maps.digest_of); None for anything else (an MJCF may
  include other files)."""
  if not path.endswith((".yaml", ".yml")) or not os.path.isfile(path):
    return None
  from mjx_env import maps
  try:
    return maps.digest_of(path)
  except Exception:   # noqa: BLE001 - not a map: not kept
    return None


def _inside(path: str) -> bool:
  """Under one of the digested directories (source_digest)."""
  root = os.path.realpath(_root())
  p = os.path.realpath(path)
  return any(p.startswith(os.path.join(root, top) + os.sep) for top in (*_PACKAGES, "assets"))


def _versions() -> dict:
  from importlib import metadata
  out = {}
  for pkg in ("jax", "jaxlib", "mujoco", "mujoco-mjx", "numpy"):
    try:
      out[pkg] = metadata.version(pkg)
    except metadata.PackageNotFoundError:
      out[pkg] = None
  return out


def key(recipe, args) -> str:
  """The file name (hex digest) of the program `recipe` builds, traced for
  `args` (arrays or ShapeDtypeStructs)."""
  from jax._src import config as jax_config
  leaves, tree = jax.tree.flatten(args)
  avals = []
  for x in leaves:
    a = jax.api_util.shaped_abstractify(x)
    avals.append((tuple(a.shape), str(a.dtype), bool(getattr(a, "weak_type", False))))
  dev = jax.devices()[0]
  env = sorted((k, v) for k, v in os.environ.items()
               if k.startswith("BATCHNAV_") and k not in ("BATCHNAV_COMPILE_CACHE", "BATCHNAV_COMPILE_LOG",
                                                          "BATCHNAV_COMPILE_AHEAD"))
  ident = {"format": FORMAT, "recipe": recipe, "tree": str(tree), "avals": avals,
           "trace": re.sub(r" at 0x[0-9a-f]+", "", repr(jax_config.trace_context())), "platform": dev.platform,
           "device_kind": getattr(dev, "device_kind", ""), "versions": _versions(), "env": env,
           "source": source_digest()}
  return hashlib.sha256(json.dumps(ident, sort_keys=True, default=repr).encode()).hexdigest()


class Program:
  """A compiled exported program called with the original argument tree:
  flattens the arguments, runs the flat executable, rebuilds the results."""

  def __init__(self, compiled, out_tree):
    self._compiled = compiled
    self._out_tree = out_tree

  def __call__(self, *args):
    return jax.tree.unflatten(self._out_tree, self._compiled(*jax.tree.leaves(args)))

  def memory_analysis(self):
    return self._compiled.memory_analysis()


def _flat(fn, tree, box):
  def flat(*leaves):
    out, box["out_tree"] = jax.tree.flatten(fn(*jax.tree.unflatten(tree, leaves)))
    return out
  return flat


_READ: dict = {}   # path -> (Exported, pickled out_tree) read by this process (a key's content never changes)
_TREES: dict = {}  # path -> out_tree


def _read_exported(path):
  """(Exported, its pickled result tree) kept at `path`, or None: no file,
  or one torn, foreign or stale. Imports nothing of batchnav's (the result
  tree, which names batchnav's types, stays pickled), so the thread that
  starts the device can use it while batchnav imports. Read once per
  process."""
  if path in _READ:
    return _READ[path]
  if not os.path.exists(path):
    return None
  try:
    with open(path, "rb") as f:
      blob = pickle.load(f)
    if blob.get("format") != FORMAT or not isinstance(blob.get("out_tree"), bytes):
      return None
    got = _READ[path] = jax.export.deserialize(bytearray(blob["exported"])), blob["out_tree"]
    return got
  except Exception:   # noqa: BLE001
    return None


def _read(path):
  """The (Exported, out_tree) kept at `path`, or None (the caller traces
  again and replaces it). Read once per process: output_shapes and
  compiled ask for the same file."""
  got = _read_exported(path)
  if got is None:
    return None
  if path not in _TREES:
    try:
      _TREES[path] = pickle.loads(got[1])
    except Exception:   # noqa: BLE001 - a type that is gone: traced again
      return None
  return got[0], _TREES[path]


def _write(path, exported, out_tree, recipe) -> None:
  from eval.output import results
  blob = pickle.dumps({"format": FORMAT, "recipe": recipe, "exported": bytes(exported.serialize()),
                       "out_tree": pickle.dumps(out_tree, protocol=pickle.HIGHEST_PROTOCOL)},
                      protocol=pickle.HIGHEST_PROTOCOL)

  def w(tmp):
    with open(tmp, "wb") as f:
      f.write(blob)
  os.makedirs(os.path.dirname(path), exist_ok=True)
  results.atomic_write(path, w)


def _shapes(avals) -> list:
  """An exported program's argument or result avals as ShapeDtypeStructs."""
  return [jax.ShapeDtypeStruct(a.shape, a.dtype, weak_type=a.weak_type) for a in avals]


_USED: list[str] = []    # the kept programs this process compiled, in order (hints)
_LOADING: dict = {}      # path -> Future of the program compiled ahead (preload)
_LOCK = threading.Lock()


def _note(path: str) -> None:
  with _LOCK:
    if path not in _USED:
      _USED.append(path)


# BATCHNAV_ settings that only change what a process reports, not what it compiles
REPORT_ONLY_ENV = ("BATCHNAV_MARKS",)


def hint_path(argv) -> str | None:
  """Where the kept programs a command read last time are listed: keyed on
  its arguments, the working directory, the BATCHNAV_ settings (but
  REPORT_ONLY_ENV) and batchnav's sources. None where programs are not kept."""
  if _DIR[0] is None:
    return None
  env = sorted((k, v) for k, v in os.environ.items() if k.startswith("BATCHNAV_") and k not in REPORT_ONLY_ENV)
  ident = {"argv": list(argv), "cwd": os.path.realpath(os.getcwd()), "env": env, "source": source_digest()}
  return os.path.join(_DIR[0], "hints", hashlib.sha256(json.dumps(ident).encode()).hexdigest() + ".json")


def write_hint(argv) -> None:
  """Lists the kept programs this process compiled under `argv`'s hint
  (nothing where none was compiled or programs are not kept)."""
  path = hint_path(argv)
  if path is None or not _USED:
    return
  hint = {"programs": [os.path.basename(p) for p in _USED]}
  try:
    with open(path) as f:
      if json.load(f) == hint:
        return   # a warm run's hint is already there: no write (and disk flush) at every exit
  except Exception:   # noqa: BLE001 - none yet, or torn: write it
    pass
  from eval.output import results
  try:
    os.makedirs(os.path.dirname(path), exist_ok=True)
    results.write_json(path, hint)
  except OSError:   # a read-only or full disk: the next run reads its programs as it reaches them
    pass


def read_hint(argv) -> list:
  """The kept programs `argv` read last time (its hint), deserialized:
  [(path, Exported)]; empty without a hint or where programs are not kept.
  Needs no device and imports nothing of batchnav's."""
  path = hint_path(argv)
  if path is None or not os.path.isfile(path):
    return []
  try:
    with open(path) as f:
      names = json.load(f)["programs"]
  except Exception:   # noqa: BLE001 - a torn or foreign hint: nothing ahead
    return []
  out = []
  for n in names:
    p = os.path.join(_DIR[0], os.path.basename(str(n)))
    got = _read_exported(p)
    if got is not None:
      out.append((p, got[0]))
  return out


def preload(programs) -> list[str]:
  """Compiles ahead, in this thread, the programs `read_hint` returned, each
  for its own argument shapes: the process's `compiled` then takes them
  instead of compiling them when it reaches them (waiting for one still
  compiling here). `batchnav` calls this in the thread that starts the
  device, while the rest of batchnav imports (eval/launch.py). Returns the
  paths compiled ahead (none where programs are not usable here)."""
  if not programs or not usable():
    return []
  futs = []
  with _LOCK:
    for p, exported in programs:
      if p not in _LOADING:
        _LOADING[p] = concurrent.futures.Future()
        futs.append((p, exported, _LOADING[p]))
  for p, exported, fut in futs:
    try:
      fut.set_result(jax.jit(exported.call).lower(*_shapes(exported.in_avals)).compile())
    except BaseException as e:   # noqa: BLE001 - compiled() then compiles it itself
      fut.set_exception(e)
  return [p for p, _, _ in futs]


def usable() -> bool:
  """A directory is set, and this is one process on one device."""
  return _DIR[0] is not None and jax.device_count() == 1 and jax.process_count() == 1


def output_shapes(args, recipe):
  """The result tree (ShapeDtypeStructs) of the kept program `recipe`
  traced for `args`, read from its file without compiling it; None where
  no file holds it (the caller traces, jax.eval_shape)."""
  if recipe is None or not usable():
    return None
  path = os.path.join(_DIR[0], key(recipe, args) + ".exported")
  got = _read(path)
  if got is None:
    return None
  exported, out_tree = got
  return jax.tree.unflatten(out_tree, _shapes(exported.out_avals))


def compiled(fn, args, recipe):
  """`fn` (jitted) compiled for `args`, through the exported program on disk
  when there is one (else exported and written now). Returns a callable
  with `fn`'s argument and result trees, or None where this program is not
  kept (no directory set, several devices or processes, or its export
  fails: a host callback), for the caller to compile `fn` itself."""
  if not usable():
    return None
  d = _DIR[0]
  leaves, tree = jax.tree.flatten(args)
  path = os.path.join(d, key(recipe, args) + ".exported")
  got = _read(path)
  if got is None:
    box = {}
    try:
      exported = jax.export.export(jax.jit(_flat(fn, tree, box)))(*leaves)
      out_tree = box["out_tree"]
    except Exception:   # noqa: BLE001 - not exportable (host callbacks): the caller traces it
      return None
    try:
      _write(path, exported, out_tree, recipe)
    except Exception:   # noqa: BLE001 - a full or read-only disk: this run still works
      pass
  else:
    exported, out_tree = got
  executable = None
  ahead = _LOADING.get(path) if got is not None else None
  if ahead is not None:
    try:
      executable = ahead.result()
    except Exception:   # noqa: BLE001 - the ahead compile failed: compile it here
      pass
  if executable is None:
    executable = jax.jit(exported.call).lower(*leaves).compile()
  _note(path)
  return Program(executable, out_tree)


KINDS = ("prelude", "solver", "runner", "grid", "trajectories")
_WITH_POLICY = ("runner", "grid", "trajectories")


def evaluation_recipes(spec) -> dict[str, list | None]:
  """The recipe of each of a run's programs, by kind: 'prelude', 'solver'
  (the shortest paths), 'runner', 'grid' (a sweep's or a tune's grid runner
  on `spec`'s base configs), 'trajectories' (the figures' episodes); None
  where the run holds something batchnav cannot fingerprint (a controller
  of the user's, a file of the user's other than a ROS map). Computed once
  per run: a user's map is read for its digest here."""
  from mjx_env import struct
  configs = {"scenario": struct.to_dict(spec.scenario_config), "env": struct.to_dict(spec.env_config)}
  files = {p: _content(p) for p in outside_files(configs)}   # a user's map: its bytes go in the key
  if None in files.values():
    return dict.fromkeys(KINDS)
  policy = spec.policy if cacheable_policy(spec.policy) else None
  if policy is not None and policy.startswith("ppo:"):   # the directory itself, whatever the working directory
    policy = "ppo:" + os.path.realpath(policy[len("ppo:"):])
  found = sorted(files.items())

  def one(kind):
    if kind not in _WITH_POLICY:
      return [kind, spec.scenario, configs, None, found]
    return None if policy is None else [kind, spec.scenario, configs, policy, found]
  return {k: one(k) for k in KINDS}


def evaluation_recipe(kind: str, spec) -> list | None:
  """evaluation_recipes(spec)[kind]."""
  return evaluation_recipes(spec)[kind]


def recipes(spec) -> dict[str, list | None]:
  """evaluation_recipes where programs are kept (a directory is set), else
  None for every kind."""
  return evaluation_recipes(spec) if _DIR[0] is not None else dict.fromkeys(KINDS)
