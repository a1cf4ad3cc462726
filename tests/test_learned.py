"""The learned baseline: brax PPO training (eval/train/ppo.py), the saved policy
directory, and its loader as a Policy (policies/learned.py).

One tiny training run (module fixture) on a task a short run learns: the
`open` arena cut to 1.6 m x 1.0 m with start_margin 0.5 (start and goal on the
axis y = 0, 0.6 m apart, goal disc 0.25 m), yaw jitter 0, time limit 3 s
(30 control steps): driving straight ahead succeeds in about 1.7 s.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import policies
from eval.train import brax_compat, ppo
from mjx_env import robots
from mjx_env.env import EnvConfig, NavEnv, Observation
from mjx_env.sensors import LaserScan
from mjx_env.struct import ConfigError
from policies import learned

TASK = ["scenario.arena_length=1.6", "scenario.arena_width=1.0", "scenario.start_margin=0.5",
        "scenario.yaw_jitter=0.0", "env.time_limit=3.0"]
TINY = dict(num_envs=16, batch_size=16, num_minibatches=4, unroll_length=10, num_evals=3,
            num_eval_envs=8, num_resets_per_eval=0, policy_hidden="16,16", value_hidden="16,16",
            learning_rate=1e-3)
STEPS = 4096


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
  """The tiny run, and how many times brax's eval unroll was compiled (jax
  logs each compile, or read from the compile cache, at DEBUG)."""
  out = str(tmp_path_factory.mktemp("ppo") / "open_tiny")
  compiles = []

  class Count(logging.Handler):
    def emit(self, record):
      if record.getMessage().startswith("Compiling jit(generate_eval_unroll)"):
        compiles.append(record)

  log = logging.getLogger("jax._src.interpreters.pxla")
  handler, level = Count(), log.level
  log.addHandler(handler)
  log.setLevel(logging.DEBUG)
  try:
    res = ppo.train("open", None, STEPS, out, TASK, seed=0, verbose=False, keep_checkpoints=True, **TINY)
  finally:
    log.removeHandler(handler)
    log.setLevel(level)
  return dict(res, eval_unroll_compiles=len(compiles))


def test_evaluations_share_one_compiled_unroll(trained):
  """brax's evaluator runs num_evals times (the untrained policy's row first)
  on one compiled eval unroll (eval/train/brax_compat.py places its fresh
  state as the unroll returns it; without that the first row compiles a
  program of its own)."""
  assert len(trained["rows"]) == TINY["num_evals"]
  assert trained["eval_unroll_compiles"] == 1


@pytest.fixture(scope="module")
def env():
  sc, ec = ppo.resolve_env("open", None, TASK, "planar")
  return NavEnv("open", sc, ec, normalize_action=True)


@pytest.fixture(scope="module")
def states(env):
  """Reset states of 3 episodes (the task's worlds are all alike)."""
  return jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(3), 3))


@pytest.fixture(scope="module")
def observations(states):
  """3 different observations: the reset ones with the lidar ranges scaled
  and the odometry pose and twist redrawn per row."""
  o = states.pipeline_state.observation
  k1, k2, k3 = jax.random.split(jax.random.PRNGKey(4), 3)
  return o.replace(scan=o.scan.replace(ranges=o.scan.ranges * jax.random.uniform(k1, (3, 1), minval=0.2, maxval=1.0)),
                   odom=jax.random.normal(k2, (3, 3)) * 0.3,
                   twist=jax.random.uniform(k3, (3, 2), minval=-1.0) * jnp.array([0.22, 2.84]))


def env_flat(env, obs):
  """The environment's own flat observation (method name across versions)."""
  return (env.flat_obs if hasattr(env, "flat_obs") else env._flat_obs)(obs)


