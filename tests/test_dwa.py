"""The dwa controller (policies/dwa.py): window, arc clearance, scoring,
selection, escape and oscillation memory, jitted and not; vmap over params;
config errors; one closed-loop run through the public API."""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import policies
from mjx_env import robots, struct
from mjx_env.sensors import LaserScan
from policies import dwa

JIT = pytest.mark.parametrize("no_jit", [False, True], ids=["jit", "nojit"])
N_RAYS = 360


@struct.dataclass
class Obs:
  """Observation without a global path (what mjx_env.env gives today)."""
  scan: LaserScan
  odom: jax.Array
  goal: jax.Array
  twist: jax.Array


@struct.dataclass
class PathObs(Obs):
  path: jax.Array = None


def scan_of(ranges, angle_min=0.0, increment=2 * math.pi / N_RAYS):
  return LaserScan(ranges=jnp.asarray(ranges, jnp.float32), angle_min=angle_min,
                   angle_increment=increment, range_min=0.12, range_max=3.5)


def scan_points(points, n=N_RAYS, mount=(0.0, 0.0)):
  """A scan (from a lidar at `mount`) that returns each (x, y) robot-frame point
  on its nearest ray."""
  r = np.full(n, np.inf)
  for x, y in points:
    dx, dy = x - mount[0], y - mount[1]
    i = int(round(math.atan2(dy, dx) / (2 * math.pi / n))) % n
    r[i] = min(r[i], math.hypot(dx, dy))
  return scan_of(r)


def make_obs(scan=None, goal=(3.0, 0.0), odom=(0.0, 0.0, 0.0), vel=(0.0, 0.0), path=None):
  kw = dict(scan=scan if scan is not None else scan_of(np.full(N_RAYS, np.inf)),
            odom=jnp.asarray(odom, jnp.float32), goal=jnp.asarray(goal, jnp.float32),
            twist=jnp.asarray(vel, jnp.float32))
  if path is None:
    return Obs(**kw)
  return PathObs(path=jnp.asarray(path, jnp.float32).reshape(-1, 2), **kw)


@pytest.fixture(scope="module")
def burger():
  return robots.get("turtlebot3_burger")


@pytest.fixture(scope="module")
def params(burger):
  return dwa.default_params(burger)


@pytest.fixture(scope="module")
def act():
  return jax.jit(dwa.act)


def run(act, no_jit, params, obs, memory=None):
  memory = dwa.init(params) if memory is None else memory
  with jax.disable_jit(no_jit):
    tw, mem = act(params, memory, obs)
  return np.asarray(tw), mem


def test_registered_and_defaults(burger):
  assert policies.get("dwa") is dwa.POLICY
  p = dwa.default_params(burger)
  # BARN's values, capped by the TurtleBot3's limits (0.22 m/s, 2.84 rad/s, 2.5 m/s^2, 3.2 rad/s^2)
  assert (p.max_vel_x, p.min_vel_x, p.max_vel_theta, p.min_vel_theta) == (0.22, 0.1, 1.57, -1.57)
  assert (p.acc_lim_x, p.acc_lim_theta, p.escape_vel) == (2.5, 3.2, -0.22)
  assert (p.vx_samples, p.vtheta_samples, p.sim_time, p.pdist_scale, p.gdist_scale,
          p.occdist_scale, p.inflation_radius, p.footprint_padding) == (6, 20, 2.0, 0.75, 1.0, 0.1, 0.30, 0.1)
  assert (p.robot_radius, p.lidar_x, p.lidar_y) == (burger.radius, burger.lidar.mount[0], burger.lidar.mount[1])
  r2 = dwa.default_params(robots.get("rosbot2"))
  assert (r2.max_vel_x, r2.acc_lim_x, r2.acc_lim_theta, r2.escape_vel) == (0.5, 1.5, 6.0, -0.5)
  dwa.POLICY.check(p, burger)


