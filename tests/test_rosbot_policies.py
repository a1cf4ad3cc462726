"""rosbot_ranges ([003] action_controller.cpp) and lidar_regions ([004]
Obstacle_avoid.py) branch by branch on hand-made observations, the expected
(v, w) written out from the reports' code; each case jitted and under
jax.disable_jit, and all cases again as one vmapped batch. Then the
subsumption wrapper: unit cases, the registry, and subsumption(state_machine)
against state_machine in an open world with goals off to the side."""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mjx_env
import policies
from mjx_env import world as world_lib
from mjx_env.outcomes import SUCCESS
from mjx_env.observation import Observation
from mjx_env.scenarios import clutter
from mjx_env.sensors import LaserScan
from mjx_env.struct import ConfigError
from eval.pipeline import rollout
from policies import lidar_regions as lr
from policies import rosbot_ranges as rr
from policies import subsumption as sub

INF = math.inf
N_RAYS = 720


def obs_of(scan=None, ranges=(INF, INF, INF, INF), imu_yaw=0.0, odom=(0.0, 0.0, 0.0),
           goal=(5.0, 0.0), time=0.0, n_rays=N_RAYS, range_max=12.0):
  f = jnp.float32
  if scan is None:
    scan = np.full(n_rays, np.inf, np.float32)
  return Observation(
      scan=LaserScan(ranges=jnp.asarray(scan, f), angle_min=0.0, angle_increment=2 * math.pi / n_rays,
                     range_min=0.2, range_max=range_max),
      ranges=jnp.asarray(ranges, f), imu_yaw=jnp.asarray(imu_yaw, f), odom=jnp.asarray(odom, f),
      odom_distance=jnp.zeros((), f), goal=jnp.asarray(goal, f), twist=jnp.zeros((2,), f),
      time=jnp.asarray(time, f))


def stack(trees):
  return jax.tree.map(lambda *xs: jnp.stack(xs), *trees)


@pytest.fixture(scope="module", params=["jit", "nojit"])
def mode(request):
  return request.param


@pytest.fixture(scope="module")
def rr_jit():
  return jax.jit(rr.act)


@pytest.fixture(scope="module")
def lr_jit():
  return jax.jit(lr.act)


def call(jitted, fn, mode, *args):
  if mode == "jit":
    return jitted(*args)
  with jax.disable_jit():
    return fn(*args)


# ---- rosbot_ranges ---------------------------------------------------------
Y0 = math.radians(10.0)          # initial heading captured before each case
PREV = (0.123, -0.456)           # a previous command no rule produces

# id: (FL, FR, RL, RR, yaw - init [deg]) -> (v, w, branch)
RR_CASES = {
    # rule 1: both front >= 0.6
    "r1_straight": ((0.7, 0.9, INF, INF, 0.0), (0.35, 0.0, rr.STRAIGHT)),
    "r1_straight_inf_69deg": ((INF, INF, INF, INF, 69.0), (0.35, 0.0, rr.STRAIGHT)),
    "r1_straight_minus69deg": ((INF, 0.7, 0.1, 0.1, -69.0), (0.35, 0.0, rr.STRAIGHT)),
    "r1_reorient_right_71deg": ((INF, INF, INF, INF, 71.0), (0.25, -1.5, rr.REORIENT_RIGHT)),
    "r1_reorient_left_minus71deg": ((0.65, 0.75, INF, INF, -71.0), (0.25, 1.5, rr.REORIENT_LEFT)),
    # rule 2: a front sensor <= 0.2
    "r2_blocked_rl": ((0.1, 0.15, 0.1, INF, 0.0), (0.0, 0.0, rr.BLOCKED)),
    "r2_blocked_boundaries": ((0.2, 0.05, INF, 0.2, 0.0), (0.0, 0.0, rr.BLOCKED)),
    "r2_back": ((0.1, 0.1, 0.5, 0.5, 0.0), (-0.2, 0.0, rr.BACK)),
    "r2_back_rear_inf": ((0.15, 0.05, INF, INF, 90.0), (-0.2, 0.0, rr.BACK)),
    "r2_sharp_right": ((0.1, 0.5, INF, INF, 0.0), (0.05, -1.5, rr.SHARP_RIGHT)),
    "r2_sharp_left": ((INF, 0.15, INF, INF, 0.0), (0.05, 1.5, rr.SHARP_LEFT)),
    # rule 3: both front in (0.2, 0.6]
    "r3_big_right": ((0.3, 0.55, INF, INF, 0.0), (0.3, -1.0, rr.BIG_RIGHT)),
    "r3_big_left": ((0.58, 0.25, INF, INF, 0.0), (0.3, 1.0, rr.BIG_LEFT)),
    "r3_skid_left": ((0.4, 0.45, INF, INF, 0.0), (0.01, 1.5, rr.SKID_LEFT)),
    "r3_skid_left_diff_0.15": ((0.3, 0.45, INF, INF, 0.0), (0.01, 1.5, rr.SKID_LEFT)),
    # rules 4 and 5
    "r4_veer_right": ((0.4, 0.85, INF, INF, 0.0), (0.3, -1.0, rr.VEER_RIGHT)),
    "r4_veer_right_inf": ((0.5, INF, INF, INF, 0.0), (0.3, -1.0, rr.VEER_RIGHT)),
    "r5_veer_left": ((INF, 0.3, INF, INF, 0.0), (0.3, 1.0, rr.VEER_LEFT)),
    # a later matching rule overrides an earlier one (only at the 0.6 boundary)
    "override_r1_by_r3": ((0.6, 0.6, INF, INF, 0.0), (0.01, 1.5, rr.SKID_LEFT)),
    "override_r1_reorient_by_r3": ((0.6, 0.6, INF, INF, 80.0), (0.01, 1.5, rr.SKID_LEFT)),
    "override_r1_by_r4": ((0.6, 0.9, INF, INF, 0.0), (0.3, -1.0, rr.VEER_RIGHT)),
    "override_r1_reorient_by_r5": ((INF, 0.6, INF, INF, -80.0), (0.3, 1.0, rr.VEER_LEFT)),
    # no rule: the previous command is kept
    "none_fl_mid_fr_0.7": ((0.4, 0.7, INF, INF, 0.0), (PREV[0], PREV[1], rr.NONE)),
    "none_fr_mid_fl_0.7": ((0.7, 0.5, INF, INF, 90.0), (PREV[0], PREV[1], rr.NONE)),
    "none_fr_0.8_not_clear": ((0.4, 0.8, INF, INF, 0.0), (PREV[0], PREV[1], rr.NONE)),
}


