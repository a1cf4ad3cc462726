"""The navigation environment: pure reset(key) / step(state, action).

One `step` is one control period: the command is held for k physics steps
(k = control_period / physics_dt), after which the sensors are read at the
robot's current pose. The episode's record (mjx_env/episode.py) is updated at
every physics step inside the environment, so a rollout needs no trajectory
storage to produce its per-episode result; outcomes and their priority are in
mjx_env/outcomes.py. The drive (kinematic or wheeled MJX, or the planar
backend) comes from one factory (mjx_env/drives.py).
The class is a brax `Env` without importing brax: its State has brax State's
fields (pipeline_state / obs / reward / done / metrics / info), and brax's
wrappers and trainers run on it. brax's import is most of a second of a
command's start, and an evaluation needs none of it; a NavEnv made once
brax is imported registers itself as a virtual subclass of brax's Env, so
`isinstance(env, brax.envs.Env)` holds for brax's trainers (SAC checks it).
"""
from __future__ import annotations

import abc
import contextlib
import contextvars
import dataclasses
import sys

import jax
import jax.numpy as jnp
import numpy as np

from mjx_env import episode as episode_lib
from mjx_env import observation as obs_lib
from mjx_env import planning, robots, scenarios, struct
from mjx_env import world as world_lib
from mjx_env.drives import limit_twist, make_drive
from mjx_env.episode import Episode
from mjx_env.observation import Observation
from mjx_env.outcomes import (COLLISION, NUMERICAL_FAILURE, OUTCOMES, RUNNING, STUCK,  # noqa: F401
                              SUCCESS, TIMEOUT)
from mjx_env import sensors
from mjx_env.sensors import LidarNoise
from mjx_env.world import World

P, S = struct.param, struct.static
# MJX's contact candidates by default: the 4 nearest boxes and the 4 nearest pillars
# (obstacle_slots.py). The contacts are every slot's wherever no more than 4 of a kind
# touch the robot at once. In every paired run measured (clutter, BARN, maps, the ROSbot 2)
# each episode ended as with every slot, paths within 7.3e-5 m where it collided (the
# solver's float order), at 1.4-6x the rollout speed (docs/backends.md).
CONTACT_SLOTS = 4


def world_key(episode_key: jax.Array) -> jax.Array:
  """The key a world is generated from, out of its episode's key: the one
  rule every consumer (reset, solvability, export, the C MuJoCo reference)
  uses. An episode key splits into (world, sensor noise, run)."""
  return jax.random.split(episode_key, 3)[0]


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
  contact_slots: int = S(CONTACT_SLOTS, lo=0, hi=100000,
                         doc="MJX contact candidates (kinematic drive on the mjx backend): k > 0 the k nearest "
                             "boxes and k nearest pillars, chosen every physics step; 0 every obstacle slot "
                             "(the planar backend and the wheeled drive test every obstacle: there only 0 "
                             f"and the default, {CONTACT_SLOTS}, are accepted)")
  control_period: float = S(0.1, lo=1e-3, hi=10.0, doc="sense-and-act period [s], a multiple of physics_dt")
  time_limit: float = P(60.0, lo=0.1, hi=3600.0,
                        doc="episode time limit [s] (traced: runs of any limit share one compiled program)")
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
  lidar_chunk: int = S(0, lo=0, hi=100000,
                       doc="lidar cast: 0 tests every ray against every obstacle slot at once; c > 0 "
                           "scans the slots c at a time (less memory; agrees to float32 rounding)")
  path_points: int = S(0, lo=0, hi=4096,
                       doc="points of the global plan in the observation (0: none): the scenario's "
                           "own (barn: BARN's reference path), else the grid shortest path, else "
                           "the straight line to the goal")

  @property
  def substeps(self) -> int:
    return int(round(self.control_period / self.physics_dt))

  @property
  def num_physics_steps(self):
    """Physics steps in the time limit: an int, or an int32 array when the
    limit is traced (inside a compiled program)."""
    if not isinstance(self.time_limit, jax.core.Tracer):   # a number (Python or numpy): static lengths
      return int(round(float(self.time_limit) / self.physics_dt))
    return jnp.round(jnp.asarray(self.time_limit, jnp.float32) / self.physics_dt).astype(jnp.int32)

  @property
  def num_control_steps(self):
    """Control steps that cover the time limit (an int, or int32 when traced)."""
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
    struct.require(self.contact_slots in (0, CONTACT_SLOTS) or (self.drive == "kinematic" and self.backend == "mjx"),
                   f"{prefix}contact_slots={self.contact_slots} applies to the kinematic drive on the mjx "
                   f"backend only (the planar backend and the wheeled drive test every obstacle)")
    struct.require(abs(k - round(k)) < 1e-6 and round(k) >= 1,
                   f"{prefix}control_period={self.control_period} must be a positive multiple of "
                   f"{prefix}physics_dt={self.physics_dt}")


