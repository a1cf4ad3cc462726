"""Your own controller: `--policy path/to/file.py:NAME` or `--policy package.module:NAME`.

`load(spec)` imports the file (by path, relative to the working directory)
or the module (from sys.path) and takes its attribute NAME, which must be

  * a `policies.base.Policy` instance, or
  * a zero-argument function (or other callable) returning one.

The policy is returned under the exact spelling given (its `name`, as
results report it, is that spelling) and `policies.get` registers it under
that spelling, so the second lookup does not import again (a changed file
is not re-read within one process).

Its parameters are settable with `--set policy.X=...` and sweepable with
`--grid policy.X=...` when `default_params(robot)` returns an instance of an
`mjx_env.struct.dataclass` whose fields are `struct.param(...)` numbers (a
`struct.static(...)` field is settable but not sweepable, as for the
built-ins). A plain `dataclasses.dataclass` is not a JAX pytree, so it is
refused with a one-line error saying to use `mjx_env.struct.dataclass`.

Checks, each raising `ConfigError` with one line before any rollout:
  at load: the file exists, it imports (first line of the exception), NAME
  exists, NAME is (or returns) a Policy; at `default_params`: it runs and
  returns a struct dataclass whose leaves are numbers (bool/int/float or
  numeric arrays); at `Policy.check` (run spec resolution, every sweep
  cell): the same leaf check after --set, then `check_traceable`, an
  abstract trace (`jax.eval_shape`, no compile, no FLOPs) of init and act
  on an abstract Observation of the run's robot: the twist must be shape
  (2,) float32 and the memory act returns must have init's tree structure,
  shapes and dtypes. Built-in policies skip the trace (`Policy.trace_check`
  is set only here).

`provenance(name)` -> {"source": "file", "path", "attribute", "sha256"} or
{"source": "module", "module", "path", "attribute", "sha256"} (sha256 of the
source file; None for a module without one) for a loaded policy, None for a
built-in.
"""
from __future__ import annotations

import dataclasses
import hashlib
import importlib
import importlib.util
import os
import re
import sys
import traceback

import jax
import jax.numpy as jnp
import numpy as np

from mjx_env.robots import RobotSpec
from mjx_env.struct import ConfigError
from policies.base import Policy

_PROVENANCE: dict[str, dict] = {}
_MODULE_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*")
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def is_loadable(name) -> bool:
  """Whether `name` has the form SOURCE:NAME this module resolves."""
  if not isinstance(name, str) or ":" not in name or name.startswith("ppo:"):
    return False
  src, _, attr = name.rpartition(":")
  return bool(src.strip()) and bool(attr.strip())


def _first_line(e: BaseException) -> str:
  msg = str(e).strip().splitlines()
  return f"{type(e).__name__}: {msg[0]}" if msg else type(e).__name__


def _sha256(path: str | None) -> str | None:
  if not path or not os.path.isfile(path):
    return None
  with open(path, "rb") as f:
    return hashlib.sha256(f.read()).hexdigest()


def _is_file_spec(src: str) -> bool:
  return src.endswith(".py") or "/" in src or os.sep in src


def _import_file(spelling: str, src: str):
  path = os.path.abspath(os.path.expanduser(src))
  if not os.path.isfile(path):
    raise ConfigError(f"policy={spelling}: no such file {src}")
  digest = _sha256(path)
  modname = "batchnav_user_policy_" + hashlib.sha256(f"{path}\0{digest}".encode()).hexdigest()[:20]
  if modname in sys.modules:
    return sys.modules[modname], path, digest
  spec = importlib.util.spec_from_file_location(modname, path)
  if spec is None or spec.loader is None:
    raise ConfigError(f"policy={spelling}: cannot import {src} (not a Python file)")
  mod = importlib.util.module_from_spec(spec)
  sys.modules[modname] = mod     # dataclasses and pickling look modules up here
  try:
    spec.loader.exec_module(mod)
  except Exception as e:
    del sys.modules[modname]
    raise ConfigError(f"policy={spelling}: cannot import {src} ({_first_line(e)})") from None
  return mod, path, digest


def _import_module(spelling: str, src: str):
  if not _MODULE_NAME.fullmatch(src):
    raise ConfigError(f"policy={spelling}: {src!r} is neither a .py file path nor a module name")
  try:
    mod = importlib.import_module(src)
  except ModuleNotFoundError as e:
    if e.name and src.startswith(e.name) and (src == e.name or src[len(e.name)] == "."):
      raise ConfigError(f"policy={spelling}: no module named {e.name!r} (on sys.path)") from None
    raise ConfigError(f"policy={spelling}: cannot import {src} ({_first_line(e)})") from None
  except Exception as e:
    raise ConfigError(f"policy={spelling}: cannot import {src} ({_first_line(e)})") from None
  path = getattr(mod, "__file__", None)
  return mod, (os.path.abspath(path) if path else None), _sha256(path)


