"""`dwa`: the dynamic window approach (Fox, Burgard, Thrun 1997) as ROS
base_local_planner's TrajectoryPlanner runs it with `dwa: true`; defaults from
the BARN challenge's move_base configuration (docs/barn.md, "The dwa
controller").

Each control step, with (v, w) = obs.twist, pose = obs.odom and p = params:

Window. v_hi = clip(min(max_vel_x, |goal - pose| / sim_time, v + acc_lim_x *
sim_period), min_vel_x, max_vel_x), v_lo = clip(v - acc_lim_x * sim_period,
min_vel_x, v_hi); w_hi = clip(w + acc_lim_theta * sim_period, min_vel_theta,
max_vel_theta), w_lo = clip(w - acc_lim_theta * sim_period, min_vel_theta,
w_hi). Where the reachable interval meets the absolute limits, the window is
their intersection (base_local_planner's formulas); where it does not, the
window collapses onto the nearest absolute limit, so a sample is never outside
[min_vel_x, max_vel_x] x [min_vel_theta, max_vel_theta].

Samples (base_local_planner's order, ties go to the first). Forward arcs: vx_i
= v_lo + i (v_hi - v_lo) / (vx_samples - 1), i < vx_samples (v_lo alone when
vx_samples = 1); for each, w = clip(0, w_lo, w_hi) first, then w_j = w_lo + j
dw, j < vtheta_samples - 1, dw = (w_hi - w_lo) / (vtheta_samples - 1).
(base_local_planner samples w = 0 even outside the window; here it is clipped
into it.) In-place rotations: v = 0, s_j = w_lo + j dw, j < vtheta_samples,
commanded as sign(s_j) max(|s_j|, min_in_place_vel_theta), clipped to the
absolute limits.

Arcs. Each sample (v, w) is held for sim_time: an exact unicycle arc from the
current pose (a circle of radius v / w, a segment when |w| sim_time < 1e-3).
Obstacles are the scan's returns within obstacle_range, as points in the robot
frame at the start pose: (lidar_x, lidar_y) + r (cos a, sin a) with a =
scan.angles() (any field of view and mount offset). The footprint is a disc of
radius r_in = robot_radius + footprint_padding about the robot centre: the
circular-footprint branch of base_local_planner's CostmapModel, in place of
BARN's padded rectangle. d = the minimum over the whole arc of the distance
from the centre to the nearest point, in closed form (distance from a point to
a circular arc: |rho - |R|| where the point's bearing about the arc centre lies
within the swept angle, else the nearer end point), so the check is exact in
continuous time (sim_granularity -> 0) and costs (arcs x rays), no time steps.
An arc is admissible iff d > r_in.

With footprint = "rectangle" the footprint is instead BARN's polygon: the
rectangle of half extents (half_length, half_width) about the centre, grown
by footprint_padding on every side as costmap_2d's padFootprint grows it
(sharp corners), tested at arc_samples poses evenly spaced in time along each
arc, the start and end included (base_local_planner's sampled trajectory;
the default 51 poses are its 0.02 m sim_granularity at 0.5 m/s for 2 s). A
point p' in the pose's frame lies inside it iff max(|p'_x| - H_x, |p'_y| -
H_y) <= 0 (H = half extents + padding); the arc is admissible iff no valid
point lies inside it at any sample. This costs (arcs x rays x arc_samples)
per step against the disc's (arcs x rays).

Cost (meter_scoring: true; distances in metres):
  pdist_scale * path_dist + gdist_scale * goal_dist + occdist_scale * resolution * occ
  path_dist  distance from the arc's end to the global path polyline
  goal_dist  distance from the arc's end to the local goal: where the path
             polyline first leaves the square local window (side local_window,
             odometry-axis aligned, centred on the robot) after entering it,
             or the path's last point if it never leaves (MapGrid::setLocalGoal
             on a plan resampled at infinite resolution); the goal if the path
             never enters the window
  occ        costmap_2d's inflation cost at the arc's closest approach,
             252 exp(-cost_scaling_factor (d - r_in)) for d <= inflation_radius,
             else 0 (the maximum over the arc, the cost falling with distance).
             With the rectangle: the maximum over the arc of the cost along the
             padded outline (CostmapModel::footprintCost), 252
             exp(-cost_scaling_factor max(D - r_ins, 0)) for D <=
             inflation_radius, else 0, where D is the least distance from a
             point to the padded rectangle and r_ins = min(H_x, H_y) the padded
             footprint's inscribed radius (the inflation layer's)
The distances are Euclidean, where base_local_planner uses wavefront (grid,
obstacle-aware) distances. The global path is obs.path, (K, 2) in the
odometry frame, with obs.goal appended (so a plan that stops short of the goal
still leads into it); without that field, or with K = 0, it is the straight
segment from the start (the odometry origin) to obs.goal.

Selection (base_local_planner's createTrajectories):
  1. unless escaping: the admissible forward arc of least cost (mode FORWARD);
  2. an in-place rotation replaces it (or stands in for none) if it is
     admissible, its cost is <= the forward arc's, |s_j| > dw, and it does not
     reverse a committed turn (s_j < 0 needs not stuck_left, s_j > 0 not
     stuck_right); among those, the one whose point heading_lookahead ahead of
     its end pose is nearest the local goal (mode ROTATE);
  3. none: back off, (escape_vel, 0), even into an obstacle (mode ESCAPE),
     and enter escaping at the current pose if not already escaping.
Memory: choosing a rotation w < 0 sets stuck_right if rotating_right was set,
then rotating_right (w > 0: stuck_left, rotating_left), and re-anchors at the
current position; moving more than oscillation_reset_dist from the anchor
clears all four flags. Escaping ends (checked every step) once the
robot is more than escape_reset_dist or escape_reset_theta from the pose where
it began. So a robot boxed in backs off until a rotation or arc is free, then
turns toward the local goal before driving forward again.
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from mjx_env import struct
from mjx_env.geometry import wrap_angle
from policies.base import Policy, twist

FORWARD, ROTATE, ESCAPE = range(3)
MODES = ("forward", "rotate", "escape")

LETHAL_COST = 252.0          # costmap_2d INSCRIBED_INFLATED_OBSTACLE - 1
_STRAIGHT = 1e-3             # |w| sim_time below which an arc is a segment [rad]

P = struct.param
S = struct.static


@struct.dataclass
class Params:
  max_vel_x: float = P(0.5, lo=0.0, hi=10.0, doc="max forward speed [m/s] (BARN; capped at the robot's v_max)")
  min_vel_x: float = P(0.1, lo=0.0, hi=10.0, doc="min forward speed of a sampled arc [m/s] (BARN)")
  max_vel_theta: float = P(1.57, lo=-20.0, hi=20.0, doc="max turn rate [rad/s] (BARN; capped at w_max)")
  min_vel_theta: float = P(-1.57, lo=-20.0, hi=20.0, doc="min turn rate [rad/s] (BARN; capped at -w_max)")
  min_in_place_vel_theta: float = P(0.314, lo=0.0, hi=20.0, doc="least in-place turn rate [rad/s] (BARN)")
  acc_lim_x: float = P(10.0, lo=0.0, hi=100.0, doc="linear acceleration limit [m/s^2] (BARN; capped at a_max)")
  acc_lim_theta: float = P(20.0, lo=0.0, hi=200.0, doc="angular acceleration limit [rad/s^2] (BARN; capped at alpha_max)")
  escape_vel: float = P(-0.5, lo=-10.0, hi=0.0, doc="back-off speed when nothing is admissible [m/s] (BARN; capped at -v_max)")
  sim_time: float = P(2.0, lo=0.0, hi=20.0, doc="arc horizon [s] (BARN)")
  sim_period: float = P(0.1, lo=0.0, hi=10.0, doc="window period [s] (the control period)")
  pdist_scale: float = P(0.75, lo=0.0, hi=100.0, doc="weight of the distance to the path [1/m] (BARN)")
  gdist_scale: float = P(1.0, lo=0.0, hi=100.0, doc="weight of the distance to the local goal [1/m] (BARN)")
  occdist_scale: float = P(0.1, lo=0.0, hi=100.0, doc="weight of the obstacle cost (BARN)")
  resolution: float = P(0.05, lo=0.0, hi=1.0, doc="meter_scoring factor of occdist_scale: BARN's local costmap cell [m]")
  heading_lookahead: float = P(0.325, lo=0.0, hi=10.0, doc="look-ahead scoring in-place rotations [m] (BARN)")
  oscillation_reset_dist: float = P(0.05, lo=0.0, hi=10.0, doc="travel that clears the turn flags [m] (BARN)")
  escape_reset_dist: float = P(0.1, lo=0.0, hi=10.0, doc="travel that ends escaping [m] (BARN)")
  escape_reset_theta: float = P(0.1, lo=0.0, hi=math.pi, doc="rotation that ends escaping [rad] (BARN)")
  robot_radius: float = P(0.105, lo=0.0, hi=2.0, doc="footprint disc radius [m] (the robot's)")
  half_length: float = P(0.105, lo=0.0, hi=2.0,
                         doc="footprint rectangle half length [m] (the robot's footprint_half, else its radius)")
  half_width: float = P(0.105, lo=0.0, hi=2.0,
                        doc="footprint rectangle half width [m] (the robot's footprint_half, else its radius)")
  footprint_padding: float = P(0.1, lo=0.0, hi=2.0, doc="added to the footprint [m] (BARN costmap)")
  inflation_radius: float = P(0.30, lo=0.0, hi=10.0, doc="obstacle cost reach from the centre [m] (BARN costmap)")
  cost_scaling_factor: float = P(10.0, lo=0.0, hi=1000.0, doc="inflation decay [1/m] (costmap_2d default)")
  obstacle_range: float = P(2.5, lo=0.0, hi=100.0, doc="returns beyond this are ignored [m] (BARN costmap)")
  local_window: float = P(10.0, lo=0.0, hi=1000.0, doc="side of the local window [m] (BARN local costmap)")
  lidar_x: float = P(0.0, lo=-2.0, hi=2.0, doc="lidar mount x in the robot frame [m] (the robot's)")
  lidar_y: float = P(0.0, lo=-2.0, hi=2.0, doc="lidar mount y in the robot frame [m] (the robot's)")
  vx_samples: int = S(6, lo=1, hi=64, doc="forward speeds sampled (BARN)")
  vtheta_samples: int = S(20, lo=1, hi=128, doc="turn rates sampled (BARN)")
  footprint: str = S("disc", choices=("disc", "rectangle"),
                     doc="planning footprint: the disc robot_radius or the rectangle half_length x half_width")
  arc_samples: int = S(51, lo=2, hi=1001, doc="poses per arc the rectangle is tested at (rectangle only)")

  def check(self, prefix="policy."):
    def le(a, b):
      return bool(np.all(np.asarray(getattr(self, a)) <= np.asarray(getattr(self, b))))

    for lo, hi in (("min_vel_x", "max_vel_x"), ("min_vel_theta", "max_vel_theta")):
      struct.require(le(lo, hi), f"{prefix}{lo}={getattr(self, lo)} must be <= "
                                 f"{prefix}{hi}={getattr(self, hi)}")
    for name in ("sim_time", "sim_period", "resolution", "local_window"):
      v = getattr(self, name)
      struct.require(bool(np.all(np.asarray(v) > 0)), f"{prefix}{name}={v} must be > 0")


@struct.dataclass
class Memory:
  mode: jax.Array            # () int32 FORWARD / ROTATE / ESCAPE of the last command
  escaping: jax.Array        # () bool
  escape_pose: jax.Array     # (3,) odometry pose where escaping began
  anchor: jax.Array          # (2,) position of the last in-place rotation
  rotating_left: jax.Array   # () bool
  rotating_right: jax.Array  # () bool
  stuck_left: jax.Array      # () bool: rotated left twice since the anchor; no right turn
  stuck_right: jax.Array     # () bool: rotated right twice since the anchor; no left turn


def default_params(robot) -> Params:
  w = min(1.57, robot.w_max)
  half = robot.footprint_half or (robot.radius, robot.radius)
  return Params(
      max_vel_x=min(0.5, robot.v_max), min_vel_x=min(0.1, robot.v_max),
      max_vel_theta=w, min_vel_theta=-w, min_in_place_vel_theta=min(0.314, w),
      acc_lim_x=min(10.0, robot.a_max), acc_lim_theta=min(20.0, robot.alpha_max),
      escape_vel=max(-0.5, -robot.v_max), robot_radius=robot.radius,
      half_length=half[0], half_width=half[1],
      lidar_x=float(robot.lidar.mount[0]), lidar_y=float(robot.lidar.mount[1]))


def init(params: Params) -> Memory:
  del params
  f = jnp.asarray(False)
  return Memory(mode=jnp.asarray(FORWARD, jnp.int32), escaping=f,
                escape_pose=jnp.zeros((3,), jnp.float32), anchor=jnp.zeros((2,), jnp.float32),
                rotating_left=f, rotating_right=f, stuck_left=f, stuck_right=f)


# ---- pieces (pure, exposed for tests) ---------------------------------------

def window(params: Params, pose, goal, vel):
  """(v_lo, v_hi, w_lo, w_hi): the dynamic window clipped to the limits."""
  p = params
  v, w = vel[0], vel[1]
  v_goal = jnp.minimum(p.max_vel_x, jnp.linalg.norm(goal - pose[:2]) / p.sim_time)
  v_hi = jnp.clip(jnp.minimum(v_goal, v + p.acc_lim_x * p.sim_period), p.min_vel_x, p.max_vel_x)
  v_lo = jnp.clip(v - p.acc_lim_x * p.sim_period, p.min_vel_x, v_hi)
  w_hi = jnp.clip(w + p.acc_lim_theta * p.sim_period, p.min_vel_theta, p.max_vel_theta)
  w_lo = jnp.clip(w - p.acc_lim_theta * p.sim_period, p.min_vel_theta, w_hi)
  return v_lo, v_hi, w_lo, w_hi


def samples(params: Params, pose, goal, vel):
  """Forward samples (vx_samples * vtheta_samples, 2), rotation samples
  (vtheta_samples, 2) as commanded, the rotations' raw s_j (vtheta_samples,)
  and dw."""
  p = params
  nv, nw = p.vx_samples, p.vtheta_samples
  v_lo, v_hi, w_lo, w_hi = window(p, pose, goal, vel)
  vs = v_lo + (v_hi - v_lo) * (jnp.arange(nv, dtype=jnp.float32) / max(nv - 1, 1))
  dw = (w_hi - w_lo) / (nw - 1) if nw > 1 else jnp.inf
  j = jnp.arange(nw, dtype=jnp.float32)
  ws = jnp.concatenate([jnp.clip(0.0, w_lo, w_hi)[None], w_lo + j[:nw - 1] * (0.0 if nw == 1 else dw)])
  fwd = jnp.stack(jnp.broadcast_arrays(vs[:, None], ws[None, :]), -1).reshape(nv * nw, 2)
  s = w_lo + j * (0.0 if nw == 1 else dw)
  w_rot = jnp.where(s > 0, jnp.maximum(s, p.min_in_place_vel_theta),
                    jnp.minimum(s, -p.min_in_place_vel_theta))
  w_rot = jnp.clip(w_rot, p.min_vel_theta, p.max_vel_theta)
  rot = jnp.stack([jnp.zeros_like(w_rot), w_rot], -1)
  return fwd, rot, s, dw


def scan_points(params: Params, scan):
  """Returns (points (R, 2) in the robot frame, valid (R,))."""
  r = scan.ranges
  a = scan.angles()
  valid = jnp.isfinite(r) & (r <= params.obstacle_range)
  rs = jnp.where(valid, r, 0.0)
  pts = jnp.stack([params.lidar_x + rs * jnp.cos(a), params.lidar_y + rs * jnp.sin(a)], -1)
  return pts, valid


def arc_end(vw, T):
  """End pose (N, 3) in the start frame of the arcs vw (N, 2) held for T."""
  v, w = vw[:, 0], vw[:, 1]
  th = w * T
  straight = jnp.abs(th) < _STRAIGHT
  ws = jnp.where(straight, 1.0, w)
  rad = v / ws
  x = jnp.where(straight, v * T, rad * jnp.sin(th))
  y = jnp.where(straight, 0.5 * v * T * th, rad * (1.0 - jnp.cos(th)))
  return jnp.stack([x, y, th], -1)


def arc_clearance(vw, T, pts, valid):
  """Minimum over each arc (N,) of the distance from the moving centre to the
  nearest valid point; +inf with none. Closed form, (N, R) work, one square
  root per (arc, point) and no trigonometry per point."""
  v, w = vw[:, 0:1], vw[:, 1:2]                       # (N, 1)
  th = w * T
  straight = jnp.abs(th) < _STRAIGHT
  px, py = pts[None, :, 0], pts[None, :, 1]           # (1, R)
  end = arc_end(vw, T)
  ex, ey = end[:, 0:1], end[:, 1:2]
  d2_ends = jnp.minimum(px * px + py * py, (px - ex) ** 2 + (py - ey) ** 2)
  # segment 0 -> (vT, 0)
  L = v * T
  t = jnp.clip(px, jnp.minimum(0.0, L), jnp.maximum(0.0, L))
  d2_seg = (px - t) ** 2 + py * py
  # circle about c = (0, rad): the closest circle point is on the arc iff the
  # point's bearing about c, from u0 = start - c in the turning sense, is
  # within the sweep phi = |w| T (sector tests by cross products)
  sg = jnp.where(w >= 0, 1.0, -1.0)
  rad = v / jnp.where(straight, 1.0, w)
  qx, qy = px, py - rad
  u0x, u0y = 0.0, -rad
  u1x, u1y = ex, ey - rad
  c0 = sg * (u0x * qy - u0y * qx)
  c1 = sg * (qx * u1y - qy * u1x)
  phi = jnp.abs(th)
  on_arc = jnp.where(phi <= jnp.pi, (c0 >= 0) & (c1 >= 0), ~((c0 < 0) & (c1 < 0))) | (phi >= 2 * jnp.pi)
  d2_circ = (jnp.sqrt(qx * qx + qy * qy) - jnp.abs(rad)) ** 2
  d2 = jnp.where(straight, d2_seg, jnp.where(on_arc, jnp.minimum(d2_circ, d2_ends), d2_ends))
  d2 = jnp.where(valid[None, :], d2, jnp.inf)
  return jnp.sqrt(jnp.min(d2, axis=-1, initial=jnp.inf))


def rect_clearance(vw, T, pts, valid, half, n):
  """The rectangle of half extents `half` (2,) about the centre, moved
  along each arc vw (N, 2) held for T and tested at n poses evenly spaced
  in time, start and end included. Returns (gap (N,), dist (N,)): gap the
  least over poses and valid points of max(|p'_x| - half_x, |p'_y| - half_y)
  (<= 0: a point inside), dist the least Euclidean distance from a point to
  the rectangle (0 inside); +inf with no valid point. A scan over the
  poses keeps running minima, so the work is (N, R) per pose."""
  hx, hy = half[0], half[1]
  px, py = pts[None, :, 0], pts[None, :, 1]            # (1, R)

  def one(carry, t):
    g_min, d_min = carry
    pose = arc_end(vw, t)                              # (N, 3) at time t
    c, s = jnp.cos(pose[:, 2:3]), jnp.sin(pose[:, 2:3])
    dx, dy = px - pose[:, 0:1], py - pose[:, 1:2]
    ax = jnp.abs(c * dx + s * dy) - hx
    ay = jnp.abs(-s * dx + c * dy) - hy
    g = jnp.where(valid[None, :], jnp.maximum(ax, ay), jnp.inf)
    d2 = jnp.where(valid[None, :], jnp.maximum(ax, 0.0) ** 2 + jnp.maximum(ay, 0.0) ** 2, jnp.inf)
    return (jnp.minimum(g_min, jnp.min(g, -1)), jnp.minimum(d_min, jnp.min(d2, -1))), None

  inf = jnp.full((vw.shape[0],), jnp.inf, jnp.float32)
  ts = jnp.linspace(0.0, 1.0, n, dtype=jnp.float32) * T
  (g, d2), _ = jax.lax.scan(one, (inf, inf), ts)
  return g, jnp.sqrt(d2)


def _inflation(params: Params, d, r):
  """costmap_2d's inflation layer: 252 exp(-cost_scaling_factor max(d - r,
  0)) within inflation_radius of the obstacle, else 0."""
  c = LETHAL_COST * jnp.exp(-params.cost_scaling_factor * jnp.maximum(d - r, 0.0))
  return jnp.where(d <= params.inflation_radius, c, 0.0)


def obstacle_cost(params: Params, d):
  """costmap_2d inflation cost at centre distance d (0 .. 252)."""
  return _inflation(params, d, params.robot_radius + params.footprint_padding)


def outline_cost(params: Params, dist):
  """costmap_2d inflation cost on the padded rectangle's outline, its least
  distance to an obstacle point being `dist` (0 .. 252)."""
  p = params
  return _inflation(p, dist, jnp.minimum(p.half_length, p.half_width) + p.footprint_padding)


def global_path(obs) -> jax.Array:
  """(K + 1, 2) polyline in the odometry frame: obs.path with obs.goal
  appended (a no-op segment when the plan ends at the goal; it closes a plan
  that stops short of it); the start -> goal segment without a plan."""
  goal = jnp.asarray(obs.goal, jnp.float32)[None]
  path = getattr(obs, "path", None)
  if path is None or path.shape[0] == 0:
    return jnp.concatenate([jnp.zeros((1, 2), jnp.float32), goal])
  return jnp.concatenate([jnp.asarray(path, jnp.float32), goal])


def path_distance(path, q):
  """Distance (N,) from points q (N, 2) to the polyline path (K >= 2, 2)."""
  a, b = path[:-1][None], path[1:][None]              # (1, K-1, 2)
  ab = b - a
  den = jnp.sum(ab * ab, -1)
  t = jnp.clip(jnp.sum((q[:, None] - a) * ab, -1) / jnp.where(den > 0, den, 1.0), 0.0, 1.0)
  foot = a + t[..., None] * ab
  return jnp.min(jnp.linalg.norm(q[:, None] - foot, axis=-1), axis=-1)


def local_goal(path, pos, half, goal):
  """Where the path polyline first leaves the square |x - pos|_inf <= half
  after entering it (its last point if it never leaves; goal if it never
  enters). Segments are clipped to the square exactly (Liang-Barsky), so
  sparse waypoints count as a path resampled at any resolution."""
  a, b = path[:-1], path[1:]                          # (K-1, 2)
  d = b - a
  lo, hi = pos - half, pos + half
  flat = d == 0
  safe = jnp.where(flat, 1.0, d)
  t1, t2 = (lo - a) / safe, (hi - a) / safe
  inside_flat = (a >= lo) & (a <= hi)
  t_lo = jnp.where(flat, jnp.where(inside_flat, -jnp.inf, jnp.inf), jnp.minimum(t1, t2))
  t_hi = jnp.where(flat, jnp.where(inside_flat, jnp.inf, -jnp.inf), jnp.maximum(t1, t2))
  t_in = jnp.maximum(0.0, jnp.max(t_lo, -1))
  t_out = jnp.minimum(1.0, jnp.min(t_hi, -1))
  hit = t_in <= t_out
  k = jnp.arange(a.shape[0])
  k0 = jnp.argmax(hit)
  leave = hit & (t_out < 1.0) & (k >= k0)
  k1 = jnp.argmax(leave)
  exit_pt = a[k1] + t_out[k1] * d[k1]
  return jnp.where(jnp.any(hit), jnp.where(jnp.any(leave), exit_pt, path[-1]), goal)


def to_odom(pose, local):
  """Poses (N, 3) in the robot frame at `pose` -> odometry frame."""
  c, s = jnp.cos(pose[2]), jnp.sin(pose[2])
  x = pose[0] + c * local[:, 0] - s * local[:, 1]
  y = pose[1] + s * local[:, 0] + c * local[:, 1]
  return jnp.stack([x, y, pose[2] + local[:, 2]], -1)


def footprint_gap(params: Params, vw, pts, valid):
  """(gap (N,), occ (N,)): how far each arc's footprint stays clear of the
  points beyond the padded footprint (admissible iff gap > 0) and its
  obstacle cost."""
  p = params
  if p.footprint == "rectangle":
    half = jnp.stack([p.half_length, p.half_width]) + p.footprint_padding
    gap, dist = rect_clearance(vw, p.sim_time, pts, valid, half, p.arc_samples)
    return gap, outline_cost(p, dist)
  d = arc_clearance(vw, p.sim_time, pts, valid)
  return d - (p.robot_radius + p.footprint_padding), obstacle_cost(p, d)


def score(params: Params, obs, vw):
  """(cost (N,), gap (N,): admissible iff > 0 (footprint_gap), end poses in
  odom (N, 3), local goal (2,))."""
  p = params
  pose = jnp.asarray(obs.odom, jnp.float32)
  goal = jnp.asarray(obs.goal, jnp.float32)
  pts, valid = scan_points(p, obs.scan)
  gap, occ = footprint_gap(p, vw, pts, valid)
  end = to_odom(pose, arc_end(vw, p.sim_time))
  path = global_path(obs)
  lg = local_goal(path, pose[:2], 0.5 * p.local_window, goal)
  pd = path_distance(path, end[:, :2])
  gd = jnp.linalg.norm(end[:, :2] - lg, axis=-1)
  cost = p.pdist_scale * pd + p.gdist_scale * gd + p.occdist_scale * p.resolution * occ
  return cost, gap, end, lg


# ---- the controller -----------------------------------------------------------

def act(params: Params, memory: Memory, obs):
  p, m = params, memory
  pose = jnp.asarray(obs.odom, jnp.float32)
  fwd, rot, s, dw = samples(p, pose, jnp.asarray(obs.goal, jnp.float32), obs.twist)
  nf = fwd.shape[0]
  cost, gap, end, lg = score(p, obs, jnp.concatenate([fwd, rot]))
  ok = gap > 0
  # 1. forward arcs
  f_ok = ok[:nf] & ~m.escaping
  f_cost = jnp.where(f_ok, cost[:nf], jnp.inf)
  i_f = jnp.argmin(f_cost)
  any_f = jnp.any(f_ok)
  # 2. in-place rotations, scored by the look-ahead point's distance to the local goal
  r_end = end[nf:]
  ahead = r_end[:, :2] + p.heading_lookahead * jnp.stack([jnp.cos(r_end[:, 2]), jnp.sin(r_end[:, 2])], -1)
  r_ok = (ok[nf:] & ((cost[nf:] <= f_cost[i_f]) | ~any_f) & (jnp.abs(s) > dw)
          & (((s < 0) & ~m.stuck_left) | ((s > 0) & ~m.stuck_right)))
  ahead_d = jnp.where(r_ok, jnp.linalg.norm(ahead - lg, axis=-1), jnp.inf)
  i_r = jnp.argmin(ahead_d)
  any_r = jnp.any(r_ok)
  legal = any_f | any_r
  mode = jnp.where(any_r, ROTATE, jnp.where(any_f, FORWARD, ESCAPE)).astype(jnp.int32)
  back = jnp.stack([p.escape_vel, jnp.zeros_like(p.escape_vel)]).astype(jnp.float32)
  cmd = jnp.where(mode == ROTATE, rot[i_r], jnp.where(mode == FORWARD, fwd[i_f], back))
  v, w = cmd[0], cmd[1]
  # oscillation flags
  turning = legal & ~(v > 0)
  right, left = turning & (w < 0), turning & (w > 0)
  stuck_right = m.stuck_right | (right & m.rotating_right)
  stuck_left = m.stuck_left | (left & m.rotating_left)
  rot_right = m.rotating_right | right
  rot_left = m.rotating_left | left
  anchor = jnp.where(turning, pose[:2], m.anchor)
  moved = jnp.linalg.norm(pose[:2] - anchor) > p.oscillation_reset_dist
  keep = ~moved
  # escaping
  start_esc = ~legal & ~m.escaping
  esc_pose = jnp.where(start_esc, pose, m.escape_pose)
  escaping = m.escaping | ~legal
  away = ((jnp.linalg.norm(pose[:2] - esc_pose[:2]) > p.escape_reset_dist)
          | (jnp.abs(wrap_angle(pose[2] - esc_pose[2])) > p.escape_reset_theta))
  escaping = escaping & ~away
  mem = Memory(mode=mode, escaping=escaping, escape_pose=esc_pose, anchor=anchor,
               rotating_left=rot_left & keep, rotating_right=rot_right & keep,
               stuck_left=stuck_left & keep, stuck_right=stuck_right & keep)
  return twist(v, w), mem


POLICY = Policy(name="dwa", params_cls=Params, default_params=default_params, init=init, act=act,
                needs_path=True,
                description="dynamic window approach (base_local_planner, BARN defaults)")
