"""The controller interface.

A controller is a `Policy`: parameters are a pytree of floats (a sweep vmaps
over them), memory is explicit (int32 modes and the like), and

    memory = policy.init(params)
    twist, memory = policy.act(params, memory, obs)

are pure, jittable and vmappable. twist is (v [m/s], w [rad/s]), shape (2,).
"""
from __future__ import annotations

import dataclasses
from typing import Any, Callable

import jax
import jax.numpy as jnp

from mjx_env import struct
from mjx_env.robots import RobotSpec
from policies import checks


@dataclasses.dataclass(frozen=True)
class Policy:
  name: str
  params_cls: type
  default_params: Callable[[RobotSpec], Any]    # preset-aware defaults
  init: Callable[[Any], Any]                    # params -> memory
  act: Callable[[Any, Any, Any], tuple[jax.Array, Any]]
  description: str = ""
  needs_ranges: bool | Callable[[Any], bool] = False   # needs the range sensors (ROSbot); or params -> bool
  needs_path: bool = False                      # follows obs.path (the run gets env.path_points)
  trace_check: bool = False                     # loaded from a user's file/module: check by abstract trace
  source: str | None = None                     # a loaded controller's source file, named in its trace errors
  check_robot: Callable[[Any, RobotSpec, str], None] | None = None   # (params, robot, prefix): fits the robot?

  def check(self, params, robot: RobotSpec | None = None, prefix="policy.") -> None:
    if self.trace_check:   # a loaded controller (policies/loading.py): a pytree of numbers, before validate
      checks.check_params(params, self.name, prefix)
    struct.validate(params, prefix)
    chk = getattr(params, "check", None)
    if chk is not None:
      chk(prefix)
    if self.check_robot is not None and robot is not None:
      self.check_robot(params, robot, prefix)
    needs = self.needs_ranges(params) if callable(self.needs_ranges) else self.needs_ranges
    if needs and robot is not None and robot.ranges is None:
      raise struct.ConfigError(
          f"policy={self.name!r} needs range sensors, which robot={robot.name!r} does not have")
    if self.trace_check and robot is not None:
      checks.check_traceable(self, params, robot)   # init/act shapes by jax.eval_shape


def fixed_sum(x: jax.Array, axis: int = -1) -> jax.Array:
  """Sum along `axis` in one fixed order, whatever the batch around it:
  zero-padded to a power of two, then halved (x[:h] + x[h:]) until one
  element is left. jnp.sum leaves the order to XLA, and XLA:CPU's
  vectorised reduction (YNNPACK) picks it by the shape of the whole batch,
  so under vmap a sum over a scan's rays rounds differently in a batch of 8
  and of 16 (by about 1 ulp), and an episode would not be bitwise the same
  at every --batch-size. Elementwise adds of slices are not reordered. A
  controller that sums more than two numbers into a command uses this
  (potential_field's repulsion); a min, max or a sum of two is exact in any
  order. Pairwise halving is also the more accurate order: error O(log n)."""
  x = jnp.moveaxis(jnp.asarray(x), axis, -1)
  n = x.shape[-1]
  if n == 0:
    return jnp.zeros(x.shape[:-1], x.dtype)
  width = 1 << (n - 1).bit_length()
  x = jnp.pad(x, [(0, 0)] * (x.ndim - 1) + [(0, width - n)])
  while x.shape[-1] > 1:
    h = x.shape[-1] // 2
    x = x[..., :h] + x[..., h:]
  return x[..., 0]


def twist(v, w) -> jax.Array:
  return jnp.stack([jnp.asarray(v, jnp.float32), jnp.asarray(w, jnp.float32)])
