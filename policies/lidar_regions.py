"""`lidar_regions` ([004], Obstacle_avoid.py: lidar_callback, navigate,
rotate): lidar region minima, the two front IR sensors, a timed backward
("random") state and an orientation correction toward the goal.

Regions of the 720-ray scan (ray i at i * 0.5 deg, counterclockwise from
forward), the report's python slices (half-open), each
min(min(ranges[a:b]), 12), so +inf (no return) reads as 12 m:
  right [539:610]  fright [611:684]  front [0:35]  front2 [683:719]
  fleft [36:107]   left [108:179]
As in the report, rays 35, 107, 179 and 610 belong to no region, 683 belongs
to both fright and front2, and 719 (-0.5 deg) to none. (A full-circle scan
from angle 0 with another ray count gets the same slices scaled by
num_rays / 720, rounded.) Any other scan (a partial one such as the
Jackal's 270 deg, or a circle starting elsewhere) gets each region by angle:
the rays whose angles lie within the region's first and last ray, from
-90.5 deg (right) to +89 deg (left), so any scan covering that half circle
fits; one that does not is refused before compiling.

Scaled to other robots (`default_params`): the obstacle threshold d is 2.5
footprint radii, the ROSbot's 0.3 m at its 0.12 m radius (0.4125 m on the
Jackal, 0.2625 m on the TurtleBot3). The front IR pair is ROSbot hardware:
on a robot without range sensors `policy.front_ir=false` drops the two IR
terms from navigate() and runs on the lidar alone (the run is refused with
that hint otherwise).

Each step (v m/s, w rad/s; d = 0.3 m):
  0. backward hold: while time < back_until -> (-v_back, 0) = (-0.1, 0) and
     nothing else runs (the "random" state; [004]: "move backwards for x
     amount of time"; the code itself has no timer).
  1. navigate():
       front, fright, front2, fleft, IR FL, IR FR all > d -> (v, 0) = (0.2, 0)
       elif left > d  -> (0, +w) = (0, +0.4)
       elif right > d -> (0, -w) = (0, -0.4)
       else           -> (-v_back, 0), and back_until = time + back_time
                         (1.0 s: this and the following control periods
                         whose start time is < back_until - 1 ms)
  2. rotate() (overrides navigate's command when it fires):
       front > 1 and front2 > 1 and left > d and fright > d and right > d
       and |e| > 5 deg -> (0, +w_orient) if e > 0 else (0, -w_orient),
       w_orient = 0.2,
     e = wrap(bearing to the goal - heading), both from odometry: the bearing
     of obs.goal seen from obs.odom[:2], the heading obs.odom[2].
     It never fires together with navigate's backward branch (that needs
     left <= d and right <= d).

Report code the rules rest on, and the choices made here:
- rotate() tests `regions['left'] > 0.3` twice and never fleft (probably
  meant fleft); kept literally, so an obstacle in fleft does not stop the
  orientation turn. orient_check_fleft=True adds the fleft test instead.
- rotate() compares theta_deg (IMU yaw) with +-175 because the goal lay at
  180 deg in the world frame (spawn yaw 3.14, goal straight ahead):
  `(0 < theta < 175) -> +0.2`, `(-175 < theta < 0) -> -0.2` is exactly
  e = 180 - theta, |e| > 5 deg, turn by the sign of e, toward a fixed world
  heading. Generalised here to the goal bearing from the current odometry
  pose (e = wrap(bearing - heading)), so it also steers back toward the goal
  after a detour. At |e| = 180 deg exactly (theta = 0 in the report) the code
  does nothing; here wrap() gives +180 and it turns left.
- navigate() and rotate() run back to back in one callback with one publish:
  the command is rotate's if it fires, else navigate's.
- The IR sensors read +inf without a return, which passes "> d" as the
  Gazebo plugin's max range would.
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from mjx_env import struct
from mjx_env.geometry import wrap_angle
from policies.base import Policy, twist

REGION_NAMES = ("right", "fright", "front", "front2", "fleft", "left")
SLICES_720 = {"right": (539, 610), "fright": (611, 684), "front": (0, 35),
              "front2": (683, 719), "fleft": (36, 107), "left": (108, 179)}
FORWARD, LEFT, RIGHT, BACK, BACK_HOLD, ORIENT_LEFT, ORIENT_RIGHT = range(7)
BRANCHES = ("forward", "left", "right", "back", "back_hold", "orient_left", "orient_right")
FL, FR = 0, 1                 # front IR sensors in RobotSpec.ranges.names order
HOLD_EPS = 1e-3               # [s] slack on back_until against float32 time

P, S = struct.param, struct.static


@struct.dataclass
class Params:
  d: float = P(0.3, lo=0.0, hi=12.0, doc="obstacle threshold on regions and IR [m]")
  v: float = P(0.2, lo=0.0, hi=10.0, doc="forward speed [m/s]")
  w: float = P(0.4, lo=0.0, hi=20.0, doc="avoidance turn rate [rad/s]")
  v_back: float = P(0.1, lo=0.0, hi=10.0, doc="backward speed, commanded as -v_back [m/s]")
  back_time: float = P(1.0, lo=0.0, hi=60.0, doc="duration of the backward state [s]")
  w_orient: float = P(0.2, lo=0.0, hi=20.0, doc="orientation-correction turn rate [rad/s]")
  orient_tol_deg: float = P(5.0, lo=0.0, hi=180.0, doc="orientation tolerance [deg]")
  orient_clear: float = P(1.0, lo=0.0, hi=12.0, doc="front/front2 must exceed this to correct [m]")
  range_clip: float = P(12.0, lo=0.0, hi=100.0, doc="region minima clipped here [m]")
  orient_check_fleft: bool = S(False, doc="rotate() also needs fleft > d (the report tests left twice)")
  front_ir: bool = S(True, doc="navigate() also needs the two front IR ranges > d; false: the lidar alone "
                               "(a robot without range sensors)")

  def check(self, prefix="policy."):
    struct.require(self.d < self.orient_clear,
                   f"{prefix}d={self.d} must be < {prefix}orient_clear={self.orient_clear}")


@struct.dataclass
class Memory:
  back_until: jax.Array   # () [s] backward state while obs.time < back_until - 1 ms
  branch: jax.Array       # () int32 branch that set this step's command


ROSBOT_RADIUS = 0.12   # [m] rosbot2's footprint disc, which d = 0.3 m was set for
D_RADII = 2.5          # d in footprint radii


def default_params(robot) -> Params:
  if robot is None or abs(robot.radius - ROSBOT_RADIUS) < 1e-9:
    return Params()
  return Params(d=D_RADII * robot.radius)


def needs_ranges(params: Params) -> bool:
  return bool(params.front_ir)


def init(params: Params) -> Memory:
  del params
  return Memory(back_until=jnp.asarray(-jnp.inf, jnp.float32), branch=jnp.asarray(FORWARD, jnp.int32))


def _wrap_deg(a: float) -> float:
  return (a + 180.0) % 360.0 - 180.0


def region_angles() -> dict[str, tuple[float, float]]:
  """Each region's first and last ray in the report's 720-ray layout, in
  degrees counterclockwise from forward, wrapped to [-180, 180)."""
  return {k: (_wrap_deg(0.5 * a), _wrap_deg(0.5 * (b - 1))) for k, (a, b) in SLICES_720.items()}


def region_slices(num_rays: int, angle_min: float = 0.0,
                  angle_increment: float | None = None) -> dict[str, tuple[int, int]]:
  """Each region's rays as a half-open index range of the scan. A full circle
  from angle 0 (angle_increment 2 pi / num_rays, the default) uses the
  report's slices, scaled by num_rays / 720 where that differs; any other
  layout takes the rays within each region's angles (region_angles) and
  raises ConfigError for a region the scan does not cover."""
  inc = 2.0 * math.pi / num_rays if angle_increment is None else float(angle_increment)
  if abs(angle_min) < 1e-9 and abs(inc * num_rays - 2.0 * math.pi) < 1e-6:
    if num_rays == 720:
      return dict(SLICES_720)
    s = num_rays / 720.0
    return {k: (int(round(a * s)), int(round(b * s))) for k, (a, b) in SLICES_720.items()}
  out = {}
  tol = 1e-4   # [rays]: a region edge that falls on a ray keeps it
  for k, (lo, hi) in region_angles().items():
    a = math.ceil(((math.radians(lo) - angle_min) % (2.0 * math.pi)) / inc - tol)
    b = math.floor(((math.radians(hi) - angle_min) % (2.0 * math.pi)) / inc + tol)
    if a < 0 or b > num_rays - 1 or a > b:
      last = math.degrees(angle_min + inc * (num_rays - 1))
      raise struct.ConfigError(
          f"policy=lidar_regions: region {k} ({lo:+.1f} to {hi:+.1f} deg) lies outside the scan "
          f"({math.degrees(angle_min):+.1f} to {last:+.1f} deg); its regions need -90.5 to +89 deg")
    out[k] = (a, b + 1)
  return out


def regions(ranges: jax.Array, clip: float = 12.0, angle_min: float = 0.0,
            angle_increment: float | None = None) -> dict[str, jax.Array]:
  """lidar_callback: min over each region's rays, then min with `clip` (inf -> clip)."""
  n = ranges.shape[-1]
  return {k: jnp.minimum(jnp.min(ranges[..., a:b], axis=-1), clip)
          for k, (a, b) in region_slices(n, angle_min, angle_increment).items()}


