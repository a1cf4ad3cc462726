"""Batched episode rollouts: reset, then (policy act -> env step) under jit.

Each episode's key is fold_in(PRNGKey(seed), episode_index), so an episode's
world, noise and outcome do not depend on the batch it runs in. The batch
advances in chunks of control steps inside a while_loop that stops once every
episode is done (each episode ends by its time limit at the latest), so a
batch of short episodes does not pay for the longest possible one. Per-episode
results come from the environment's running Episode record; no trajectory is
stored unless asked for (`trajectories`).
"""
from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from mjx_env import NavEnv, struct
from mjx_env.outcomes import SUCCESS
from mjx_env.episode import Episode

CHUNK = 10  # control steps per while_loop iteration


def episode_keys(seed: int, episodes) -> jax.Array:
  """Per-episode PRNG keys. Shape: (n, 2) uint32 (raw keys)."""
  base = jax.random.PRNGKey(seed)
  return jax.vmap(lambda i: jax.random.fold_in(base, i))(jnp.asarray(episodes, jnp.uint32))


@struct.dataclass
class EpisodeRecord:
  """One episode's result, as the rollout hands it to statistics and the
  results writer (one column each in episodes.parquet). Leaves are scalars
  per episode, or (n,) / (cells, n) arrays for a batch."""
  outcome: jax.Array            # int32 code, mjx_env/outcomes.py
  time_to_goal_s: jax.Array     # [s] when the goal was reached, NaN unless the outcome is success
  reached_goal_s: jax.Array     # [s] first time the goal was reached, NaN if never (even after a collision)
  path_length_m: jax.Array      # [m] true distance driven
  min_clearance_m: jax.Array    # [m] footprint to the nearest obstacle surface, < 0 in contact
  collisions: jax.Array         # int32 contact onsets
  first_collision_s: jax.Array  # [s] NaN if none
  dithering_per_min: jax.Array  # turn-rate sign reversals per minute of episode
  w_sign_flips: jax.Array       # int32 turn-rate sign reversals
  duration_s: jax.Array         # [s] when the episode ended
  escaped: jax.Array            # bool: left the trap region (worlds with a trap)
  escape_time_s: jax.Array      # [s] NaN if not escaped
  has_trap: jax.Array           # bool: the world has a trap region
  start_x: jax.Array            # [m] world frame
  start_y: jax.Array
  start_yaw: jax.Array          # [rad]
  goal_x: jax.Array             # [m]
  goal_y: jax.Array
  num_obstacles: jax.Array      # int32 valid obstacle slots, walls included

  def columns(self) -> dict:
    """{field: array} in field order, as numpy arrays."""
    return {f.name: np.asarray(getattr(self, f.name)) for f in dataclasses.fields(self)}


def _record(ep: Episode, world) -> EpisodeRecord:
  success = ep.outcome == SUCCESS
  minutes = jnp.maximum(ep.end_time, 1e-9) / 60.0
  return EpisodeRecord(
      outcome=ep.outcome,
      time_to_goal_s=jnp.where(success, ep.success_time, jnp.nan),
      reached_goal_s=ep.success_time,
      path_length_m=ep.path_length,
      min_clearance_m=ep.min_clearance,
      collisions=ep.collisions,
      first_collision_s=ep.first_collision_time,
      dithering_per_min=ep.w_sign_flips.astype(jnp.float32) / minutes,
      w_sign_flips=ep.w_sign_flips,
      duration_s=ep.end_time,
      escaped=ep.escaped,
      escape_time_s=ep.escape_time,
      has_trap=world.trap_valid,
      start_x=world.start[0], start_y=world.start[1], start_yaw=world.start[2],
      goal_x=world.goal[0], goal_y=world.goal[1],
      num_obstacles=(jnp.sum(world.box_valid) + jnp.sum(world.pillar_valid)).astype(jnp.int32),
  )


def episode_fn(env: NavEnv, policy, reset_forward: bool = False):
  """(params, key) -> (state, memory) initial pair, and the one-step function.
  The reset skips MJX's forward unless `reset_forward` (NavEnv.reset_world):
  the first step computes it, and nothing here reads the reset state's
  derived quantities (eval/experiments/reset_forward.py: what it saves)."""
  def init(params, key, scenario_config=None, config=None, world=None, episode=None, plan=None):
    if world is None:
      return env.reset(key, scenario_config, config, episode, reset_forward), policy.init(params)
    _, k_noise, k_run = jax.random.split(key, 3)
    return env.reset_world(world, k_noise, k_run, config, plan, reset_forward), policy.init(params)

  def step(params, state, memory, config=None):
    tw, mem_n = policy.act(params, memory, state.pipeline_state.observation)
    return env.step(state, tw, config), mem_n

  return init, step


def make_runner(env: NavEnv, policy, chunk: int = CHUNK, reset_forward: bool = False):
  """Returns run(params, keys, scenario_config=None, config=None, worlds=None,
  episodes=None, plans=None) -> EpisodeRecord of (n,) arrays, jitted.

  params is one parameter pytree (unbatched); keys (n, 2). Worlds come from
  the keys (and, for episode-indexed scenarios, the episode indices (n,)
  int32) unless a batch of worlds (n leading) is given: hand-made ones, or
  `make_prelude`'s, with their plans (n, K, 2); without plans a given world
  gets the env's own plan of it. See `make_grid_runner` for many parameter
  sets on the same worlds. `reset_forward`: see episode_fn."""
  return jax.jit(_batched(env, policy, chunk, reset_forward=reset_forward))