@JIT
@pytest.mark.parametrize("vel", [(0.0, 0.0), (0.15, 0.5), (0.22, -1.5), (0.6, 3.0), (-0.3, -4.0)])
def test_samples_inside_window_and_limits(params, vel, no_jit):
  p = params.replace(acc_lim_x=0.5, acc_lim_theta=2.0)   # a window narrower than the limits
  with jax.disable_jit(no_jit):
    fwd, rot, s, dw = dwa.samples(p, jnp.zeros(3), jnp.array([3.0, 0.0]), jnp.asarray(vel))
  fwd, rot = np.asarray(fwd), np.asarray(rot)
  v, w = vel
  tol = 1e-6
  assert fwd.shape == (p.vx_samples * p.vtheta_samples, 2) and rot.shape == (p.vtheta_samples, 2)
  assert np.all((fwd[:, 0] >= p.min_vel_x - tol) & (fwd[:, 0] <= p.max_vel_x + tol))
  assert np.all((fwd[:, 1] >= p.min_vel_theta - tol) & (fwd[:, 1] <= p.max_vel_theta + tol))
  dv, dth = p.acc_lim_x * p.sim_period, p.acc_lim_theta * p.sim_period
  if max(v - dv, p.min_vel_x) <= min(v + dv, p.max_vel_x):   # the reachable window meets the limits
    assert np.all((fwd[:, 0] >= v - dv - tol) & (fwd[:, 0] <= v + dv + tol))
  if max(w - dth, p.min_vel_theta) <= min(w + dth, p.max_vel_theta):
    assert np.all((fwd[:, 1] >= w - dth - tol) & (fwd[:, 1] <= w + dth + tol))
  # extremes of the window are sampled; the straight-most sample first
  v_lo, v_hi, w_lo, w_hi = (float(x) for x in dwa.window(p, jnp.zeros(3), jnp.array([3.0, 0.0]), jnp.asarray(vel)))
  np.testing.assert_allclose([fwd[:, 0].min(), fwd[:, 0].max()], [v_lo, v_hi], atol=1e-6)
  np.testing.assert_allclose(fwd[0, 1], np.clip(0.0, w_lo, w_hi), atol=1e-6)
  # in-place rotations: v = 0, |w| >= min_in_place, inside the absolute limits
  assert np.all(rot[:, 0] == 0.0)
  assert np.all(np.abs(rot[:, 1]) >= p.min_in_place_vel_theta - tol)
  assert np.all((rot[:, 1] >= p.min_vel_theta - tol) & (rot[:, 1] <= p.max_vel_theta + tol))


def test_window_slows_near_goal(params):
  # max_vel_x <- min(max_vel_x, |goal| / sim_time) = 0.15 m/s for a goal 0.3 m away
  _, v_hi, _, _ = dwa.window(params, jnp.zeros(3), jnp.array([0.3, 0.0]), jnp.array([0.2, 0.0]))
  np.testing.assert_allclose(float(v_hi), 0.15, atol=1e-6)
  # but never below min_vel_x
  _, v_hi, _, _ = dwa.window(params, jnp.zeros(3), jnp.array([0.05, 0.0]), jnp.array([0.2, 0.0]))
  np.testing.assert_allclose(float(v_hi), params.min_vel_x, atol=1e-6)


