"""The guarantees behind numbers users publish (README "Guarantees")."""
import hashlib
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mjx_env
import policies
from eval import cli
from eval.pipeline import spec as config_lib
from eval.pipeline import envs, evaluation
from eval.stats import metrics
from eval.output import results
from eval.pipeline import rollout
from mjx_env import scenarios
from mjx_env.observation import Observation
from mjx_env.outcomes import NUMERICAL_FAILURE, OUTCOMES
from mjx_env.sensors import LaserScan

HASHES = os.path.join(os.path.dirname(__file__), "data", "world_hashes.json")
SHORT = ["time_limit=3"]


def _same(a: dict, b: dict, keys=None):
  for k in keys or a:
    x, y = np.asarray(a[k]), np.asarray(b[k])
    ok = np.array_equal(x, y, equal_nan=True) if x.dtype.kind == "f" else np.array_equal(x, y)
    assert ok, f"column {k} differs: {x} vs {y}"


@pytest.fixture(scope="module")
def short_spec():
  return config_lib.resolve(sets=SHORT)


@pytest.fixture(scope="module")
def planar_spec():
  return config_lib.resolve(sets=SHORT + ["env.backend=planar"])


def test_batch_size_independence(short_spec, planar_spec):
  """Episode i's record is bitwise the same in a batch of 1, 8 or 1024, in
  chunks, and out of order. (MJX for 1 and 8; the 1024-world batch on the
  planar backend, whose rollout machinery is the same, to keep CI short.)"""
  r8, t8 = evaluation.run_episodes(short_spec, np.arange(7), 0, solvable=False)
  assert t8["batch_size"] == 8     # 7 episodes padded to the 8-world bucket
  r1, _ = evaluation.run_episodes(short_spec, np.arange(7), 0, batch_size=1, solvable=False)
  _same(r8, r1)
  rev, _ = evaluation.run_episodes(short_spec, np.arange(6, -1, -1), 0, solvable=False)
  _same(r8, {k: v[::-1] for k, v in rev.items()})
  p8, _ = evaluation.run_episodes(planar_spec, np.arange(7), 0, solvable=False)
  p3, _ = evaluation.run_episodes(planar_spec, np.arange(7), 0, batch_size=3, solvable=False)  # 3+3+1 padded
  big, _ = evaluation.run_episodes(planar_spec, np.arange(1024), 0, batch_size=1024, solvable=False)
  _same(p8, p3)
  _same(p8, {k: v[:7] for k, v in big.items()})
  assert sum(metrics.outcome_counts(big["outcome"]).values()) == 1024


def test_prepared_programs_are_the_ones_the_run_uses(planar_spec, monkeypatch):
  """evaluation.prepare (what a leaderboard calls for its next entries)
  compiles in background threads the very programs run_episodes then asks
  for: a run started while they compile shares each compile (one program
  object per program, whichever thread compiled it), and its records are
  a plain run's."""
  monkeypatch.setenv("BATCHNAV_COMPILE_AHEAD", "1")   # whatever the suite's environment says
  ref, _ = evaluation.run_episodes(planar_spec, np.arange(7), 0)
  envs._COMPILED.clear()      # a fresh process's view (the compiles themselves may come from the disk cache)
  futs = evaluation.prepare(planar_spec, 7, 0)
  assert len(futs) == 3       # prelude, rollout, shortest-path columns
  rec, _ = evaluation.run_episodes(planar_spec, np.arange(7), 0)
  programs = {id(f.result()) for f in futs}
  assert programs == {id(f.result()) for f in envs._COMPILED.values()}
  _same(ref, rec)


def test_thread_local_jax_context_compiles_in_the_callers_thread(planar_spec, monkeypatch):
  """Inside a thread-local jax context (`with jax.default_device(cpu)` in a
  user's test on a GPU host), which background threads do not see, nothing
  compiles ahead or beside, and a program compiled outside the context is
  not handed out inside it (nor the other way round)."""
  monkeypatch.setenv("BATCHNAV_COMPILE_AHEAD", "1")
  cpu = jax.devices("cpu")[0]
  assert envs.compile_beside()
  with jax.default_device(cpu):
    assert not envs.compile_beside()
    assert evaluation.prepare(planar_spec, 7, 0) is None
  f, x = jax.jit(lambda v: v + 1), jnp.ones(3)
  outside = envs.compiled(f, x)
  with jax.default_device(cpu):
    inside = envs.compiled(f, x)
  assert inside is not outside and envs.compiled(f, x) is outside


SHIPPED = policies.names() + ("subsumption(state_machine)", "ppo:assets/policies/ppo_clutter")


