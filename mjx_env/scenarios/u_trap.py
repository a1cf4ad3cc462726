"""`u_trap`: a U of three walls with the robot inside it ([003] scenario 4).

U frame: origin at the centre of the mouth (the plane through the open ends
of the two side walls), u along the U's axis into the U, v to its left. The
mouth centre sits at (mouth_x, 0) in the world and the axis points along +x
rotated by the yaw jitter, so the U opens toward -x and its closed end is at
+x. With depth D (mouth plane to the inner face of the closed end), mouth
width M (between the side walls' inner faces) and wall thickness t:

  back wall   centre (D + t/2, 0),          half (t/2, M/2 + t)
  side walls  centre ((D + t)/2, +-(M/2 + t/2)), half ((D + t)/2, t/2)

The side walls run the full outer depth D + t, so they overlap the back wall
at both closed corners (no gap a ray could pass through). The walls' convex
hull is the rectangle u in [0, D + t], |v| <= M/2 + t.

The robot starts in front of the mouth on the U's axis (0.2-0.4 m before the
mouth plane, lateral jitter), facing into it (yaw = U yaw + heading jitter),
as a robot about to drive into the U ([003] scenario 4). The defaults give a
U wide and deep enough (mouth 1.0-1.4 m, depth 0.8-1.2 m) for a robot to
drive in and turn around inside: with the first defaults (mouth 0.5-0.8 m,
robot starting inside it) every point of the U lay within the state
machine's stopping distance of a wall and no controller could move at all
(docs/results.md). The goal (a point) is beyond the closed end near the +x
arena wall, so the robot must come out of the U and go around it. Trap
region (escape metric): the hull grown by trap_margin (0.5 m) on every side,
u in [-m, D + t + m], |v| <= M/2 + t + m; a start with inset > -trap_margin
lies inside it. All lengths in metres.
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from mjx_env import struct
from mjx_env.scenarios import common
from mjx_env.scenarios.common import f32, uniform
from mjx_env.world import World

P, S = struct.param, struct.static


@struct.dataclass
class UTrapConfig:
  arena_length: float = P(6.0, lo=1.0, hi=100.0, doc="arena extent along x [m]")
  arena_width: float = P(4.0, lo=1.0, hi=100.0, doc="arena extent along y [m]")
  depth_min: float = P(0.8, lo=0.05, hi=50.0,
                       doc="inner depth D, mouth plane to the closed end ~ U(depth_min, depth_max) [m]")
  depth_max: float = P(1.2, lo=0.05, hi=50.0, doc="")
  mouth_min: float = P(1.0, lo=0.05, hi=50.0,
                       doc="mouth width M between the side walls' inner faces ~ U(mouth_min, mouth_max) [m]")
  mouth_max: float = P(1.4, lo=0.05, hi=50.0, doc="")
  wall_thickness: float = P(0.05, lo=0.01, hi=1.0, doc="thickness t of the U's walls [m]")
  wall_height: float = P(0.5, lo=0.01, hi=5.0, doc="height of the U's walls [m]")
  mouth_x: float = P(-0.5, lo=-50.0, hi=50.0, doc="x of the mouth centre (the U opens toward -x) [m]")
  yaw_jitter: float = P(0.2, lo=0.0, hi=0.8, doc="U axis yaw ~ U(-j, j) around +x [rad]")
  trap_margin: float = P(0.5, lo=0.0, hi=10.0, doc="trap region = walls' hull grown by this [m]")
  start_inset_min: float = P(-0.4, lo=-5.0, hi=50.0,
                             doc="start centre's depth inside the mouth plane along the axis "
                                 "~ U(min, max) [m]; negative: in front of the mouth")
  start_inset_max: float = P(-0.2, lo=-5.0, hi=50.0, doc="")
  start_lateral: float = P(0.05, lo=0.0, hi=5.0, doc="start offset from the axis ~ U(-s, s) [m]")
  heading_jitter: float = P(0.2, lo=0.0, hi=3.1416,
                            doc="start yaw = U yaw + U(-j, j) (facing the closed end) [rad]")
  goal_margin: float = P(0.5, lo=0.0, hi=50.0, doc="goal x = arena_length / 2 - goal_margin [m]")
  goal_lateral: float = P(0.5, lo=0.0, hi=50.0, doc="goal y ~ U(-g, g) [m]")
  goal_radius: float = P(0.25, lo=0.01, hi=10.0, doc="success radius [m]")

  @property
  def num_boxes(self) -> int:
    return 4 + 3

  @property
  def num_pillars(self) -> int:
    return 0

  def check(self, prefix="scenario."):
    struct.validate(self, prefix)
    common.check_order(self, prefix, ("depth_min", "depth_max"), ("mouth_min", "mouth_max"),
                       ("start_inset_min", "start_inset_max"))
    if common.has_arrays(self):
      return
    r, c = common.max_robot_radius(), common.CLEARANCE
    L, W, t = self.arena_length, self.arena_width, self.wall_thickness
    # The start disc clears the walls.
    struct.require(self.mouth_min / 2 - self.start_lateral >= r + c,
                   f"{prefix}mouth_min={self.mouth_min}: a robot of radius {r} m offset by "
                   f"start_lateral={self.start_lateral} does not fit in the mouth")
    struct.require(self.depth_min - self.start_inset_max >= r + c,
                   f"{prefix}start_inset_max={self.start_inset_max}: the robot would touch the closed "
                   f"end of a U of depth_min={self.depth_min}")
    struct.require(self.start_inset_min > -self.trap_margin,
                   f"{prefix}start_inset_min={self.start_inset_min}: the start must lie inside the trap "
                   f"region (start_inset_min > -trap_margin={-self.trap_margin})")
    # Worst-case extents over the yaw jitter: the hull, and the start disc.
    hull = np.array([[0.0, -1], [1, -1], [1, 1], [0, 1]]) * [self.depth_max + t, self.mouth_max / 2 + t]
    s_lo = min(self.start_inset_min, 0.0)
    starts = np.array([[s_lo, -self.start_lateral], [s_lo, self.start_lateral]])
    xs, ys, sx = [], [], []
    for yaw in common.yaw_grid(self.yaw_jitter):
      h = common.np_rot(yaw, hull)
      xs += [h[:, 0].min(), h[:, 0].max()]
      ys += [np.abs(h[:, 1]).max()]
      sx += [common.np_rot(yaw, starts)[:, 0].min()]
    x_hi = self.mouth_x + max(xs) + 1e-3
    goal_x = L / 2 - self.goal_margin
    struct.require(self.goal_margin >= max(self.goal_radius, r) + c,
                   f"{prefix}goal_margin={self.goal_margin}: the goal disc would touch the arena wall")
    struct.require(x_hi <= goal_x - max(self.goal_radius, r) - c,
                   f"{prefix}depth_max={self.depth_max}: the U (closed end at x={x_hi:.3f} m with "
                   f"mouth_x={self.mouth_x}) leaves no room for the goal at x={goal_x:.3f} m behind it")
    struct.require(max(ys) + 1e-3 <= W / 2 - 2 * r - common.PASSAGE,
                   f"{prefix}mouth_max={self.mouth_max}: the U ({2 * max(ys):.3f} m wide) leaves no "
                   f"passage around it in arena_width={W}")
    struct.require(self.goal_lateral <= W / 2 - max(self.goal_radius, r) - c,
                   f"{prefix}goal_lateral={self.goal_lateral}: the goal disc would touch a side wall")
    struct.require(self.mouth_x + min(min(xs), min(sx)) - r - c - 1e-3 >= -L / 2,
                   f"{prefix}mouth_x={self.mouth_x}: the U / start lies outside the arena "
                   f"(arena_length={L})")


def generate(cfg: UTrapConfig, key: jax.Array, robot_radius: float) -> World:
  k_depth, k_mouth, k_yaw, k_in, k_lat, k_head, k_goal = jax.random.split(key, 7)
  D = uniform(k_depth, cfg.depth_min, cfg.depth_max)      # depth ~ U(depth_min, depth_max)
  M = uniform(k_mouth, cfg.mouth_min, cfg.mouth_max)      # mouth ~ U(mouth_min, mouth_max)
  yaw = uniform(k_yaw, -1.0, 1.0) * cfg.yaw_jitter        # U yaw ~ U(-j, j)
  t = jnp.asarray(cfg.wall_thickness, f32)
  origin = jnp.stack([jnp.asarray(cfg.mouth_x, f32), jnp.zeros((), f32)])

  # Walls in the U frame: back, left, right.
  local = jnp.stack([jnp.stack([D + t / 2, 0.0 * D]),
                     jnp.stack([(D + t) / 2, M / 2 + t / 2]),
                     jnp.stack([(D + t) / 2, -(M / 2 + t / 2)])])
  half = jnp.stack([jnp.stack([t / 2, M / 2 + t]),
                    jnp.stack([(D + t) / 2, t / 2]),
                    jnp.stack([(D + t) / 2, t / 2])])
  pos = common.to_world(origin, yaw, local)

  # Trap: the hull u in [0, D + t], |v| <= M/2 + t, grown by the margin.
  m = jnp.asarray(cfg.trap_margin, f32)
  u0, u1, hv = -m, D + t + m, M / 2 + t + m
  trap = common.to_world(origin, yaw, jnp.stack([jnp.stack([u0, -hv]), jnp.stack([u1, -hv]),
                                                 jnp.stack([u1, hv]), jnp.stack([u0, hv])]))

  inset = uniform(k_in, cfg.start_inset_min, cfg.start_inset_max)
  lat = uniform(k_lat, -1.0, 1.0) * cfg.start_lateral
  sxy = common.to_world(origin, yaw, jnp.stack([inset, lat]))
  start = jnp.concatenate([sxy, (yaw + uniform(k_head, -1.0, 1.0) * cfg.heading_jitter)[None]])
  goal = jnp.stack([cfg.arena_length / 2 - cfg.goal_margin,
                    uniform(k_goal, -1.0, 1.0) * cfg.goal_lateral]).astype(f32)
  return common.assemble(
      cfg.arena_length, cfg.arena_width, box_pos=pos, box_half=half, box_yaw=jnp.full((3,), yaw),
      box_height=jnp.full((3,), cfg.wall_height, f32), start=start, goal=goal,
      goal_radius=cfg.goal_radius, trap=trap)
