"""Resolving a run from names and `--set key=value` overrides.

Keys live in three namespaces: `scenario.` (the scenario config), `env.`
(robot, drive, timing, noise), `policy.` (controller parameters). A bare key
is looked up in all three and must name exactly one field. Everything is
checked here, on Python values, before anything compiles; a bad input raises
ConfigError with one line naming the field and what is allowed.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Iterable

import jax
import numpy as np

import policies
from mjx_env import robots, scenarios, struct
from mjx_env.env import EnvConfig
from mjx_env.struct import ConfigError

NAMESPACES = ("scenario", "env", "policy")
PLAN_POINTS = 64   # env.path_points given to controllers that follow a global plan


@dataclasses.dataclass(frozen=True)
class RunSpec:
  scenario: str
  policy: str
  robot: str
  scenario_config: Any
  env_config: EnvConfig
  params: Any

  def to_dict(self) -> dict:
    return {"scenario": struct.to_dict(self.scenario_config), "env": struct.to_dict(self.env_config),
            "policy": _digest_arrays(struct.to_dict(self.params)
                                     if dataclasses.is_dataclass(self.params) else self.params)}


def _digest_arrays(tree):
  """Parameter trees as results files record them: numbers as they are,
  arrays (a learned policy's weights) as their shape and sha256, so a summary
  stays small and still tells two sets of weights apart."""
  import hashlib

  import numpy as np
  if isinstance(tree, dict):
    return {k: _digest_arrays(v) for k, v in tree.items()}
  if isinstance(tree, (list, tuple)):
    return [_digest_arrays(v) for v in tree]
  if hasattr(tree, "shape") and getattr(tree, "ndim", 0) > 0:
    a = np.ascontiguousarray(np.asarray(tree))
    return {"array_shape": list(a.shape), "dtype": str(a.dtype), "sha256": hashlib.sha256(a.tobytes()).hexdigest()}
  return tree


def parse_sets(items: Iterable[str]) -> list[tuple[str, str]]:
  out = []
  for it in items:
    if "=" not in it:
      raise ConfigError(f"--set {it!r}: expected key=value")
    k, v = it.split("=", 1)
    k, v = k.strip(), v.strip()
    if not k:
      raise ConfigError(f"--set {it!r}: empty key")
    out.append((k, v))
  return out


def leaf_paths(obj, prefix: str = "") -> list[str]:
  """Dotted paths of the settable fields of a (possibly nested) config."""
  out = []
  for f in dataclasses.fields(obj):
    v = getattr(obj, f.name)
    if dataclasses.is_dataclass(v):
      out += leaf_paths(v, prefix + f.name + ".")
    else:
      out.append(prefix + f.name)
  return out


def get_path(obj, path: str):
  for part in path.split("."):
    obj = getattr(obj, part)
  return obj


def set_path(obj, path: str, value):
  head, _, rest = path.partition(".")
  if not rest:
    return obj.replace(**{head: value})
  return obj.replace(**{head: set_path(getattr(obj, head), rest, value)})


def field_of(obj, path: str):
  """(owning dataclass instance, dataclasses.Field) of a leaf path."""
  *parents, name = path.split(".")
  for part in parents:
    obj = getattr(obj, part)
  return obj, {f.name: f for f in dataclasses.fields(obj)}[name]


def lookup(key: str, objs: dict[str, Any]) -> tuple[str, str]:
  """(namespace, dotted field path) for a namespaced or bare key."""
  ns, _, rest = key.partition(".")
  if rest and ns in objs:
    if rest not in leaf_paths(objs[ns]):
      raise ConfigError(f"--set {key}: unknown {ns} field {rest!r}; "
                        f"{ns} fields: {', '.join(leaf_paths(objs[ns]))}")
    return ns, rest
  if rest and ns not in objs and not any(key in leaf_paths(o) for o in objs.values()):
    raise ConfigError(f"--set {key}: unknown namespace {ns!r}, one of {', '.join(NAMESPACES)}")
  hits = [(n, p) for n, o in objs.items() for p in leaf_paths(o)
          if p == key or p.endswith("." + key)]
  if not hits:
    allowed = "; ".join(f"{n}: {', '.join(leaf_paths(o))}" for n, o in objs.items())
    raise ConfigError(f"--set {key}: unknown key; known keys are {allowed}")
  if len(hits) > 1:
    raise ConfigError(f"--set {key}: ambiguous, write one of {', '.join(n + '.' + p for n, p in hits)}")
  return hits[0]


def apply(objs: dict[str, Any], key: str, text: str) -> dict[str, Any]:
  """objs with the field named by `key` set from its text form."""
  ns, path = lookup(key, objs)
  owner, f = field_of(objs[ns], path)
  val = struct.coerce(type(owner), f.name, text, prefix=f"{ns}.{path.rpartition('.')[0] + '.' if '.' in path else ''}")
  return {**objs, ns: set_path(objs[ns], path, val)}


def resolve(scenario: str = "clutter", policy: str = "state_machine", robot: str | None = None,
            sets: Iterable[str] | dict = ()) -> RunSpec:
  if jax.config.jax_enable_x64:   # else a dtype mismatch deep in the rollout's trace
    raise ConfigError("jax_enable_x64 is on: batchnav's programs (worlds, physics, controllers) are float32; "
                      "turn it off (JAX_ENABLE_X64=0, or outside jax.enable_x64())")
  cfg_cls, _ = scenarios.get(scenario)
  pol = policies.get(policy)
  pairs = list(sets.items()) if isinstance(sets, dict) else parse_sets(sets)
  pairs = [(k, str(v) if not isinstance(v, str) else v) for k, v in pairs]
  # The robot decides the defaults of the others, so settle it first.
  for k, v in pairs:
    if k in ("robot", "env.robot"):
      robot = v
  info = scenarios.info(scenario)
  robot = robot or info.robot_default or EnvConfig().robot
  asset = next((v for k, v in pairs if k in ("robot_asset", "env.robot_asset")), "")
  spec = robots.get(robot, asset)
  # The scenario's protocol (barn: 100 s, a collision ends the episode) and
  # what the controller needs (a global plan) come before the user's --set.
  env = EnvConfig(robot=robot).replace(**info.env_defaults)
  if getattr(pol, "needs_path", False) and env.path_points == 0:
    env = env.replace(path_points=PLAN_POINTS)
  objs = {"scenario": cfg_cls(), "env": env, "policy": pol.default_params(spec)}
  for k, v in pairs:
    if k in ("robot", "env.robot"):
      continue
    objs = apply(objs, k, v)
  check(objs["scenario"], objs["env"], pol, objs["policy"])
  return RunSpec(scenario=scenario, policy=policy, robot=robot, scenario_config=objs["scenario"],
                 env_config=objs["env"], params=objs["policy"])


def default_dict(spec: RunSpec) -> dict:
  """The config (to_dict) this spec's scenario, controller and robot have
  with no --set: what a field absent from an older results file stood for."""
  return resolve(spec.scenario, spec.policy, spec.robot).to_dict()


def same_config(old, new, defaults) -> bool:
  """An earlier run's recorded config (old) against this command's (new), as
  JSON trees: equal, except that a field the old one lacks (one added to
  batchnav since) matches where this command leaves it at its default
  (`defaults`, default_dict's tree). A field the new one lacks does not.
  This relies on the rule that a new field's default reproduces what runs
  did before it existed; a field whose default later changes is misread in
  manifests that predate it."""
  if isinstance(old, dict) and isinstance(new, dict):
    if set(old) - set(new):
      return False
    d = defaults if isinstance(defaults, dict) else {}
    return all(same_config(old[k], new[k], d.get(k)) if k in old else (k in d and new[k] == d[k])
               for k in new)
  return old == new


def check(scenario_config, env_config, pol, params) -> None:
  scenario_config.check("scenario.")
  env_config.check("env.")
  pol.check(params, robots.get(env_config.robot, env_config.robot_asset), "policy.")


def check_run_size(num_episodes: int, batch_size: int | None = None, flags: bool = False) -> None:
  """Episode and batch counts must be >= 1; `flags` names them as the CLI's
  --num-episodes / --batch-size."""
  names = ("--num-episodes", "--batch-size") if flags else ("num_episodes", "batch_size")
  if num_episodes < 1:
    raise ConfigError(f"{names[0]}={num_episodes}: must be >= 1")
  if batch_size is not None and batch_size < 1:
    raise ConfigError(f"{names[1]}={batch_size}: must be >= 1")


MAX_SEED = 2**32 - 1   # PRNGKey(seed) keeps 32 bits: a larger seed would wrap onto a smaller one
MAX_EPISODE = 2**32 - 1  # fold_in takes a uint32 episode index


def check_seed(seed: int, flag: str = "--seed") -> None:
  """Seeds select randomness and are never wrapped: 0 .. 2**32-1."""
  if not 0 <= seed <= MAX_SEED:
    raise ConfigError(f"{flag}={seed}: must be in 0 .. {MAX_SEED} (seeds are not wrapped)")


def check_episodes(first: int, count: int, flag: str = "--num-episodes") -> None:
  """Episode indices first .. first+count-1 must be in 0 .. 2**32-1."""
  if first < 0 or first + count - 1 > MAX_EPISODE:
    value = first if flag == "--episode" else count
    raise ConfigError(f"{flag}={value}: episode indices must be in 0 .. {MAX_EPISODE}")


def _range_end_doc(owner, name: str) -> str:
  """The description of a range's upper field (X_max) that has none of its
  own: its lower field's (X_min), whose text names both ends."""
  if name.endswith("_max"):
    low = name[:-4] + "_min"
    docs = {f.name: f.metadata.get("doc", "") for f in dataclasses.fields(owner)}
    if docs.get(low):
      return f"upper end of the {low} .. {name} range: {docs[low]}"
  return ""


def _float_text(x: float) -> str:
  """6 significant digits, still reading as a float: 0.0774648 (not
  0.07746478873239437), 6.0, 1e-05."""
  t = f"{x:.6g}"
  return t if any(c in t for c in ".en") else t + ".0"


def _array_text(a: np.ndarray, most: int = 24) -> str:
  """An array on one line, 4 significant digits; past `most` values, its first 6."""
  if a.size > most:
    return "[" + ", ".join(f"{x:.4g}" for x in a.ravel()[:6]) + ", ...]"
  if a.ndim == 0:
    return f"{a.item():.4g}"
  return "[" + ", ".join(_array_text(x, most) for x in a) + "]"


def describe_keys(spec: RunSpec) -> str:
  """Every --set key of a run with its current value, type, range and doc."""
  lines = []
  for ns, obj in (("scenario", spec.scenario_config), ("env", spec.env_config), ("policy", spec.params)):
    lines.append(f"{ns}.  ({type(obj).__name__})")
    for path in leaf_paths(obj):
      owner, f = field_of(obj, path)
      meta = f.metadata
      value = get_path(obj, path)
      kind = "static" if meta.get("static") else "sweepable" if isinstance(value, float) else "param"
      shown = _float_text(value) if isinstance(value, float) else repr(value)
      if getattr(value, "ndim", 0) >= 1:   # an array on one line: its shape, dtype and (first) values
        a = np.asarray(value)
        kind = f"array {a.shape} {a.dtype}"
        shown = _array_text(a)
      rng = ""
      if meta.get("choices"):
        rng = " one of " + ", ".join(map(str, meta["choices"]))
      elif meta.get("lo") is not None or meta.get("hi") is not None:
        rng = f" in [{meta.get('lo')}, {meta.get('hi')}]"
      doc = meta.get("doc", "") or _range_end_doc(owner, f.name)
      lines.append(f"  {ns}.{path} = {shown}  [{kind}{rng}]  {doc}")
  return "\n".join(lines)
