"""Building blocks shared by the hand-made scenarios (u_trap, corner, door,
two_obstacles, sudden): robot-independent config checks, local frames,
oriented rectangles, and assembling a parked World from obstacle arrays.

Config checks run on Python values before anything is traced and before the
robot is known, so every clearance they guarantee is computed for the largest
robot footprint of `robots.ROBOTS` (ROSbot 2, r = 0.12 m) plus CLEARANCE.
All lengths in metres, angles in radians.
"""
from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from mjx_env import robots, struct
from mjx_env.scenarios import placement
from mjx_env.world import World, park

CLEARANCE = 0.02           # [m] start / goal clearance every check guarantees
ARENA_WALL_HEIGHT = 0.5    # [m] above both lidar planes (0.172 m, 0.20 m)
PASSAGE = 0.1              # [m] extra width beyond the robot's diameter a detour needs
f32 = jnp.float32


@functools.lru_cache(maxsize=None)
def max_robot_radius() -> float:
  """The largest footprint radius among the robot presets [m]."""
  return max(robots.get(n).radius for n in robots.ROBOTS)


def has_arrays(cfg) -> bool:
  """True when some field holds an array (a traced / batched config): the
  geometric checks then cannot run on Python values and are skipped."""
  return any(hasattr(v, "shape") for v in vars(cfg).values())


def check_order(cfg, prefix: str, *pairs: tuple[str, str]) -> None:
  """Raises ConfigError when a (min, max) field pair is inverted."""
  for a, b in pairs:
    va, vb = getattr(cfg, a), getattr(cfg, b)
    struct.require(va <= vb, f"{prefix}{a}={va} must be <= {prefix}{b}={vb}")


def uniform(key, lo, hi, shape=()):
  """U(lo, hi) in float32; lo, hi may be traced."""
  return jax.random.uniform(key, shape, f32, lo, hi)


def rot(yaw):
  """2x2 rotation matrix (yaw may be traced)."""
  c, s = jnp.cos(yaw), jnp.sin(yaw)
  return jnp.stack([jnp.stack([c, -s]), jnp.stack([s, c])]).astype(f32)


def to_world(origin, yaw, local):
  """Points (..., 2) of a frame at origin (2,) rotated by yaw into the world."""
  return (jnp.asarray(local, f32) @ rot(yaw).T + origin).astype(f32)


def rect_polygon(center, half, yaw):
  """Corners (4, 2) of an oriented rectangle, counterclockwise."""
  hx, hy = half[0], half[1]
  local = jnp.stack([jnp.stack([-hx, -hy]), jnp.stack([hx, -hy]),
                     jnp.stack([hx, hy]), jnp.stack([-hx, hy])])
  return to_world(center, yaw, local)


def np_rot(yaw: float, pts: np.ndarray) -> np.ndarray:
  """numpy twin of `to_world` with zero origin (for config checks)."""
  c, s = math.cos(yaw), math.sin(yaw)
  return pts @ np.array([[c, -s], [s, c]]).T


def yaw_grid(j: float, n: int = 129) -> np.ndarray:
  """Yaws covering [-j, j] for worst-case extents in config checks. The
  extents of a rotated polygon are attained at a vertex, and a vertex's
  coordinate is a sinusoid in yaw of amplitude A (its distance from the
  rotation centre), so the grid misses the true extreme by at most
  A (1 - cos(h / 2)) ~ A h^2 / 8 for grid step h: 0.3 mm at A = 10 m for
  |j| <= 1 rad; the checks add 1 mm of slack."""
  return np.linspace(-j, j, n) if j > 0 else np.zeros(1)


def assemble(length, width, *, box_pos, box_half, box_yaw, box_height, box_valid=None,
             pillar_pos=None, pillar_radius=None, pillar_height=None, pillar_valid=None,
             start, goal, goal_radius, goal_is_line=False, goal_normal=(1.0, 0.0),
             trap=None, box_pos_to=None, box_move_t0=None, box_move_time=None) -> World:
  """A parked World: the 4 arena walls (slots 0-3, ARENA_WALL_HEIGHT tall)
  followed by the given boxes; pillars as given (none if pillar_pos is None).

  Boxes are static unless box_pos_to / box_move_t0 / box_move_time (for the
  scenario's boxes, not the walls) are given. `trap` (4, 2), CCW, sets
  trap_valid; None means no trap region."""
  nb = box_pos.shape[0]
  wpos, whalf, wyaw, wh = placement.arena_walls(length, width, height=ARENA_WALL_HEIGHT)
  if box_valid is None:
    box_valid = jnp.ones((nb,), bool)
  bpos = jnp.concatenate([wpos, jnp.asarray(box_pos, f32)])
  to = bpos if box_pos_to is None else jnp.concatenate([wpos, jnp.asarray(box_pos_to, f32)])
  t0 = (jnp.full((nb,), jnp.inf, f32) if box_move_t0 is None
        else jnp.broadcast_to(jnp.asarray(box_move_t0, f32), (nb,)))
  tm = (jnp.ones((nb,), f32) if box_move_time is None
        else jnp.broadcast_to(jnp.asarray(box_move_time, f32), (nb,)))
  if pillar_pos is None:
    pillar_pos = jnp.zeros((0, 2), f32)
    pillar_radius = pillar_height = jnp.zeros((0,), f32)
    pillar_valid = jnp.zeros((0,), bool)
  elif pillar_valid is None:
    pillar_valid = jnp.ones(pillar_radius.shape, bool)
  trap_valid = trap is not None
  world = World(
      box_pos=bpos, box_half=jnp.concatenate([whalf, jnp.asarray(box_half, f32)]),
      box_yaw=jnp.concatenate([wyaw, jnp.broadcast_to(jnp.asarray(box_yaw, f32), (nb,))]),
      box_height=jnp.concatenate([wh, jnp.broadcast_to(jnp.asarray(box_height, f32), (nb,))]),
      box_valid=jnp.concatenate([jnp.ones((4,), bool), box_valid]),
      box_pos_to=to,
      box_move_t0=jnp.concatenate([jnp.full((4,), jnp.inf, f32), t0]),
      box_move_time=jnp.concatenate([jnp.ones((4,), f32), tm]),
      pillar_pos=jnp.asarray(pillar_pos, f32), pillar_radius=jnp.asarray(pillar_radius, f32),
      pillar_height=jnp.broadcast_to(jnp.asarray(pillar_height, f32), pillar_radius.shape),
      pillar_valid=pillar_valid,
      start=jnp.asarray(start, f32), goal=jnp.asarray(goal, f32),
      goal_radius=jnp.asarray(goal_radius, f32), goal_is_line=jnp.asarray(goal_is_line),
      goal_normal=jnp.asarray(goal_normal, f32),
      trap=jnp.zeros((4, 2), f32) if trap is None else jnp.asarray(trap, f32),
      trap_valid=jnp.asarray(trap_valid))
  return park(world)