def _observations(robot, n: int, path_points: int) -> Observation:
  """n different observations in the robot's layout: each row's nearest
  return 0.1-1.5 m away and the rest up to 4 m beyond, a fifth of the rays
  missing, random odometry, goal, twist and plan."""
  ks = jax.random.split(jax.random.PRNGKey(5), 8)
  rays = robot.lidar.num_rays
  ranges = jnp.where(jax.random.uniform(ks[0], (n, rays)) < 0.2, jnp.inf,
                     jax.random.uniform(ks[1], (n, 1), minval=0.1, maxval=1.5)
                     + jax.random.uniform(ks[7], (n, rays), maxval=4.0) ** 2)
  scan = LaserScan(ranges=ranges, angle_min=robot.lidar.angle_min, angle_increment=robot.lidar.angle_increment,
                   range_min=robot.lidar.range_min, range_max=robot.lidar.range_max)
  goal = jax.random.normal(ks[2], (n, 2)) * 3.0
  path = jnp.linspace(0.0, 1.0, max(path_points, 1))[None, :path_points, None] * goal[:, None, :]
  return Observation(scan=scan, ranges=jax.random.uniform(ks[3], (n, robot.num_ranges), minval=0.05, maxval=2.0),
                     imu_yaw=jnp.zeros(n), odom=jax.random.normal(ks[4], (n, 3)) * 0.5,
                     odom_distance=jnp.zeros(n), goal=goal,
                     twist=jax.random.uniform(ks[5], (n, 2), minval=-1.0) * jnp.array([0.22, 2.84]),
                     time=jnp.zeros(n), path=path + 0.05 * jax.random.normal(ks[6], path.shape),
                     goal_is_line=jnp.zeros(n, bool))


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_controller_acts_alike_at_every_batch_size(name):
  """A controller's command for one observation is bitwise the same in a
  batch of 8 and of 64 (all 64 observations compared). XLA:CPU picks a reduction's order by the batch's
  shape, so a plain jnp.sum over the scan breaks this (potential_field did
  before policies.fixed_sum: 7 of 8 clutter episodes drifted by step 25)."""
  pol = policies.get(name)
  robot = mjx_env.robots.get("rosbot2" if pol.needs_ranges else "turtlebot3_burger")
  params = pol.default_params(robot)
  obs = _observations(robot, 64, config_lib.PLAN_POINTS if pol.needs_path else 0)
  act = jax.jit(jax.vmap(lambda o: pol.act(params, pol.init(params), o)))
  big = act(obs)
  for i in range(0, 64, 8):   # all 64 rows in batches of 8: one program of each size
    small = act(jax.tree.map(lambda x: x[i:i + 8], obs))
    for a, b in zip(jax.tree.leaves(small), jax.tree.leaves(big)):
      np.testing.assert_array_equal(np.asarray(a), np.asarray(b)[i:i + 8])
  if not name.endswith("primitives"):   # the primitives are open loop: time alone sets the command
    assert len({tuple(r) for r in np.asarray(big[0]).tolist()}) >= 4   # the observations do steer it


def test_nearby_episode_counts_share_one_program(planar_spec):
  """2, 5 and 8 episodes run in the same 8-world bucket: one compile, not three,
  and the shorter runs are the longer run's first episodes."""
  env = envs.env_for(planar_spec)
  run = envs.runner(env, planar_spec.policy)
  recs = {2: evaluation.run_episodes(planar_spec, np.arange(2), 0, solvable=False)}
  compiled = run._cache_size()
  recs.update({n: evaluation.run_episodes(planar_spec, np.arange(n), 0, solvable=False) for n in (5, 8)})
  assert {t["batch_size"] for _, t in recs.values()} == {8}
  assert run._cache_size() == compiled
  _same({k: v[:2] for k, v in recs[8][0].items()}, recs[2][0])
  assert [evaluation.batch_bucket(n) for n in (1, 8, 9, 15, 16, 17, 1000, 4096, 10000)] == \
      [8, 8, 9, 15, 16, 18, 1024, 4096, 10240]
  for n in range(9, 5000, 7):
    assert n <= evaluation.batch_bucket(n) < 1.125 * n


def test_same_command_twice_identical_files(tmp_path):
  argv = ["eval", "--num-episodes", "7", "--seed", "11", "--no-plots", "--quiet", "--set", SHORT[0]]
  a, b = str(tmp_path / "a"), str(tmp_path / "b")
  assert cli.main(argv + ["--out", a]) == 0
  assert cli.main(argv + ["--out", b]) == 0
  pa, pb = (open(os.path.join(d, "episodes.parquet"), "rb").read() for d in (a, b))
  assert pa == pb
  sa, sb = (results.read_json(os.path.join(d, "summary.json")) for d in (a, b))
  for s in (sa, sb):
    s.pop("timing")
  assert sa == sb