def random_obs(key, robot, n):
  k1, k2, k3, k4, k5 = jax.random.split(key, 5)
  nr = robot.num_ranges
  extra = {}
  names = {f.name for f in dataclasses.fields(Observation)}
  if "path" in names:
    extra["path"] = jnp.zeros((n, 0, 2))
  if "goal_is_line" in names:
    extra["goal_is_line"] = jnp.zeros((n,), bool)
  return Observation(**extra,
      scan=LaserScan(ranges=jnp.where(jax.random.uniform(k1, (n, robot.lidar.num_rays)) < 0.2, jnp.inf,
                                      jax.random.uniform(k2, (n, robot.lidar.num_rays), maxval=15.0))),
      ranges=jax.random.uniform(k3, (n, nr), maxval=2.0), imu_yaw=jnp.zeros(n),
      odom=jax.random.normal(k4, (n, 3)), odom_distance=jnp.zeros(n),
      goal=jax.random.normal(k5, (n, 2)) * 3.0, twist=jax.random.normal(k5, (n, 2)) * 0.3,
      time=jnp.zeros(n))


def test_every_evaluation_keeps_a_loadable_checkpoint(trained):
  """--keep-checkpoints: one policy directory per progress row, named by its
  step; the last is the final policy, the first the untrained one."""
  from eval import cli
  assert ppo.options_from_args(cli._parser().parse_args(["train", "--keep-checkpoints"]))["keep_checkpoints"]
  d, rows = trained["out_dir"], trained["rows"]
  dirs = [ppo.checkpoint_dir(d, r["step"]) for r in rows]
  assert sorted(os.listdir(os.path.join(d, "checkpoints"))) == [os.path.basename(c) for c in dirs]
  final = np.load(os.path.join(d, "params.npz"))
  for c, r in zip(dirs, rows):
    spec = json.load(open(os.path.join(c, "policy.json")))
    assert spec["training"]["steps_done"] == r["step"] and spec["training"]["keep_checkpoints"] is True
    assert learned.load_ppo(c).spec["training"]["steps_done"] == r["step"]   # loads as a Policy
  last, first = np.load(os.path.join(dirs[-1], "params.npz")), np.load(os.path.join(dirs[0], "params.npz"))
  assert sorted(last.files) == sorted(final.files)
  assert all(np.array_equal(last[k], final[k]) for k in final.files)
  assert not np.array_equal(first["policy/params/hidden_0/kernel"], final["policy/params/hidden_0/kernel"])


def test_training_writes_a_loadable_policy_directory(trained):
  d = trained["out_dir"]
  for f in ("policy.json", "params.npz", "progress.csv", "progress.json", "learning_curve.png"):
    assert os.path.isfile(os.path.join(d, f)), f
  with open(os.path.join(d, "learning_curve.png"), "rb") as f:
    assert f.read(8) == b"\x89PNG\r\n\x1a\n"
  spec = json.load(open(os.path.join(d, "policy.json")))
  assert spec["observation"] == {**spec["observation"], "kind": learned.OBS_KIND, "size": 41, "obs_bins": 36}
  assert spec["robot"]["name"] == "turtlebot3_burger" and spec["robot"]["lidar_num_rays"] == 360
  assert spec["robot"]["lidar_range_max"] == 3.5 and spec["robot"]["num_ranges"] == 0
  assert spec["action"]["scale"] == [0.22, 2.84]
  assert spec["network"]["policy_hidden"] == [16, 16] and spec["network"]["activation"] == "swish"
  assert spec["training"]["num_envs"] == 16 and spec["training"]["scenario"] == "open"
  assert spec["training"]["env_config"]["time_limit"] == 3.0 and spec["seed"] == 0
  assert spec["reward"] == {**spec["reward"], "progress_per_m": 1.0, "contact_onset": -1.0, "success": 5.0,
                            "turn_change_per_w_max": -0.0}
  # saved after every evaluation while training; the last save says it finished
  assert spec["training"]["finished"] is True and spec["training"]["steps_done"] >= STEPS
  assert spec["versions"]["brax"] and spec["versions"]["jax"]
  z = np.load(os.path.join(d, "params.npz"))
  assert z["normalizer/mean"].shape == (41,) and np.all(z["normalizer/std"] > 0)
  assert z["policy/params/hidden_0/kernel"].shape == (41, 16)
  assert z["policy/params/hidden_2/kernel"].shape == (16, 4)   # loc and scale of 2 actions
  prog = json.load(open(os.path.join(d, "progress.json")))
  assert len(prog["rows"]) == 3 and prog["rows"][-1]["step"] >= STEPS
  lines = open(os.path.join(d, "progress.csv")).read().splitlines()
  assert lines[0].split(",") == list(ppo.COLUMNS) and len(lines) == 4
  for r in prog["rows"]:
    assert 0.0 <= r["success_rate"] <= 1.0 and r["eval_episodes"] == 8
    assert r["success_ci95_lo"] <= r["success_rate"] <= r["success_ci95_hi"]
  assert prog["rows"][-1]["steps_per_s"] > 0
  pol = policies.get("ppo:" + d)
  assert pol.name == "ppo:" + d


