"""The navigation environment: pure reset(key) / step(state, action).

One `step` is one control period: the command is held for k physics steps
(k = control_period / physics_dt), after which the sensors are read at the
robot's current pose. Episode bookkeeping (outcome, clearances, path length,
...) is updated at every physics step inside the environment, so a rollout
needs no trajectory storage to produce its per-episode record.

Outcomes, in priority order (the first that applies is the episode's):
  numerical_failure > collision > success > stuck > timeout
An episode ends at success, stuck, timeout, a non-finite state, or (with
terminate_on_collision) its first contact; a finished episode is frozen.
The class is a brax `Env`: its State has pipeline_state / obs / reward / done
/ metrics / info, and brax's wrappers and trainers run on it.
"""
from __future__ import annotations

import abc

import jax
import jax.numpy as jnp

try:  # brax is pinned and installed; only its Env / State types are used here
  from brax.envs import base as brax_base
except ImportError:  # pragma: no cover - a host without brax still runs evaluations
  brax_base = None

from mjx_env import geometry, robots, scenarios, struct
from mjx_env import world as world_lib
from mjx_env.kinematic_drive import KinematicDrive, limit_twist
from mjx_env.planar_drive import PlanarDrive
from mjx_env.wheeled_drive import WheeledDrive
from mjx_env.sensors import LaserScan, LidarNoise, lidar, range_sensors
from mjx_env.world import World

OUTCOMES = ("numerical_failure", "collision", "success", "stuck", "timeout")
NUMERICAL_FAILURE, COLLISION, SUCCESS, STUCK, TIMEOUT = range(5)
RUNNING = -1

P, S = struct.param, struct.static