def scan_regions(scan, clip: float = 12.0) -> dict[str, jax.Array]:
  """regions() of a LaserScan, by its own (static) layout."""
  inc = scan.angle_increment if scan.angle_increment else None
  return regions(scan.ranges, clip, scan.angle_min, inc)


def check_robot(params: Params, robot, prefix: str = "policy.") -> None:
  """The regions fit the robot's scan, and the IR pair is there if used (before any compile)."""
  if params.front_ir and robot.ranges is None:
    raise struct.ConfigError(
        f"policy=lidar_regions needs range sensors, which robot={robot.name!r} does not have; "
        f"set {prefix}front_ir=false to run on the lidar alone")
  lid = robot.lidar
  try:
    region_slices(lid.num_rays, lid.angle_min, lid.angle_increment)
  except struct.ConfigError as e:
    raise struct.ConfigError(f"{e} (robot={robot.name!r})") from None


def goal_error(obs) -> jax.Array:
  """Bearing of the goal minus heading, from odometry, wrapped [rad]."""
  g = obs.goal - obs.odom[:2]
  return wrap_angle(jnp.arctan2(g[1], g[0]) - obs.odom[2])


def act(params: Params, memory: Memory, obs):
  p = params
  reg = scan_regions(obs.scan, p.range_clip)
  if p.front_ir:
    ir_fl, ir_fr = obs.ranges[FL], obs.ranges[FR]
  else:   # the lidar alone: the IR terms always pass
    ir_fl = ir_fr = jnp.asarray(jnp.inf, jnp.float32)
  t = obs.time
  d = p.d
  # navigate()
  front_clear = ((reg["front"] > d) & (reg["fright"] > d) & (reg["front2"] > d)
                 & (reg["fleft"] > d) & (ir_fl > d) & (ir_fr > d))
  left_clear = reg["left"] > d
  right_clear = reg["right"] > d
  br = jnp.where(front_clear, FORWARD, jnp.where(left_clear, LEFT, jnp.where(right_clear, RIGHT, BACK)))
  v = jnp.where(front_clear, p.v, jnp.where(left_clear | right_clear, 0.0, -p.v_back))
  w = jnp.where(front_clear, 0.0, jnp.where(left_clear, p.w, jnp.where(right_clear, -p.w, 0.0)))
  # rotate()
  e = goal_error(obs)
  # sic: the report tests left twice (never fleft).
  sides = (reg["left"] > d) & (reg["left"] > d) & (reg["fright"] > d) & (reg["right"] > d)
  if p.orient_check_fleft:
    sides = sides & (reg["fleft"] > d)
  orient = ((reg["front"] > p.orient_clear) & (reg["front2"] > p.orient_clear) & sides
            & (jnp.abs(e) > jnp.radians(p.orient_tol_deg)))
  v = jnp.where(orient, 0.0, v)
  w = jnp.where(orient, jnp.where(e > 0, p.w_orient, -p.w_orient), w)
  br = jnp.where(orient, jnp.where(e > 0, ORIENT_LEFT, ORIENT_RIGHT), br)
  # The timed backward state, entered by navigate()'s last branch.
  holding = t < memory.back_until - HOLD_EPS
  start = ~holding & (br == BACK)
  back_until = jnp.where(start, t + p.back_time, memory.back_until)
  v = jnp.where(holding, -p.v_back, v)
  w = jnp.where(holding, 0.0, w)
  br = jnp.where(holding, BACK_HOLD, br)
  return twist(v, w), Memory(back_until=back_until.astype(jnp.float32), branch=br.astype(jnp.int32))


def idle(params: Params, memory: Memory, obs, tw) -> jax.Array:
  """Avoidance inactive: navigate() chose the free-space branch (v, 0) and no
  backward hold or orientation turn is running."""
  del params, obs, tw
  return memory.branch == FORWARD


POLICY = Policy(name="lidar_regions", params_cls=Params, default_params=default_params,
                init=init, act=act, needs_ranges=needs_ranges, check_robot=check_robot,
                description="[004] ROSbot lidar regions + front IR, timed back-up, goal orientation")