def test_short_run_raises_the_return(trained):
  rows = trained["rows"]
  first, last = rows[0]["eval_reward"], rows[-1]["eval_reward"]
  assert last > first + 0.2, (first, last)


def test_reward_weights_scale_their_terms(env, states):
  """NavEnv's reward with RewardWeights: progress x2 and a turn-change penalty
  give 2 * (the default reward) - 0.5 * |w after - w before| / w_max on a
  step with no contact and no success; the near term takes
  near * (1 - clearance / near_margin) off where the clearance after the step
  is inside the margin, and nothing beyond it."""
  from mjx_env import world as world_lib
  from mjx_env.env import RewardWeights
  other = NavEnv("open", env.scenario_config, env.config, normalize_action=True,
                 reward_weights=RewardWeights(progress=2.0, turn_change=0.5))
  wide = NavEnv("open", env.scenario_config, env.config, normalize_action=True,
                reward_weights=RewardWeights(near=0.3, near_margin=10.0))     # every pose is near
  narrow = NavEnv("open", env.scenario_config, env.config, normalize_action=True,
                  reward_weights=RewardWeights(near=0.3, near_margin=0.001))   # none is
  s0 = jax.tree.map(lambda x: x[0], states)

  @jax.jit
  def both(a):
    n0, n1, n2, n3 = env.step(s0, a), other.step(s0, a), wide.step(s0, a), narrow.step(s0, a)
    ps = n2.pipeline_state
    clear = world_lib.clearance(ps.world, wide.drive.pose(ps.physics)[:2], wide.robot.radius, ps.episode.time)
    return (n0.reward, n1.reward, n2.reward, n3.reward, clear, n1.pipeline_state.twist,
            n1.pipeline_state.episode.collisions)
  r0, r1, r2, r3, clear, twist, coll = both(jnp.array([1.0, 1.0]))
  assert int(coll) == 0 and float(r0) > 0.0           # drove toward the goal, touched nothing
  turn = abs(float(twist[1]) - float(s0.pipeline_state.twist[1])) / env.robot.w_max
  assert turn > 0.05
  np.testing.assert_allclose(float(r1), 2.0 * float(r0) - 0.5 * turn, rtol=1e-5, atol=1e-7)
  assert 0.001 < float(clear) < 10.0
  np.testing.assert_allclose(float(r2), float(r0) - 0.3 * (1.0 - float(clear) / 10.0), rtol=1e-5, atol=1e-7)
  assert float(r3) == float(r0)
  with pytest.raises(ConfigError, match="reward.contact"):
    NavEnv("open", env.scenario_config, env.config, reward_weights=RewardWeights(contact=-1.0))
  with pytest.raises(ConfigError, match="reward.near_margin"):
    NavEnv("open", env.scenario_config, env.config, reward_weights=RewardWeights(near_margin=0.0))


def test_flat_obs_equals_the_env_bitwise(env, states, observations):
  flat = jax.jit(jax.vmap(lambda o: learned.flat_obs(o, env.robot, env.obs_bins)))
  np.testing.assert_array_equal(np.asarray(flat(states.pipeline_state.observation)), np.asarray(states.obs))
  theirs = jax.jit(jax.vmap(lambda o: env_flat(env, o)))(observations)
  np.testing.assert_array_equal(np.asarray(flat(observations)), np.asarray(theirs))
  rosbot = NavEnv("open", config=EnvConfig(robot="rosbot2", backend="planar"), obs_bins=24)
  both = jax.jit(lambda k: (lambda o: (jax.vmap(lambda x: learned.flat_obs(x, rosbot.robot, 24))(o),
                                        jax.vmap(lambda x: env_flat(rosbot, x))(o)))(random_obs(k, rosbot.robot, 3)))
  ours, theirs = both(jax.random.PRNGKey(1))
  np.testing.assert_array_equal(np.asarray(ours), np.asarray(theirs))
  assert ours.shape == (3, 24 + 5 + 4)