def rr_case(case):
  (fl, fr, rl, rear_r, dyaw), _ = case
  obs = obs_of(ranges=(fl, fr, rl, rear_r), imu_yaw=Y0 + math.radians(dyaw))
  mem = rr.Memory(cmd=jnp.asarray(PREV, jnp.float32), init_yaw=jnp.asarray(Y0, jnp.float32),
                  started=jnp.asarray(True), branch=jnp.asarray(rr.NONE, jnp.int32))
  return mem, obs


@pytest.mark.parametrize("name", list(RR_CASES))
def test_rosbot_ranges_branch(name, mode, rr_jit):
  p = rr.Params()
  mem, obs = rr_case(RR_CASES[name])
  tw, m = call(rr_jit, rr.act, mode, p, mem, obs)
  v, w, branch = RR_CASES[name][1]
  np.testing.assert_allclose(np.asarray(tw), [v, w], atol=1e-6)
  assert rr.BRANCHES[int(m.branch)] == rr.BRANCHES[branch]
  np.testing.assert_allclose(np.asarray(m.cmd), [v, w], atol=1e-6)   # what set_vel holds next


def test_rosbot_ranges_vmapped_batch():
  cases = list(RR_CASES.values())
  mem, obs = stack([rr_case(c)[0] for c in cases]), stack([rr_case(c)[1] for c in cases])
  tw, m = jax.jit(jax.vmap(rr.act, in_axes=(None, 0, 0)))(rr.Params(), mem, obs)
  expect = np.array([c[1] for c in cases])
  np.testing.assert_allclose(np.asarray(tw), expect[:, :2], atol=1e-6)
  np.testing.assert_array_equal(np.asarray(m.branch), expect[:, 2].astype(int))


def test_rosbot_ranges_sequence(mode, rr_jit):
  """Initial heading captured at the first call, +-70 deg measured from it,
  commands kept when no rule fires (set_vel is a global)."""
  p = rr.Params()
  m = rr.init(p)
  run = lambda m, o: call(rr_jit, rr.act, mode, p, m, o)   # noqa: E731
  tw, m = run(m, obs_of(ranges=(0.4, 0.7, INF, INF), imu_yaw=1.0))   # no rule at the start
  np.testing.assert_allclose(np.asarray(tw), [0.0, 0.0])             # main(): set_vel = 0
  assert bool(m.started) and float(m.init_yaw) == pytest.approx(1.0)
  tw, m = run(m, obs_of(imu_yaw=1.0 + math.radians(75.0)))
  np.testing.assert_allclose(np.asarray(tw), [0.25, -1.5])
  assert float(m.init_yaw) == pytest.approx(1.0)                     # not re-captured
  tw, m = run(m, obs_of(ranges=(0.4, 0.7, INF, INF), imu_yaw=0.0))  # no rule: keep (0.25, -1.5)
  np.testing.assert_allclose(np.asarray(tw), [0.25, -1.5])
  assert int(m.branch) == rr.NONE
  tw, m = run(m, obs_of(imu_yaw=1.0 - math.radians(75.0)))
  np.testing.assert_allclose(np.asarray(tw), [0.25, 1.5])
  tw, m = run(m, obs_of(imu_yaw=1.0 - math.radians(65.0)))
  np.testing.assert_allclose(np.asarray(tw), [0.35, 0.0])


