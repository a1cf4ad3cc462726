"""The lidar's tile index of a map's boxes (mjx_env/maps/lidar_index.py):
scans cast against a tile's list read what scans against every box read,
bit for bit, in the sensors, in an evaluation's rollout and in a sweep's
grid, and the index is left out wherever the noise could bring a reading
in from beyond its reach."""
import contextlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mjx_env
import policies
from eval.pipeline import rollout
from mjx_env import robots, sensors
from mjx_env.maps import lidar_index
from mjx_env.scenarios import occupancy_map as om

ROB = robots.get("turtlebot3_burger")
DEPOT = om.MapConfig(map="depot")


@pytest.fixture(scope="module")
def depot():
  w = jax.jit(lambda k: om.generate(DEPOT, k, ROB.radius))(jax.random.PRNGKey(3))
  return w, lidar_index.of_map(DEPOT.geometry(), ROB.lidar.range_max)


def test_normal_draws_lie_within_the_bound():
  """needed_reach relies on |jax.random.normal| <= NORMAL_BOUND in float32:
  sqrt(2) erfinv of the most extreme uniforms it can draw."""
  lo = np.nextafter(np.float32(-1), np.float32(0))
  hi = np.nextafter(np.float32(1), np.float32(0))
  ext = np.sqrt(np.float32(2)) * np.asarray(jax.lax.erf_inv(jnp.array([lo, hi], jnp.float32)))
  assert np.all(np.abs(ext) < sensors.NORMAL_BOUND), ext
  x = jax.random.normal(jax.random.PRNGKey(0), (1 << 20,))
  assert float(jnp.max(jnp.abs(x))) < sensors.NORMAL_BOUND


def test_lists_hold_every_box_within_reach(depot):
  """Each tile's list is every box whose bounding square lies within reach
  of the tile (and within a millimetre of it, none farther), much shorter than the map's 1,134 slots."""
  _, idx = depot
  lo, hi = lidar_index.bounds(DEPOT.geometry().box_pos, DEPOT.geometry().box_half, DEPOT.geometry().box_yaw)
  rng = np.random.default_rng(0)
  for t in rng.choice(idx.nx * idx.ny, 40, replace=False):
    ix, iy = t % idx.nx, t // idx.nx
    x, y = idx.x0 + ix * idx.tile, idx.y0 + iy * idx.tile
    gx = np.maximum(0, np.maximum(lo[:, 0] - (x + idx.tile), x - hi[:, 0]))
    gy = np.maximum(0, np.maximum(lo[:, 1] - (y + idx.tile), y - hi[:, 1]))
    got, gap = set(idx.ids[t][idx.valid[t]]), np.hypot(gx, gy)
    assert set(np.flatnonzero(gap <= idx.reach)) <= got <= set(np.flatnonzero(gap <= idx.reach + 1e-3))
  assert idx.num_boxes == 1134 and idx.width < idx.num_boxes / 2


def test_cast_near_is_cast_bit_for_bit(depot):
  """From anywhere (free space, inside walls, outside the map), every ray's
  value is the full cast's where that is within reach, and beyond reach
  where that is."""
  w, idx = depot
  geo = DEPOT.geometry()
  rng = np.random.default_rng(1)
  lo, hi = geo.box_pos.min(0) - 6.0, geo.box_pos.max(0) + 6.0
  origins = jnp.asarray(rng.uniform(lo, hi, (384, 2)).astype(np.float32))
  headings = jnp.asarray(rng.uniform(-np.pi, np.pi, 384).astype(np.float32))
  ang = jnp.asarray(ROB.lidar.angles())
  z = ROB.lidar.mount[2]
  full = np.asarray(jax.jit(jax.vmap(lambda o, h: sensors.cast(w, o, z, h + ang)))(origins, headings))
  near = np.asarray(jax.jit(jax.vmap(lambda o, h: sensors.cast_near(w, idx, o, z, h + ang)))(origins, headings))
  within = full <= idx.reach
  assert 0.2 < within.mean() < 0.9      # both cases are exercised
  np.testing.assert_array_equal(near[within], full[within])
  assert np.all(near[~within] > idx.reach)