@JIT
def test_arc_clearance_matches_dense_sampling(no_jit):
  rng = np.random.default_rng(0)
  pts = rng.uniform(-1.5, 1.5, (200, 2)).astype(np.float32)
  valid = rng.uniform(size=200) > 0.1
  vw = np.array([[0.5, 0.0], [0.5, 1.0], [0.3, -1.57], [0.2, 4.0], [0.0, 1.0], [-0.4, 0.0],
                 [-0.3, 0.7], [0.5, 2e-4], [0.3, 2.5], [0.4, -2.0]], np.float32)   # sweeps 0 .. 8 rad
  T = 2.0
  with jax.disable_jit(no_jit):
    d = np.asarray(dwa.arc_clearance(jnp.asarray(vw), T, jnp.asarray(pts), jnp.asarray(valid)))
    end = np.asarray(dwa.arc_end(jnp.asarray(vw), T))
  t = np.linspace(0.0, T, 4001)
  for k, (v, w) in enumerate(vw):
    if abs(w) > 1e-9:
      xy = np.stack([v / w * np.sin(w * t), v / w * (1 - np.cos(w * t))], -1)
    else:
      xy = np.stack([v * t, 0 * t], -1)
    ref = np.min(np.linalg.norm(xy[:, None] - pts[None, valid], axis=-1))
    np.testing.assert_allclose(d[k], ref, atol=2e-4, err_msg=f"arc {k} {v, w}")
    np.testing.assert_allclose(end[k, :2], xy[-1], atol=1e-4)
  # no valid point: +inf
  assert np.isinf(np.asarray(dwa.arc_clearance(jnp.asarray(vw), T, jnp.asarray(pts), jnp.zeros(200, bool)))).all()


@JIT
def test_rect_clearance_matches_brute_force(no_jit):
  """The rectangle's gap and distance at n poses along each arc equal a
  direct numpy evaluation; with many poses the sampled check converges."""
  rng = np.random.default_rng(1)
  pts = rng.uniform(-1.2, 1.2, (150, 2)).astype(np.float32)
  valid = rng.uniform(size=150) > 0.1
  vw = np.array([[0.5, 0.0], [0.5, 1.0], [0.3, -1.57], [0.0, 1.57], [0.0, -0.7], [-0.4, 0.0],
                 [0.2, 3.0]], np.float32)
  T, half, n = 2.0, np.array([0.31, 0.265], np.float32), 21
  with jax.disable_jit(no_jit):
    gap, dist = (np.asarray(a) for a in dwa.rect_clearance(jnp.asarray(vw), T, jnp.asarray(pts),
                                                           jnp.asarray(valid), jnp.asarray(half), n))
  t = np.linspace(0.0, T, n)
  for k, (v, w) in enumerate(vw):
    th = w * t
    if abs(w) > 1e-9:
      x, y = v / w * np.sin(th), v / w * (1 - np.cos(th))
    else:
      x, y = v * t, 0 * t
    dx, dy = pts[None, valid, 0] - x[:, None], pts[None, valid, 1] - y[:, None]
    lx = np.abs(np.cos(th)[:, None] * dx + np.sin(th)[:, None] * dy) - half[0]
    ly = np.abs(-np.sin(th)[:, None] * dx + np.cos(th)[:, None] * dy) - half[1]
    np.testing.assert_allclose(gap[k], np.min(np.maximum(lx, ly)), atol=1e-5, err_msg=f"arc {k}")
    ref = np.min(np.hypot(np.maximum(lx, 0), np.maximum(ly, 0)))
    np.testing.assert_allclose(dist[k], ref, atol=1e-5, err_msg=f"arc {k}")
  none = dwa.rect_clearance(jnp.asarray(vw), T, jnp.asarray(pts), jnp.zeros(150, bool), jnp.asarray(half), n)
  assert all(np.isinf(np.asarray(a)).all() for a in none)


