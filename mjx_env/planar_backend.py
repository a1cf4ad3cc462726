"""The planar backend: the kinematic drive in plain JAX, no MJX.

The same Drive interface as the MJX drives (mjx_env/drives.py) and the same motion in
free space: each physics step moves the base by v dt along the midpoint
heading th + w dt / 2 and turns it by w dt (the MJX drive's deadbeat servo
produces exactly this update). Contact: where the new footprint would overlap
an obstacle, it is pushed back out along the nearest obstacle's distance
gradient to a hair inside contact (PENETRATION), a few passes for corners,
so the body never enters an obstacle and slides along walls as the
frictionless MJX contact lets it. MJX's soft contact instead lets the body
sink a few millimetres under the drive's bounded push: the two backends agree
on contact onsets, and differ by those millimetres after one.
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from mjx_env import geometry, struct
from mjx_env.maps import lidar_index
from mjx_env.robots import RobotSpec
from mjx_env.world import World, box_pos_at

PENETRATION = 1e-4   # [m] depth a resolved contact is left at (in contact, clearance < 0)
PASSES = 3


@struct.dataclass
class PlanarState:
  qpos: jax.Array   # (3,) x, y, yaw
  qvel: jax.Array   # (3,) velocity over the last step


def _nearest(world: World, xy: jax.Array, t, index=None) -> tuple[jax.Array, jax.Array]:
  """Signed distance to the nearest obstacle and its outward unit gradient.
  With `index` (a maps.lidar_index.BoxIndex of the world's box slots) only
  the boxes of xy's tile are tested: the same (distance, gradient), bit for
  bit, wherever the nearest obstacle is within index.reach (its lists are
  in slot order, so ties resolve to the same box), which covers every use
  here (a push only below the robot's radius)."""
  bpos, half, yaw, valid = box_pos_at(world, t), world.box_half, world.box_yaw, world.box_valid
  if index is not None:
    ids, ok = lidar_index.rows(index, xy)
    # gathered once, apart (an optimization barrier), not again per use
    bpos, half, yaw, valid = jax.lax.optimization_barrier((bpos[ids], half[ids], yaw[ids], valid[ids] & ok))
  local = geometry.to_local(xy, bpos, yaw)                            # (B, 2)
  q = jnp.abs(local) - half
  outside = jnp.maximum(q, 0.0)
  d_out = jnp.linalg.norm(outside, axis=-1)
  d_in = jnp.minimum(jnp.max(q, -1), 0.0)
  db = jnp.where(valid, d_out + d_in, jnp.inf)
  # gradient in the box frame: along the outside offset, or the face normal inside
  face = jnp.where(q[:, :1] > q[:, 1:], jnp.array([1.0, 0.0]), jnp.array([0.0, 1.0]))
  g_loc = jnp.where((d_out > 0)[:, None], outside / jnp.maximum(d_out, 1e-12)[:, None], face)
  g_loc = g_loc * jnp.where(local >= 0, 1.0, -1.0)
  c, s = jnp.cos(yaw), jnp.sin(yaw)
  gb = jnp.stack([c * g_loc[:, 0] - s * g_loc[:, 1], s * g_loc[:, 0] + c * g_loc[:, 1]], -1)
  off = xy - world.pillar_pos
  r = jnp.linalg.norm(off, axis=-1)
  dp = jnp.where(world.pillar_valid, r - world.pillar_radius, jnp.inf)
  gp = jnp.where((r > 1e-12)[:, None], off / jnp.maximum(r, 1e-12)[:, None], jnp.array([1.0, 0.0]))
  d = jnp.concatenate([db, dp])
  g = jnp.concatenate([gb, gp])
  i = jnp.argmin(d)
  return d[i], g[i]


@dataclasses.dataclass(frozen=True, eq=False)
class PlanarBackend:
  robot: RobotSpec
  num_boxes: int
  num_pillars: int
  dt: float
  box_index: object = None   # maps.lidar_index.BoxIndex of the box slots, or None (every box)

  def init(self, world: World, forward: bool = True) -> PlanarState:   # nothing derived to skip
    return PlanarState(qpos=world.start.astype(jnp.float32), qvel=jnp.zeros((3,), jnp.float32))

  def pose(self, s: PlanarState) -> jax.Array:
    return s.qpos

  def step(self, world: World, s: PlanarState, twist: jax.Array, t_next) -> PlanarState:
    v, w = twist[0], twist[1]
    th = s.qpos[2] + 0.5 * w * self.dt
    xy = s.qpos[:2] + v * self.dt * jnp.stack([jnp.cos(th), jnp.sin(th)])
    target = self.robot.radius - PENETRATION
    for _ in range(PASSES):   # static unroll
      d, g = _nearest(world, xy, t_next, self.box_index)
      xy = xy + jnp.where(d < target, target - d, 0.0) * g
    qpos = jnp.concatenate([xy, (s.qpos[2] + w * self.dt)[None]])
    return PlanarState(qpos=qpos, qvel=(qpos - s.qpos) / self.dt)

  def odometry_increment(self, s_prev: PlanarState, s: PlanarState) -> jax.Array:
    return geometry.pose_increment(self.pose(s_prev), self.pose(s))

