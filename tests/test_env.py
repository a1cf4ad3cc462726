"""Kinematics of the drive and the outcome logic, on hand-made worlds."""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mjx_env
from mjx_state import state_only
from mjx_env import world as world_lib
from mjx_env.outcomes import COLLISION, STUCK, SUCCESS, TIMEOUT


def _env(**kw):
  cfg = mjx_env.EnvConfig(**kw)
  from mjx_env.scenarios import clutter
  sc = clutter.ClutterConfig(max_boxes=0, max_pillars=1, boxes_min=0, boxes_max=0,
                             pillars_min=0, pillars_max=1)
  env = mjx_env.NavEnv("clutter", sc, cfg)
  return env


@pytest.fixture(scope="module")
def small_env():
  """4 box slots (the walls' slots; worlds are built by hand here), 1 pillar."""
  return _env(time_limit=12.0, stuck_time=3.0)


@pytest.fixture(scope="module")
def fns(small_env):
  env = small_env
  reset = jax.jit(lambda w: env.reset_world(w, jax.random.PRNGKey(0), jax.random.PRNGKey(1)))
  step = jax.jit(env.step)
  return reset, step


def _worldfor(env, **kw):
  """An empty world (all slots parked), robot at the origin facing +x, goal far away."""
  kw = {"goal": [50.0, 0.0], **kw}
  w = world_lib.empty(env.scenario_config.num_boxes, env.scenario_config.num_pillars)
  return w.replace(**{k: jnp.asarray(v, jnp.float32) if k not in ("goal_is_line",) else jnp.asarray(v)
                      for k, v in kw.items()})


def _unicycle(v_cmd, w_cmd, robot, dt, n):
  """Exact integration (arcs) of the acceleration-limited twist profile."""
  x = y = th = 0.0
  v = w = 0.0
  out = []
  for _ in range(n):
    v += float(np.clip(v_cmd - v, -robot.a_max * dt, robot.a_max * dt))
    w += float(np.clip(w_cmd - w, -robot.alpha_max * dt, robot.alpha_max * dt))
    if abs(w) < 1e-12:
      x += v * dt * math.cos(th)
      y += v * dt * math.sin(th)
    else:
      x += v / w * (math.sin(th + w * dt) - math.sin(th))
      y += -v / w * (math.cos(th + w * dt) - math.cos(th))
    th += w * dt
    out.append((x, y, th))
  return np.array(out)


@pytest.mark.parametrize("v,w", [(0.2, 0.0), (0.2, 0.5), (0.1, -1.5), (0.22, 2.84)])
def test_open_field_matches_unicycle(small_env, fns, v, w):
  """10 s of a constant twist in an empty world: x' = v cos th, y' = v sin th,
  th' = w. The drive's velocity servo is deadbeat and uses the midpoint
  heading, so each physics step is the exact chord of the arc; what remains is
  float32 rounding of the accumulated state, at most ~n ulp(|q|) / 2 after n
  steps: 1e-4 absolute plus 2e-5 relative (the heading reaches 15 rad)."""
  env = small_env
  reset, step = fns
  s = reset(_worldfor(env, goal=[50.0, 0.0]))
  poses = []
  for _ in range(100):  # 100 control steps x 10 physics steps = 10 s
    s = step(s, jnp.array([v, w]))
    poses.append(np.asarray(s.pipeline_state.physics.qpos[:3]))
  ref = _unicycle(v, w, env.robot, env.config.physics_dt, 1000)[9::10]
  poses = np.array(poses)
  np.testing.assert_allclose(poses[:, :2], ref[:, :2], atol=1e-4, rtol=2e-5)
  np.testing.assert_allclose(poses[:, 2], ref[:, 2], atol=1e-4, rtol=2e-5)
  np.testing.assert_allclose(s.pipeline_state.twist, [v, w], atol=1e-6)
  # Odometry (noise-free) agrees with the true motion, expressed from the start pose.
  np.testing.assert_allclose(s.pipeline_state.odom[:2], poses[-1, :2], atol=2e-3)