def _world_hash(scenario: str) -> str:
  cfg_cls, gen = scenarios.get(scenario)
  keys = rollout.episode_keys(0, np.arange(4))
  if scenarios.info(scenario).episode_indexed:
    ws = jax.jit(jax.vmap(lambda k, i: gen(cfg_cls(), mjx_env.world_key(k), 0.105, i)))(keys, jnp.arange(4))
  else:
    ws = jax.jit(jax.vmap(lambda k: gen(cfg_cls(), mjx_env.world_key(k), 0.105)))(keys)
  h = hashlib.sha256()
  for leaf in jax.tree.leaves(ws):
    h.update(np.asarray(leaf).tobytes())
  return h.hexdigest()


@pytest.mark.parametrize("scenario", sorted(scenarios.SCENARIOS))
def test_pinned_random_streams(scenario):
  """The first worlds of seed 0 hash to stored values: a JAX or generator change
  that alters the random streams fails here, loudly, instead of silently
  changing published numbers. After an intended change, regenerate with
  `python tests/test_guarantees.py --update`."""
  stored = json.load(open(HASHES))
  assert scenario in stored, f"no stored hash for {scenario}; run with --update"
  assert _world_hash(scenario) == stored[scenario], (
      f"{scenario}: worlds of seed 0 changed (JAX {jax.__version__}); results are not comparable "
      "with those of the pinned versions")


def test_results_record_prng_and_versions(short_spec):
  v = results.versions()
  for k in ("jax", "jaxlib", "mujoco", "mujoco-mjx", "brax", "jax_prng_impl", "device"):
    assert v[k]
  assert v["jax_prng_impl"] == "threefry2x32"


def test_nan_world_is_quarantined(planar_spec):
  """A NaN in one world: that episode is numerical_failure from its first
  non-finite step and frozen; every other world is bitwise unchanged; the
  summary stays finite and leaves it out of the other denominators."""
  env = envs.env_for(planar_spec)
  pol = policies.get("state_machine")
  run = rollout.make_runner(env, pol)
  keys = rollout.episode_keys(0, np.arange(5))
  worlds = jax.vmap(lambda k: env.generate_world(mjx_env.world_key(k)))(keys)
  clean = run(planar_spec.params, keys, None, None, worlds).columns()
  # A NaN radius of pillar 0 in world 2, after the start: the robot's clearance
  # (and everything downstream) becomes NaN at the first physics step.
  bad = worlds.replace(pillar_radius=worlds.pillar_radius.at[2, 0].set(jnp.nan))
  rec = run(planar_spec.params, keys, None, None, bad).columns()
  assert rec["outcome"][2] == NUMERICAL_FAILURE
  others = [0, 1, 3, 4]
  _same({k: v[others] for k, v in clean.items()}, {k: v[others] for k, v in rec.items()})
  assert np.isfinite(rec["path_length_m"][2]) and rec["duration_s"][2] == 0.0
  s = metrics.summarize(rec, seed=0)
  assert s["outcomes"]["numerical_failure"]["count"] == 1
  assert s["outcomes"]["success"]["denominator"] == 4 and s["valid_episodes"] == 4
  assert sum(o["count"] for o in s["outcomes"].values()) == 5
  for m in s["metrics"].values():
    assert m["mean"] is None or np.isfinite(m["mean"])


def test_nan_mid_episode_freezes_at_first_bad_step(planar_spec):
  """A controller that emits NaN after 1 s: the episode ends there, its state
  frozen at the last finite step."""
  from policies.base import Policy
  sm = policies.get("state_machine")

  def act(params, memory, obs):
    tw, mem = sm.act(params, memory, obs)
    return jnp.where(obs.time >= 1.0, jnp.nan, tw), mem

  bad_pol = Policy(name="nan_after_1s", params_cls=sm.params_cls, default_params=sm.default_params,
                   init=sm.init, act=act)
  env = envs.env_for(planar_spec)
  keys = rollout.episode_keys(0, np.arange(2))
  rec = rollout.make_runner(env, bad_pol)(planar_spec.params, keys).columns()
  assert np.all(rec["outcome"] == NUMERICAL_FAILURE)
  np.testing.assert_allclose(rec["duration_s"], 1.0, atol=1e-6)
  assert np.all(np.isfinite(rec["path_length_m"])) and np.all(rec["path_length_m"] > 0)


def test_every_episode_once(planar_spec):
  rec, _ = evaluation.run_episodes(planar_spec, np.arange(7), 0, batch_size=3, solvable=False)  # 3+3+1
  assert list(rec["episode"]) == list(range(7))
  assert set(rec["outcome_name"]) <= set(OUTCOMES)
  assert sum(metrics.outcome_counts(rec["outcome"]).values()) == 7


if __name__ == "__main__":
  import sys
  if "--update" in sys.argv:
    json.dump({s: _world_hash(s) for s in sorted(scenarios.SCENARIOS)}, open(HASHES, "w"), indent=2)
    print(f"wrote {HASHES}")
