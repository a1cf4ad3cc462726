"""`two_obstacles`: a staggered pair of obstacles in the straight path ([003] scenario 2).

The path is the x axis: start at (-arena_length/2 + start_margin, 0) facing
+x (yaw ~ U(-yaw_jitter, yaw_jitter)), goal straight ahead at
(arena_length/2 - start_margin, 0), a point or (goal_line) the finish line
through it, normal +x. Along the path from the start:

  obstacle 1 at x_s + d1,       y = +l1 (left of the path)
  obstacle 2 at x_s + d1 + d2,  y = -l2 (right of the path)
  d1 ~ U(first_min, first_max), d2 ~ U(spacing_min, spacing_max),
  l1, l2 ~ U(lateral_min, lateral_max) independently.

Each obstacle is a box (half extents ~ U(size_min, size_max) per axis, yaw
~ U(-box_yaw_jitter, box_yaw_jitter)) or a pillar (radius ~ U(size_min,
size_max)), per `shape`; with "mixed" each is a box with probability 1/2,
independently. Slots: one box and one pillar slot per obstacle, the unused
one parked. With the defaults each obstacle covers the path's centre line,
so the robot must weave left-right. All lengths in metres.
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from mjx_env import struct
from mjx_env.scenarios import common
from mjx_env.scenarios.common import f32, uniform
from mjx_env.world import World

P, S = struct.param, struct.static
SHAPES = ("box", "pillar", "mixed")


@struct.dataclass
class TwoObstaclesConfig:
  arena_length: float = P(6.0, lo=1.0, hi=100.0, doc="arena extent along x [m]")
  arena_width: float = P(4.0, lo=1.0, hi=100.0, doc="arena extent along y [m]")
  start_margin: float = P(0.5, lo=0.0, hi=50.0, doc="start / goal distance from the end walls [m]")
  yaw_jitter: float = P(0.1, lo=0.0, hi=3.1416, doc="start yaw ~ U(-j, j) around +x [rad]")
  first_min: float = P(1.5, lo=0.0, hi=100.0, doc="start to obstacle 1 along the path ~ U(min, max) [m]")
  first_max: float = P(2.0, lo=0.0, hi=100.0, doc="")
  spacing_min: float = P(0.8, lo=0.0, hi=100.0, doc="obstacle 1 to obstacle 2 along the path ~ U(min, max) [m]")
  spacing_max: float = P(1.2, lo=0.0, hi=100.0, doc="")
  lateral_min: float = P(0.05, lo=0.0, hi=50.0,
                         doc="obstacle centre's offset from the path (1 left, 2 right) ~ U(min, max) [m]")
  lateral_max: float = P(0.2, lo=0.0, hi=50.0, doc="")
  size_min: float = P(0.15, lo=0.01, hi=5.0, doc="box half extent / pillar radius ~ U(min, max) [m]")
  size_max: float = P(0.25, lo=0.01, hi=5.0, doc="")
  box_yaw_jitter: float = P(3.1416, lo=0.0, hi=3.1416, doc="box yaw ~ U(-j, j) [rad]")
  shape: str = S("mixed", choices=SHAPES, doc="obstacle shape; mixed: box or pillar with p = 1/2 each")
  obstacle_height: float = P(0.5, lo=0.01, hi=5.0, doc="obstacle height [m]")
  goal_radius: float = P(0.25, lo=0.01, hi=10.0, doc="success radius [m]")
  goal_line: bool = S(False, doc="success on crossing the line x = goal x; false: the goal disc")

  @property
  def num_boxes(self) -> int:
    return 4 + 2

  @property
  def num_pillars(self) -> int:
    return 2

  def check(self, prefix="scenario."):
    struct.validate(self, prefix)
    common.check_order(self, prefix, ("first_min", "first_max"), ("spacing_min", "spacing_max"),
                       ("lateral_min", "lateral_max"), ("size_min", "size_max"))
    if common.has_arrays(self):
      return
    r, c = common.max_robot_radius(), common.CLEARANCE
    L, W = self.arena_length, self.arena_width
    rg = max(r, self.goal_radius) + c
    ob = self.size_max * (math.sqrt(2.0) if self.shape != "pillar" else 1.0)   # bounding radius
    struct.require(self.start_margin >= rg,
                   f"{prefix}start_margin={self.start_margin}: must be >= {rg:.3f} (start / goal "
                   f"clear of the end walls)")
    struct.require(self.first_min - ob >= r + c,
                   f"{prefix}first_min={self.first_min}: obstacle 1 would touch the start")
    free = (L - 2 * self.start_margin) - (self.first_max + self.spacing_max) - ob
    struct.require(free >= rg,
                   f"{prefix}spacing_max={self.spacing_max}: with first_max={self.first_max} obstacle 2 "
                   f"would touch the goal or leave the arena (arena_length={L})")
    struct.require(self.lateral_max + ob <= W / 2 - 2 * r - common.PASSAGE,
                   f"{prefix}lateral_max={self.lateral_max}: an obstacle leaves no passage beside it "
                   f"in arena_width={W}")


def generate(cfg: TwoObstaclesConfig, key: jax.Array, robot_radius: float) -> World:
  k_yaw, k_d1, k_d2, k_lat, k_half, k_rad, k_byaw, k_shape = jax.random.split(key, 8)
  L, W = cfg.arena_length, cfg.arena_width
  xs = -L / 2 + cfg.start_margin
  d1 = uniform(k_d1, cfg.first_min, cfg.first_max)
  d2 = uniform(k_d2, cfg.spacing_min, cfg.spacing_max)
  lat = uniform(k_lat, cfg.lateral_min, cfg.lateral_max, (2,))
  xy = jnp.stack([jnp.stack([xs + d1, lat[0]]), jnp.stack([xs + d1 + d2, -lat[1]])]).astype(f32)
  half = uniform(k_half, cfg.size_min, cfg.size_max, (2, 2))
  rad = uniform(k_rad, cfg.size_min, cfg.size_max, (2,))
  byaw = uniform(k_byaw, -1.0, 1.0, (2,)) * cfg.box_yaw_jitter
  if cfg.shape == "box":
    is_box = jnp.ones((2,), bool)
  elif cfg.shape == "pillar":
    is_box = jnp.zeros((2,), bool)
  else:
    is_box = jax.random.bernoulli(k_shape, 0.5, (2,))
  start = jnp.stack([xs, 0.0, uniform(k_yaw, -1.0, 1.0) * cfg.yaw_jitter])
  goal = jnp.stack([L / 2 - cfg.start_margin, 0.0])
  h = jnp.asarray(cfg.obstacle_height, f32)
  return common.assemble(
      L, W, box_pos=xy, box_half=half, box_yaw=byaw, box_height=jnp.full((2,), h),
      box_valid=is_box, pillar_pos=xy, pillar_radius=rad, pillar_height=jnp.full((2,), h),
      pillar_valid=~is_box, start=start, goal=goal, goal_radius=cfg.goal_radius,
      goal_is_line=cfg.goal_line)