def test_velocity_and_acceleration_limits(small_env, fns):
  env = small_env
  reset, step = fns
  s = reset(_worldfor(env))
  s = step(s, jnp.array([5.0, -9.0]))
  tw = np.asarray(s.pipeline_state.twist)
  dt, k = env.config.physics_dt, env.config.substeps
  np.testing.assert_allclose(tw, [min(env.robot.v_max, k * dt * env.robot.a_max),
                                  -min(env.robot.w_max, k * dt * env.robot.alpha_max)], rtol=1e-5)
  for _ in range(9):   # w_max / alpha_max = 0.89 s
    s = step(s, jnp.array([5.0, -9.0]))
  np.testing.assert_allclose(s.pipeline_state.twist, [env.robot.v_max, -env.robot.w_max], rtol=1e-6)


def test_wall_stops_the_body(small_env, fns):
  """Driving into a wall: MJX contact stops the body at the footprint, counted
  as one collision onset, and the episode's outcome is collision; in contact,
  the step depends on the state alone."""
  env = small_env
  reset, step = fns
  w = _worldfor(env)
  w = w.replace(box_pos=w.box_pos.at[0].set(jnp.array([1.0, 0.0])),
                box_pos_to=w.box_pos.at[0].set(jnp.array([1.0, 0.0])),
                box_half=w.box_half.at[0].set(jnp.array([0.05, 1.0])),
                box_valid=w.box_valid.at[0].set(True))
  s = reset(w)
  push = jnp.array([0.22, 0.0])
  for _ in range(50):
    s = step(s, push)
  # Pressed against the wall, the episode still running, the step reads the
  # state alone (mj_getState's integration state), not what the last forward
  # left in the data: from the state in fresh data, the same compiled step
  # gives the same bits. The rollouts rely on it (their reset skips the
  # forward: Drive.init).
  d = s.pipeline_state.physics
  fresh = jax.tree.map(lambda x: jnp.asarray(np.asarray(x)),   # uncommitted, as d: one program
                       state_only(env.drive.model, d))
  assert not bool(s.pipeline_state.episode.done)
  assert np.any(np.asarray(d.qfrc_constraint) != 0) and not np.any(np.asarray(fresh.qfrc_constraint))
  compiled = step._cache_size()
  jax.tree.map(np.testing.assert_array_equal,
               step(s.replace(pipeline_state=s.pipeline_state.replace(physics=fresh)), push), step(s, push))
  assert step._cache_size() == compiled
  for _ in range(30):
    s = step(s, push)
  ep = s.pipeline_state.episode
  x = float(s.pipeline_state.physics.qpos[0])
  assert 0.95 - env.robot.radius - 0.01 < x < 0.95 - env.robot.radius + 0.005
  assert int(ep.collisions) == 1 and bool(ep.collided)
  assert float(ep.min_clearance) < 0.0
  for _ in range(40):   # pushing on: stuck after stuck_time, outcome stays collision
    s = step(s, jnp.array([0.22, 0.0]))
  ep = s.pipeline_state.episode
  assert bool(ep.done) and int(ep.outcome) == COLLISION


def test_collision_just_before_goal_is_collision(small_env, fns):
  """A graze on a pillar right before the goal: the goal is reached, but the
  outcome is collision (collision > success)."""
  env = small_env
  reset, step = fns
  r = env.robot.radius
  w = _worldfor(env, goal=[1.0, 0.0], goal_radius=0.05,
                pillar_pos=[[0.9, r + 0.05 - 0.002]], pillar_radius=[0.05])
  w = w.replace(pillar_valid=jnp.array([True]))
  s = reset(w)
  for _ in range(80):
    s = step(s, jnp.array([0.22, 0.0]))
  ep = s.pipeline_state.episode
  assert bool(ep.done)
  assert np.isfinite(float(ep.success_time)), "the goal was reached"
  assert float(ep.first_collision_time) < float(ep.success_time)
  assert int(ep.outcome) == COLLISION