def test_lidar_clip_of_the_observation(env, observations):
  """--obs-lidar-max R: each ray clipped to R metres and divided by R, the
  rest of the vector unchanged; the env's and the loader's functions agree."""
  near = NavEnv("open", env.scenario_config, env.config, normalize_action=True, obs_lidar_max=1.0)
  fns = jax.jit(jax.vmap(lambda o: (env_flat(near, o), learned.flat_obs(o, env.robot, 36, 1.0),
                                    learned.flat_obs(o, env.robot, 36))))
  clipped, loader, full = (np.asarray(a) for a in fns(observations))
  np.testing.assert_array_equal(clipped, loader)
  r = np.minimum(np.asarray(observations.scan.ranges), 1.0).reshape(3, 36, -1).min(-1)
  np.testing.assert_allclose(clipped[:, :36], r, rtol=1e-6)
  np.testing.assert_array_equal(clipped[:, 36:], full[:, 36:])
  assert np.any(clipped[:, :36] != full[:, :36])


def test_log_lidar_scale_of_the_observation(env, observations):
  """--obs-lidar-scale log: log(r / range_min) / log(lidar_max / range_min),
  r clipped to [range_min, lidar_max]: 0 at range_min, 1 at lidar_max."""
  log_env = NavEnv("open", env.scenario_config, env.config, normalize_action=True, obs_lidar_scale="log")
  o = observations.replace(scan=observations.scan.replace(
      ranges=observations.scan.ranges.at[:, 0].set(0.05).at[:, 1].set(jnp.inf)))
  fns = jax.jit(jax.vmap(lambda x: (env_flat(log_env, x), learned.flat_obs(x, env.robot, 36, 0.0, "log"))))
  ours, loader = (np.asarray(a) for a in fns(o))
  np.testing.assert_array_equal(ours, loader)
  lo, top = env.robot.lidar.range_min, env.robot.lidar.range_max
  r = np.clip(np.asarray(o.scan.ranges), lo, top).reshape(3, 36, -1).min(-1)
  np.testing.assert_allclose(ours[:, :36], np.log(r / lo) / np.log(top / lo), rtol=1e-5, atol=1e-6)
  assert np.all(ours[:, 0] == 0.0) and np.all((ours[:, :36] >= 0) & (ours[:, :36] <= 1))


def test_loaded_policy_reads_its_lidar_clip(trained, env, observations, tmp_path):
  """A policy whose policy.json says lidar_max = 1 m sees its lidar so: it acts
  on ranges r as the same network clipped at range_max acts on
  min(r, 1 m) * range_max / 1 m."""
  import shutil
  d = str(tmp_path / "near")
  shutil.copytree(trained["out_dir"], d, ignore=shutil.ignore_patterns("checkpoints"))
  sj = json.load(open(os.path.join(d, "policy.json")))
  assert sj["observation"]["lidar_max"] == env.robot.lidar.range_max   # the default, recorded
  sj["observation"]["lidar_max"] = 1.0
  json.dump(sj, open(os.path.join(d, "policy.json"), "w"))
  near, full = learned.load_ppo(d), learned.load_ppo(trained["out_dir"])
  top = env.robot.lidar.range_max
  scaled = observations.replace(scan=observations.scan.replace(
      ranges=jnp.minimum(observations.scan.ranges, 1.0) * top))
  a = np.asarray(jax.vmap(lambda o: near.act(near.default_params(env.robot), near.init(None), o)[0])(observations))
  b = np.asarray(jax.vmap(lambda o: full.act(full.default_params(env.robot), full.init(None), o)[0])(scaled))
  np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
  sj["observation"]["lidar_max"] = 9.0
  with pytest.raises(ConfigError, match="lidar_max"):
    learned.check_compatible(sj, env.robot)
  sj["observation"].update(lidar_max=1.0, lidar_scale="sqrt")
  with pytest.raises(ConfigError, match="lidar_scale"):
    learned.check_compatible(sj, env.robot)


