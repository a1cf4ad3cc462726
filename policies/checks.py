"""Checks of a controller that need no compile, each a one-line ConfigError
before any rollout (policies/base.py `Policy.check` runs them on a loaded
controller; policies/loading.py on its default parameters):

  check_params       the parameters are a struct dataclass (a JAX pytree) of numbers
  check_traceable    init and act trace (jax.eval_shape) on an abstract observation
                     of the run's robot: the twist float32[2], act's memory init's
  order_dependent_sums  whether act adds floats in an order XLA chooses (a warning)

They take a policy by its attributes (name, init, act, source), so this
module imports neither base nor loading.
"""
from __future__ import annotations

import dataclasses
import os
import traceback

import jax
import jax.numpy as jnp
import numpy as np

from mjx_env.robots import RobotSpec
from mjx_env.struct import ConfigError


def _first_line(e: BaseException) -> str:
  msg = str(e).strip().splitlines()
  return f"{type(e).__name__}: {msg[0]}" if msg else type(e).__name__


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


def _where(e: BaseException, policy) -> str:
  """' at file.py:LINE' of the innermost traceback frame in the user's source."""
  src = policy.source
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


def order_dependent_sums(policy, params, robot: RobotSpec) -> str | None:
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


def check_traceable(policy, params, robot: RobotSpec) -> None:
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
