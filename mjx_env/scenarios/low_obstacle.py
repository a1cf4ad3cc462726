"""`low_obstacle`: a clutter arena whose obstacles are lower than the lidar plane ([003], [004]).

Everything is drawn exactly as in `clutter` (same fields, same generator,
density included; see clutter.py), then heights are assigned: n_tall ~
U{tall_min..tall_max} of the placed obstacles (boxes and pillars alike,
chosen uniformly at random without replacement; fewer if fewer were placed)
get tall_height, every other obstacle gets obstacle_height, which here
defaults to 0.1 m: below both lidar planes (TurtleBot3 0.172 m, ROSbot
0.20 m), so no lidar ray sees them, and above the ROSbot's IR range sensors
(0.03 m), which do. The defaults make every obstacle low. The arena walls
stay ARENA_WALL_HEIGHT (0.5 m) tall. Contact ignores height: a low obstacle
blocks the robot's body like any other. All lengths in metres.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from mjx_env import struct
from mjx_env.scenarios import clutter, common
from mjx_env.world import World

P, S = struct.param, struct.static


@struct.dataclass
class LowObstacleConfig(clutter.ClutterConfig):
  obstacle_height: float = P(0.1, lo=0.01, hi=5.0,
                             doc="height of the low obstacles (all not drawn tall) [m]; default below "
                                 "both lidar planes, above the IR sensors")
  tall_min: int = P(0, lo=0, hi=512, doc="tall obstacles among those placed ~ U{tall_min..tall_max}")
  tall_max: int = P(0, lo=0, hi=512, doc="")
  tall_height: float = P(0.5, lo=0.01, hi=5.0, doc="height of the tall obstacles [m]")

  def check(self, prefix="scenario."):
    super().check(prefix)
    common.check_order(self, prefix, ("tall_min", "tall_max"))
    n = self.max_boxes + self.max_pillars
    struct.require(self.tall_max <= n,
                   f"{prefix}tall_max={self.tall_max} exceeds the obstacle slots "
                   f"max_boxes + max_pillars = {n}")


def generate(cfg: LowObstacleConfig, key: jax.Array, robot_radius: float) -> World:
  k_world, k_tall, k_pick = jax.random.split(key, 3)
  w = clutter.generate(cfg, k_world, robot_radius)
  nb = cfg.max_boxes
  valid = jnp.concatenate([w.box_valid[4:], w.pillar_valid])
  n_tall = jax.random.randint(k_tall, (), cfg.tall_min, cfg.tall_max + 1)
  # A uniformly random subset of n_tall placed obstacles: the n_tall smallest
  # of i.i.d. uniform priorities among the valid slots.
  prio = jnp.where(valid, jax.random.uniform(k_pick, valid.shape), 2.0)
  rank = jnp.argsort(jnp.argsort(prio))
  tall = valid & (rank < n_tall)
  h = jnp.where(tall, cfg.tall_height, cfg.obstacle_height).astype(jnp.float32)
  return w.replace(
      box_height=jnp.concatenate([jnp.full((4,), common.ARENA_WALL_HEIGHT, jnp.float32), h[:nb]]),
      pillar_height=h[nb:])