def load(spelling: str) -> Policy:
  """The user's Policy named by `spelling` ("file.py:NAME" or "pkg.mod:NAME"),
  renamed to `spelling` and marked for the abstract trace check."""
  src, _, attr = spelling.rpartition(":")
  src, attr = src.strip(), attr.strip()
  if not _IDENT.fullmatch(attr):
    raise ConfigError(f"policy={spelling}: {attr!r} is not a Python name (expected SOURCE:NAME)")
  if _is_file_spec(src):
    mod, path, digest = _import_file(spelling, src)
    prov = {"source": "file", "path": path, "attribute": attr, "sha256": digest}
  else:
    mod, path, digest = _import_module(spelling, src)
    prov = {"source": "module", "module": src, "path": path, "attribute": attr, "sha256": digest}
  if not hasattr(mod, attr):
    found = [k for k, v in vars(mod).items() if isinstance(v, Policy)]
    hint = f"; Policy objects there: {', '.join(found)}" if found else ""
    raise ConfigError(f"policy={spelling}: {src} has no attribute {attr!r}{hint}")
  obj = getattr(mod, attr)
  if not isinstance(obj, Policy) and callable(obj) and not isinstance(obj, type):
    try:
      obj = obj()
    except Exception as e:
      raise ConfigError(f"policy={spelling}: {attr}() raised ({_first_line(e)})") from None
    if not isinstance(obj, Policy):
      raise ConfigError(f"policy={spelling}: {attr}() returned {type(obj).__name__}, not a "
                        "policies.base.Policy")
  if not isinstance(obj, Policy):
    raise ConfigError(f"policy={spelling}: {attr} is a {type(obj).__name__}, not a policies.base.Policy "
                      "(or a zero-argument function returning one)")
  user_defaults = obj.default_params

  def default_params(robot):
    try:
      p = user_defaults(robot)
    except ConfigError:
      raise
    except Exception as e:
      raise ConfigError(f"policy={spelling}: default_params(robot) raised ({_first_line(e)})") from None
    check_params(p, spelling)
    return p

  pol = dataclasses.replace(obj, name=spelling, default_params=default_params, trace_check=True)
  _PROVENANCE[spelling] = prov
  return pol


def provenance(name: str) -> dict | None:
  """Where a loaded policy came from (see the module docstring); None for a
  built-in. For a wrapper such as subsumption(x.py:P), the inner policy's."""
  if name in _PROVENANCE:
    return dict(_PROVENANCE[name])
  m = re.fullmatch(r"subsumption\((.+)\)", name.strip()) if isinstance(name, str) else None
  return provenance(m.group(1).strip()) if m else None


# ---------------------------------------------------------------------------- checks


def _numeric(x) -> bool:
  if isinstance(x, (bool, int, float, np.bool_, np.integer, np.floating)):
    return True
  dt = getattr(x, "dtype", None)
  return dt is not None and hasattr(x, "shape") and (
      jnp.issubdtype(dt, jnp.floating) or jnp.issubdtype(dt, jnp.integer) or jnp.issubdtype(dt, jnp.bool_))


def check_params(params, name: str, prefix: str = "policy.") -> None:
  """params must be a struct dataclass (a pytree) whose leaves are numbers."""
  if not dataclasses.is_dataclass(params) or isinstance(params, type):
    raise ConfigError(f"policy={name}: default_params(robot) returned {type(params).__name__}, not an "
                      "mjx_env.struct.dataclass of parameters (use an empty one for none)")
  leaves = jax.tree_util.tree_leaves(params)
  if len(leaves) == 1 and leaves[0] is params:
    raise ConfigError(f"policy={name}: params {type(params).__name__} is a plain dataclass, not a JAX "
                      "pytree; declare it with @mjx_env.struct.dataclass")
  for path, leaf in jax.tree_util.tree_flatten_with_path(params)[0]:
    if not _numeric(leaf):
      key = prefix + ".".join(str(getattr(k, "name", getattr(k, "key", k))) for k in path)
      raise ConfigError(f"{key}={leaf!r}: not a number (policy={name}); params must be numbers or numeric "
                        "arrays, declare other fields with struct.static(...)")


def abstract_observation(robot: RobotSpec):
  """An Observation of `robot` made of ShapeDtypeStructs (what act sees per world)."""
  from mjx_env.env import Observation
  from mjx_env.sensors import LaserScan
  f32 = lambda *s: jax.ShapeDtypeStruct(s, jnp.float32)
  lid = robot.lidar
  scan = LaserScan(ranges=f32(lid.num_rays), angle_min=lid.angle_min, angle_increment=lid.angle_increment,
                   range_min=lid.range_min, range_max=lid.range_max)
  obs = Observation(scan=scan, ranges=f32(robot.num_ranges), imu_yaw=f32(), odom=f32(3),
                    odom_distance=f32(), goal=f32(2), twist=f32(2), time=f32())
  # Fields with defaults (e.g. an optional plan) take their default's shape and dtype.
  return jax.tree.map(lambda x: x if isinstance(x, jax.ShapeDtypeStruct) else
                      jax.ShapeDtypeStruct(np.shape(x), jnp.asarray(x).dtype), obs)