def test_contact_query_is_the_same_near_obstacles(depot):
  """The planar backend's nearest-obstacle query on a tile's boxes gives
  every box's (distance, gradient) bit for bit wherever the nearest lies
  within reach (a contact push needs it within the robot's radius), at
  points on, near and inside the walls and in the open."""
  from mjx_env import planar_backend
  w, idx = depot
  geo = DEPOT.geometry()
  rng = np.random.default_rng(4)
  corners = geo.box_pos[rng.integers(0, len(geo.box_pos), 512)] + geo.box_half[rng.integers(0, 1134, 512)] * \
      rng.choice([-1.0, 1.0], (512, 2))
  pts = np.concatenate([corners + rng.normal(0, 0.05, (512, 2)),
                        rng.uniform(geo.box_pos.min(0) - 5, geo.box_pos.max(0) + 5, (256, 2))]).astype(np.float32)
  near = lambda index: jax.jit(jax.vmap(lambda p: planar_backend._nearest(w, p, 0.0, index)))(jnp.asarray(pts))
  (d0, g0), (d1, g1) = near(None), near(idx)
  within = np.asarray(d0) <= idx.reach
  assert within.mean() > 0.6 and (np.asarray(d0) < ROB.radius).sum() > 100
  np.testing.assert_array_equal(np.asarray(d1)[within], np.asarray(d0)[within])
  np.testing.assert_array_equal(np.asarray(g1)[within], np.asarray(g0)[within])
  assert np.all(np.asarray(d1)[~within] > idx.reach)


def test_noise_decides_whether_the_index_is_used(depot):
  """The scan with noise reads the same through the index; noise that could
  bring a reading in from beyond reach turns the index off."""
  w, idx = depot
  env = mjx_env.NavEnv("map", DEPOT, mjx_env.EnvConfig(backend="planar"))
  assert env.box_index is idx and env.lidar_gate() is True
  assert mjx_env.NavEnv("map", DEPOT, mjx_env.EnvConfig(backend="planar"), lidar_index=False).box_index is None
  assert mjx_env.NavEnv("map", om.MapConfig(map="turtlebot3_world")).box_index is None   # lists ~ every box
  for sa, sr, ok in ((0.02, 0.01, True), (0.3, 0.0, False), (0.0, 0.2, False)):
    c = mjx_env.EnvConfig(backend="planar", lidar_sigma_abs=sa, lidar_sigma_rel=sr)
    assert env.lidar_gate(c) is ok
    assert bool(jax.jit(env.lidar_gate)(c)) is ok        # traced noise: the same answer
  noise = sensors.LidarNoise(sigma_abs=0.02, sigma_rel=0.01, dropout=0.05, angle_offset=0.01)
  poses = jnp.concatenate([w.start[None, :2] + jnp.asarray(np.random.default_rng(2).normal(0, 0.5, (64, 2)),
                                                            jnp.float32), jnp.zeros((64, 1))], 1)
  keys = jax.random.split(jax.random.PRNGKey(5), 64)

  def scans(use):
    return jax.jit(jax.vmap(lambda p, k: sensors.lidar(w, ROB.lidar, p, 0.0, noise, k, 0, idx, use).ranges))(
        poses, keys)
  np.testing.assert_array_equal(np.asarray(scans(True)), np.asarray(scans(False)))


def _records_equal(a, b):
  for k in a.__dataclass_fields__:
    x, y = np.asarray(getattr(a, k)), np.asarray(getattr(b, k))
    assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), k


def test_rollout_and_sweep_grid_read_the_same(depot, monkeypatch):
  """Episode records of a depot rollout with the index are those without it;
  a sweep's grid program shares one gate over its cells (a cond, not both
  casts under a select)."""
  cfg = mjx_env.EnvConfig(backend="planar", time_limit=2.0)
  on = mjx_env.NavEnv("map", DEPOT, cfg)
  off = mjx_env.NavEnv("map", DEPOT, cfg, lidar_index=False)
  pol = policies.get("state_machine")
  params = pol.default_params(on.robot)
  eps = np.arange(2)
  keys, ep = rollout.episode_keys(0, eps), jnp.asarray(eps, jnp.int32)
  worlds, plans = rollout.make_prelude(on)(keys, ep, on.scenario_config)
  args = (params, keys, on.scenario_config, cfg, worlds, ep, plans)
  _records_equal(rollout.make_runner(on, pol)(*args), rollout.make_runner(off, pol)(*args))

  cells = [cfg, cfg.replace(lidar_sigma_abs=0.5)]
  stack = lambda *xs: jnp.stack([jnp.asarray(x) for x in xs])
  config_b = jax.tree.map(stack, *cells)
  assert bool(on.lidar_gate(config_b)) is False and bool(on.lidar_gate(jax.tree.map(stack, cfg, cfg))) is True
  params_b = jax.tree.map(lambda x: stack(x, x), params)
  scen_b = jax.tree.map(lambda x: stack(x, x), on.scenario_config)

  def conds():
    grid = rollout.make_grid_runner(on, pol)
    return str(jax.make_jaxpr(grid)(params_b, keys, scen_b, config_b, worlds, ep, plans)).count(" cond[")
  shared = conds()
  monkeypatch.setattr(on, "shared_lidar_gate", lambda c: contextlib.nullcontext())   # each cell's own gate
  assert shared > conds()      # the reset's scan and the step's: one cond each