def test_rectangle_footprint_branch(act):
  """footprint="rectangle": BARN's padded 0.42 x 0.33 m polygon, not a disc.
  A point by the padded corner is inside the rectangle but outside the
  inscribed disc; a point beside the padded side is clear of the rectangle
  driving straight on but inside the circumscribed disc."""
  jackal = robots.get("jackal")
  p = dwa.default_params(jackal)
  assert (p.half_length, p.half_width) == pytest.approx((0.21, 0.165))
  rect = p.replace(footprint="rectangle")
  hx, hy = p.half_length + p.footprint_padding, p.half_width + p.footprint_padding
  mount = (p.lidar_x, p.lidar_y)
  corner = make_obs(scan=scan_points([(hx - 0.02, hy - 0.02)], mount=mount), goal=(3.0, 0.0))
  _, mem = run(act, False, rect, corner)
  assert int(mem.mode) == dwa.ESCAPE                         # every footprint pose contains it
  inscribed = p.replace(robot_radius=min(p.half_length, p.half_width))
  _, mem = run(act, False, inscribed, corner)
  assert int(mem.mode) != dwa.ESCAPE
  beside = make_obs(scan=scan_points([(x, -(hy + 0.03)) for x in np.linspace(-0.3, 1.5, 40)], mount=mount),
                    goal=(3.0, 0.0))
  tw, mem = run(act, False, rect, beside)
  assert int(mem.mode) == dwa.FORWARD and tw[0] > 0
  fwd, _, _, _ = dwa.samples(rect, beside.odom, beside.goal, beside.twist)
  gap, _, _, _ = jax.jit(dwa.score)(rect, beside, fwd)
  straight = np.asarray(fwd)[:, 1] == 0.0
  assert np.all(np.asarray(gap)[straight] > 0)                # the wall alongside is clear
  circum = p.replace(robot_radius=math.hypot(p.half_length, p.half_width))
  _, mem = run(act, False, circum, beside)
  assert int(mem.mode) == dwa.ESCAPE                         # the circumscribed disc touches it
  # outline cost: 252 within the padded inscribed radius of the outline, decaying to inflation_radius
  r_ins = hy
  np.testing.assert_allclose(
      np.asarray(dwa.outline_cost(p, jnp.array([0.0, r_ins, r_ins + 0.02, p.inflation_radius + 0.01]))),
      [dwa.LETHAL_COST, dwa.LETHAL_COST, dwa.LETHAL_COST * math.exp(-p.cost_scaling_factor * 0.02), 0.0],
      rtol=1e-5)


def test_scan_points_use_angles_mount_and_range(params):
  # a 180-degree scanner starting at -90 degrees, mounted 0.1 m behind the centre
  p = params.replace(lidar_x=-0.1, lidar_y=0.05, obstacle_range=2.5)
  r = np.full(181, np.inf)
  r[90], r[0], r[180] = 1.0, 0.5, 3.0          # straight ahead, to the right, too far (left)
  sc = scan_of(r, angle_min=-math.pi / 2, increment=math.pi / 180)
  pts, valid = dwa.scan_points(p, sc)
  pts, valid = np.asarray(pts), np.asarray(valid)
  np.testing.assert_allclose(pts[90], [0.9, 0.05], atol=1e-6)
  np.testing.assert_allclose(pts[0], [-0.1, -0.45], atol=1e-6)
  assert valid[90] and valid[0] and not valid[180] and valid.sum() == 2


@JIT
def test_free_space_goal_aligned_arc(params, act, no_jit):
  tw, mem = run(act, no_jit, params, make_obs(goal=(3.0, 0.0)))
  assert int(mem.mode) == dwa.FORWARD
  np.testing.assert_allclose(tw, [params.max_vel_x, 0.0], atol=1e-6)
  tw, mem = run(act, no_jit, params, make_obs(goal=(2.0, 2.0)))
  assert int(mem.mode) == dwa.FORWARD and tw[0] > 0 and tw[1] > 0.1
  tw, mem = run(act, no_jit, params, make_obs(goal=(2.0, -2.0)))
  assert int(mem.mode) == dwa.FORWARD and tw[0] > 0 and tw[1] < -0.1