def make_prelude(env: NavEnv):
  """prelude(keys, episodes, scenario_config) -> (worlds, plans), jitted:
  what `env.reset` builds before the first step (`NavEnv.world_and_plan`:
  the world of each key and its global plan), as a program of its own. Evaluations run it and hand
  both to the runner, so every controller on the same worlds shares one
  compile of world generation and path planning (about half of a planar
  rollout's compile on CPU) instead of compiling it into each rollout."""
  def one(key, episode, scenario_config):
    return env.world_and_plan(key, scenario_config, episode)
  return jax.jit(jax.vmap(one, in_axes=(0, 0, None)))


def _batched(env, policy, chunk, reset_forward=False):
  init, step = episode_fn(env, policy, reset_forward)

  def run(params, keys, scenario_config=None, config=None, worlds=None, episodes=None, plans=None):
    # The limit comes from the traced config, so runs of any time limit share this program.
    max_iters = -(-(env.config if config is None else config).num_control_steps // chunk) + 1
    state, mem = jax.vmap(init, in_axes=(None, 0, None, None, 0, 0, 0))(
        params, keys, scenario_config, config, worlds, episodes, plans)
    bstep = jax.vmap(step, in_axes=(None, 0, 0, None))

    def chunk_body(carry):
      i, state, mem = carry
      def one(c, _):
        s, m = c
        return bstep(params, s, m, config), None
      (state, mem), _ = jax.lax.scan(one, (state, mem), None, length=chunk)
      return i + 1, state, mem

    def cond(carry):
      i, state, _ = carry
      return (i < max_iters) & ~jnp.all(state.pipeline_state.episode.done)

    _, state, mem = jax.lax.while_loop(cond, chunk_body, (0, state, mem))
    sim = state.pipeline_state
    return jax.vmap(_record)(sim.episode, sim.world)

  return run


def make_grid_runner(env: NavEnv, policy, chunk: int = CHUNK):
  """run(params_b, keys, scenario_b, config_b, worlds=None, episodes=None,
  plans=None) -> EpisodeRecord of (cells, n) arrays.

  The three pytrees carry a leading cell axis (every leaf batched; build them
  with jax.tree.map over cells). Every cell runs on the same keys, so on the
  same worlds wherever the scenario config is shared: common random numbers."""
  run = jax.vmap(_batched(env, policy, chunk), in_axes=(0, None, 0, 0, None, None, None))

  def grid(params_b, keys, scenario_b, config_b, worlds=None, episodes=None, plans=None):
    with env.shared_lidar_gate(config_b):
      return run(params_b, keys, scenario_b, config_b, worlds, episodes, plans)

  return jax.jit(grid)


def trajectories(env: NavEnv, policy, params, keys, episodes=None, worlds=None, plans=None, program=None):
  """Full trajectories for plotting. Returns numpy dict with pose (n, T+1, 3),
  twist (n, T+1, 2), done (n, T+1), ranges (n, T+1, R), and the worlds.
  `worlds` and `plans` (n leading), where the caller has them (the
  evaluation's prelude made them for these episodes), are used instead of
  generating them again: a program without world generation and planning,
  the rollouts' own reset path, and a fifth less compile for an MJX one.
  `program`: trajectory_program's, compiled by the caller for these
  arguments (evaluation.FigureRun's, through the program cache)."""
  episodes = jnp.arange(len(keys), dtype=jnp.int32) if episodes is None else jnp.asarray(episodes, jnp.int32)
  run = program if program is not None else trajectory_program(env, policy, worlds is not None)
  traj, rec, worlds = run(params, keys, episodes, worlds, plans)
  return jax.tree.map(np.asarray, dict(traj=traj, record=rec.columns(), world=worlds))


@functools.lru_cache(maxsize=16)
def trajectory_program(env: NavEnv, policy, given: bool):
  """The jitted trajectory recorder for (env, policy), the worlds generated
  from the keys or `given`; params are an argument, so runs of other
  parameter values reuse it."""
  init, step = episode_fn(env, policy)
  T = env.config.num_control_steps

  def run(params, keys, episodes, worlds, plans):
    axes = (None, 0, None, None, 0, 0, 0) if given else (None, 0, None, None, None, 0, None)
    state, mem = jax.vmap(init, in_axes=axes)(params, keys, None, None, worlds, episodes, plans)
    bstep = jax.vmap(step, in_axes=(None, 0, 0))

    def snap(s):
      sim = s.pipeline_state
      return dict(pose=jax.vmap(env.drive.pose)(sim.physics), twist=sim.twist, done=sim.episode.done,
                  ranges=sim.observation.scan.ranges)

    def body(c, _):
      s, m = c
      s, m = bstep(params, s, m)
      return (s, m), snap(s)

    first = snap(state)
    (state, _), traj = jax.lax.scan(body, (state, mem), None, length=T)
    traj = jax.tree.map(lambda a, b: jnp.concatenate([a[None], b], 0), first, traj)
    traj = jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), traj)
    sim = state.pipeline_state
    return traj, jax.vmap(_record)(sim.episode, sim.world), sim.world

  return jax.jit(run)