@pytest.mark.parametrize("init_deg,yaw_deg,wrap,expect", [
    (170.0, -170.0, True, (0.35, 0.0)),     # 20 deg to the left: inside +-70
    (170.0, -170.0, False, (0.25, 1.5)),    # raw degrees: -170 < 170 - 70
    (-170.0, 170.0, True, (0.35, 0.0)),
    (-170.0, 170.0, False, (0.25, -1.5)),   # raw: 170 > -170 + 70
    (0.0, 100.0, False, (0.25, -1.5)),      # away from the wrap both agree
    (0.0, 100.0, True, (0.25, -1.5)),
])
def test_rosbot_ranges_heading_wrap(init_deg, yaw_deg, wrap, expect):
  p = rr.Params(heading_wrap=wrap)
  m = rr.init(p)
  _, m = rr.act(p, m, obs_of(imu_yaw=math.radians(init_deg)))
  tw, _ = rr.act(p, m, obs_of(imu_yaw=math.radians(yaw_deg)))
  np.testing.assert_allclose(np.asarray(tw), expect, atol=1e-6)


def test_rosbot_ranges_params():
  from mjx_env import robots
  ros, tb3 = robots.get("rosbot2"), robots.get("turtlebot3_burger")
  for name in ("rosbot_ranges", "lidar_regions"):
    pol = policies.get(name)
    assert pol.needs_ranges
    pol.check(pol.default_params(ros), ros)
    with pytest.raises(ConfigError, match="needs range sensors"):
      pol.check(pol.default_params(ros), tb3)
  pol = policies.get("rosbot_ranges")
  p = pol.default_params(ros)
  assert (p.d_near, p.d_far, p.d_clear, p.heading_limit_deg) == (0.2, 0.6, 0.8, 70.0)
  with pytest.raises(ConfigError, match="d_near"):
    pol.check(p.replace(d_near=0.7), ros)
  with pytest.raises(ConfigError, match="heading_limit_deg"):
    pol.check(p.replace(heading_limit_deg=200.0), ros)


