"""The description of one randomized world, shared by every backend.

A world is a fixed budget of obstacle slots (so every world of a batch has the
same shapes and one compiled program serves them all) with a validity mask.
Slots that are not used are parked far outside the arena. The arena walls are
ordinary box slots. Units: metres, radians, seconds; frames follow REP-103
(x forward, y left, yaw counterclockwise).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from mjx_env import geometry, struct

PARK_XY = 500.0        # parked slots sit at x, y >= PARK_XY [m], far from any arena


@struct.dataclass
class World:
  # Oriented boxes, walls included. Shape: (B, 2) / (B,).
  box_pos: jax.Array        # centre x, y at t = 0 [m]
  box_half: jax.Array       # half extents along the box's own axes [m]
  box_yaw: jax.Array        # [rad]
  box_height: jax.Array     # top of the box above the floor [m]
  box_valid: jax.Array      # bool
  # Linear motion of boxes ("sudden" obstacles): from box_pos to box_pos_to
  # during [box_move_t0, box_move_t0 + box_move_time]. Static boxes: t0 = inf.
  box_pos_to: jax.Array     # (B, 2) [m]
  box_move_t0: jax.Array    # (B,) [s]
  box_move_time: jax.Array  # (B,) [s], > 0
  # Vertical cylinders. Shape: (P, 2) / (P,).
  pillar_pos: jax.Array
  pillar_radius: jax.Array
  pillar_height: jax.Array
  pillar_valid: jax.Array
  # Task.
  start: jax.Array          # (3,) x, y, yaw of the robot at t = 0
  goal: jax.Array           # (2,) goal point, or a point on the finish line
  goal_radius: jax.Array    # () success inside this distance of `goal` (point goals)
  goal_is_line: jax.Array   # () bool: success once (p - goal) . goal_normal >= 0
  goal_normal: jax.Array    # (2,) unit normal of the finish line, pointing past it
  # Trap region for the escape metric: convex polygon, CCW, (4, 2), already
  # grown by the scenario's margin; trap_valid False where there is no trap.
  trap: jax.Array
  trap_valid: jax.Array     # () bool

  @property
  def num_boxes(self) -> int:
    return self.box_valid.shape[-1]

  @property
  def num_pillars(self) -> int:
    return self.pillar_valid.shape[-1]


def box_pos_at(world: World, t: jax.Array) -> jax.Array:
  """Box centres at time t. Shape: (B, 2)."""
  a = jnp.clip((t - world.box_move_t0) / world.box_move_time, 0.0, 1.0)
  a = jnp.where(jnp.isfinite(world.box_move_t0), a, 0.0)
  return world.box_pos + a[:, None] * (world.box_pos_to - world.box_pos)


def parked_xy(n: int, offset: int = 0) -> jax.Array:
  """Distinct far-away positions for n unused slots. Shape: (n, 2)."""
  i = jnp.arange(n, dtype=jnp.float32) + offset
  return jnp.stack([PARK_XY + 3.0 * i, jnp.full_like(i, PARK_XY)], -1)


def park(world: World) -> World:
  """Moves invalid slots to their parking spots (call once after generation)."""
  bp = jnp.where(world.box_valid[:, None], world.box_pos, parked_xy(world.num_boxes))
  bt = jnp.where(world.box_valid[:, None], world.box_pos_to, bp)
  pp = jnp.where(world.pillar_valid[:, None], world.pillar_pos,
                 parked_xy(world.num_pillars, offset=world.num_boxes))
  return world.replace(box_pos=bp, box_pos_to=bt, pillar_pos=pp)


def clearance(world: World, xy: jax.Array, radius: float | jax.Array,
              t: jax.Array = 0.0) -> jax.Array:
  """Distance from a disc footprint at xy to the nearest obstacle surface [m].

  Negative means overlap. Every floor-standing obstacle counts, low ones too:
  the robot body spans the floor up to its top. Shape: ().
  """
  db = geometry.dist_boxes(xy, box_pos_at(world, t), world.box_half, world.box_yaw)
  dp = geometry.dist_circles(xy, world.pillar_pos, world.pillar_radius)
  db = jnp.where(world.box_valid, db, jnp.inf)
  dp = jnp.where(world.pillar_valid, dp, jnp.inf)
  return jnp.minimum(jnp.min(db, initial=jnp.inf), jnp.min(dp, initial=jnp.inf)) - radius


def in_polygon(poly: jax.Array, p: jax.Array) -> jax.Array:
  """True where p (2,) is inside the convex CCW polygon (V, 2)."""
  e = jnp.roll(poly, -1, axis=0) - poly
  r = p - poly
  return jnp.all(e[:, 0] * r[:, 1] - e[:, 1] * r[:, 0] >= 0.0)


def goal_reached(world: World, xy: jax.Array) -> jax.Array:
  line = jnp.dot(xy - world.goal, world.goal_normal) >= 0.0
  point = jnp.linalg.norm(xy - world.goal) <= world.goal_radius
  return jnp.where(world.goal_is_line, line, point)


def goal_distance(world: World, xy: jax.Array) -> jax.Array:
  """Distance still to go: to the goal disc, or to the finish line. Shape: ()."""
  line = jnp.maximum(-jnp.dot(xy - world.goal, world.goal_normal), 0.0)
  point = jnp.maximum(jnp.linalg.norm(xy - world.goal) - world.goal_radius, 0.0)
  return jnp.where(world.goal_is_line, line, point)


def empty(num_boxes: int, num_pillars: int) -> World:
  """A world with every slot invalid and parked, start at the origin."""
  B, P = num_boxes, num_pillars
  f = jnp.float32
  w = World(
      box_pos=jnp.zeros((B, 2), f), box_half=jnp.full((B, 2), 0.1, f),
      box_yaw=jnp.zeros((B,), f), box_height=jnp.full((B,), 0.5, f),
      box_valid=jnp.zeros((B,), bool), box_pos_to=jnp.zeros((B, 2), f),
      box_move_t0=jnp.full((B,), jnp.inf, f), box_move_time=jnp.ones((B,), f),
      pillar_pos=jnp.zeros((P, 2), f), pillar_radius=jnp.full((P,), 0.1, f),
      pillar_height=jnp.full((P,), 0.5, f), pillar_valid=jnp.zeros((P,), bool),
      start=jnp.zeros((3,), f), goal=jnp.array([1.0, 0.0], f),
      goal_radius=jnp.asarray(0.2, f), goal_is_line=jnp.asarray(False),
      goal_normal=jnp.array([1.0, 0.0], f), trap=jnp.zeros((4, 2), f),
      trap_valid=jnp.asarray(False))
  return park(w)