def _where(e: BaseException, policy: Policy) -> str:
  """' at file.py:LINE' of the innermost traceback frame in the user's source."""
  src = (_PROVENANCE.get(policy.name) or {}).get("path")
  if not src:
    return ""
  frames = [f for f in traceback.extract_tb(e.__traceback__) if os.path.abspath(f.filename) == src]
  return f" at {os.path.basename(src)}:{frames[-1].lineno}" if frames else ""


def _subjaxprs(eqn):
  for v in eqn.params.values():
    for x in (v if isinstance(v, (tuple, list)) else (v,)):
      if hasattr(x, "eqns"):
        yield x
      elif hasattr(x, "jaxpr") and hasattr(x.jaxpr, "eqns"):
        yield x.jaxpr


def _float_sums(jaxpr) -> list[int]:
  """Sizes of the float additions over more than two numbers whose order XLA
  chooses: reduce_sum (jnp.sum, mean, norm), cumsum, and dot_general's
  contraction (jnp.dot, @), in jaxpr and the jaxprs inside it."""
  sizes = []
  for eqn in jaxpr.eqns:
    name, x = eqn.primitive.name, (eqn.invars[0].aval if eqn.invars else None)
    if x is not None and hasattr(x, "dtype") and jnp.issubdtype(x.dtype, jnp.floating):
      if name == "reduce_sum":
        axes = eqn.params["axes"]
      elif name == "cumsum":
        axes = (eqn.params["axis"],)
      elif name == "dot_general":
        axes = eqn.params["dimension_numbers"][0][0]
      else:
        axes = None
      if axes is not None:
        n = int(np.prod([x.shape[a] for a in axes])) if axes else 1
        if n > 2:
          sizes.append(n)
    for sub in _subjaxprs(eqn):
      sizes += _float_sums(sub)
  return sizes


def order_dependent_sums(policy: Policy, params, robot: RobotSpec) -> str | None:
  """One line if act adds up more than two floats in an order XLA picks
  (jnp.sum, mean, dot, ...), else None. XLA:CPU chooses that order by the
  whole batch's shape, so such a controller's episodes can round
  differently at another --batch-size (README, "Batch-size independence");
  policies.fixed_sum adds in one order. Found by tracing act on an abstract
  observation (jax.make_jaxpr: no compile)."""
  try:
    mem = jax.eval_shape(policy.init, params)
    jaxpr = jax.make_jaxpr(policy.act)(params, mem, abstract_observation(robot))
  except Exception:     # check_traceable reports what cannot be traced
    return None
  sizes = _float_sums(jaxpr.jaxpr)
  if not sizes:
    return None
  return (f"policy={policy.name}: act adds up floats in an order XLA chooses (jnp.sum, mean or dot over "
          f"{max(sizes)} values; {len(sizes)} such sum{'s' if len(sizes) > 1 else ''}), which can round "
          "differently at another --batch-size; policies.fixed_sum adds in one order "
          "(docs/your_controller.md)")


def check_traceable(policy: Policy, params, robot: RobotSpec) -> None:
  """Abstract trace of init and act (jax.eval_shape: no compile, no FLOPs).
  Raises ConfigError (one line) if either cannot be traced, the twist is not
  (2,) float32, or act's memory differs from init's in structure, shape or dtype."""
  name = policy.name
  obs = abstract_observation(robot)
  try:
    mem = jax.eval_shape(policy.init, params)
  except Exception as e:
    raise ConfigError(f"policy={name}: init cannot be traced by JAX{_where(e, policy)} "
                      f"({_first_line(e)})") from None
  try:
    out = jax.eval_shape(policy.act, params, mem, obs)
  except Exception as e:
    raise ConfigError(f"policy={name}: act cannot be traced by JAX{_where(e, policy)} "
                      f"({_first_line(e)})") from None
  if not isinstance(out, (tuple, list)) or len(out) != 2:
    raise ConfigError(f"policy={name}: act must return (twist, memory), got {type(out).__name__}"
                      + (f" of length {len(out)}" if isinstance(out, (tuple, list)) else ""))
  tw, mem_n = out
  if not hasattr(tw, "shape") or tuple(tw.shape) != (2,) or jnp.dtype(tw.dtype) != jnp.float32:
    got = f"{jnp.dtype(tw.dtype).name}{list(tw.shape)}" if hasattr(tw, "shape") else type(tw).__name__
    raise ConfigError(f"policy={name}: act's twist must be float32[2] (v, w), got {got} "
                      "(build it with policies.base.twist(v, w))")
  t_init, t_act = jax.tree_util.tree_structure(mem), jax.tree_util.tree_structure(mem_n)
  if t_init != t_act:
    raise ConfigError(f"policy={name}: act's memory has a different structure from init's "
                      f"({t_act} vs {t_init})")
  for (path, a), b in zip(jax.tree_util.tree_flatten_with_path(mem)[0], jax.tree_util.tree_leaves(mem_n)):
    sa, sb = (tuple(a.shape), jnp.dtype(a.dtype)), (tuple(b.shape), jnp.dtype(b.dtype))
    if sa != sb:
      raise ConfigError(f"policy={name}: act's memory{jax.tree_util.keystr(path)} is "
                        f"{sb[1].name}{list(sb[0])}, init's is {sa[1].name}{list(sa[0])} (must match)")