def test_success_and_timeout_at_the_limit():
  """Reaching the goal on the very last physics step is success; one step
  later is timeout, and the episode then lasts exactly the time limit. (The
  outcome logic is the environment's, shared by both backends: the planar one
  keeps the three compiles here short.)"""
  probe = _env(time_limit=5.0, control_period=0.01, stuck_time=100.0, backend="planar")
  reset = jax.jit(lambda w: probe.reset_world(w, jax.random.PRNGKey(0), jax.random.PRNGKey(1)))
  w = _worldfor(probe, goal=[0.5, 0.0], goal_is_line=True)
  s = reset(w)
  step = jax.jit(probe.step)
  while not bool(s.pipeline_state.episode.done):
    s = step(s, jnp.array([0.2, 0.0]))
  ep = s.pipeline_state.episode
  assert int(ep.outcome) == SUCCESS
  j = int(ep.steps)                      # physics step that reached the line
  dt = probe.config.physics_dt
  for limit, outcome in ((j * dt, SUCCESS), ((j - 1) * dt, TIMEOUT)):
    env = _env(time_limit=round(limit, 6), control_period=0.01, stuck_time=100.0, backend="planar")
    s = jax.jit(lambda w: env.reset_world(w, jax.random.PRNGKey(0), jax.random.PRNGKey(1)))(w)
    st = jax.jit(env.step)
    for _ in range(env.config.num_control_steps):
      s = st(s, jnp.array([0.2, 0.0]))
    ep = s.pipeline_state.episode
    assert bool(ep.done) and int(ep.outcome) == outcome, (limit, int(ep.outcome))
    if outcome == TIMEOUT:
      np.testing.assert_allclose(float(ep.end_time), limit, atol=1e-5)
      assert int(ep.steps) == j - 1


def test_stuck(small_env, fns):
  env = small_env
  reset, step = fns
  s = reset(_worldfor(env))
  n = 0
  while not bool(s.pipeline_state.episode.done):
    s = step(s, jnp.array([0.0, 1.0]))   # spinning in place makes no progress
    n += 1
  ep = s.pipeline_state.episode
  assert int(ep.outcome) == STUCK
  np.testing.assert_allclose(float(ep.end_time), env.config.stuck_time, atol=env.config.control_period + 1e-6)
  # A finished episode is frozen.
  s2 = step(s, jnp.array([0.2, 0.0]))
  np.testing.assert_array_equal(s2.pipeline_state.physics.qpos, s.pipeline_state.physics.qpos)
  assert float(s2.reward) == 0.0


def test_brax_env_interface():
  """An evaluation's imports leave brax out (most of a second of a command's
  start), and a planar environment mujoco.mjx too; a NavEnv made once brax is
  imported is a brax Env all the same, and brax's wrappers run on it."""
  import os
  import subprocess
  import sys
  root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
  code = ("import sys, eval.cli, eval.pipeline.evaluation, eval.stats.metrics, mjx_env, policies; "
          "mjx_env.make('clutter', config=mjx_env.EnvConfig(backend='planar')); "
          "planar_mjx = 'mujoco.mjx' in sys.modules; mjx_env.make('clutter'); "
          "print(planar_mjx, 'mujoco.mjx' in sys.modules, sorted(m for m in sys.modules if m.split('.')[0] == 'brax'))")
  out = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True, timeout=300,
                       env=dict(os.environ, PYTHONPATH=root))
  assert out.returncode == 0 and out.stdout.strip().splitlines()[-1] == "False True []", out.stdout + out.stderr
  from brax.envs import base
  env = mjx_env.make("clutter", config=mjx_env.EnvConfig(backend="planar"))
  assert isinstance(env, base.Env) and env.unwrapped is env
  s = jax.jit(env.reset)(jax.random.PRNGKey(3))
  assert s.obs.shape == (env.observation_size,) and env.action_size == 2
  from brax.envs.wrappers import training
  wrapped = training.wrap(env, episode_length=20, action_repeat=1)
  ws = jax.jit(wrapped.reset)(jax.random.split(jax.random.PRNGKey(0), 2))
  ws = jax.jit(wrapped.step)(ws, jnp.zeros((2, 2)))
  assert ws.obs.shape == (2, env.observation_size)
  assert np.all(np.isfinite(np.asarray(ws.obs)))


def test_solver_iterations_reach_the_model():
  """env.solver_iterations is the MJX solver's cap (docs: BENCHMARKS.md,
  coarser physics); the default stays 8."""
  assert _env().drive.mj_model.opt.iterations == 8
  env = _env(solver_iterations=2)
  assert env.drive.mj_model.opt.iterations == 2 and int(env.drive.model.opt.iterations) == 2