@struct.dataclass
class EnvConfig:
  robot: str = S("turtlebot3_burger", choices=robots.ROBOTS, doc="robot preset")
  robot_asset: str = S("", doc="MJCF file replacing the preset's (same body/geom/site names)")
  drive: str = S("kinematic", choices=("kinematic", "wheeled"),
                 doc="kinematic (planar base tracking the twist) or wheeled (MJX dynamics, docs/wheeled.md)")
  backend: str = S("mjx", choices=("mjx", "planar"),
                   doc="physics: MJX (reference) or the plain-JAX planar backend (kinematic drive)")
  physics_dt: float = S(0.01, lo=1e-4, hi=0.05, doc="physics step [s]")
  solver_iterations: int = S(8, lo=1, hi=100,
                             doc="MJX constraint solver iterations (kinematic drive on the mjx backend)")
  control_period: float = S(0.1, lo=1e-3, hi=10.0, doc="sense-and-act period [s], a multiple of physics_dt")
  time_limit: float = S(60.0, lo=0.1, hi=3600.0, doc="episode time limit [s]")
  terminate_on_collision: bool = S(False, doc="end the episode at the first contact")
  stuck_speed: float = P(0.02, lo=0.0, hi=10.0, doc="stuck: average speed below this ...[m/s]")
  stuck_time: float = P(10.0, lo=0.1, hi=3600.0, doc="... over this long [s]")
  lidar_sigma_abs: float = P(0.0, lo=0.0, hi=1.0, doc="lidar range noise, absolute [m]")
  lidar_sigma_rel: float = P(0.0, lo=0.0, hi=1.0, doc="lidar range noise, proportional [-]")
  lidar_dropout: float = P(0.0, lo=0.0, hi=1.0, doc="probability a ray returns nothing")
  lidar_angle_offset: float = P(0.0, lo=0.0, hi=0.5, doc="per-world mounting yaw error ~ U(-a, a) [rad]")
  odom_sigma_dist: float = P(0.0, lo=0.0, hi=1.0, doc="odometry: relative error per step of distance [-]")
  odom_sigma_yaw: float = P(0.0, lo=0.0, hi=1.0, doc="odometry: relative error per step of rotation [-]")
  imu_sigma_yaw: float = P(0.0, lo=0.0, hi=1.0, doc="IMU yaw white noise [rad]")
  imu_drift: float = P(0.0, lo=0.0, hi=1.0, doc="IMU yaw drift rate per world ~ N(0, d) [rad/s]")

  @property
  def substeps(self) -> int:
    return int(round(self.control_period / self.physics_dt))

  @property
  def num_physics_steps(self) -> int:
    return int(round(self.time_limit / self.physics_dt))

  @property
  def num_control_steps(self) -> int:
    """Control steps that cover the time limit (the rollout's scan length)."""
    return -(-self.num_physics_steps // self.substeps)

  def check(self, prefix="env."):
    struct.validate(self, prefix)
    robots.get(self.robot, self.robot_asset)   # a bad asset fails here, before any compile
    k = self.control_period / self.physics_dt
    struct.require(not (self.drive == "wheeled" and self.backend == "planar"),
                   f"{prefix}drive=wheeled needs {prefix}backend=mjx (the planar backend is kinematic)")
    struct.require(self.solver_iterations == 8 or (self.drive == "kinematic" and self.backend == "mjx"),
                   f"{prefix}solver_iterations applies to the kinematic drive on the mjx backend only "
                   f"(the planar backend has no solver; the wheeled drive fixes its own)")
    struct.require(abs(k - round(k)) < 1e-6 and round(k) >= 1,
                   f"{prefix}control_period={self.control_period} must be a positive multiple of "
                   f"{prefix}physics_dt={self.physics_dt}")


@struct.dataclass
class Observation:
  """What a controller sees each control step (robot frame unless noted)."""
  scan: LaserScan            # lidar, ranges (num_rays,)
  ranges: jax.Array          # (S,) range sensors in RobotSpec.ranges.names order; (0,) if none
  imu_yaw: jax.Array         # () heading [rad] in the world frame, wrapped
  odom: jax.Array            # (3,) x, y, yaw in the odometry frame (start pose = origin)
  odom_distance: jax.Array   # () travelled distance by odometry [m]
  goal: jax.Array            # (2,) goal in the odometry frame [m]
  twist: jax.Array           # (2,) current v [m/s], w [rad/s]
  time: jax.Array            # () [s]


@struct.dataclass
class Episode:
  """Running per-episode record (all scalars)."""
  steps: jax.Array            # int32 physics steps taken (time = steps * physics_dt, no drift)
  time: jax.Array
  done: jax.Array
  outcome: jax.Array          # int32, RUNNING until done
  end_time: jax.Array         # [s] when it ended
  success_time: jax.Array     # [s] first time the goal was reached, nan if never
  collided: jax.Array         # bool, sticky
  collisions: jax.Array       # int32, contact onsets
  in_contact: jax.Array
  first_collision_time: jax.Array
  min_clearance: jax.Array    # [m] footprint to nearest obstacle surface
  path_length: jax.Array      # [m] true distance travelled
  w_sign_flips: jax.Array     # int32, sign reversals of the commanded turn rate
  last_w_sign: jax.Array
  stuck_anchor: jax.Array     # (2,)
  stuck_since: jax.Array
  escaped: jax.Array          # bool: left the trap region (if the world has one)
  escape_time: jax.Array
  nonfinite: jax.Array        # bool


@struct.dataclass
class SimState:
  world: World
  physics: object             # mjx.Data
  twist: jax.Array            # (2,) applied (limited) twist
  noise: LidarNoise
  imu_bias_rate: jax.Array    # () [rad/s]
  odom: jax.Array             # (3,)
  odom_distance: jax.Array
  key: jax.Array
  observation: Observation
  episode: Episode


if brax_base is None:  # pragma: no cover
  @struct.dataclass
  class _State:
    """brax.envs.base.State's fields."""
    pipeline_state: object
    obs: jax.Array
    reward: jax.Array
    done: jax.Array
    metrics: dict
    info: dict

  class _Env(abc.ABC):
    pass

  class brax_base:  # noqa: N801 - stands in for the brax module
    State, Env = _State, _Env


def _tree_where(c, a, b):
  return jax.tree.map(lambda x, y: jnp.where(c, x, y), a, b)


def _all_finite(tree) -> jax.Array:
  leaves = [jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree)
            if jnp.issubdtype(x.dtype, jnp.floating)]
  return jnp.all(jnp.stack(leaves))