def test_loaded_act_is_brax_mean_action_jittable_batch_independent(trained, env, observations):
  pol = learned.load_ppo(trained["out_dir"])
  params = pol.default_params(env.robot)
  mem = pol.init(params)
  assert mem.dtype == jnp.int32
  obs = observations
  act = jax.jit(jax.vmap(lambda o: pol.act(params, mem, o)[0]))
  tw3 = np.asarray(act(obs))
  tw1 = np.asarray(act(jax.tree.map(lambda x: x[1:2], obs)))
  np.testing.assert_array_equal(tw1[0], tw3[1])
  assert len({tuple(r) for r in tw3.tolist()}) == 3   # different observations, different actions
  # brax's own deterministic inference on the same observation, from train's return
  infer = trained["make_policy"](trained["params"], deterministic=True)
  x = jax.jit(jax.vmap(lambda o: env_flat(env, o)))(obs)
  a, _ = jax.jit(infer)(x, jax.random.PRNGKey(0))
  scale = np.array([env.robot.v_max, env.robot.w_max], np.float32)
  # equal up to float32 rounding: the loaded MLP sums each layer in input order
  np.testing.assert_allclose(tw3, np.clip(np.asarray(a), -1, 1) * scale, rtol=1e-5, atol=1e-6)
  assert np.all(np.abs(tw3) <= scale + 1e-7)
  # the mean action is tanh(loc): from the raw network output
  norm, pp, _ = trained["params"]
  from brax.training.acme import running_statistics
  nets = learned.make_networks(41, json.load(open(os.path.join(trained["out_dir"], "policy.json")))["network"])
  logits = nets.policy_network.apply(running_statistics.NestedMeanStd(mean=norm.mean, std=norm.std), pp, x)
  np.testing.assert_allclose(np.asarray(a), np.tanh(np.asarray(logits)[:, :2]), rtol=1e-6, atol=1e-7)


def test_loaded_policy_runs_in_the_evaluation_rollout(trained, env):
  from eval.pipeline import rollout
  pol = policies.get("ppo:" + trained["out_dir"])
  eval_env = NavEnv("open", env.scenario_config, env.config)   # twist commands, as batchnav eval
  rec = rollout.make_runner(eval_env, pol)(pol.default_params(eval_env.robot), rollout.episode_keys(0, range(2)))
  rec = rec.columns() if hasattr(rec, "columns") else {k: np.asarray(v) for k, v in rec.items()}
  assert rec["outcome"].shape == (2,) and np.all(rec["outcome"] >= 0)   # every episode finished
  assert np.all(np.isfinite(rec["path_length_m"])) and np.all(rec["path_length_m"] > 0.1)


def test_other_robot_fails_in_one_line(trained):
  d = trained["out_dir"]
  pol = policies.get("ppo:" + d)
  params = pol.default_params(robots.get("turtlebot3_burger"))
  pol.check(params, robots.get("turtlebot3_burger"))
  with pytest.raises(ConfigError) as e:
    pol.check(params, robots.get("rosbot2"))
  msg = str(e.value)
  assert "\n" not in msg and "turtlebot3_burger" in msg and "rosbot2" in msg
  from eval.pipeline import spec
  with pytest.raises(ConfigError, match="rosbot2"):
    spec.resolve("open", "ppo:" + d, "rosbot2")
  spec.resolve("open", "ppo:" + d, "turtlebot3_burger")
  sj = json.load(open(os.path.join(d, "policy.json")))
  other = {**sj, "robot": {**sj["robot"], "lidar_num_rays": 720}}
  with pytest.raises(ConfigError, match="lidar_num_rays"):
    learned.check_compatible(other, robots.get("turtlebot3_burger"))
  other = {**sj, "observation": {**sj["observation"], "obs_bins": 7}}
  with pytest.raises(ConfigError, match="obs_bins"):
    learned.check_compatible(other, robots.get("turtlebot3_burger"))
  with pytest.raises(ConfigError, match="no policy.json"):
    policies.get("ppo:" + os.path.dirname(d))


def _args(*argv):
  ap = argparse.ArgumentParser()
  ppo.add_train_parser(ap.add_subparsers(dest="cmd"))
  return ap.parse_args(["train", *argv])


