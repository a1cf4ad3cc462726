"""Writing a world's obstacles into the shared MJX model and data: sizes into a
per-world copy of geom_size (vmap-friendly), positions into mocap_pos.
Shared by the MJX drives (kinematic_drive, wheeled_drive), which set
`model`, `num_boxes`, `num_pillars` and `_ids = (box_geoms, pillar_geoms,
box_mocaps, pillar_mocaps)`."""
from __future__ import annotations

import jax.numpy as jnp
from mujoco import mjx

from mjx_env import mjcf
from mjx_env.world import World, box_pos_at


class ObstacleSlots:

  def world_model(self, world: World) -> mjx.Model:
    """The shared model with this world's obstacle sizes."""
    box_g, pil_g, _, _ = self._ids
    size = self.model.geom_size
    h = jnp.full((self.num_boxes, 1), mjcf.PROXY_HALF_HEIGHT, jnp.float32)
    size = size.at[box_g].set(jnp.concatenate([world.box_half, h], -1))
    pil = jnp.stack([world.pillar_radius, jnp.full_like(world.pillar_radius, mjcf.PROXY_HALF_HEIGHT),
                     jnp.zeros_like(world.pillar_radius)], -1)
    size = size.at[pil_g].set(pil)
    return self.model.replace(geom_size=size)

  def _mocap(self, world: World, t, mocap_pos):
    """Obstacle positions at time t (moving boxes included)."""
    _, _, box_m, pil_m = self._ids
    z = jnp.full((self.num_boxes, 1), mjcf.PROXY_Z, jnp.float32)
    mocap_pos = mocap_pos.at[box_m].set(jnp.concatenate([box_pos_at(world, t), z], -1))
    zp = jnp.full((self.num_pillars, 1), mjcf.PROXY_Z, jnp.float32)
    return mocap_pos.at[pil_m].set(jnp.concatenate([world.pillar_pos, zp], -1))

  def _box_quats(self, world: World) -> jnp.ndarray:
    half = world.box_yaw / 2
    z = jnp.zeros_like(half)
    return jnp.stack([jnp.cos(half), z, z, jnp.sin(half)], -1)