# ---- lidar_regions ---------------------------------------------------------
def scan_of(**regions):
  """720 rays of +inf, and one ray mid-way in each named region at its value."""
  s = np.full(N_RAYS, np.inf, np.float32)
  for name, val in regions.items():
    a, b = lr.SLICES_720[name]
    s[(a + b) // 2] = val
  return s


def goal_at(deg, dist=5.0):
  return (dist * math.cos(math.radians(deg)), dist * math.sin(math.radians(deg)))


T0 = 5.0
F, L, R, B, H, OL, OR = lr.FORWARD, lr.LEFT, lr.RIGHT, lr.BACK, lr.BACK_HOLD, lr.ORIENT_LEFT, lr.ORIENT_RIGHT
C = 0.31   # just clear of d = 0.3

# id: (regions, IR (FL, FR), goal, odom) -> (v, w, branch)
LR_CASES = {
    "forward_all_inf": ({}, (INF, INF), (5.0, 0.0), (0, 0, 0), (0.2, 0.0, F)),
    "forward_all_just_clear": (dict(front=C, fright=C, front2=C, fleft=C, left=C, right=C), (C, C),
                               (5.0, 0.0), (0, 0, 0), (0.2, 0.0, F)),
    "left_front_blocked": (dict(front=0.25), (INF, INF), (5.0, 0.0), (0, 0, 0), (0.0, 0.4, L)),
    "left_front2_at_d": (dict(front2=0.3), (INF, INF), (5.0, 0.0), (0, 0, 0), (0.0, 0.4, L)),
    "left_fright_blocked": (dict(fright=0.2), (INF, INF), (5.0, 0.0), (0, 0, 0), (0.0, 0.4, L)),
    "left_fleft_blocked": (dict(fleft=0.28), (INF, INF), (5.0, 0.0), (0, 0, 0), (0.0, 0.4, L)),
    "left_ir_fl_blocked": ({}, (0.25, INF), (5.0, 0.0), (0, 0, 0), (0.0, 0.4, L)),
    "left_ir_fr_blocked": ({}, (INF, 0.1), (5.0, 0.0), (0, 0, 0), (0.0, 0.4, L)),
    "right": (dict(front=0.25, left=0.2), (INF, INF), (5.0, 0.0), (0, 0, 0), (0.0, -0.4, R)),
    "right_ir_and_left": (dict(left=0.3), (0.2, 0.2), (5.0, 0.0), (0, 0, 0), (0.0, -0.4, R)),
    "back": (dict(front=0.25, left=0.2, right=0.29), (INF, INF), (5.0, 0.0), (0, 0, 0), (-0.1, 0.0, B)),
    "back_ir_only_front": (dict(left=0.1, right=0.1), (0.05, INF), goal_at(40), (0, 0, 0), (-0.1, 0.0, B)),
    # orientation correction toward the goal bearing (|e| > 5 deg, front/front2 > 1 m, sides > d)
    "orient_left_30": ({}, (INF, INF), goal_at(30), (0, 0, 0), (0.0, 0.2, OL)),
    "orient_right_30": ({}, (INF, INF), goal_at(-30), (0, 0, 0), (0.0, -0.2, OR)),
    "orient_within_tol_4": ({}, (INF, INF), goal_at(4), (0, 0, 0), (0.2, 0.0, F)),
    "orient_beyond_tol_6": ({}, (INF, INF), goal_at(6), (0, 0, 0), (0.0, 0.2, OL)),
    "orient_beyond_tol_minus6": ({}, (INF, INF), goal_at(-6), (0, 0, 0), (0.0, -0.2, OR)),
    "no_orient_front_0.9": (dict(front=0.9), (INF, INF), goal_at(30), (0, 0, 0), (0.2, 0.0, F)),
    "no_orient_front2_1.0": (dict(front2=1.0), (INF, INF), goal_at(30), (0, 0, 0), (0.2, 0.0, F)),
    "no_orient_left_at_d": (dict(left=0.3), (INF, INF), goal_at(30), (0, 0, 0), (0.2, 0.0, F)),
    "no_orient_right_at_d": (dict(right=0.3), (INF, INF), goal_at(30), (0, 0, 0), (0.2, 0.0, F)),
    "no_orient_fright": (dict(fright=0.25), (INF, INF), goal_at(-30), (0, 0, 0), (0.0, 0.4, L)),
    # rotate() never tests fleft (left twice) nor the IR: it overrides navigate's left turn
    "orient_over_left_turn_fleft": (dict(fleft=0.25), (INF, INF), goal_at(-30), (0, 0, 0),
                                    (0.0, -0.2, OR)),
    "orient_over_left_turn_ir": ({}, (INF, 0.2), goal_at(40), (0, 0, 0), (0.0, 0.2, OL)),
    # the bearing comes from the odometry pose
    "odom_facing_goal": ({}, (INF, INF), (1.0, 3.0), (1.0, 1.0, math.pi / 2), (0.2, 0.0, F)),
    "odom_goal_left": ({}, (INF, INF), (0.0, 1.0), (1.0, 1.0, math.pi / 2), (0.0, 0.2, OL)),
    "odom_goal_right": ({}, (INF, INF), (2.0, 1.0), (1.0, 1.0, math.pi / 2), (0.0, -0.2, OR)),
    "odom_unwrapped_yaw": ({}, (INF, INF), (5.0, 1.0), (0.0, 0.0, 4 * math.pi), (0.0, 0.2, OL)),
    "goal_behind_turns_left": ({}, (INF, INF), (-5.0, 0.0), (0, 0, 0), (0.0, 0.2, OL)),
}


def lr_case(case):
  regions, ir, goal, odom, _ = case
  obs = obs_of(scan=scan_of(**regions), ranges=(ir[0], ir[1], INF, INF), goal=goal, odom=odom, time=T0)
  mem = lr.Memory(back_until=jnp.asarray(-jnp.inf, jnp.float32), branch=jnp.asarray(F, jnp.int32))
  return mem, obs


@pytest.mark.parametrize("name", list(LR_CASES))
def test_lidar_regions_branch(name, mode, lr_jit):
  p = lr.Params()
  mem, obs = lr_case(LR_CASES[name])
  tw, m = call(lr_jit, lr.act, mode, p, mem, obs)
  v, w, branch = LR_CASES[name][-1]
  np.testing.assert_allclose(np.asarray(tw), [v, w], atol=1e-6)
  assert lr.BRANCHES[int(m.branch)] == lr.BRANCHES[branch]
  if branch == B:
    assert float(m.back_until) == pytest.approx(T0 + 1.0)
  else:
    assert float(m.back_until) == -np.inf


def test_lidar_regions_vmapped_batch():
  cases = list(LR_CASES.values())
  mem, obs = stack([lr_case(c)[0] for c in cases]), stack([lr_case(c)[1] for c in cases])
  tw, m = jax.jit(jax.vmap(lr.act, in_axes=(None, 0, 0)))(lr.Params(), mem, obs)
  expect = np.array([c[-1] for c in cases])
  np.testing.assert_allclose(np.asarray(tw), expect[:, :2], atol=1e-6)
  np.testing.assert_array_equal(np.asarray(m.branch), expect[:, 2].astype(int))


def test_lidar_regions_fleft_option():
  p = lr.Params(orient_check_fleft=True)
  mem, obs = lr_case(LR_CASES["orient_over_left_turn_fleft"])
  tw, m = jax.jit(lr.act)(p, mem, obs)
  np.testing.assert_allclose(np.asarray(tw), [0.0, 0.4])   # navigate()'s left turn stands
  assert int(m.branch) == L


def test_lidar_regions_slices_and_clip():
  """The report's slices, min over each, clipped at 12 (inf -> 12)."""
  reg = lr.regions(jnp.full(N_RAYS, jnp.inf))
  assert all(float(v) == 12.0 for v in reg.values())
  for idx, hit in [(0, {"front"}), (34, {"front"}), (35, set()), (36, {"fleft"}), (107, set()),
                   (108, {"left"}), (178, {"left"}), (179, set()), (300, set()), (539, {"right"}),
                   (609, {"right"}), (610, set()), (611, {"fright"}), (683, {"fright", "front2"}),
                   (718, {"front2"}), (719, set())]:
    s = np.full(N_RAYS, np.inf, np.float32)
    s[idx] = 0.5
    reg = {k: float(v) for k, v in lr.regions(jnp.asarray(s)).items()}
    assert {k for k, v in reg.items() if v == 0.5} == hit, idx
    assert all(v == 12.0 for k, v in reg.items() if k not in hit)
  s = np.full(N_RAYS, 15.0, np.float32)
  assert all(float(v) == 12.0 for v in lr.regions(jnp.asarray(s)).values())


def test_lidar_regions_regions_by_angle_on_a_partial_scan():
  """On the Jackal's 270 deg scan each region is the rays within the report's
  angles for it (its first to last ray, in degrees from forward); the
  full circle from 0 keeps the report's slices; a scan that misses part of
  the front half circle is refused, naming the region."""
  jackal = mjx_env.robots.get("jackal").lidar
  sl = lr.region_slices(jackal.num_rays, jackal.angle_min, jackal.angle_increment)
  ang = np.degrees(jackal.angles().astype(np.float64))
  for k, (lo, hi) in lr.region_angles().items():
    a, b = sl[k]
    inside = np.nonzero((ang >= lo - 1e-3) & (ang <= hi + 1e-3))[0]
    assert (a, b) == (inside[0], inside[-1] + 1), k
  assert lr.region_angles()["right"] == (-90.5, -55.5) and lr.region_angles()["left"] == (54.0, 89.0)
  assert lr.region_slices(720, 0.0, 2 * math.pi / 720) == lr.SLICES_720
  with pytest.raises(ConfigError, match=r"region right \(-90.5 to -55.5 deg\) lies outside the scan"):
    lr.region_slices(241, math.radians(-60.0), math.radians(0.5))


def jackal_obs(hit_deg=None, value=0.3, goal=(5.0, 0.0)):
  lid = mjx_env.robots.get("jackal").lidar
  s = np.full(lid.num_rays, np.inf, np.float32)
  if hit_deg is not None:
    s[int(np.argmin(np.abs(np.degrees(lid.angles()) - hit_deg)))] = value
  f = jnp.float32
  return Observation(
      scan=LaserScan(ranges=jnp.asarray(s), angle_min=lid.angle_min, angle_increment=lid.angle_increment,
                     range_min=lid.range_min, range_max=lid.range_max),
      ranges=jnp.zeros((0,), f), imu_yaw=jnp.zeros((), f), odom=jnp.zeros((3,), f),
      odom_distance=jnp.zeros((), f), goal=jnp.asarray(goal, f), twist=jnp.zeros((2,), f),
      time=jnp.asarray(T0, f))


@pytest.mark.parametrize("hit_deg, value, expect", [
    (None, 0.3, (0.2, 0.0, F)),        # nothing in range: forward
    (10.0, 0.4, (0.0, 0.4, L)),        # front inside d = 2.5 x 0.165 m: turn left
    (-30.0, 0.4, (0.0, 0.4, L)),       # fright
    (10.0, 0.42, (0.2, 0.0, F)),       # just outside the Jackal's d (0.4125 m)
    (120.0, 0.1, (0.2, 0.0, F)),       # behind the regions (ray at +120 deg): ignored
])
def test_lidar_regions_on_the_jackal_without_ir(hit_deg, value, expect, lr_jit):
  """The ROSbot's rules on the Jackal: regions by angle on its 270 deg scan,
  d in footprint radii, and the lidar alone (front_ir=false); the robot
  without range sensors is refused unless front_ir is off."""
  pol = policies.get("lidar_regions")
  jackal = mjx_env.robots.get("jackal")
  p = pol.default_params(jackal)
  assert p.d == pytest.approx(2.5 * 0.165) and pol.default_params(mjx_env.robots.get("rosbot2")).d == 0.3
  with pytest.raises(ConfigError, match="front_ir=false"):
    pol.check(p, jackal)
  p = p.replace(front_ir=False)
  pol.check(p, jackal)
  mem = lr.init(p)
  tw, m = lr_jit(p, mem, jackal_obs(hit_deg, value))
  np.testing.assert_allclose(np.asarray(tw), expect[:2], atol=1e-6)
  assert int(m.branch) == expect[2]


def test_lidar_regions_front_ir_off_ignores_the_ir(lr_jit):
  p = lr.Params(front_ir=False)
  mem, obs = lr_case(LR_CASES["left_ir_fl_blocked"])
  tw, m = lr_jit(p, mem, obs)
  np.testing.assert_allclose(np.asarray(tw), [0.2, 0.0])
  assert int(m.branch) == F


def test_lidar_regions_timed_back(mode, lr_jit):
  """The backward state lasts back_time (1.0 s = 10 control periods from the
  trigger), overrides everything meanwhile, then releases."""
  p = lr.Params()
  blocked = scan_of(front=0.25, left=0.2, right=0.2)
  clear = scan_of()
  t = lambda n: np.float32(n) * np.float32(0.01)   # noqa: E731  env time: steps * physics_dt
  m = lr.init(p)
  tw, m = call(lr_jit, lr.act, mode, p, m, obs_of(scan=blocked, time=t(200)))
  np.testing.assert_allclose(np.asarray(tw), [-0.1, 0.0])
  assert int(m.branch) == B and float(m.back_until) == pytest.approx(3.0)
  for n in range(210, 300, 10):   # clear scan, goal off to the side: still backing
    tw, m = call(lr_jit, lr.act, mode, p, m, obs_of(scan=clear, goal=goal_at(45), time=t(n)))
    np.testing.assert_allclose(np.asarray(tw), [-0.1, 0.0])
    assert int(m.branch) == H, n
  tw, m = call(lr_jit, lr.act, mode, p, m, obs_of(scan=clear, time=t(300)))
  np.testing.assert_allclose(np.asarray(tw), [0.2, 0.0])
  assert int(m.branch) == F
  # still blocked at the release: a new backward period starts there
  m = lr.init(p)
  _, m = call(lr_jit, lr.act, mode, p, m, obs_of(scan=blocked, time=t(200)))
  for n in range(210, 300, 10):
    _, m = call(lr_jit, lr.act, mode, p, m, obs_of(scan=blocked, time=t(n)))
    assert int(m.branch) == H
  tw, m = call(lr_jit, lr.act, mode, p, m, obs_of(scan=blocked, time=t(300)))
  assert int(m.branch) == B and float(m.back_until) == pytest.approx(4.0)
  # another duration
  p2 = p.replace(back_time=0.5)
  m = lr.init(p2)
  _, m = call(lr_jit, lr.act, mode, p2, m, obs_of(scan=blocked, time=t(200)))
  branches = []
  for n in range(210, 260, 10):
    _, m = call(lr_jit, lr.act, mode, p2, m, obs_of(scan=clear, time=t(n)))
    branches.append(int(m.branch))
  assert branches == [H, H, H, H, F]


# ---- subsumption -----------------------------------------------------------
def test_subsumption_registry_and_params():
  from mjx_env import robots
  tb3, ros = robots.get("turtlebot3_burger"), robots.get("rosbot2")
  pol = policies.get("subsumption(state_machine)")
  assert pol.name == "subsumption(state_machine)" and not pol.needs_ranges
  assert isinstance(pol, sub.WrapperPolicy) and pol.inner is policies.get("state_machine")
  assert policies.get("subsumption(state_machine)") is pol
  p = pol.default_params(tb3)
  assert p.inner.v_max == tb3.v_max and p.goal.k_heading == 1.5
  pol.check(p, tb3)
  with pytest.raises(ConfigError, match=r"policy\.inner\.r_stop"):
    pol.check(p.replace(inner=p.inner.replace(r_stop=0.9)), tb3)
  with pytest.raises(ConfigError, match=r"policy\.goal\.k_heading"):
    pol.check(p.replace(goal=p.goal.replace(k_heading=-1.0)), tb3)
  for inner in ("rosbot_ranges", "lidar_regions"):
    q = policies.get(f"subsumption({inner})")
    assert q.needs_ranges
    q.check(q.default_params(ros), ros)
    with pytest.raises(ConfigError, match="needs range sensors"):
      q.check(q.default_params(tb3), tb3)
  with pytest.raises(ConfigError, match="unknown policy"):
    policies.get("subsumption(nope)")


def tb3_obs(scan=None, goal=(5.0, 0.0)):
  return obs_of(scan=scan, ranges=(), goal=goal, n_rays=360, range_max=3.5)


def test_subsumption_state_machine_unit():
  pol = policies.get("subsumption(state_machine)")
  from mjx_env import robots
  p = pol.default_params(robots.get("turtlebot3_burger"))
  act = jax.jit(pol.act)
  # free space, goal 60 deg to the left: inner (0.22, 0), goal seeking saturates at 1.5
  tw, m = act(p, pol.init(p), tb3_obs(goal=goal_at(60)))
  np.testing.assert_allclose(np.asarray(tw), [0.22, 1.5], rtol=1e-6)
  assert bool(m.seeking)
  tw, m = act(p, pol.init(p), tb3_obs(goal=goal_at(-20)))
  np.testing.assert_allclose(np.asarray(tw), [0.22, -1.5 * math.radians(20)], rtol=1e-5)
  # an obstacle within r_safe: the inner state machine's command stands
  s = np.full(360, np.inf, np.float32)
  s[20] = 0.105 + 0.3
  tw_in, _ = jax.jit(policies.get("state_machine").act)(p.inner, pol.init(p).inner, tb3_obs(scan=s))
  tw, m = act(p, pol.init(p), tb3_obs(scan=s, goal=goal_at(60)))
  np.testing.assert_allclose(np.asarray(tw), np.asarray(tw_in))
  assert not bool(m.seeking) and float(tw[1]) < 0   # obstacle on the left: turns right
  # a sweep vmaps over inner and goal parameters together
  ps = jax.tree.map(lambda *x: jnp.stack(x), p, p.replace(goal=p.goal.replace(w_max=0.5),
                                                          inner=p.inner.replace(v_max=0.1)))
  tw, _ = jax.vmap(pol.act, in_axes=(0, None, None))(ps, pol.init(p), tb3_obs(goal=goal_at(60)))
  np.testing.assert_allclose(np.asarray(tw), [[0.22, 1.5], [0.1, 0.5]], rtol=1e-6)


def test_subsumption_reactive_head_on_is_not_idle():
  """reactive's default idle test: w == 0 alone is not enough (a head-on
  obstacle, phi = 0, has w = 0 but v < v_max)."""
  pol = policies.get("subsumption(reactive)")
  from mjx_env import robots
  p = pol.default_params(robots.get("turtlebot3_burger"))
  s = np.full(360, np.inf, np.float32)
  s[0] = 0.105 + 0.5   # dead ahead: r = 0.5 (1 - 0.4) = 0.3 < r_safe
  tw, m = jax.jit(pol.act)(p, pol.init(p), tb3_obs(scan=s, goal=goal_at(60)))
  assert float(tw[1]) == 0.0 and 0.0 < float(tw[0]) < 0.22 and not bool(m.seeking)
  tw, m = jax.jit(pol.act)(p, pol.init(p), tb3_obs(goal=goal_at(60)))
  np.testing.assert_allclose(np.asarray(tw), [0.22, 1.5], rtol=1e-6)


def test_subsumption_rosbot_units():
  from mjx_env import robots
  ros = robots.get("rosbot2")
  q = policies.get("subsumption(rosbot_ranges)")
  p = q.default_params(ros)
  act = jax.jit(q.act)
  tw, m = act(p, q.init(p), obs_of(goal=goal_at(-30)))              # rule 1: heading hold replaced
  np.testing.assert_allclose(np.asarray(tw), [0.35, -1.5 * math.radians(30)], rtol=1e-5)
  tw, m = act(p, q.init(p), obs_of(ranges=(0.4, 0.45, INF, INF), goal=goal_at(-30)))   # rule 3
  np.testing.assert_allclose(np.asarray(tw), [0.01, 1.5], rtol=1e-6)
  assert not bool(m.seeking)
  q = policies.get("subsumption(lidar_regions)")
  p = q.default_params(ros)
  act = jax.jit(q.act)
  tw, m = act(p, q.init(p), obs_of(goal=goal_at(3)))                 # forward branch
  np.testing.assert_allclose(np.asarray(tw), [0.2, 1.5 * math.radians(3)], rtol=1e-4)
  tw, m = act(p, q.init(p), obs_of(goal=goal_at(30)))                # rotate() is avoidance-side
  np.testing.assert_allclose(np.asarray(tw), [0.0, 0.2], atol=1e-6)
  assert not bool(m.seeking)


GOALS = np.array([[1.5, 1.0], [1.0, -1.5], [-1.0, 1.0], [0.5, 2.0]], np.float32)


@pytest.fixture(scope="module")
def open_env():
  sc = clutter.ClutterConfig(max_boxes=0, max_pillars=1, boxes_min=0, boxes_max=0,
                             pillars_min=0, pillars_max=1)
  return mjx_env.NavEnv("clutter", sc, mjx_env.EnvConfig(time_limit=20.0, stuck_time=3600.0,
                                                        backend="planar"))   # controller behaviour: the cheap compile


def open_worlds(env):
  """No walls; one far-away pillar (out of lidar range) keeps the clearance finite."""
  w = world_lib.empty(env.scenario_config.num_boxes, env.scenario_config.num_pillars)
  w = w.replace(pillar_valid=jnp.array([True]), pillar_pos=jnp.array([[40.0, -40.0]], jnp.float32),
                goal_radius=jnp.asarray(0.25, jnp.float32))
  return jax.vmap(lambda g: w.replace(goal=g))(jnp.asarray(GOALS))


def run_open(env, pol, params):
  _, step = rollout.episode_fn(env, pol)

  @jax.jit
  def run(worlds):
    def one(w):
      k = jax.random.PRNGKey(0)
      s, m = env.reset_world(w, k, k), pol.init(params)
      (s, m), _ = jax.lax.scan(lambda c, _: (step(params, *c), None), (s, m), None,
                               length=env.config.num_control_steps)
      return s.pipeline_state.episode.outcome, s.pipeline_state.physics.qpos[:2]
    return jax.vmap(one)(worlds)

  return jax.tree.map(np.asarray, run(open_worlds(env)))


def test_subsumption_reaches_side_goals_state_machine_does_not(open_env):
  sm = policies.get("state_machine")
  wrapped = policies.get("subsumption(state_machine)")
  out_sm, xy_sm = run_open(open_env, sm, sm.default_params(open_env.robot))
  out_sub, _ = run_open(open_env, wrapped, wrapped.default_params(open_env.robot))
  assert np.all(out_sub == SUCCESS), out_sub
  assert not np.any(out_sm == SUCCESS), out_sm
  np.testing.assert_allclose(xy_sm[:, 1], 0.0, atol=1e-4)   # straight along +x, 20 s
  assert np.all(xy_sm[:, 0] > 4.0)


def test_rosbot_ranges_in_the_env_veers_right_of_a_left_obstacle():
  """ROSbot with its real IR sensors: a pillar ahead-left is seen by FL only
  (0.2 < FL <= 0.6, FR no return) -> rule 4 (0.3, -1.0), it veers right, then
  rule 1 takes it straight past without touching the pillar."""
  sc = clutter.ClutterConfig(max_boxes=0, max_pillars=1, boxes_min=0, boxes_max=0,
                             pillars_min=0, pillars_max=1)
  env = mjx_env.NavEnv("clutter", sc, mjx_env.EnvConfig(robot="rosbot2", time_limit=3.0,
                                                        stuck_time=3600.0, backend="planar"))
  w = world_lib.empty(sc.num_boxes, sc.num_pillars).replace(
      pillar_valid=jnp.array([True]), pillar_pos=jnp.array([[0.75, 0.15]], jnp.float32),
      pillar_radius=jnp.array([0.1], jnp.float32), goal=jnp.array([50.0, 0.0], jnp.float32))
  pol = policies.get("rosbot_ranges")
  p = pol.default_params(env.robot)
  _, step = rollout.episode_fn(env, pol)

  @jax.jit
  def run():
    k = jax.random.PRNGKey(0)
    s, m = env.reset_world(w, k, k), pol.init(p)
    first = s.pipeline_state.observation.ranges

    def body(c, _):
      s, m = step(p, *c)
      return (s, m), (m.branch, s.pipeline_state.physics.qpos[2])
    (s, m), (branch, yaw) = jax.lax.scan(body, (s, m), None, length=env.config.num_control_steps)
    return first, branch, yaw, s.pipeline_state.episode, s.pipeline_state.physics.qpos[:2]

  first, branch, yaw, ep, xy = jax.tree.map(np.asarray, run())
  assert 0.2 < first[rr.FL] <= 0.6 and np.isinf(first[rr.FR]), first
  assert branch[0] == rr.VEER_RIGHT
  assert yaw.min() < -0.1                               # turned right, away from the pillar
  assert rr.STRAIGHT in branch[1:]
  assert not ep.collided and ep.min_clearance > 0.0
  assert xy[0] > 0.9                                    # drove on past the pillar
