"""The Drive interface and the one factory that picks an implementation.

A drive moves the robot through one world: it owns the physics state (an
`mjx.Data`, or the planar backend's `PlanarState`) and offers pure functions
of (world, state), so a batch vmaps over both. Three implementations:
  kinematic  MJX, planar base tracking the twist   (mjx_env/kinematic_drive.py)
  wheeled    MJX, chassis on driven wheels          (mjx_env/wheeled_drive.py)
  planar     plain JAX, the kinematic motion        (mjx_env/planar_backend.py)
"""
from __future__ import annotations

from typing import Any, Protocol

import jax
import jax.numpy as jnp

from mjx_env.planar_backend import PlanarBackend
from mjx_env.robots import RobotSpec
from mjx_env.world import World


class Drive(Protocol):
  robot: RobotSpec
  num_boxes: int
  num_pillars: int
  dt: float

  def init(self, world: World, forward: bool = True) -> Any:
    """The physics state at the world's start pose, at rest. `forward=False`
    leaves an MJX drive's derived quantities (body poses, contacts,
    constraint forces: mjx.forward's output) unset: every step computes
    them from the state before it integrates, so the steps are the same bit
    for bit (tests/test_env.py, test_wheeled.py); the rollouts skip it
    (eval/pipeline/rollout.py)."""

  def pose(self, state: Any) -> jax.Array:
    """(x, y, yaw) now. Shape: (3,)."""

  def step(self, world: World, state: Any, twist: jax.Array, t_next: jax.Array) -> Any:
    """One physics step under the (already limited) twist (v, w)."""

  def odometry_increment(self, state_prev: Any, state: Any) -> jax.Array:
    """(ds, dth) the robot's encoders report between two states. Shape: (2,)."""


def make_drive(robot: RobotSpec, num_boxes: int, num_pillars: int, drive: str, backend: str,
               physics_dt: float, solver_iterations: int, contact_slots: int = 0,
               box_index=None) -> Drive:
  """The drive for an EnvConfig's (drive, backend) pair; EnvConfig.check has
  already refused the pairs that do not exist (wheeled on planar).
  `box_index` (maps.lidar_index.BoxIndex of the box slots): the planar
  backend's contact query tests its tile's boxes only (the same bits)."""
  args = (robot, num_boxes, num_pillars, physics_dt)
  if backend == "planar" and drive != "wheeled":
    return PlanarBackend(*args, box_index=box_index)
  # The MJX drives are imported here, not at the top: a planar run never
  # loads mujoco.mjx (0.7 s of a command's start on 2 CPU cores).
  if drive == "wheeled":
    from mjx_env.wheeled_drive import WheeledDrive
    return WheeledDrive(*args)
  from mjx_env.kinematic_drive import KinematicDrive
  return KinematicDrive(*args, iterations=solver_iterations, contact_slots=contact_slots)


def limit_twist(robot: RobotSpec, cmd: jax.Array, prev: jax.Array, dt: float) -> jax.Array:
  """Velocity limits, then acceleration limits relative to the previous twist."""
  v = jnp.clip(cmd[0], -robot.v_max, robot.v_max)
  w = jnp.clip(cmd[1], -robot.w_max, robot.w_max)
  v = prev[0] + jnp.clip(v - prev[0], -robot.a_max * dt, robot.a_max * dt)
  w = prev[1] + jnp.clip(w - prev[1], -robot.alpha_max * dt, robot.alpha_max * dt)
  return jnp.stack([v, w])