def _row_of_boxes():
  """Six boxes in a row along +x (the nearest 0.3 m ahead of the robot's
  edge), two pillars, one far and one at the side; the robot at the origin."""
  w = world_lib.empty(6, 2)
  xs = jnp.array([4.0, 0.6, 3.0, 8.0, 1.6, 20.0])
  return w.replace(box_pos=jnp.stack([xs, jnp.zeros(6)], -1), box_half=jnp.full((6, 2), 0.2),
                   box_valid=jnp.array([True, True, True, True, True, False]),
                   pillar_pos=jnp.array([[9.0, 0.0], [0.0, 0.7]]), pillar_radius=jnp.full((2,), 0.1),
                   pillar_valid=jnp.ones((2,), bool), goal=jnp.array([50.0, 0.0]))


def test_nearest_obstacles_keeps_the_closest_slots_with_all_their_fields():
  from mjx_env.obstacle_slots import nearest_obstacles, slot_counts
  w = _row_of_boxes()
  near = nearest_obstacles(w, jnp.zeros(2), 0.0, 2, 1)
  np.testing.assert_allclose(np.asarray(near.box_pos[:, 0]), [0.6, 1.6])
  np.testing.assert_allclose(np.asarray(near.pillar_pos), [[0.0, 0.7]])
  assert near.box_move_t0.shape == (2,) and near.box_valid.all()
  # A moving box ranks by where it is at t, and keeps its motion.
  w2 = w.replace(box_pos_to=w.box_pos.at[3].set([0.3, 0.0]), box_move_t0=w.box_move_t0.at[3].set(0.0),
                 box_move_time=w.box_move_time.at[3].set(1.0))
  later = nearest_obstacles(w2, jnp.zeros(2), 1.0, 1, 1)
  np.testing.assert_allclose(np.asarray(world_lib.box_pos_at(later, 1.0)), [[0.3, 0.0]], atol=1e-6)
  # Unused slots rank last; counts never exceed the world's; 0 keeps every slot.
  assert not nearest_obstacles(w, jnp.zeros(2), 0.0, 6, 2).box_valid[-1]
  assert slot_counts(6, 2, 4) == (4, 2) and slot_counts(6, 2, 0) == (6, 2)
  assert nearest_obstacles(w, jnp.zeros(2), 0.0, 6, 2) is w


def test_contact_slots_give_the_contacts_of_every_slot():
  """With 2 box and 2 pillar slots filled each physics step by the nearest
  obstacles, a robot driven into the row of boxes stops against the first
  exactly where the model of every slot stops it."""
  from mjx_env.kinematic_drive import KinematicDrive
  from mjx_env import robots
  robot = robots.get("turtlebot3_burger")
  w = _row_of_boxes()
  poses = {}
  for k in (0, 2):
    drive = KinematicDrive(robot, 6, 2, 0.01, contact_slots=k)
    assert len(drive._ids[0]) == (6 if k == 0 else 2)

    @jax.jit
    def run(w):
      def body(d, i):
        return drive.step(w, d, jnp.array([robot.v_max, 0.0]), (i + 1) * 0.01), None
      d, _ = jax.lax.scan(body, drive.init(w, forward=False), jnp.arange(250))
      return drive.pose(d)
    poses[k] = np.asarray(run(w))
  # 0.22 m/s for 2.5 s would reach x = 0.55; the box face at 0.4 stops the footprint first.
  assert poses[0][0] < 0.4 - robot.radius + 0.02
  np.testing.assert_allclose(poses[2], poses[0], atol=1e-5)


def test_contact_slots_default_to_four_on_mjx_only():
  """A user who sets nothing gets 4 box and 4 pillar slots on the MJX
  kinematic drive; the planar backend and the wheeled drive, which test
  every obstacle, take the default (and 0) but refuse another count."""
  from mjx_env import ConfigError, EnvConfig
  from mjx_env.drives import make_drive
  from mjx_env import robots
  assert EnvConfig().contact_slots == 4
  robot = robots.get("turtlebot3_burger")
  c = EnvConfig()
  drive = make_drive(robot, 6, 6, c.drive, c.backend, c.physics_dt, c.solver_iterations, c.contact_slots)
  assert (len(drive._ids[0]), len(drive._ids[1])) == (4, 4)
  for backend, drive_kind in (("planar", "kinematic"), ("mjx", "wheeled")):
    for k in (0, 4):
      EnvConfig(backend=backend, drive=drive_kind, contact_slots=k).check()
    with pytest.raises(ConfigError, match="contact_slots=8"):
      EnvConfig(backend=backend, drive=drive_kind, contact_slots=8).check()