class NavEnv(brax_base.Env):
  """Differential-drive navigation in one scenario. Action: twist (v, w) in
  m/s and rad/s (or in [-1, 1]^2 with normalize_action, for learning)."""

  def __init__(self, scenario: str = "clutter", scenario_config=None,
               config: EnvConfig | None = None, normalize_action: bool = False,
               obs_bins: int = 36):
    cfg_cls, gen = scenarios.get(scenario)
    self.scenario = scenario
    self.scenario_config = cfg_cls() if scenario_config is None else scenario_config
    self.config = EnvConfig() if config is None else config
    self.scenario_config.check()
    self.config.check()
    self.robot = robots.get(self.config.robot, self.config.robot_asset)
    self._generate = gen
    self.normalize_action = normalize_action
    self.obs_bins = obs_bins
    sc = self.scenario_config
    args = (self.robot, sc.num_boxes, sc.num_pillars, self.config.physics_dt)
    if self.config.drive == "wheeled":
      self.drive = WheeledDrive(*args)
    elif self.config.backend == "planar":
      self.drive = PlanarDrive(*args)
    else:
      self.drive = KinematicDrive(*args, iterations=self.config.solver_iterations)

  # ---- brax Env interface -------------------------------------------------
  @property
  def observation_size(self) -> int:
    return self.obs_bins + 5 + self.robot.num_ranges

  @property
  def action_size(self) -> int:
    return 2

  @property
  def backend(self) -> str:
    return self.config.backend

  @property
  def dt(self) -> float:
    return self.config.control_period

  def generate_world(self, key: jax.Array, scenario_config=None) -> World:
    sc = self.scenario_config if scenario_config is None else scenario_config
    return self._generate(sc, key, self.robot.radius)

  def reset(self, rng: jax.Array, scenario_config=None,
            config: EnvConfig | None = None) -> brax_base.State:
    """A new episode from its key: world, sensor noise and all. The optional
    configs override the environment's (same static fields; their floats may be
    traced, e.g. by a sweep)."""
    k_world, k_noise, k_run = jax.random.split(rng, 3)
    return self.reset_world(self.generate_world(k_world, scenario_config), k_noise, k_run, config)

  def reset_world(self, world: World, k_noise: jax.Array, k_run: jax.Array,
                  config: EnvConfig | None = None) -> brax_base.State:
    c = self.config if config is None else config
    k_off, k_drift = jax.random.split(k_noise)
    noise = LidarNoise(
        sigma_abs=jnp.asarray(c.lidar_sigma_abs, jnp.float32),
        sigma_rel=jnp.asarray(c.lidar_sigma_rel, jnp.float32),
        dropout=jnp.asarray(c.lidar_dropout, jnp.float32),
        angle_offset=c.lidar_angle_offset * jax.random.uniform(k_off, (), jnp.float32, -1.0, 1.0))
    f = jnp.float32
    z = jnp.zeros((), f)
    start = world.start
    clear0 = world_lib.clearance(world, start[:2], self.robot.radius, z)
    inside = world_lib.in_polygon(world.trap, start[:2]) & world.trap_valid
    ep = Episode(
        steps=jnp.zeros((), jnp.int32), time=z, done=jnp.asarray(False), outcome=jnp.asarray(RUNNING, jnp.int32), end_time=z,
        success_time=jnp.asarray(jnp.nan, f), collided=clear0 <= 0.0,
        collisions=(clear0 <= 0.0).astype(jnp.int32), in_contact=clear0 <= 0.0,
        first_collision_time=jnp.where(clear0 <= 0.0, z, jnp.nan), min_clearance=clear0,
        path_length=z, w_sign_flips=jnp.zeros((), jnp.int32), last_w_sign=z,
        stuck_anchor=start[:2], stuck_since=z, escaped=world.trap_valid & ~inside,
        escape_time=jnp.where(world.trap_valid & ~inside, z, jnp.nan), nonfinite=jnp.asarray(False))
    # A world that is already non-finite is a numerical failure from the start.
    # (box_move_t0 is +inf for static boxes: only NaN counts in the world.)
    nan_world = jnp.any(jnp.stack([jnp.any(jnp.isnan(x)) for x in jax.tree.leaves(world)
                                   if jnp.issubdtype(x.dtype, jnp.floating)]))
    bad = jnp.isnan(clear0) | nan_world   # +inf clearance: a world with no obstacles at all
    ep = ep.replace(nonfinite=bad, done=bad, outcome=jnp.where(bad, NUMERICAL_FAILURE, RUNNING))
    sim = SimState(
        world=world, physics=self.drive.init(world), twist=jnp.zeros((2,), f), noise=noise,
        imu_bias_rate=c.imu_drift * jax.random.normal(k_drift, (), f),
        odom=jnp.zeros((3,), f), odom_distance=z, key=k_run,
        observation=None, episode=ep)
    sim = sim.replace(observation=self._observe(sim, c))
    return brax_base.State(pipeline_state=sim, obs=self._flat_obs(sim.observation),
                           reward=z, done=jnp.zeros((), f), metrics={}, info={})

  def step(self, state: brax_base.State, action: jax.Array,
           config: EnvConfig | None = None) -> brax_base.State:
    c = self.config if config is None else config
    sim = state.pipeline_state
    cmd = jnp.asarray(action, jnp.float32)
    if self.normalize_action:
      cmd = jnp.clip(cmd, -1.0, 1.0) * jnp.array([self.robot.v_max, self.robot.w_max])
    new = self._advance(sim, cmd, c)
    new = new.replace(observation=_tree_where(new.episode.done & sim.episode.done,
                                              sim.observation, self._observe(new, c)))
    g0 = world_lib.goal_distance(sim.world, self.drive.pose(sim.physics)[:2])
    g1 = world_lib.goal_distance(new.world, self.drive.pose(new.physics)[:2])
    ep = new.episode
    onset = (ep.collisions - sim.episode.collisions).astype(jnp.float32)
    reward = jnp.where(sim.episode.done, 0.0,
                       (g0 - g1) - 1.0 * onset + 5.0 * ((ep.outcome == SUCCESS) & ~sim.episode.done))
    return state.replace(pipeline_state=new, obs=self._flat_obs(new.observation),
                         reward=reward.astype(jnp.float32), done=ep.done.astype(jnp.float32))

  # ---- internals ----------------------------------------------------------
  def _advance(self, sim: SimState, cmd: jax.Array, c: EnvConfig) -> SimState:
    """k physics steps under one command; bookkeeping at every step."""
    robot, dt, world = self.robot, c.physics_dt, sim.world
    pose0 = self.drive.pose(sim.physics)

    def physics_step(carry, _):
      data, twist, ep = carry
      twist_n = limit_twist(robot, cmd, twist, dt)
      t_n = (ep.steps + 1).astype(jnp.float32) * dt
      data_n = self.drive.step(world, data, twist_n, t_n)
      pose = self.drive.pose(data_n)
      xy = pose[:2]
      clear = world_lib.clearance(world, xy, robot.radius, t_n)
      finite = _all_finite((data_n.qpos, data_n.qvel, twist_n)) & ~jnp.isnan(clear)
      contact = clear <= 0.0
      onset = contact & ~ep.in_contact
      reached = world_lib.goal_reached(world, xy)
      prev_xy = self.drive.pose(data)[:2]
      trap_in = world_lib.in_polygon(world.trap, xy)
      leaving = world.trap_valid & ~ep.escaped & ~trap_in
      coll_end = c.terminate_on_collision & contact
      ended = reached | coll_end
      ep_n = ep.replace(
          steps=ep.steps + 1, time=t_n,
          success_time=jnp.where(reached & jnp.isnan(ep.success_time), t_n, ep.success_time),
          collided=ep.collided | contact,
          collisions=ep.collisions + onset.astype(jnp.int32),
          in_contact=contact,
          first_collision_time=jnp.where(contact & ~ep.collided, t_n, ep.first_collision_time),
          min_clearance=jnp.minimum(ep.min_clearance, clear),
          path_length=ep.path_length + jnp.linalg.norm(xy - prev_xy),
          escaped=ep.escaped | leaving,
          escape_time=jnp.where(leaving, t_n, ep.escape_time),
          done=ended, end_time=jnp.where(ended, t_n, ep.end_time))
      # A non-finite step is discarded: the episode freezes at its last finite state.
      failed = ~finite
      ep_n = _tree_where(failed, ep.replace(nonfinite=True, done=True, end_time=ep.time), ep_n)
      data_n = _tree_where(failed, data, data_n)
      twist_n = jnp.where(failed, twist, twist_n)
      # Steps after the end (earlier in this control period), or past the time
      # limit, change nothing.
      frozen = ep.done | (ep.steps >= c.num_physics_steps)
      out = _tree_where(frozen, (data, twist, ep), (data_n, twist_n, ep_n))
      return out, None

    ep0 = sim.episode
    (data, twist, ep), _ = jax.lax.scan(physics_step, (sim.physics, sim.twist, ep0), None,
                                        length=c.substeps)

    # Control-rate bookkeeping: stuck detector, turn-rate sign reversals, timeout.
    xy = self.drive.pose(data)[:2]
    moved = jnp.linalg.norm(xy - ep.stuck_anchor) > c.stuck_speed * c.stuck_time
    anchor = jnp.where(moved, xy, ep.stuck_anchor)
    since = jnp.where(moved, ep.time, ep.stuck_since)
    stuck = ep.time - since >= c.stuck_time - 1e-6
    w_sign = jnp.sign(cmd[1])
    flip = (w_sign != 0) & (ep.last_w_sign != 0) & (w_sign != ep.last_w_sign)
    timeout = ep.steps >= c.num_physics_steps
    live = ~ep0.done
    ended = ep.done | stuck | timeout
    outcome = jnp.select(
        [ep.nonfinite, ep.collided, ~jnp.isnan(ep.success_time), stuck, timeout],
        [NUMERICAL_FAILURE, COLLISION, SUCCESS, STUCK, TIMEOUT], RUNNING).astype(jnp.int32)
    ep = ep.replace(
        stuck_anchor=anchor, stuck_since=since,
        w_sign_flips=ep.w_sign_flips + (flip & live).astype(jnp.int32),
        last_w_sign=jnp.where(w_sign != 0, w_sign, ep.last_w_sign),
        end_time=jnp.where(ended & ~ep.done, ep.time, ep.end_time),
        done=ended, outcome=jnp.where(ended, outcome, RUNNING))
    ep = _tree_where(ep0.done, ep0, ep)

    # Odometry: wheel encoders where the drive has wheels (slip shows as
    # odometry error), else the true motion of this control period; then the
    # configured noise.
    key, k_o1, k_o2 = jax.random.split(sim.key, 3)
    if hasattr(self.drive, "odometry_increment"):
      ds, dth = self.drive.odometry_increment(sim.physics, data)
    else:
      pose1 = self.drive.pose(data)
      dxy = pose1[:2] - pose0[:2]
      ds = jnp.cos(pose0[2]) * dxy[0] + jnp.sin(pose0[2]) * dxy[1]   # forward displacement
      dth = geometry.wrap_angle(pose1[2] - pose0[2])
    ds_m = ds * (1.0 + c.odom_sigma_dist * jax.random.normal(k_o1))
    dth_m = dth * (1.0 + c.odom_sigma_yaw * jax.random.normal(k_o2))
    oth = sim.odom[2] + 0.5 * dth_m
    odom = sim.odom + jnp.stack([ds_m * jnp.cos(oth), ds_m * jnp.sin(oth), dth_m])
    odom = jnp.where(ep0.done, sim.odom, odom)
    odist = sim.odom_distance + jnp.where(ep0.done, 0.0, jnp.abs(ds_m))
    return sim.replace(physics=data, twist=twist, episode=ep, odom=odom, odom_distance=odist,
                       key=jnp.where(ep0.done, sim.key, key))

  def _observe(self, sim: SimState, c: EnvConfig) -> Observation:
    pose = self.drive.pose(sim.physics)
    t = sim.episode.time
    k_scan, k_imu = jax.random.split(jax.random.fold_in(sim.key, 7))
    scan = lidar(sim.world, self.robot.lidar, pose, t, sim.noise, k_scan)
    if self.robot.ranges is not None:
      rng = range_sensors(sim.world, self.robot.ranges, pose, t)
    else:
      rng = jnp.zeros((0,), jnp.float32)
    yaw = pose[2] + sim.imu_bias_rate * t + c.imu_sigma_yaw * jax.random.normal(k_imu)
    start = sim.world.start
    c0, s0 = jnp.cos(start[2]), jnp.sin(start[2])
    d = sim.world.goal - start[:2]
    goal = jnp.stack([c0 * d[0] + s0 * d[1], -s0 * d[0] + c0 * d[1]])
    return Observation(scan=scan, ranges=rng, imu_yaw=geometry.wrap_angle(yaw), odom=sim.odom,
                       odom_distance=sim.odom_distance, goal=goal, twist=sim.twist, time=t)

  def _flat_obs(self, obs: Observation) -> jax.Array:
    """Fixed-size vector for learning: min-pooled lidar bins scaled to [0, 1],
    goal distance / bearing in the robot's odometry frame, twist, ranges."""
    spec = self.robot.lidar
    r = jnp.minimum(obs.scan.ranges, spec.range_max) / spec.range_max
    bins = r.reshape(self.obs_bins, -1).min(-1)
    g = obs.goal - obs.odom[:2]
    c, s = jnp.cos(obs.odom[2]), jnp.sin(obs.odom[2])
    gx, gy = c * g[0] + s * g[1], -s * g[0] + c * g[1]
    dist = jnp.sqrt(gx**2 + gy**2)
    bearing = jnp.arctan2(gy, gx)
    rng = jnp.minimum(obs.ranges, 1.0) if self.robot.ranges is not None else obs.ranges
    vec = jnp.concatenate([bins, jnp.stack([jnp.tanh(dist / 3.0), jnp.cos(bearing), jnp.sin(bearing),
                                            obs.twist[0] / self.robot.v_max,
                                            obs.twist[1] / self.robot.w_max]), rng])
    return vec.astype(jnp.float32)


def make(scenario: str = "clutter", robot: str | None = None, scenario_config=None,
         config: EnvConfig | None = None, **kw) -> NavEnv:
  """Builds a NavEnv; `robot` overrides config.robot."""
  config = EnvConfig() if config is None else config
  if robot is not None:
    config = config.replace(robot=robot)
  return NavEnv(scenario, scenario_config, config, **kw)