@struct.dataclass
class RewardWeights:
  """NavEnv.step's reward per control step, for learning (evaluation never
  reads it): progress * (goal distance before - after) [m] - contact * (new
  contacts) + success (once, on the step the episode succeeds) - turn_change *
  |w_after - w_before| / w_max (the applied yaw rate's change over the step,
  a smoothness term) - near * clip(1 - clearance / near_margin, 0, 1) (the
  footprint's clearance after the step: a penalty that grows as the robot
  comes within near_margin of an obstacle, full at contact); 0 once the
  episode is over."""
  progress: float = S(1.0, lo=0.0, hi=1e3, doc="per metre of progress toward the goal")
  contact: float = S(1.0, lo=0.0, hi=1e3, doc="penalty per contact onset")
  success: float = S(5.0, lo=0.0, hi=1e3, doc="bonus on the step the episode succeeds")
  turn_change: float = S(0.0, lo=0.0, hi=1e3, doc="penalty per |delta w| / w_max between control steps")
  near: float = S(0.0, lo=0.0, hi=1e3, doc="penalty per control step at contact, falling linearly to 0 at near_margin")
  near_margin: float = S(0.1, lo=1e-3, hi=10.0, doc="clearance [m] below which the near penalty applies")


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
  plan: jax.Array             # (K, 2) global plan in the odometry frame
  observation: Observation
  episode: Episode


@struct.dataclass
class State:
  """brax.envs.base.State's fields, as brax's wrappers and trainers read them."""
  pipeline_state: object
  obs: jax.Array
  reward: jax.Array
  done: jax.Array
  metrics: dict = dataclasses.field(default_factory=dict)
  info: dict = dataclasses.field(default_factory=dict)


class BraxEnv(abc.ABC):
  """brax.envs.base.Env's interface (reset, step, observation_size,
  action_size, backend, unwrapped) without brax's import."""

  @property
  def unwrapped(self):
    return self

  def __init__(self):
    brax_env = getattr(sys.modules.get("brax.envs.base"), "Env", None)
    if brax_env is not None and not issubclass(type(self), brax_env):
      brax_env.register(type(self))


INDEX_WIDTH_FRACTION = 0.75
_LIDAR_GATE = contextvars.ContextVar("batchnav_lidar_gate", default=None)


