"""Writing a world's obstacles into the shared MJX model and data: sizes into a
per-world copy of geom_size (vmap-friendly), positions into mocap_pos.
Shared by the MJX drives (kinematic_drive, wheeled_drive), which set
`model`, `num_boxes`, `num_pillars` and `_ids = (box_geoms, pillar_geoms,
box_mocaps, pillar_mocaps)`.

The model may hold fewer slots than the world (`contact_slots`): then
`contact_world` keeps the world's nearest boxes and pillars to the robot,
chosen again every physics step, and only those are contact candidates."""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from mjx_env.quiet_mjx import mjx

from mjx_env import geometry, mjcf
from mjx_env.world import World, box_pos_at


def slot_counts(num_boxes: int, num_pillars: int, contact_slots: int) -> tuple[int, int]:
  """Box and pillar slots of the MJX model: all of the world's (0), else at
  most contact_slots of each."""
  if contact_slots <= 0:
    return num_boxes, num_pillars
  return min(num_boxes, contact_slots), min(num_pillars, contact_slots)


def nearest_obstacles(world: World, xy: jax.Array, t: jax.Array, num_boxes: int,
                      num_pillars: int) -> World:
  """The world restricted to its num_boxes boxes and num_pillars pillars
  nearest to the point xy at time t (signed distance to the shape; unused
  slots rank last), every per-slot field gathered, so box_pos_at of the
  result is the chosen boxes' positions. The world itself where the counts
  are its own."""
  if (num_boxes, num_pillars) == (world.num_boxes, world.num_pillars):
    return world
  db = geometry.dist_boxes(xy, box_pos_at(world, t), world.box_half, world.box_yaw)
  dp = geometry.dist_circles(xy, world.pillar_pos, world.pillar_radius)
  ib = jax.lax.top_k(-jnp.where(world.box_valid, db, jnp.inf), num_boxes)[1] if num_boxes else jnp.zeros(0, jnp.int32)
  ip = jax.lax.top_k(-jnp.where(world.pillar_valid, dp, jnp.inf), num_pillars)[1] if num_pillars else jnp.zeros(0, jnp.int32)
  picked = {f.name: getattr(world, f.name)[ib if f.name.startswith("box_") else ip]
            for f in dataclasses.fields(world) if f.name.startswith(("box_", "pillar_"))}
  return world.replace(**picked)


class ObstacleSlots:

  def contact_world(self, world: World, xy: jax.Array, t) -> World:
    """The obstacles the model holds at robot position xy and time t: the
    world's own, or its nearest where the model has fewer slots."""
    box_g, pil_g, _, _ = self._ids
    return nearest_obstacles(world, xy, t, len(box_g), len(pil_g))

  def world_model(self, world: World) -> mjx.Model:
    """The shared model with this world's obstacle sizes."""
    box_g, pil_g, _, _ = self._ids
    size = self.model.geom_size
    h = jnp.full((world.num_boxes, 1), mjcf.PROXY_HALF_HEIGHT, jnp.float32)
    size = size.at[box_g].set(jnp.concatenate([world.box_half, h], -1))
    pil = jnp.stack([world.pillar_radius, jnp.full_like(world.pillar_radius, mjcf.PROXY_HALF_HEIGHT),
                     jnp.zeros_like(world.pillar_radius)], -1)
    size = size.at[pil_g].set(pil)
    return self.model.replace(geom_size=size)

  def _mocap(self, world: World, t, mocap_pos):
    """Obstacle positions at time t (moving boxes included)."""
    _, _, box_m, pil_m = self._ids
    z = jnp.full((world.num_boxes, 1), mjcf.PROXY_Z, jnp.float32)
    mocap_pos = mocap_pos.at[box_m].set(jnp.concatenate([box_pos_at(world, t), z], -1))
    zp = jnp.full((world.num_pillars, 1), mjcf.PROXY_Z, jnp.float32)
    return mocap_pos.at[pil_m].set(jnp.concatenate([world.pillar_pos, zp], -1))

  def _box_quats(self, world: World) -> jnp.ndarray:
    half = world.box_yaw / 2
    z = jnp.zeros_like(half)
    return jnp.stack([jnp.cos(half), z, z, jnp.sin(half)], -1)
