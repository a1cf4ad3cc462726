"""`door`: a wall across the arena with one gap (a door) of width w; goal behind it.

The wall is the plane x = wall_x, thickness wall_thickness, built from two
boxes spanning the arena's width; each reaches DOOR_OVERLAP into the arena's
side wall so no gap opens at the ends. Door width w ~ U(door_min, door_max)
is the distance between the two boxes' facing end faces, and the door
centre's y ~ U(-door_offset, door_offset). w may be narrower than the
robot (down to 0: a closed wall), so a sweep over the door width finds where
a controller stops getting through.

Start at x = -arena_length/2 + start_margin, y ~ U(-start_lateral,
start_lateral), yaw ~ U(-yaw_jitter, yaw_jitter) around +x (facing the wall);
goal at x = arena_length/2 - start_margin, y ~ U(-goal_lateral, goal_lateral):
a point with goal_radius, or (goal_line) the finish line through it,
normal +x. No trap region. All lengths in metres.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from mjx_env import struct
from mjx_env.scenarios import common
from mjx_env.scenarios.common import f32, uniform
from mjx_env.world import World

P, S = struct.param, struct.static
DOOR_OVERLAP = 0.05   # [m] each wall box runs this far into the arena's side wall (0.1 m thick)
MIN_SEGMENT = 0.05    # [m] the shortest wall piece beside the door the checks allow


@struct.dataclass
class DoorConfig:
  arena_length: float = P(6.0, lo=1.0, hi=100.0, doc="arena extent along x [m]")
  arena_width: float = P(4.0, lo=1.0, hi=100.0, doc="arena extent along y [m]")
  wall_x: float = P(0.0, lo=-50.0, hi=50.0, doc="x of the door wall's mid-plane [m]")
  wall_thickness: float = P(0.1, lo=0.01, hi=2.0, doc="door wall thickness along x [m]")
  wall_height: float = P(0.5, lo=0.01, hi=5.0, doc="door wall height [m]")
  door_min: float = P(0.4, lo=0.0, hi=50.0,
                      doc="door width ~ U(door_min, door_max) [m]; may be below the robot's diameter")
  door_max: float = P(0.8, lo=0.0, hi=50.0, doc="")
  door_offset: float = P(0.5, lo=0.0, hi=50.0, doc="door centre y ~ U(-o, o) [m]")
  start_margin: float = P(0.5, lo=0.0, hi=50.0, doc="start / goal distance from the end walls [m]")
  start_lateral: float = P(0.5, lo=0.0, hi=50.0, doc="start y ~ U(-s, s) [m]")
  goal_lateral: float = P(0.5, lo=0.0, hi=50.0, doc="goal y ~ U(-g, g) [m]")
  yaw_jitter: float = P(0.3, lo=0.0, hi=3.1416, doc="start yaw ~ U(-j, j) around +x [rad]")
  goal_radius: float = P(0.25, lo=0.01, hi=10.0, doc="success radius [m]")
  goal_line: bool = S(False, doc="success on crossing the line x = goal x; false: the goal disc")

  @property
  def num_boxes(self) -> int:
    return 4 + 2

  @property
  def num_pillars(self) -> int:
    return 0

  def check(self, prefix="scenario."):
    struct.validate(self, prefix)
    common.check_order(self, prefix, ("door_min", "door_max"))
    if common.has_arrays(self):
      return
    r, c = common.max_robot_radius(), common.CLEARANCE
    L, W, t = self.arena_length, self.arena_width, self.wall_thickness
    rg = max(r, self.goal_radius) + c
    struct.require(self.door_offset + self.door_max / 2 <= W / 2 - MIN_SEGMENT,
                   f"{prefix}door_max={self.door_max}: with door_offset={self.door_offset} the door "
                   f"does not fit in arena_width={W}")
    struct.require(self.start_margin >= rg,
                   f"{prefix}start_margin={self.start_margin}: must be >= {rg:.3f} (start / goal "
                   f"clear of the end walls)")
    struct.require(self.wall_x - t / 2 - (-L / 2 + self.start_margin) >= r + c,
                   f"{prefix}wall_x={self.wall_x}: the start (start_margin={self.start_margin}) "
                   f"is not in front of the wall")
    struct.require((L / 2 - self.start_margin) - (self.wall_x + t / 2) >= rg,
                   f"{prefix}wall_x={self.wall_x}: the goal (start_margin={self.start_margin}) "
                   f"is not behind the wall")
    struct.require(self.start_lateral <= W / 2 - r - c,
                   f"{prefix}start_lateral={self.start_lateral}: the start would touch a side wall")
    struct.require(self.goal_lateral <= W / 2 - rg,
                   f"{prefix}goal_lateral={self.goal_lateral}: the goal would touch a side wall")


def generate(cfg: DoorConfig, key: jax.Array, robot_radius: float) -> World:
  k_w, k_off, k_sy, k_yaw, k_gy = jax.random.split(key, 5)
  L, W = cfg.arena_length, cfg.arena_width
  w = uniform(k_w, cfg.door_min, cfg.door_max)                 # door width
  yc = uniform(k_off, -1.0, 1.0) * cfg.door_offset             # door centre y
  t = jnp.asarray(cfg.wall_thickness, f32)
  x = jnp.asarray(cfg.wall_x, f32)
  top = W / 2 + DOOR_OVERLAP                                   # outer ends of the two boxes
  hi_lo, hi_hi = yc + w / 2, top                               # box above the door (y > door)
  lo_lo, lo_hi = -top, yc - w / 2                              # box below it
  pos = jnp.stack([jnp.stack([x, (hi_lo + hi_hi) / 2]), jnp.stack([x, (lo_lo + lo_hi) / 2])])
  half = jnp.stack([jnp.stack([t / 2, (hi_hi - hi_lo) / 2]), jnp.stack([t / 2, (lo_hi - lo_lo) / 2])])

  start = jnp.stack([-L / 2 + cfg.start_margin,
                     uniform(k_sy, -1.0, 1.0) * cfg.start_lateral,
                     uniform(k_yaw, -1.0, 1.0) * cfg.yaw_jitter])
  goal = jnp.stack([L / 2 - cfg.start_margin, uniform(k_gy, -1.0, 1.0) * cfg.goal_lateral])
  return common.assemble(
      L, W, box_pos=pos, box_half=half.astype(f32), box_yaw=jnp.zeros((2,), f32),
      box_height=jnp.full((2,), cfg.wall_height, f32), start=start, goal=goal,
      goal_radius=cfg.goal_radius, goal_is_line=cfg.goal_line)
