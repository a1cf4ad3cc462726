"""`corner`: the robot facing into a corner of two walls at angle alpha ([000] task 26).

Corner frame: origin at the vertex (where the two walls' inner faces meet),
x along the bisector pointing out of the corner (toward the robot). The
inner faces are the rays from the vertex along e+- = (cos(alpha/2), +-sin(alpha/2)),
each wall_length long; each wall is a box of thickness t on the outer side of
its face (outer normals n+ = (-sin(alpha/2), cos(alpha/2)), n- = (-sin(alpha/2), -cos(alpha/2))).
To close the joint each box also runs `ext` behind the vertex along its own
face line, ext = t * min(cot(alpha/2), 1 / sin(alpha)): the exact miter for
alpha >= pi/2, and for sharper corners as far as it goes without poking out
of the other wall's outer face. Neither box ever enters the wedge, so the
corner the robot sees is exactly the configured angle.

In the world the vertex sits at (vertex_x, 0) and the bisector points along
yaw pi + U(-yaw_jitter, yaw_jitter): the corner opens toward -x.

Start: on the bisector at distance (r + gap) / sin(alpha/2) from the vertex,
gap ~ U(gap_min, gap_max), so the gap between the robot's footprint (radius
r) and each wall is exactly `gap` whatever the angle; facing the vertex, yaw
jitter ~ U(-heading_jitter, heading_jitter). Goal (a point), per goal_mode:
  behind_robot   on the bisector goal_distance beyond the start, away from
                 the corner: the robot must turn around and leave;
  behind_corner  on the bisector goal_distance behind the vertex: the robot
                 must leave the corner and go around one wall.
Trap region (escape metric): the triangle bounded by the two walls' outer
face lines and the line x = wall_length cos(alpha/2) through the walls' far
inner corners (it contains both boxes), each edge moved outward by
trap_margin; vertices CCW [apex, far right, far left, far left] (the last
repeated to make 4). The start lies inside it (checked). All lengths in
metres, angles in radians.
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
GOAL_MODES = ("behind_robot", "behind_corner")


def _ext(alpha, t, np_=jnp):
  """How far each wall box runs behind the vertex [m]."""
  return t * np_.minimum(1.0 / np_.tan(alpha / 2), 1.0 / np_.sin(alpha))


def _local_walls(alpha, length, t, np_=jnp):
  """Wall boxes in the corner frame: centres (2, 2), halves (2, 2), yaws (2,)."""
  s, c = np_.sin(alpha / 2), np_.cos(alpha / 2)
  ext = _ext(alpha, t, np_)
  mid = (length - ext) / 2
  cen = np_.stack([np_.stack([mid * c - t / 2 * s, mid * s + t / 2 * c]),
                   np_.stack([mid * c - t / 2 * s, -(mid * s + t / 2 * c)])])
  half = np_.stack([np_.stack([(length + ext) / 2, t / 2])] * 2)
  return cen, half, np_.stack([alpha / 2, -alpha / 2])


def _local_trap(alpha, length, t, m, np_=jnp):
  """Trap polygon (4, 2) in the corner frame, CCW."""
  s, c = np_.sin(alpha / 2), np_.cos(alpha / 2)
  xf = length * c + m                       # far edge x
  o = t + m                                 # outer face lines moved out by m
  apex = np_.stack([-o / s, 0.0 * s])
  u = (xf + o * s) / c                      # along e+- where the outer lines meet x = xf
  left = np_.stack([u * c - o * s, u * s + o * c])
  right = np_.stack([u * c - o * s, -(u * s + o * c)])
  return np_.stack([apex, right, left, left])


def _np_box_corners(cen, half, yaw):
  out = []
  for p, h, a in zip(cen, half, yaw):
    loc = np.array([[-1.0, -1], [1, -1], [1, 1], [-1, 1]]) * h
    out.append(common.np_rot(float(a), loc) + p)
  return np.concatenate(out)


@struct.dataclass
class CornerConfig:
  arena_length: float = P(6.0, lo=1.0, hi=100.0, doc="arena extent along x [m]")
  arena_width: float = P(4.0, lo=1.0, hi=100.0, doc="arena extent along y [m]")
  alpha: float = P(1.5708, lo=0.3, hi=2.8, doc="angle between the walls' inner faces [rad]")
  wall_length: float = P(1.5, lo=0.1, hi=50.0, doc="length of each wall's inner face from the vertex [m]")
  wall_thickness: float = P(0.05, lo=0.01, hi=1.0, doc="wall thickness t [m]")
  wall_height: float = P(0.5, lo=0.01, hi=5.0, doc="wall height [m]")
  vertex_x: float = P(1.0, lo=-50.0, hi=50.0, doc="x of the vertex; the corner opens toward -x [m]")
  yaw_jitter: float = P(0.3, lo=0.0, hi=1.0, doc="bisector yaw ~ pi + U(-j, j) [rad]")
  gap_min: float = P(0.1, lo=0.0, hi=50.0,
                     doc="start: gap between the footprint and each wall ~ U(gap_min, gap_max) [m]")
  gap_max: float = P(0.3, lo=0.0, hi=50.0, doc="")
  heading_jitter: float = P(0.2, lo=0.0, hi=3.1416, doc="start yaw = toward the vertex + U(-j, j) [rad]")
  trap_margin: float = P(0.3, lo=0.0, hi=10.0, doc="trap triangle's edges moved outward by this [m]")
  goal_mode: str = S("behind_robot", choices=GOAL_MODES,
                     doc="goal on the bisector behind the robot, or behind the corner")
  goal_distance: float = P(1.5, lo=0.0, hi=100.0,
                           doc="goal distance beyond the start (behind_robot) or behind the vertex "
                               "(behind_corner), along the bisector [m]")
  goal_radius: float = P(0.25, lo=0.01, hi=10.0, doc="success radius [m]")

  @property
  def num_boxes(self) -> int:
    return 4 + 2

  @property
  def num_pillars(self) -> int:
    return 0

  def check(self, prefix="scenario."):
    struct.validate(self, prefix)
    common.check_order(self, prefix, ("gap_min", "gap_max"))
    if common.has_arrays(self):
      return
    r, c = common.max_robot_radius(), common.CLEARANCE
    L, W, t, a = self.arena_length, self.arena_width, self.wall_thickness, self.alpha
    sa, ca = math.sin(a / 2), math.cos(a / 2)
    struct.require(self.gap_min >= c, f"{prefix}gap_min={self.gap_min}: must be >= {c} (start clearance)")
    d_lo = self.gap_min / sa          # nearest start, for any footprint radius
    d_hi = (r + self.gap_max) / sa
    struct.require(d_hi < self.wall_length * ca + self.trap_margin - 1e-3,
                   f"{prefix}gap_max={self.gap_max}: at alpha={a} the start ({d_hi:.3f} m from the vertex) "
                   f"lies beyond the walls' trap region; lengthen wall_length={self.wall_length} "
                   f"or lower gap_max")
    cen, half, yaw = _local_walls(a, self.wall_length, t, np)
    walls = _np_box_corners(cen, half, yaw)
    behind = float(max(0.0, -walls[:, 0].min()))   # how far the walls reach behind the vertex
    rg = max(self.goal_radius, r) + c
    if self.goal_mode == "behind_robot":
      goals = [d_lo + self.goal_distance, d_hi + self.goal_distance]
      struct.require((d_lo + self.goal_distance) * sa >= rg,
                     f"{prefix}goal_distance={self.goal_distance}: the goal disc would touch the walls")
    else:
      goals = [-self.goal_distance]
      struct.require(self.goal_distance - behind >= rg,
                     f"{prefix}goal_distance={self.goal_distance}: the goal behind the corner would touch "
                     f"the walls (they reach {behind:.3f} m behind the vertex)")
    pad = 2 * r + common.PASSAGE if self.goal_mode == "behind_corner" else 1e-3
    for j in common.yaw_grid(self.yaw_jitter):
      b = math.pi + j
      wpts = common.np_rot(b, walls) + [self.vertex_x, 0.0]
      struct.require(np.all(np.abs(wpts[:, 0]) <= L / 2 - pad) and np.all(np.abs(wpts[:, 1]) <= W / 2 - pad),
                     f"{prefix}wall_length={self.wall_length}: the corner (alpha={a}, vertex_x={self.vertex_x}, "
                     f"yaw_jitter={self.yaw_jitter}) does not fit in the arena {L} x {W}"
                     + (" with a passage around it" if pad > 1e-3 else ""))
      u = np.array([math.cos(b), math.sin(b)])
      for d, rr in [(d_hi, r + c)] + [(g, rg) for g in goals]:
        p = np.array([self.vertex_x, 0.0]) + d * u
        struct.require(abs(p[0]) <= L / 2 - rr and abs(p[1]) <= W / 2 - rr,
                       f"{prefix}vertex_x={self.vertex_x}: the start or goal ({d:.3f} m from the vertex "
                       f"along the bisector) lies outside the arena {L} x {W}")


def generate(cfg: CornerConfig, key: jax.Array, robot_radius: float) -> World:
  k_yaw, k_gap, k_head = jax.random.split(key, 3)
  a = jnp.asarray(cfg.alpha, f32)
  t = jnp.asarray(cfg.wall_thickness, f32)
  b = jnp.pi + uniform(k_yaw, -1.0, 1.0) * cfg.yaw_jitter    # bisector yaw, out of the corner
  vertex = jnp.stack([jnp.asarray(cfg.vertex_x, f32), jnp.zeros((), f32)])

  cen, half, yaw = _local_walls(a, jnp.asarray(cfg.wall_length, f32), t)
  pos = common.to_world(vertex, b, cen)
  trap = common.to_world(vertex, b, _local_trap(a, cfg.wall_length, t, cfg.trap_margin))

  gap = uniform(k_gap, cfg.gap_min, cfg.gap_max)             # gap ~ U(gap_min, gap_max)
  d = (robot_radius + gap) / jnp.sin(a / 2)                  # start's distance from the vertex
  u = jnp.stack([jnp.cos(b), jnp.sin(b)])
  sxy = vertex + d * u
  start = jnp.concatenate([sxy, (b + jnp.pi + uniform(k_head, -1.0, 1.0) * cfg.heading_jitter)[None]])
  start = start.at[2].set(jnp.mod(start[2] + jnp.pi, 2 * jnp.pi) - jnp.pi)
  if cfg.goal_mode == "behind_robot":
    goal = sxy + cfg.goal_distance * u
  else:
    goal = vertex - cfg.goal_distance * u
  return common.assemble(
      cfg.arena_length, cfg.arena_width, box_pos=pos, box_half=half, box_yaw=yaw + b,
      box_height=jnp.full((2,), cfg.wall_height, f32), start=start, goal=goal.astype(f32),
      goal_radius=cfg.goal_radius, trap=trap)
