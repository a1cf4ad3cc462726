"""Ray and distance primitives on the cases that break naive code: rays along
box faces, tangent to circles, from a robot touching a wall, obstacles at
range_min and range_max. Nothing returns NaN; the documented values hold."""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_env import geometry, sensors, world as world_lib


def _dirs(angles):
  a = jnp.asarray(angles, jnp.float32)
  return jnp.stack([jnp.cos(a), jnp.sin(a)], -1)


def test_ray_along_box_face():
  # Box [0, 2] x [0, 1]; rays along its bottom face y = 0 and its top face y = 1.
  c, h, yaw = jnp.array([[1.0, 0.5]]), jnp.array([[1.0, 0.5]]), jnp.array([0.0])
  t = geometry.ray_boxes(jnp.array([-1.0, 0.0]), _dirs([0.0]), c, h, yaw)
  assert np.isfinite(t).all() and float(t[0, 0]) == pytest.approx(1.0)   # grazing the face counts
  t = geometry.ray_boxes(jnp.array([-1.0, 1.0 + 1e-6]), _dirs([0.0]), c, h, yaw)
  assert np.isinf(t).all()                                                # just above: a miss
  t = geometry.ray_boxes(jnp.array([-1.0, 2.0]), _dirs([0.0, math.pi / 2, math.pi]), c, h, yaw)
  assert not np.isnan(t).any() and np.isinf(t).all()


def test_ray_tangent_to_circle():
  c, r = jnp.array([[2.0, 0.5]]), jnp.array([0.5])
  t = geometry.ray_circles(jnp.array([0.0, 0.0]), _dirs([0.0]), c, r)    # exactly tangent
  assert not np.isnan(t).any()
  assert float(t[0, 0]) == pytest.approx(2.0, abs=1e-3) or np.isinf(t[0, 0])
  t = geometry.ray_circles(jnp.array([0.0, -1e-3]), _dirs([0.0]), c, r)  # just missing
  assert np.isinf(t).all()
  t = geometry.ray_circles(jnp.array([0.0, 1e-3]), _dirs([0.0]), c, r)   # just hitting
  assert np.isfinite(t).all() and abs(float(t[0, 0]) - 2.0) < 0.05


def test_ray_from_inside_returns_exit():
  t = geometry.ray_boxes(jnp.zeros(2), _dirs([0.0]), jnp.zeros((1, 2)), jnp.ones((1, 2)), jnp.zeros(1))
  assert float(t[0, 0]) == pytest.approx(1.0)
  t = geometry.ray_circles(jnp.zeros(2), _dirs([1.0]), jnp.zeros((1, 2)), jnp.ones(1))
  assert float(t[0, 0]) == pytest.approx(1.0)


def test_distances_signed():
  d = geometry.dist_boxes(jnp.array([3.0, 0.0]), jnp.zeros((1, 2)), jnp.array([[1.0, 1.0]]), jnp.zeros(1))
  assert float(d[0]) == pytest.approx(2.0)
  d = geometry.dist_boxes(jnp.array([0.5, 0.0]), jnp.zeros((1, 2)), jnp.array([[1.0, 1.0]]), jnp.zeros(1))
  assert float(d[0]) == pytest.approx(-0.5)
  d = geometry.dist_boxes(jnp.array([2.0, 2.0]), jnp.zeros((1, 2)), jnp.array([[1.0, 1.0]]),
                          jnp.array([math.pi / 4]))
  assert float(d[0]) == pytest.approx(2 * math.sqrt(2) - 1.0, abs=1e-5)   # faces the edge midpoint


def _wall(x, robot):
  w = world_lib.empty(1, 1)
  return w.replace(box_pos=jnp.array([[x, 0.0]]), box_pos_to=jnp.array([[x, 0.0]]),
                   box_half=jnp.array([[0.05, 3.0]]), box_valid=jnp.array([True]))


@pytest.mark.parametrize("case", ["touching", "range_min", "range_max", "beyond"])
def test_scan_edge_cases(robot, case):
  spec = robot.lidar
  lx = spec.mount[0]
  # face of the wall at distance f from the lidar along +x
  f = {"touching": robot.radius - lx, "range_min": spec.range_min, "range_max": spec.range_max,
       "beyond": spec.range_max + 0.01}[case]
  w = _wall(lx + f + 0.05, robot)
  r = np.asarray(sensors.lidar(w, spec, jnp.zeros(3), 0.0, sensors.LidarNoise(),
                               jax.random.PRNGKey(0)).ranges)
  assert not np.isnan(r).any()
  if case == "touching":          # 0.137 m: within the LDS-01's range, so seen
    assert r[0] == pytest.approx(f, abs=1e-5)
    assert float(world_lib.clearance(w, jnp.zeros(2), robot.radius)) == pytest.approx(0.0, abs=1e-6)
  elif case in ("range_min", "range_max"):   # the limits themselves are valid readings
    assert r[0] == pytest.approx(f, abs=1e-5)
  else:
    assert np.isinf(r[0])


