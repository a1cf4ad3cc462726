"""The planar backend against the MJX backend on the same worlds."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mjx_env
from mjx_env import world as world_lib
from mjx_env.scenarios import clutter


def _env(backend, **kw):
  sc = clutter.ClutterConfig(max_boxes=0, max_pillars=1, boxes_min=0, boxes_max=0, pillars_min=0,
                             pillars_max=1)
  return mjx_env.NavEnv("clutter", sc, mjx_env.EnvConfig(backend=backend, time_limit=12.0, **kw))


@pytest.fixture(scope="module")
def pair():
  out = {}
  for be in ("mjx", "planar"):
    env = _env(be)
    reset = jax.jit(lambda w, env=env: env.reset_world(w, jax.random.PRNGKey(0), jax.random.PRNGKey(1),
                                                       forward=False))   # as the rollouts
    out[be] = (env, reset, jax.jit(env.step))
  return out


def _wall_world(env):
  w = world_lib.empty(env.scenario_config.num_boxes, env.scenario_config.num_pillars)
  p = jnp.array([1.0, 0.3])
  return w.replace(box_pos=w.box_pos.at[0].set(p), box_pos_to=w.box_pos_to.at[0].set(p),
                   box_half=w.box_half.at[0].set(jnp.array([0.05, 1.0])),
                   box_yaw=w.box_yaw.at[0].set(0.3), box_valid=w.box_valid.at[0].set(True),
                   goal=jnp.array([50.0, 0.0]))


def _roll(pair, be, world, cmds):
  env, reset, step = pair[be]
  s = reset(world)
  poses, scans = [], [np.asarray(s.pipeline_state.observation.scan.ranges)]
  for c in cmds:
    s = step(s, jnp.asarray(c, jnp.float32))
    poses.append(np.asarray(env.drive.pose(s.pipeline_state.physics)))
    scans.append(np.asarray(s.pipeline_state.observation.scan.ranges))
  return np.array(poses), np.array(scans), s.pipeline_state.episode


def test_same_scan_at_same_pose(pair):
  w = _wall_world(pair["mjx"][0])
  _, sm, _ = _roll(pair, "mjx", w, [])
  _, sp, _ = _roll(pair, "planar", w, [])
  np.testing.assert_array_equal(sm, sp)


def test_free_space_motion_agrees(pair):
  w = _wall_world(pair["mjx"][0]).replace(box_valid=jnp.zeros(4, bool))
  cmds = [(0.2, 0.5)] * 50 + [(0.15, -1.0)] * 50
  pm, sm, _ = _roll(pair, "mjx", w, cmds)
  pp, sp, _ = _roll(pair, "planar", w, cmds)
  np.testing.assert_allclose(pm, pp, atol=1e-4)
  assert np.all(np.isinf(sm)) and np.all(np.isinf(sp))   # nothing to see in an empty world


def test_contact_onset_and_sliding_agree(pair):
  """Driving obliquely into a wall: both stop the body at the footprint, count
  one onset at the same step (to a physics step), and slide along it."""
  w = _wall_world(pair["mjx"][0])
  cmds = [(0.22, 0.0)] * 60
  pm, _, em = _roll(pair, "mjx", w, cmds)
  pp, _, ep = _roll(pair, "planar", w, cmds)
  assert int(em.collisions) == int(ep.collisions) == 1
  assert abs(float(em.first_collision_time) - float(ep.first_collision_time)) <= 0.011
  assert float(ep.min_clearance) > -1e-3                  # planar: never inside
  assert -0.02 < float(em.min_clearance) < 0.0           # MJX: soft contact, a few mm
  k = int(float(ep.first_collision_time) / 0.1) - 1      # control steps before the contact
  np.testing.assert_allclose(pm[:k], pp[:k], atol=1e-4)
  # After it both slide along the wall (it is yawed by 0.3 rad, so sliding lowers y);
  # their sliding speeds differ (MJX: soft contact against a per-axis clipped push).
  assert pm[-1, 1] < pm[k, 1] - 0.02 and pp[-1, 1] < pp[k, 1] - 0.02


def test_outcomes_agree_on_clutter():
  """Paired outcomes on a small batch of clutter worlds (the 2,000-episode
  comparison is in docs/backends.md). The default 8-world batch: the time
  limit is traced, so these are the programs test_guarantees runs."""
  from eval.pipeline import spec as config_lib
  from eval.pipeline import evaluation
  recs = {}
  for be in ("mjx", "planar"):
    spec = config_lib.resolve(sets=["time_limit=40", f"env.backend={be}"])
    recs[be], t = evaluation.run_episodes(spec, np.arange(8), 0, solvable=False)
    assert t["batch_size"] == 8
  agree = np.mean(recs["mjx"]["outcome"] == recs["planar"]["outcome"])
  assert agree >= 7 / 8, (recs["mjx"]["outcome"], recs["planar"]["outcome"])
  assert len(set(recs["planar"]["outcome"])) > 1   # not all one outcome (e.g. all timeouts)