class NavEnv(BraxEnv):
  """Differential-drive navigation in one scenario. Action: twist (v, w) in
  m/s and rad/s (or in [-1, 1]^2 with normalize_action, for learning).

  The environment holds what fixes the compiled program (robot, drive, slot
  counts: the configs' static fields); reset / step use its configs, and the
  optional `scenario_config` / `config` arguments pass configs with the same
  static fields whose floats may be traced (a sweep's cells)."""

  def __init__(self, scenario: str = "clutter", scenario_config=None,
               config: EnvConfig | None = None, normalize_action: bool = False,
               obs_bins: int = 36, reward_weights: RewardWeights | None = None,
               obs_lidar_max: float = 0.0, obs_lidar_scale: str = "linear",
               lidar_index: bool = True):
    super().__init__()
    cfg_cls, gen = scenarios.get(scenario)
    self.scenario = scenario
    self.scenario_config = cfg_cls() if scenario_config is None else scenario_config
    self.config = EnvConfig() if config is None else config
    self.scenario_config.check()
    self.config.check()
    self.robot = robots.get(self.config.robot, self.config.robot_asset)
    self._generate = gen
    self.info = scenarios.info(scenario)
    self.normalize_action = normalize_action
    self.obs_bins = obs_bins
    self.obs_lidar_max = float(obs_lidar_max)   # the flat observation's lidar clip [m]; 0: range_max
    self.obs_lidar_scale = obs_lidar_scale      # "linear" or "log" (mjx_env/observation.py flat)
    self.reward_weights = RewardWeights() if reward_weights is None else reward_weights
    struct.validate(self.reward_weights, "reward.")
    c = self.config
    # The tile index of box slots that are the same in every world (map
    # scenarios): the lidar and the planar contact query test a tile's boxes
    # (`lidar_index=False`: every box, as other scenarios do; the same bits,
    # tests/test_lidar_index.py). Kept only where a tile's list is clearly
    # shorter than the slots.
    self.box_index = None
    if lidar_index and self.info.box_index is not None:
      idx = self.info.box_index(self.scenario_config, self.robot.lidar.range_max)
      if idx is not None and idx.num_boxes == self.scenario_config.num_boxes \
         and idx.width <= INDEX_WIDTH_FRACTION * idx.num_boxes:
        self.box_index = idx
    self.drive = make_drive(self.robot, self.scenario_config.num_boxes, self.scenario_config.num_pillars,
                            c.drive, c.backend, c.physics_dt, c.solver_iterations, c.contact_slots,
                            self.box_index)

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

  def generate_world(self, key: jax.Array, scenario_config=None, episode=None) -> World:
    """The world of a world key. Scenarios whose episode index selects the
    world (barn) take `episode` (int32, may be traced); without one (a
    learner's resets) the index is drawn from the key."""
    sc = self.scenario_config if scenario_config is None else scenario_config
    if not self.info.episode_indexed:
      return self._generate(sc, key, self.robot.radius)
    if episode is None:
      episode = jax.random.randint(jax.random.fold_in(key, 1), (), 0, 1 << 30)
    return self._generate(sc, key, self.robot.radius, episode)

  def plan(self, world: World, scenario_config=None, episode=None) -> jax.Array:
    """The episode's global plan, (path_points, 2) in the world frame (see
    EnvConfig.path_points)."""
    k = self.config.path_points
    sc = self.scenario_config if scenario_config is None else scenario_config
    if k == 0:
      return jnp.zeros((0, 2), jnp.float32)
    if self.info.global_path is not None:
      return self.info.global_path(sc, world, self.robot.radius, k, episode)
    extent = planning.arena_extent(self.scenario_config)
    if extent is not None:
      nx, ny = planning.grid_shape(*extent, planning.PLAN_CELL)
      return planning.grid_path(world, self.robot.radius, nx, ny, planning.PLAN_CELL, k)
    a = jnp.linspace(0.0, 1.0, k)[:, None]
    return (world.start[:2] + a * (world.goal - world.start[:2])).astype(jnp.float32)

  def reset(self, rng: jax.Array, scenario_config=None,
            config: EnvConfig | None = None, episode=None, forward: bool = True) -> State:
    """A new episode from its key (and, for episode-indexed scenarios, its
    index): world, sensor noise and all. `forward=False`: see reset_world."""
    _, k_noise, k_run = jax.random.split(rng, 3)
    world, plan = self.world_and_plan(rng, scenario_config, episode)
    return self.reset_world(world, k_noise, k_run, config, plan, forward)

  def world_and_plan(self, rng: jax.Array, scenario_config=None, episode=None) -> tuple[World, jax.Array]:
    """The world of an episode key and its global plan: what `reset` builds
    before the sensors and the state (eval/pipeline/rollout.py's prelude
    builds them as a program of its own)."""
    world = self.generate_world(world_key(rng), scenario_config, episode)
    return world, self.plan(world, scenario_config, episode)

  def reset_world(self, world: World, k_noise: jax.Array, k_run: jax.Array,
                  config: EnvConfig | None = None, plan: jax.Array | None = None,
                  forward: bool = True) -> State:
    """A new episode in a given world; `plan` (K, 2) world frame, default
    the env's own plan of that world. `forward=False` leaves the MJX data's
    derived quantities (body poses, contacts) unset until the first step
    computes them (Drive.init): the same physics for less compile of an MJX
    rollout (eval/experiments/reset_forward.py), for callers that read
    nothing of the reset state's physics but its pose, as the rollouts."""
    c = self.config if config is None else config
    plan = self.plan(world) if plan is None else plan
    k_off, k_drift = jax.random.split(k_noise)
    noise = LidarNoise(
        sigma_abs=jnp.asarray(c.lidar_sigma_abs, jnp.float32),
        sigma_rel=jnp.asarray(c.lidar_sigma_rel, jnp.float32),
        dropout=jnp.asarray(c.lidar_dropout, jnp.float32),
        angle_offset=c.lidar_angle_offset * jax.random.uniform(k_off, (), jnp.float32, -1.0, 1.0))
    f = jnp.float32
    z = jnp.zeros((), f)
    sim = SimState(
        world=world, physics=self.drive.init(world, forward), twist=jnp.zeros((2,), f), noise=noise,
        imu_bias_rate=c.imu_drift * jax.random.normal(k_drift, (), f),
        odom=jnp.zeros((3,), f), odom_distance=z, key=k_run,
        plan=obs_lib.to_odometry_frame(world, plan).astype(f),
        observation=None, episode=episode_lib.start(world, self.robot.radius))
    sim = sim.replace(observation=self._observe(sim, c))
    return State(pipeline_state=sim, obs=self.flat_obs(sim.observation),
                           reward=z, done=jnp.zeros((), f), metrics={}, info={})

  def step(self, state: State, action: jax.Array,
           config: EnvConfig | None = None) -> State:
    c = self.config if config is None else config
    sim = state.pipeline_state
    cmd = jnp.asarray(action, jnp.float32)
    if self.normalize_action:
      cmd = jnp.clip(cmd, -1.0, 1.0) * jnp.array([self.robot.v_max, self.robot.w_max])
    new = self._advance(sim, cmd, c)
    new = new.replace(observation=episode_lib.tree_where(new.episode.done & sim.episode.done,
                                                         sim.observation, self._observe(new, c)))
    return state.replace(pipeline_state=new, obs=self.flat_obs(new.observation),
                         reward=self.reward(sim, new), done=new.episode.done.astype(jnp.float32))

  def reward(self, sim: SimState, new: SimState) -> jax.Array:
    """For learning, with self.reward_weights (RewardWeights; by default
    progress toward the goal [m], -1 per contact onset, +5 on reaching it;
    the turn-change and near terms off); 0 once the episode is over."""
    rw = self.reward_weights
    g0 = world_lib.goal_distance(sim.world, self.drive.pose(sim.physics)[:2])
    xy1 = self.drive.pose(new.physics)[:2]
    g1 = world_lib.goal_distance(new.world, xy1)
    ep = new.episode
    onset = (ep.collisions - sim.episode.collisions).astype(jnp.float32)
    succeeded = ((ep.outcome == SUCCESS) & ~sim.episode.done).astype(jnp.float32)
    turn = jnp.abs(new.twist[1] - sim.twist[1]) / self.robot.w_max
    near = 0.0
    if not (isinstance(rw.near, (int, float)) and rw.near == 0):   # off: not in the program
      clear = world_lib.clearance(new.world, xy1, self.robot.radius, ep.time)
      near = jnp.clip(1.0 - clear / rw.near_margin, 0.0, 1.0)
    reward = jnp.where(sim.episode.done, 0.0,
                       rw.progress * (g0 - g1) - rw.contact * onset + rw.success * succeeded
                       - rw.turn_change * turn - rw.near * near)
    return reward.astype(jnp.float32)

  def flat_obs(self, obs: Observation) -> jax.Array:
    """The learning observation vector (mjx_env/observation.py `flat`)."""
    return obs_lib.flat(obs, self.robot, self.obs_bins, self.obs_lidar_max, self.obs_lidar_scale)

  # ---- internals ----------------------------------------------------------
  def _advance(self, sim: SimState, cmd: jax.Array, c: EnvConfig) -> SimState:
    """k physics steps under one command; bookkeeping at every step."""
    robot, dt, world, drive = self.robot, c.physics_dt, sim.world, self.drive

    def physics_step(carry, _):
      data, twist, ep = carry
      twist_n = limit_twist(robot, cmd, twist, dt)
      t_n = (ep.steps + 1).astype(jnp.float32) * dt
      data_n = drive.step(world, data, twist_n, t_n)
      finite = _all_finite((data_n.qpos, data_n.qvel, twist_n))
      ep_n, failed = episode_lib.physics_update(
          ep, world, robot.radius, drive.pose(data)[:2], drive.pose(data_n)[:2], t_n, finite,
          c.terminate_on_collision)
      # A failed step is discarded: the episode freezes at its last finite state.
      data_n = episode_lib.tree_where(failed, data, data_n)
      twist_n = jnp.where(failed, twist, twist_n)
      # Steps after the end (earlier in this control period), or past the time
      # limit, change nothing.
      frozen = ep.done | (ep.steps >= c.num_physics_steps)
      return episode_lib.tree_where(frozen, (data, twist, ep), (data_n, twist_n, ep_n)), None

    ep0 = sim.episode
    (data, twist, ep), _ = jax.lax.scan(physics_step, (sim.physics, sim.twist, ep0), None,
                                        length=c.substeps)
    ep = episode_lib.control_update(ep0, ep, drive.pose(data)[:2], cmd[1], c.stuck_speed,
                                    c.stuck_time, c.num_physics_steps)

    # Odometry: the drive's encoders (wheel angles where it has wheels, so
    # slip shows as odometry error; else the true motion), then the
    # configured noise.
    key, k_o1, k_o2 = jax.random.split(sim.key, 3)
    ds, dth = drive.odometry_increment(sim.physics, data)
    ds_m = ds * (1.0 + c.odom_sigma_dist * jax.random.normal(k_o1))
    dth_m = dth * (1.0 + c.odom_sigma_yaw * jax.random.normal(k_o2))
    oth = sim.odom[2] + 0.5 * dth_m
    odom = sim.odom + jnp.stack([ds_m * jnp.cos(oth), ds_m * jnp.sin(oth), dth_m])
    odom = jnp.where(ep0.done, sim.odom, odom)
    odist = sim.odom_distance + jnp.where(ep0.done, 0.0, jnp.abs(ds_m))
    return sim.replace(physics=data, twist=twist, episode=ep, odom=odom, odom_distance=odist,
                       key=jnp.where(ep0.done, sim.key, key))

  def lidar_gate(self, config: EnvConfig | None = None):
    """Whether the lidar may cast against its tile's boxes (self.box_index):
    no reading within range_max can come from beyond the index's reach
    under config's lidar noise (sensors.needed_reach). A bool for concrete
    noise; a traced bool for traced noise, unbatched where the config is
    (one evaluation's), and reduced over a leading cell axis here where the
    config carries one (a sweep's config_b: see `shared_lidar_gate`)."""
    if self.box_index is None:
      return False
    c = self.config if config is None else config
    need = sensors.needed_reach(self.robot.lidar.range_max, c.lidar_sigma_abs, c.lidar_sigma_rel)
    if not isinstance(need, jax.Array):
      return bool(np.all(need <= self.box_index.reach))
    return jnp.all(need <= self.box_index.reach)

  @contextlib.contextmanager
  def shared_lidar_gate(self, config_b: EnvConfig | None):
    """While tracing a program that vmaps this env's steps over cells of
    configs (a sweep's grid), every scan uses the gate of all cells at once
    (one unbatched bool, so one branch runs), not each cell's own (batched:
    both branches would run under a select). The readings are the same.
    None: the env's own config."""
    tok = _LIDAR_GATE.set(self.lidar_gate(config_b))
    try:
      yield
    finally:
      _LIDAR_GATE.reset(tok)

  def _observe(self, sim: SimState, c: EnvConfig) -> Observation:
    gate = _LIDAR_GATE.get()
    gate = self.lidar_gate(c) if gate is None else gate
    return obs_lib.observe(self.robot, sim.world, self.drive.pose(sim.physics), sim.episode.time,
                           sim.key, sim.noise, sim.imu_bias_rate, c.imu_sigma_yaw, sim.odom,
                           sim.odom_distance, sim.twist, sim.plan, c.lidar_chunk,
                           self.box_index, gate)


def _all_finite(tree) -> jax.Array:
  leaves = [jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree)
            if jnp.issubdtype(x.dtype, jnp.floating)]
  return jnp.all(jnp.stack(leaves))


def make(scenario: str = "clutter", robot: str | None = None, scenario_config=None,
         config: EnvConfig | None = None, **kw) -> NavEnv:
  """Builds a NavEnv; `robot` overrides config.robot."""
  config = EnvConfig() if config is None else config
  if robot is not None:
    config = config.replace(robot=robot)
  return NavEnv(scenario, scenario_config, config, **kw)
