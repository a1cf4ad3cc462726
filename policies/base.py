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


@dataclasses.dataclass(frozen=True)
class Policy:
  name: str
  params_cls: type
  default_params: Callable[[RobotSpec], Any]    # preset-aware defaults
  init: Callable[[Any], Any]                    # params -> memory
  act: Callable[[Any, Any, Any], tuple[jax.Array, Any]]
  description: str = ""
  needs_ranges: bool = False                    # needs the range sensors (ROSbot)

  def check(self, params, robot: RobotSpec | None = None, prefix="policy.") -> None:
    struct.validate(params, prefix)
    chk = getattr(params, "check", None)
    if chk is not None:
      chk(prefix)
    if self.needs_ranges and robot is not None and robot.ranges is None:
      raise struct.ConfigError(
          f"policy={self.name!r} needs range sensors, which robot={robot.name!r} does not have")


def twist(v, w) -> jax.Array:
  return jnp.stack([jnp.asarray(v, jnp.float32), jnp.asarray(w, jnp.float32)])