@pytest.mark.parametrize("argv, match", [
    (["--algo", "sac"], "--algo"),
    (["--num-timesteps", "0"], "--num-timesteps"),
    (["--hidden", "64,x"], "--hidden"),
    (["--hidden", "64,0"], "--hidden"),
    (["--scenario", "nope"], "scenario"),
    (["--robot", "nope"], "robot"),
    (["--set", "scenario.nope=1"], "nope"),
    (["--set", "policy.gain=1"], "policy"),
    (["--backend", "gpu"], "--backend"),
    (["--num-envs", "12", "--batch-size", "5"], "num_envs"),
    (["--obs-bins", "7"], "obs_bins"),
    (["--obs-lidar-max", "9"], "obs_lidar_max"),
    (["--obs-lidar-max", "-1"], "obs_lidar_max"),
    (["--obs-lidar-scale", "sqrt"], "obs_lidar_scale"),
    (["--reward-contact", "-1"], "reward_contact"),
])
def test_bad_train_input_is_one_line_before_compile(tmp_path, argv, match):
  with pytest.raises(ConfigError, match=match) as e:
    ppo.cmd_train(_args("--out", str(tmp_path / "x"), "--num-timesteps", "100", *argv))
  assert "\n" not in str(e.value)
  assert not os.path.exists(tmp_path / "x")


def test_bad_train_options():
  with pytest.raises(ConfigError, match="unknown option"):
    ppo.make_config(num_env=4)
  with pytest.raises(ConfigError, match="activation"):
    ppo.make_config(activation="sigmoid")
  with pytest.raises(ConfigError, match="policy_hidden"):
    ppo.make_config(policy_hidden=(32, -1))
  assert ppo.make_config(policy_hidden=[32, 8]).policy_layers == (32, 8)
  assert ppo.parse_hidden("64, 64") == (64, 64)


def test_brax_shim_replicates_like_pmap():
  tree = {"a": jnp.arange(3.0), "b": (jnp.ones((2, 2), jnp.int32), jnp.float32(2.5))}
  devs = jax.local_devices()
  rep = brax_compat.device_put_replicated(tree, devs)
  for x, r in zip(jax.tree.leaves(tree), jax.tree.leaves(rep)):
    assert r.shape == (len(devs),) + x.shape and r.dtype == x.dtype
    np.testing.assert_array_equal(np.asarray(r.addressable_shards[0].data.squeeze(0)), np.asarray(x))
  out = jax.pmap(lambda t: jax.tree.map(lambda v: v * 2, t), axis_name=brax_compat.BRAX_AXIS_NAME)(rep)
  assert out["a"].sharding == rep["a"].sharding    # same placement as pmap's own outputs
  np.testing.assert_array_equal(np.asarray(out["a"])[0], [0.0, 2.0, 4.0])
  brax_compat.install()
  brax_compat.install()   # idempotent
  assert not brax_compat.needed()
  again = jax.device_put_replicated(tree, devs)
  assert jax.tree.structure(again) == jax.tree.structure(rep)


@pytest.mark.parametrize("name", ["ppo_clutter", "ppo_clutter_h200"])
def test_shipped_clutter_policy_loads_and_acts(env, observations, name):
  """assets/policies/ppo_clutter (docs/learned.md), the learned baseline the
  leaderboard runs, and ppo_clutter_h200, the 400 M-step GPU run: finished
  clutter runs for the TurtleBot3 that load by their documented spelling
  and act within the robot's limits."""
  d = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "assets", "policies", name)
  spec = json.load(open(os.path.join(d, "policy.json")))
  assert spec["training"]["scenario"] == "clutter" and spec["training"]["finished"]
  assert spec["robot"]["name"] == env.robot.name
  pol = policies.get("ppo:" + d)
  params = pol.default_params(env.robot)
  mem = pol.init(params)
  tw = np.asarray(jax.jit(jax.vmap(lambda o: pol.act(params, mem, o)[0]))(observations))
  scale = np.array([env.robot.v_max, env.robot.w_max], np.float32)
  assert np.all(np.isfinite(tw)) and np.all(np.abs(tw) <= scale + 1e-7)