@JIT
def test_colliding_straight_arc_rejected(params, act, no_jit):
  # a 0.2 m wide pillar of returns 0.45 m straight ahead, the goal beyond it;
  # BARN's angular acceleration (20 rad/s^2) opens the whole turn-rate range
  p = params.replace(acc_lim_theta=20.0)
  pillar = [(0.45, y) for y in np.linspace(-0.1, 0.1, 5)]
  obs = make_obs(scan=scan_points(pillar, mount=(p.lidar_x, p.lidar_y)), goal=(3.0, 0.0))
  fwd, _, _, _ = dwa.samples(p, obs.odom, obs.goal, obs.twist)
  _, gap, _, _ = dwa.score(p, obs, fwd)
  fwd, gap = np.asarray(fwd), np.asarray(gap)
  straight = fwd[:, 1] == 0.0
  assert np.all(gap[straight & (fwd[:, 0] > 0.11)] <= 0)    # the faster straight arcs hit it
  tw, mem = run(act, no_jit, p, obs)
  assert int(mem.mode) == dwa.FORWARD and tw[0] > 0 and abs(tw[1]) > 0.3   # it steers around
  i = int(np.argmin(np.abs(fwd - tw).sum(-1)))
  assert gap[i] > 0                                         # on an admissible arc
  # with the TurtleBot3's own 3.2 rad/s^2 no arc clears it in time: it turns in place
  tw, mem = run(act, no_jit, params, obs)
  assert int(mem.mode) == dwa.ROTATE and tw[0] == 0.0
  # the same pillar beyond obstacle_range is ignored: full speed straight on
  tw, _ = run(act, no_jit, p.replace(obstacle_range=0.4), obs)
  np.testing.assert_allclose(tw, [p.max_vel_x, 0.0], atol=1e-6)


@JIT
def test_follows_path_that_bends_left(params, act, no_jit):
  goal = (3.0, 0.0)
  tw, _ = run(act, no_jit, params, make_obs(goal=goal, path=np.zeros((0, 2))))   # K = 0: straight line
  np.testing.assert_allclose(tw[1], 0.0, atol=1e-6)
  path = [(0.0, 0.0), (0.4, 0.5), (1.5, 1.0), (2.5, 0.5), (3.0, 0.0), (3.0, 0.0)]   # padded with the goal
  tw, mem = run(act, no_jit, params, make_obs(goal=goal, path=path))
  assert int(mem.mode) == dwa.FORWARD and tw[1] > 0.1
  mirrored = [(x, -y) for x, y in path]
  tw, _ = run(act, no_jit, params, make_obs(goal=goal, path=mirrored))
  assert tw[1] < -0.1


def test_path_and_local_goal_geometry():
  path = jnp.array([[0.0, 0.0], [4.0, 0.0], [4.0, 8.0], [4.0, 8.0]])
  # inside a 10 m window centred at the origin the path leaves through y = 5
  np.testing.assert_allclose(dwa.local_goal(path, jnp.zeros(2), 5.0, jnp.array([4.0, 8.0])), [4.0, 5.0], atol=1e-6)
  # all inside: the last point
  np.testing.assert_allclose(dwa.local_goal(path, jnp.array([2.0, 4.0]), 5.0, jnp.zeros(2)), [4.0, 8.0], atol=1e-6)
  # the first run that enters counts, the path's start outside the window skipped
  np.testing.assert_allclose(dwa.local_goal(path, jnp.array([4.0, 6.0]), 1.0, jnp.zeros(2)), [4.0, 7.0], atol=1e-6)
  # a segment crossing the window with both its ends outside counts
  np.testing.assert_allclose(dwa.local_goal(path, jnp.array([3.5, 4.0]), 1.0, jnp.zeros(2)), [4.0, 5.0], atol=1e-6)
  # never inside: the goal
  np.testing.assert_allclose(dwa.local_goal(path, jnp.array([20.0, 20.0]), 1.0, jnp.array([9.0, 9.0])), [9.0, 9.0])
  # the goal closes the plan (a plan stopping short still leads into the goal); no plan: start -> goal
  short = make_obs(goal=(3.0, 0.0), path=[(0.0, 0.0), (1.0, 0.0), (1.0, 0.0)])
  np.testing.assert_allclose(dwa.global_path(short), [[0, 0], [1, 0], [1, 0], [3, 0]])
  np.testing.assert_allclose(dwa.global_path(make_obs(goal=(3.0, 1.0))), [[0, 0], [3, 1]])
  np.testing.assert_allclose(dwa.global_path(make_obs(goal=(3.0, 1.0), path=np.zeros((0, 2)))), [[0, 0], [3, 1]])
  d = dwa.path_distance(path, jnp.array([[2.0, 1.0], [5.0, 4.0], [4.0, 9.0]]))
  np.testing.assert_allclose(d, [1.0, 1.0, 1.0], atol=1e-6)
  # the obstacle cost: lethal-1 at the footprint, decaying, 0 past inflation_radius
  p = dwa.Params(robot_radius=0.1, footprint_padding=0.1, inflation_radius=0.3, cost_scaling_factor=10.0)
  np.testing.assert_allclose(dwa.obstacle_cost(p, jnp.array([0.2, 0.25, 0.3, 0.31])),
                             [252.0, 252.0 * math.exp(-0.5), 252.0 * math.exp(-1.0), 0.0], rtol=1e-5)