def test_box_fractions_give_the_slab_quotients():
  """lidar_levers' `fractions` variant (each slab's entry and exit compared
  as fractions, one division per ray and box) pairs against the slab
  quotients on the premise that it reads what they read: the same boxes
  hit, distances within one float32 ulp, on random boxes, axis-aligned
  walls, rays along their axes and origins inside boxes."""
  from eval.experiments.lidar_levers import ray_boxes_fractions
  rng = np.random.default_rng(3)
  ang = np.linspace(0.0, 2 * np.pi, 90, endpoint=False)
  dirs = _dirs(ang)
  dirs = dirs.at[:4].set(jnp.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]]))
  k = 32
  center = jnp.asarray(rng.uniform(-3, 3, (k, 2)), jnp.float32)
  half = jnp.asarray(rng.uniform(0.05, 1.5, (k, 2)), jnp.float32)
  yaw = jnp.asarray(np.where(np.arange(k) % 3 == 0, 0.0, rng.uniform(-3, 3, k)), jnp.float32)
  f_new, f_old = (jax.jit(jax.vmap(f, (0, None, None, None, None)))
                  for f in (ray_boxes_fractions, geometry.ray_boxes))
  origins = jnp.concatenate([jnp.asarray(rng.uniform(-3, 3, (60, 2)), jnp.float32), center[:4]])
  a, b = np.asarray(f_new(origins, dirs, center, half, yaw)), np.asarray(f_old(origins, dirs, center, half, yaw))
  assert np.isfinite(b).mean() > 0.05
  assert (np.isfinite(a) == np.isfinite(b)).all()
  hit = np.isfinite(b)
  assert np.abs(a[hit].view(np.int32) - b[hit].view(np.int32)).max() <= 1


def test_both_layouts_read_the_same():
  """The (obstacles x rays) layout the CPU compiles and the (rays x
  obstacles) one of other platforms: the same hits, distances within one
  float32 ulp (sensors.RAYS_MINOR picks per platform)."""
  rng = np.random.default_rng(5)
  dirs = _dirs(np.linspace(0.0, 2 * np.pi, 120, endpoint=False))
  origin = jnp.asarray(rng.uniform(-1, 1, 2), jnp.float32)
  c = jnp.asarray(rng.uniform(-3, 3, (20, 2)), jnp.float32)
  h = jnp.asarray(rng.uniform(0.05, 1.0, (20, 2)), jnp.float32)
  y = jnp.asarray(rng.uniform(-3, 3, 20), jnp.float32)
  r = jnp.asarray(rng.uniform(0.05, 0.6, 20), jnp.float32)
  for minor, major in ((geometry.ray_boxes(origin, dirs, c, h, y, True), geometry.ray_boxes(origin, dirs, c, h, y)),
                       (geometry.ray_circles(origin, dirs, c, r, True), geometry.ray_circles(origin, dirs, c, r))):
    a, b = np.asarray(minor), np.asarray(major).T
    assert a.shape == (20, 120) and np.isfinite(b).mean() > 0.02
    assert (np.isfinite(a) == np.isfinite(b)).all()
    hit = np.isfinite(b)
    assert np.abs(a[hit].view(np.int32) - b[hit].view(np.int32)).max() <= 1


def test_large_slot_sets_scan_in_chunks_with_the_dense_readings():
  """On CPU, cast scans a slot set larger than sensors.CPU_CHUNK that many
  slots at a time (a BARN world has 365 pillars): the readings are the
  dense test's bit for bit, with box and pillar sets that end mid-chunk."""
  rng = np.random.default_rng(7)
  nb, npil = 150, 300
  w = world_lib.empty(nb, npil)
  bpos = jnp.asarray(rng.uniform(-4, 4, (nb, 2)), jnp.float32)
  w = w.replace(box_pos=bpos, box_pos_to=bpos, box_half=jnp.asarray(rng.uniform(0.02, 0.2, (nb, 2)), jnp.float32),
                box_yaw=jnp.asarray(rng.uniform(-3, 3, nb), jnp.float32), box_valid=jnp.asarray(rng.random(nb) < 0.9),
                pillar_pos=jnp.asarray(rng.uniform(-4, 4, (npil, 2)), jnp.float32),
                pillar_radius=jnp.asarray(rng.uniform(0.02, 0.1, npil), jnp.float32),
                pillar_valid=jnp.asarray(rng.random(npil) < 0.9))
  angles = jnp.linspace(-np.pi, np.pi, 720, endpoint=False)
  scan = jax.jit(lambda w: sensors.cast(w, jnp.zeros(2), 0.1, angles))
  chunked = np.asarray(scan(w))
  assert max(nb, npil) > sensors.CPU_CHUNK and np.isfinite(chunked).mean() > 0.5
  kept = sensors.CPU_CHUNK
  sensors.CPU_CHUNK = 1 << 30
  try:
    dense = np.asarray(jax.jit(lambda w: sensors.cast(w, jnp.zeros(2), 0.1, angles))(w))
  finally:
    sensors.CPU_CHUNK = kept
  assert (chunked == dense).all()
