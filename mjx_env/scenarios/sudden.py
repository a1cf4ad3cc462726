"""`sudden`: a box slides into the straight path at a random time ([003]).

The path is the x axis: start at (-arena_length/2 + start_margin, 0) facing
+x (yaw ~ U(-yaw_jitter, yaw_jitter)), goal straight ahead at
(arena_length/2 - start_margin, 0), a point or (goal_line) the finish line
through it, normal +x.

The moving box (box slot 4, right after the arena walls) ends at
box_pos_to = (x_s + d, y_b), d ~ U(block_min, block_max) along the path
from the start, y_b ~ U(-block_lateral, block_lateral); it starts at
box_pos = box_pos_to + (0, +-e), e ~ U(side_min, side_max), left or right
with probability 1/2, and slides in a straight line at constant speed during
[box_move_t0, box_move_t0 + move_time], box_move_t0 ~ U(t_min, t_max) [s]
(see world.box_pos_at). Its half extents ~ U(size_min, size_max) per axis,
yaw ~ U(-box_yaw_jitter, box_yaw_jitter). The checks keep the robot's
straight corridor (the path widened by the largest robot radius) free of the
box before it moves. A TurtleBot3 at full speed (0.22 m/s) covers 1.5 m in
6.8 s, so with the defaults the box arrives before the robot does; a faster
robot may pass first (set t_min / t_max to taste).

Light clutter (optional, default none): pillars ~ U{pillars_min..pillars_max}
of radius ~ U(pillar_radius_min, pillar_radius_max), placed by rejection
sampling (placement.place_discs) at least keep_clear from the start, the goal
and every point swept by the moving box, and min_gap from each other.
All lengths in metres, times in seconds.
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from mjx_env import struct
from mjx_env.scenarios import common, placement
from mjx_env.scenarios.common import f32, uniform
from mjx_env.world import World

P, S = struct.param, struct.static
SWEEP_DISCS = 5     # keep-out discs along the moving box's sweep (for clutter placement)


@struct.dataclass
class SuddenConfig:
  arena_length: float = P(6.0, lo=1.0, hi=100.0, doc="arena extent along x [m]")
  arena_width: float = P(4.0, lo=1.0, hi=100.0, doc="arena extent along y [m]")
  start_margin: float = P(0.5, lo=0.0, hi=50.0, doc="start / goal distance from the end walls [m]")
  yaw_jitter: float = P(0.1, lo=0.0, hi=3.1416, doc="start yaw ~ U(-j, j) around +x [rad]")
  block_min: float = P(1.5, lo=0.0, hi=100.0, doc="start to the box's final centre along the path ~ U(min, max) [m]")
  block_max: float = P(2.5, lo=0.0, hi=100.0, doc="")
  block_lateral: float = P(0.1, lo=0.0, hi=50.0, doc="box's final centre y ~ U(-b, b) [m]")
  side_min: float = P(0.8, lo=0.0, hi=50.0, doc="box's start offset beside its final place ~ U(min, max) [m], side random")
  side_max: float = P(1.2, lo=0.0, hi=50.0, doc="")
  size_min: float = P(0.15, lo=0.01, hi=5.0, doc="box half extent per axis ~ U(min, max) [m]")
  size_max: float = P(0.25, lo=0.01, hi=5.0, doc="")
  box_yaw_jitter: float = P(0.0, lo=0.0, hi=3.1416, doc="box yaw ~ U(-j, j) [rad]")
  t_min: float = P(2.0, lo=0.0, hi=3600.0, doc="slide start time ~ U(t_min, t_max) [s]")
  t_max: float = P(5.0, lo=0.0, hi=3600.0, doc="")
  move_time: float = P(1.0, lo=0.01, hi=3600.0, doc="slide duration [s]")
  obstacle_height: float = P(0.5, lo=0.01, hi=5.0, doc="height of the box and the pillars [m]")
  max_pillars: int = S(0, lo=0, hi=256, doc="clutter pillar slot budget (static shape)")
  pillars_min: int = P(0, lo=0, hi=256, doc="clutter pillars ~ U{pillars_min..pillars_max}")
  pillars_max: int = P(0, lo=0, hi=256, doc="")
  pillar_radius_min: float = P(0.05, lo=0.01, hi=5.0, doc="pillar radius ~ U(min, max) [m]")
  pillar_radius_max: float = P(0.15, lo=0.01, hi=5.0, doc="")
  keep_clear: float = P(0.5, lo=0.0, hi=10.0,
                        doc="pillar-free distance around start, goal and the box's sweep [m]")
  min_gap: float = P(0.0, lo=0.0, hi=5.0, doc="minimum gap between pillars [m]")
  goal_radius: float = P(0.25, lo=0.01, hi=10.0, doc="success radius [m]")
  goal_line: bool = S(False, doc="success on crossing the line x = goal x; false: the goal disc")

  @property
  def num_boxes(self) -> int:
    return 4 + 1

  @property
  def num_pillars(self) -> int:
    return self.max_pillars

  def check(self, prefix="scenario."):
    struct.validate(self, prefix)
    common.check_order(self, prefix, ("block_min", "block_max"), ("side_min", "side_max"),
                       ("size_min", "size_max"), ("t_min", "t_max"), ("pillars_min", "pillars_max"),
                       ("pillar_radius_min", "pillar_radius_max"))
    struct.require(self.pillars_max <= self.max_pillars,
                   f"{prefix}pillars_max={self.pillars_max} exceeds the slot budget "
                   f"{prefix}max_pillars={self.max_pillars}")
    if common.has_arrays(self):
      return
    r, c = common.max_robot_radius(), common.CLEARANCE
    L, W = self.arena_length, self.arena_width
    rg = max(r, self.goal_radius) + c
    ob = self.size_max * math.sqrt(2.0)
    struct.require(self.start_margin >= rg,
                   f"{prefix}start_margin={self.start_margin}: must be >= {rg:.3f} (start / goal "
                   f"clear of the end walls)")
    struct.require(self.block_min - ob >= r + c,
                   f"{prefix}block_min={self.block_min}: the box would reach the start")
    struct.require((L - 2 * self.start_margin) - self.block_max - ob >= rg,
                   f"{prefix}block_max={self.block_max}: the box would reach the goal "
                   f"(arena_length={L})")
    struct.require(self.side_min - self.block_lateral - ob >= r + c,
                   f"{prefix}side_min={self.side_min}: the box blocks the path before it moves")
    struct.require(self.side_max + self.block_lateral + ob <= W / 2 - c,
                   f"{prefix}side_max={self.side_max}: the box starts outside the arena "
                   f"(arena_width={W})")
    struct.require(2 * self.pillar_radius_max < min(L, W),
                   f"{prefix}pillar_radius_max={self.pillar_radius_max}: pillars cannot fit in the arena")


def generate(cfg: SuddenConfig, key: jax.Array, robot_radius: float) -> World:
  (k_yaw, k_d, k_lat, k_side, k_dir, k_half, k_byaw, k_t0,
   k_np, k_rad, k_place) = jax.random.split(key, 11)
  L, W = cfg.arena_length, cfg.arena_width
  xs = -L / 2 + cfg.start_margin
  start = jnp.stack([xs, 0.0, uniform(k_yaw, -1.0, 1.0) * cfg.yaw_jitter]).astype(f32)
  goal = jnp.stack([L / 2 - cfg.start_margin, 0.0]).astype(f32)

  to = jnp.stack([xs + uniform(k_d, cfg.block_min, cfg.block_max),
                  uniform(k_lat, -1.0, 1.0) * cfg.block_lateral])
  side = jnp.where(jax.random.bernoulli(k_dir), 1.0, -1.0) * uniform(k_side, cfg.side_min, cfg.side_max)
  frm = to + jnp.stack([0.0, side])
  half = uniform(k_half, cfg.size_min, cfg.size_max, (1, 2))
  byaw = uniform(k_byaw, -1.0, 1.0, (1,)) * cfg.box_yaw_jitter
  t0 = uniform(k_t0, cfg.t_min, cfg.t_max, (1,))

  # Light clutter, kept off the start, the goal and the box's sweep.
  npil = cfg.max_pillars
  n_pil = jax.random.randint(k_np, (), cfg.pillars_min, cfg.pillars_max + 1)
  prad = uniform(k_rad, cfg.pillar_radius_min, cfg.pillar_radius_max, (npil,))
  a = jnp.linspace(0.0, 1.0, SWEEP_DISCS)[:, None]
  keep = jnp.concatenate([start[None, :2], goal[None], frm + a * (to - frm)]).astype(f32)
  box_r = jnp.linalg.norm(half[0])
  keep_r = jnp.concatenate([jnp.full((2,), robot_radius, f32) + cfg.keep_clear,
                            jnp.full((SWEEP_DISCS,), box_r + cfg.keep_clear)]).astype(f32)
  lo = jnp.stack([-L / 2, -W / 2]).astype(f32)
  hi = jnp.stack([L / 2, W / 2]).astype(f32)
  if npil:
    pxy, pvalid = placement.place_discs(k_place, prad, jnp.arange(npil) < n_pil, lo, hi, keep,
                                        keep_r, cfg.min_gap)
  else:
    pxy, pvalid = jnp.zeros((0, 2), f32), jnp.zeros((0,), bool)
  return common.assemble(
      L, W, box_pos=frm[None].astype(f32), box_half=half, box_yaw=byaw,
      box_height=jnp.full((1,), cfg.obstacle_height, f32), box_pos_to=to[None].astype(f32),
      box_move_t0=t0, box_move_time=jnp.full((1,), cfg.move_time, f32),
      pillar_pos=pxy, pillar_radius=prad, pillar_height=jnp.full((npil,), cfg.obstacle_height, f32),
      pillar_valid=pvalid, start=start, goal=goal, goal_radius=cfg.goal_radius,
      goal_is_line=cfg.goal_line)