@JIT
def test_rotates_in_place_toward_goal_behind(params, act, no_jit):
  tw, mem = run(act, no_jit, params, make_obs(goal=(-2.0, 0.5)))
  assert int(mem.mode) == dwa.ROTATE and tw[0] == 0.0 and tw[1] >= params.min_in_place_vel_theta - 1e-6
  assert bool(mem.rotating_left) and not bool(mem.rotating_right) and not bool(mem.stuck_left)
  tw, mem = run(act, no_jit, params, make_obs(goal=(-2.0, -0.5)))
  assert int(mem.mode) == dwa.ROTATE and tw[0] == 0.0 and tw[1] <= -params.min_in_place_vel_theta + 1e-6
  assert bool(mem.rotating_right) and not bool(mem.rotating_left)


@JIT
def test_oscillation_memory(params, act, no_jit):
  # rotating left twice sets stuck_left, which forbids turning right ...
  mem = dwa.init(params)
  for _ in range(2):
    tw, mem = run(act, no_jit, params, make_obs(goal=(-2.0, 0.5)), mem)
  assert bool(mem.stuck_left) and tw[1] > 0
  tw, mem = run(act, no_jit, params, make_obs(goal=(-2.0, -0.5)), mem)   # goal now on the right
  assert int(mem.mode) == dwa.ROTATE and tw[1] > 0
  # ... until the robot has moved more than oscillation_reset_dist from where it last rotated
  tw, mem = run(act, no_jit, params, make_obs(goal=(3.0, 0.0), odom=(0.04, 0.0, 0.0)), mem)
  assert int(mem.mode) == dwa.FORWARD and bool(mem.stuck_left)
  tw, mem = run(act, no_jit, params, make_obs(goal=(3.0, 0.0), odom=(0.06, 0.0, 0.0)), mem)
  assert int(mem.mode) == dwa.FORWARD and not bool(mem.stuck_left) and not bool(mem.rotating_left)
  tw, mem = run(act, no_jit, params, make_obs(goal=(-2.0, -0.5), odom=(0.06, 0.0, 0.0)), mem)
  assert int(mem.mode) == dwa.ROTATE and tw[1] < 0


@JIT
def test_no_admissible_arc_backs_off_then_escapes(params, act, no_jit):
  r_in = params.robot_radius + params.footprint_padding
  boxed = scan_points([(0.0, r_in - 0.02)], mount=(params.lidar_x, params.lidar_y))   # inside the padded disc
  pose = (0.0, 0.0, 0.0)
  tw, mem = run(act, no_jit, params, make_obs(scan=boxed, odom=pose))
  assert int(mem.mode) == dwa.ESCAPE and bool(mem.escaping)
  np.testing.assert_allclose(tw, [params.escape_vel, 0.0])
  np.testing.assert_allclose(mem.escape_pose, pose)
  # still boxed after a short back-off: keeps backing off, escape pose kept
  tw, mem = run(act, no_jit, params, make_obs(scan=boxed, odom=(-0.03, 0.0, 0.0)), mem)
  assert int(mem.mode) == dwa.ESCAPE and bool(mem.escaping)
  np.testing.assert_allclose(mem.escape_pose, pose)
  # free, but within escape_reset_dist: forward arcs are not tried, it rotates
  tw, mem = run(act, no_jit, params, make_obs(odom=(-0.05, 0.0, 0.0)), mem)
  assert int(mem.mode) == dwa.ROTATE and tw[0] == 0.0 and bool(mem.escaping)
  # past escape_reset_dist: escaping ends; the next step drives forward again
  tw, mem = run(act, no_jit, params, make_obs(odom=(-0.12, 0.0, 0.0)), mem)
  assert not bool(mem.escaping)
  tw, mem = run(act, no_jit, params, make_obs(odom=(-0.12, 0.0, 0.0)), mem)
  assert int(mem.mode) == dwa.FORWARD and tw[0] > 0
  # escaping also ends on turning more than escape_reset_theta
  _, mem = run(act, no_jit, params, make_obs(scan=boxed))
  _, mem = run(act, no_jit, params, make_obs(odom=(0.0, 0.0, 0.15)), mem)
  assert not bool(mem.escaping)


def test_vmap_over_params(params):
  batch = jax.tree.map(lambda *x: jnp.stack(x), params.replace(max_vel_x=0.22),
                       params.replace(max_vel_x=0.15), params.replace(pdist_scale=0.0, max_vel_x=0.2))
  mem = jax.vmap(dwa.init)(batch)
  obs = make_obs(goal=(3.0, 0.0))
  f = jax.vmap(dwa.act, in_axes=(0, 0, None))
  tw, mem = jax.jit(f)(batch, mem, obs)
  np.testing.assert_allclose(np.asarray(tw), [[0.22, 0.0], [0.15, 0.0], [0.2, 0.0]], atol=1e-6)
  assert mem.mode.shape == (3,)


@pytest.mark.parametrize("change, field", [
    (dict(min_vel_x=0.3, max_vel_x=0.2), "min_vel_x"),
    (dict(min_vel_theta=1.0, max_vel_theta=0.5), "min_vel_theta"),
    (dict(sim_time=0.0), "sim_time"),
    (dict(sim_period=0.0), "sim_period"),
    (dict(vx_samples=0), "vx_samples"),
    (dict(vtheta_samples=0), "vtheta_samples"),
    (dict(escape_vel=0.2), "escape_vel"),
    (dict(acc_lim_x=-1.0), "acc_lim_x"),
    (dict(footprint="square"), "footprint"),
    (dict(arc_samples=1), "arc_samples"),
])
def test_bad_params_one_line(params, burger, change, field):
  with pytest.raises(struct.ConfigError) as e:
    dwa.POLICY.check(params.replace(**change), burger)
  msg = str(e.value)
  assert "\n" not in msg and f"policy.{field}" in msg


def test_closed_loop_open_arena():
  import eval
  # 5 m to the goal at 0.22 m/s takes ~23 s: a 30 s limit
  r = eval.evaluate(scenario="open", policy="dwa", num_episodes=4, seed=0,
                    sets={"env.backend": "planar", "env.time_limit": 30})
  assert list(r.episodes["outcome_name"]) == ["success"] * 4
  assert r.summary["metrics"]["collisions"]["mean"] == 0.0


def test_reads_the_env_observation_path(params, act):
  """mjx_env's Observation: path (K, 2) followed; the default (0, 2) means none."""
  from mjx_env import Observation
  base = make_obs(goal=(3.0, 0.0))
  kw = dict(scan=base.scan, ranges=jnp.zeros((0,)), imu_yaw=jnp.float32(0.0), odom=base.odom,
            odom_distance=jnp.float32(0.0), goal=base.goal, twist=base.twist, time=jnp.float32(0.0))
  tw, _ = act(params, dwa.init(params), Observation(**kw))
  np.testing.assert_allclose(np.asarray(tw), [params.max_vel_x, 0.0], atol=1e-6)
  path = jnp.array([(0.0, 0.0), (0.4, 0.5), (1.5, 1.0), (2.5, 0.5), (3.0, 0.0), (3.0, 0.0)])
  tw, _ = act(params, dwa.init(params), Observation(path=path, **kw))
  assert float(tw[1]) > 0.1
