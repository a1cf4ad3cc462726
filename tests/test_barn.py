"""BARN: the converted worlds, the world selection, the generator, the score,
the Jackal preset and its 270 deg lidar against C MuJoCo's mj_multiRay."""
import importlib.util
import json
import math
import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mjx_env import mjcf, planning, robots, sensors, world as world_lib
from mjx_env.scenarios import SCENARIOS, barn
from mjx_env.struct import ConfigError
from mujoco_rays import mj_ranges

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SOURCE = os.path.join(ROOT, "..", "shared", "barn")
HAS_SOURCE = os.path.isfile(os.path.join(SOURCE, "barn_worlds.json"))
JACKAL = robots.get("jackal")


@pytest.fixture(scope="module")
def gen():
  """generate for the test selection, jitted and vmapped over (key, episode)."""
  cfg = barn.BarnConfig()
  f = jax.jit(jax.vmap(lambda c, k, i: barn.generate(c, k, JACKAL.radius, i), in_axes=(None, 0, 0)))
  return cfg, f


# ---- the converted asset -----------------------------------------------------------

def test_asset_counts_and_lattice():
  d = barn.data()
  assert d["cylinders"].shape == (300, 365, 2) and d["num_cylinders"].shape == (300,)
  n = d["num_cylinders"]
  assert n.min() == 181 and n.max() == 365 and int(np.argmax(n)) == 250
  assert list(n[:8]) == [209, 237, 234, 200, 230, 187, 201, 207]
  for i in (0, 6, 250, 299):
    c = d["cylinders"][i, :n[i]].astype(np.float64)
    assert np.all(d["cylinders"][i, n[i]:] == 0)
    gi, gj = (-0.075 - c[:, 0]) / 0.15, (c[:, 1] - 0.075) / 0.15
    np.testing.assert_allclose(gi, np.round(gi), atol=1e-4)
    np.testing.assert_allclose(gj, np.round(gj), atol=1e-4)
    assert len(np.unique(np.round(np.stack([gi, gj], -1)).astype(int), axis=0)) == n[i]   # no duplicates
  assert float(d["cylinder_radius"]) == 0.075 and float(d["cylinder_length"]) == 1.0


def test_path_formula_and_length():
  d = barn.data()
  # World 0's first path cell is (column 26, row 0): x = 0.15 * 26 - 4.575, y = 5.075.
  assert tuple(d["path_cells"][0, 0]) == (26, 0)
  np.testing.assert_allclose(barn.path_cells_to_metres([26, 0]), [-0.675, 5.075], atol=1e-12)
  np.testing.assert_allclose(barn.path_cells_to_metres([[0, 29]]), [[-4.575, 9.425]], atol=1e-12)
  for i in (0, 6, 137):
    k = d["num_path_cells"][i]
    assert np.all(d["path_cells"][i, k:] == -1) and np.all(d["path_cells"][i, :k] >= 0)
    pts = np.concatenate([[(-2.25, 3.0)], 0.15 * d["path_cells"][i, :k] + [-4.575, 5.075], [(-2.25, 13.0)]])
    ref = np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=-1))
    np.testing.assert_allclose(d["path_length"][i], ref, rtol=1e-12)
    np.testing.assert_allclose(barn.optimal_time(i), ref / 2, rtol=1e-12)
    path = np.asarray(barn.reference_path(None, i))
    assert path.shape == (49, 2) and int(barn.reference_path_count(i)) == k + 2
    np.testing.assert_allclose(path[:k + 2], pts, atol=1e-6)
    assert np.all(path[k + 2:] == path[k + 1])                # padded with the goal
  assert 10.0 < d["path_length"].min() and d["path_length"].max() < 14.0


@pytest.mark.skipif(not HAS_SOURCE, reason="no BARN source (barn_worlds.json) next to the project")
def test_conversion_reproduces_asset(tmp_path):
  spec = importlib.util.spec_from_file_location("barn_convert", os.path.join(ROOT, "assets", "barn", "convert.py"))
  conv = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(conv)
  out = conv.convert(SOURCE, str(tmp_path))
  new, old = np.load(out), barn.data()
  for k in old:
    np.testing.assert_array_equal(new[k], old[k], err_msg=k)
  src = json.load(open(os.path.join(SOURCE, "barn_worlds.json")))
  for w in src["worlds"][::37]:
    i = w["index"]
    assert old["num_cylinders"][i] == len(w["cylinders_xy"])
    np.testing.assert_array_equal(old["cylinders"][i, :len(w["cylinders_xy"])],
                                  np.asarray(w["cylinders_xy"], np.float32))
  lic = os.path.join(ROOT, "assets", "barn", "LICENSE")
  assert open(lic, "rb").read() == open(os.path.join(SOURCE, "LICENSE"), "rb").read()


# ---- score ---------------------------------------------------------------------------

def test_barn_score_hand_cases():
  ot = np.array([5.0, 5.0, 5.0, 5.0, 5.0, 6.0, 5.0])
  t = np.array([3.0, 10.0, 20.0, 40.0, 70.0, 24.0, 20.0])
  ok = np.array([True, True, True, True, True, True, False])
  s = barn.barn_score(ok, t, ot)
  # early -> clipped at 2 OT; exactly 2 OT; between; exactly 8 OT; late -> clipped at 8 OT; failure -> 0
  np.testing.assert_allclose(s, [0.5, 0.5, 0.25, 0.125, 0.125, 0.25, 0.0], rtol=1e-12)
  assert barn.barn_score(np.array([False]), np.array([np.nan]), np.array([5.0]))[0] == 0.0


# ---- selection and config -------------------------------------------------------------

def test_world_selection():
  assert barn.parse_worlds("test") == tuple(range(0, 300, 6)) and len(barn.parse_worlds("test")) == 50
  assert barn.parse_worlds("all") == tuple(range(300))
  assert barn.parse_worlds("3, 5:8,10:20:5") == (3, 5, 6, 7, 10, 15)
  assert barn.parse_worlds("299") == (299,)
  assert barn.BarnConfig().selection == tuple(range(0, 300, 6))


@pytest.mark.parametrize("text", ["300", "-1", "5:5", "", "abc", "0:10:0", "0:301", "1:2:3:4", " , "])
def test_bad_selection_one_line(text):
  with pytest.raises(ConfigError) as e:
    barn.BarnConfig(worlds=text).check()
  msg = str(e.value)
  assert len(msg.splitlines()) == 1 and "scenario.worlds" in msg, msg


@pytest.mark.parametrize("kw,field", [(dict(start_xy_jitter=2.0), "start_xy_jitter"),
                                      (dict(goal_radius=0.0), "goal_radius"),
                                      (dict(max_pillars=364), "max_pillars")])
def test_bad_config_one_line(kw, field):
  with pytest.raises(ConfigError) as e:
    barn.BarnConfig(**kw).check()
  assert len(str(e.value).splitlines()) == 1 and field in str(e.value)


def test_module_hooks():
  assert SCENARIOS["barn"] == (barn.BarnConfig, barn.generate)
  assert barn.EPISODE_INDEXED is True and barn.ROBOT_DEFAULT == "jackal"
  assert barn.ENV_DEFAULTS == {"time_limit": 100.0, "terminate_on_collision": True, "stuck_time": 3600.0}
  cfg = barn.BarnConfig()
  assert cfg.num_boxes == 0 and cfg.num_pillars == 365


# ---- generator --------------------------------------------------------------------------

def test_generate_selects_world_by_episode(gen):
  cfg, f = gen
  d = barn.data()
  eps = jnp.array([0, 1, 49, 50, 51], jnp.int32)             # worlds 0, 6, 294, 0 (repeat), 6
  keys = jax.random.split(jax.random.PRNGKey(3), 5)
  w = jax.tree.map(np.asarray, f(cfg, keys, eps))
  for row, k in enumerate([0, 6, 294, 0, 6]):
    n = d["num_cylinders"][k]
    np.testing.assert_array_equal(w.pillar_pos[row, :n], d["cylinders"][k, :n])
    assert w.pillar_valid[row, :n].all() and not w.pillar_valid[row, n:].any()
    assert np.all(w.pillar_pos[row, n:] >= world_lib.PARK_XY)
    np.testing.assert_array_equal(w.pillar_radius[row], np.float32(0.075))
    np.testing.assert_array_equal(w.pillar_height[row], np.float32(1.0))
    np.testing.assert_array_equal(w.start[row], np.float32([-2.25, 3.0, 1.57]))
    np.testing.assert_array_equal(w.goal[row], np.float32([-2.25, 13.0]))
    assert w.goal_radius[row] == 1.0 and not w.goal_is_line[row]
  assert w.box_valid.shape == (5, 0)
  np.testing.assert_array_equal(w.start[0], w.start[3])      # a repeat with another key: same world
  # World 6's goal is BARN's: 10 m ahead of the start, along its heading.
  np.testing.assert_allclose(w.goal[1] - w.start[1, :2], [0.0, 10.0])
  assert float(w.start[1, 2]) == np.float32(1.57)
  np.testing.assert_array_equal(np.asarray(barn.world_index(cfg, eps)), [0, 6, 294, 0, 6])


def test_start_jitter(gen):
  cfg, f = gen
  j = cfg.replace(start_xy_jitter=0.5, start_yaw_jitter=0.3)   # traced floats: same compile
  keys = jax.random.split(jax.random.PRNGKey(4), 4)
  eps = jnp.array([0, 50, 100, 150], jnp.int32)             # world 0, four repeats
  w = jax.tree.map(np.asarray, f(j, keys, eps))
  d = w.start - np.float32([-2.25, 3.0, 1.57])
  assert np.all(np.abs(d[:, :2]) <= 0.5) and np.all(np.abs(d[:, 2]) <= 0.3 + 1e-6)
  assert len(np.unique(w.start[:, 0])) == 4                  # repeats differ in the draw only
  assert np.all(w.pillar_pos == w.pillar_pos[0])
  clear = jax.vmap(lambda x: world_lib.clearance(x, x.start[:2], JACKAL.radius))(jax.tree.map(jnp.asarray, w))
  assert np.all(np.asarray(clear) > 1.0)


def test_largest_world_fits_the_budget():
  cfg = barn.BarnConfig(worlds="250")
  w = jax.jit(lambda k, i: barn.generate(cfg, k, JACKAL.radius, i))(jax.random.PRNGKey(0), jnp.int32(7))
  assert int(w.pillar_valid.sum()) == 365 == cfg.num_pillars
  np.testing.assert_array_equal(np.asarray(w.pillar_pos), barn.data()["cylinders"][250])


def test_pillars_collide_with_the_jackal_in_mujoco():
  """The simulation model's pillar proxies (capsules) touch the Jackal's
  footprint disc exactly when the disc overlaps a cylinder."""
  cfg = barn.BarnConfig(worlds="0")
  w = jax.tree.map(np.asarray, barn.generate(cfg, jax.random.PRNGKey(0), JACKAL.radius, jnp.int32(0)))
  m = mjcf.kinematic_model(JACKAL, cfg.num_boxes, cfg.num_pillars, 0.01)
  d = mujoco.MjData(m)
  mjcf.load_world(m, d, vars(w))
  g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{mjcf.PILLAR_PREFIX}100")
  c = w.pillar_pos[100]
  for gap, touching in ((0.01, False), (-0.01, True)):
    for a in np.linspace(0, 2 * np.pi, 8, endpoint=False):
      r = 0.075 + JACKAL.radius + gap
      d.qpos[:3] = [c[0] + r * np.cos(a), c[1] + r * np.sin(a), 0.0]
      mujoco.mj_forward(m, d)
      hit = any(g in (d.contact.geom1[i], d.contact.geom2[i]) for i in range(d.ncon))
      assert hit == touching, (gap, a)


# ---- footprint and solvability -----------------------------------------------------------

def test_rect_clearance():
  w = world_lib.empty(0, 2)
  w = w.replace(pillar_pos=jnp.array([[0.21 + 0.075 + 0.1, 0.0], [9.0, 9.0]]),
                pillar_radius=jnp.full((2,), 0.075), pillar_valid=jnp.array([True, False]))
  h = JACKAL.footprint_half
  assert h == (0.21, 0.165)
  rc = jax.jit(lambda w, p: barn.rect_clearance(w, p, h))
  np.testing.assert_allclose(rc(w, jnp.array([0.0, 0.0, 0.0])), 0.1, atol=1e-6)
  # Turned by 90 deg the pillar faces the long side: 0.385 - 0.165 - 0.075.
  np.testing.assert_allclose(rc(w, jnp.array([0.0, 0.0, math.pi / 2])), 0.145, atol=1e-6)
  # A pillar off the corner (0.21, 0.165) along the diagonal, 0.05 m away.
  u = np.array([0.21, 0.165]) / np.hypot(0.21, 0.165)
  p = np.array([0.21, 0.165]) + u * (0.075 + 0.05)
  w2 = w.replace(pillar_pos=w.pillar_pos.at[0].set(jnp.asarray(p, jnp.float32)))
  np.testing.assert_allclose(rc(w2, jnp.zeros(3)), 0.05, atol=1e-6)
  # The inscribed disc sees that pillar 0.267 - 0.165 = 0.102 m further away.
  disc = world_lib.clearance(w2, jnp.zeros(2), JACKAL.radius)
  np.testing.assert_allclose(disc - 0.05, np.hypot(0.21, 0.165) - 0.165, atol=1e-6)


def _blocked(w):
  """The world with a row of cylinders closing the field at y = 9.9 m."""
  x = -4.425 + 0.15 * jnp.arange(30)
  row = jnp.stack([x, jnp.full((30,), 9.9)], -1).astype(jnp.float32)
  n = int(w.pillar_valid.sum())
  return w.replace(pillar_pos=w.pillar_pos.at[n:n + 30].set(row),
                   pillar_valid=w.pillar_valid.at[n:n + 30].set(True))


def test_shortest_path_disc():
  cfg = barn.BarnConfig(worlds="0")
  w = barn.generate(cfg, jax.random.PRNGKey(0), JACKAL.radius, jnp.int32(0))
  sp = jax.jit(jax.vmap(lambda x: barn.shortest_path(cfg, x, JACKAL.radius)))
  ws = jax.tree.map(lambda a, b: jnp.stack([a, b]), w, _blocked(w))
  ok, length = (np.asarray(v) for v in sp(ws))
  assert ok[0] and not ok[1] and np.isinf(length[1])
  # Between the straight line to the goal disc (9 m) and BARN's reference path (13.59 m).
  assert 9.0 < length[0] < barn.path_length(0), length[0]
  # Each cylinder against the cells within its reach (the pillar window) or
  # against every cell: the same bits.
  with planning.pillar_windows(False):
    every = jax.jit(jax.vmap(lambda x: barn.shortest_path(cfg, x, JACKAL.radius)))(ws)
  np.testing.assert_array_equal(np.asarray(every[0]), ok)
  np.testing.assert_array_equal(np.asarray(every[1]), length)


def test_shortest_path_rect_on_open_field():
  """The rectangle's (x, y, yaw) search (coarse here: 0.1 m, 8 yaws) on world 0
  with only its walls: solvable; closed by a row of cylinders: not."""
  cfg = barn.BarnConfig(worlds="0")
  w = barn.generate(cfg, jax.random.PRNGKey(0), JACKAL.radius, jnp.int32(0))
  p = w.pillar_pos
  wall = (p[:, 0] < -4.4) | (p[:, 0] > -0.1) | (p[:, 1] < 0.1)
  walls_only = w.replace(pillar_valid=w.pillar_valid & wall)
  ws = jax.tree.map(lambda a, b: jnp.stack([a, b]), walls_only, _blocked(walls_only))
  ok, length = (np.asarray(v) for v in jax.vmap(
      lambda x: barn.shortest_path_rect(x, JACKAL.footprint_half, cell=0.1, headings=8))(ws))
  assert ok[0] and not ok[1]
  assert 8.99 <= length[0] < 9.5, length[0]


# ---- the Jackal preset and its lidar ---------------------------------------------------

def test_jackal_preset():
  j = JACKAL
  assert (j.v_max, j.w_max, j.a_max, j.alpha_max) == (2.0, 4.0, 20.0, 25.0)
  assert j.radius == 0.165 and j.footprint_half == (0.21, 0.165)
  assert j.lidar.mount == (0.055, 0.0, 0.3049)
  assert 17.0 <= j.mass <= 19.0
  lid = j.lidar
  a = lid.angles()
  assert a.shape == (720,) and not lid.full_circle
  assert a[0] == np.float32(-2.35619) and abs(float(a[-1]) - 2.35619) < 1e-6
  assert lid.angle_increment == 4.71238 / 719 and lid.angle_max == pytest.approx(2.35619, abs=1e-12)
  scan = jax.jit(lambda w: sensors.lidar(w, lid, jnp.zeros(3), 0.0, sensors.LidarNoise(),
                                         jax.random.PRNGKey(0)))(world_lib.empty(0, 1))
  assert scan.ranges.shape == (720,)
  np.testing.assert_allclose(np.asarray(scan.angles()), a, atol=1e-6)


def test_full_circle_presets_unchanged():
  for name in ("turtlebot3_burger", "rosbot2"):
    lid = robots.get(name).lidar
    n = lid.num_rays
    assert lid.full_circle and lid.angle_min == 0.0
    assert lid.angle_increment == 2.0 * math.pi / n
    np.testing.assert_array_equal(lid.angles(), (0.0 + 2.0 * math.pi / n * np.arange(n)).astype(np.float32))


def test_lidar_matches_mj_multiray_on_a_barn_world():
  cfg = barn.BarnConfig(worlds="12")
  w = barn.generate(cfg, jax.random.PRNGKey(0), JACKAL.radius, jnp.int32(0))
  spec = JACKAL.lidar
  cast = jax.jit(lambda w, o, a: sensors.cast(w, o, spec.mount[2], a))
  poses = np.array([[-2.25, 3.0, 1.57], [-2.0, 4.6, 1.2], [-1.0, 6.0, 2.5], [-3.3, 7.8, -0.4]])
  ours_all, ref_all = [], []
  for pose in poses:
    assert float(world_lib.clearance(w, jnp.asarray(pose[:2], jnp.float32), JACKAL.radius)) > -1.0
    origin, ang = sensors.lidar_geometry(spec, jnp.asarray(pose, jnp.float32))
    ours = np.asarray(cast(w, origin, ang))
    xml = mjcf.export_world(jax.tree.map(np.asarray, w.replace(start=jnp.asarray(pose, jnp.float32))), JACKAL)
    ref, _ = mj_ranges(xml, [float(origin[0]), float(origin[1]), spec.mount[2]], float(ang[0]),
                        spec.num_rays, spec.angle_increment)
    ours_all.append(ours)
    ref_all.append(ref)
  ours, ref = np.concatenate(ours_all), np.concatenate(ref_all)
  hit_o, hit_r = np.isfinite(ours), np.isfinite(ref)
  assert np.mean(hit_o == hit_r) >= 0.999
  both = hit_o & hit_r
  assert both.sum() > 2000 and (~hit_r).sum() > 50        # the open top of the field: misses
  assert np.abs(ours[both] - ref[both]).max() <= 1e-3


def test_hooks_global_path_and_annotate():
  cfg = barn.BarnConfig()
  p = np.asarray(jax.jit(lambda e: barn.global_path(cfg, None, JACKAL.radius, 200, e))(jnp.int32(51)))
  ref = np.asarray(barn.reference_path(cfg, 6))                 # episode 51 runs world 6
  np.testing.assert_allclose(p[0], ref[0], atol=1e-6)
  np.testing.assert_allclose(p[-1], [-2.25, 13.0], atol=1e-5)
  step = np.linalg.norm(np.diff(p, axis=0), axis=-1)
  assert step.max() <= barn.path_length(6) / 199 + 1e-4          # equal arc-length spacing
  # Every point lies on the reference polyline.
  a, b = ref[:-1], ref[1:]
  ab = b - a
  t = np.clip(np.einsum("pkd,kd->pk", p[:, None] - a, ab) / np.maximum((ab ** 2).sum(-1), 1e-12), 0, 1)
  d = np.linalg.norm(p[:, None] - (a + t[..., None] * ab), axis=-1).min(1)
  assert d.max() < 1e-4
  out = barn.annotate(cfg, np.array([0, 1, 50]), {"time_to_goal_s": np.array([20.0, np.nan, 5.0])})
  np.testing.assert_array_equal(out["barn_world"], [0, 6, 0])
  ot0 = barn.optimal_time(0)
  np.testing.assert_allclose(out["barn_score"], [ot0 / 20.0, 0.0, 0.5])
  np.testing.assert_allclose(out["optimal_time_s"], barn.optimal_time([0, 6, 0]))


def test_world_id_names_the_world_only_without_jitter(gen):
  """Equal ids mean equal worlds, starts and goals, bit for bit; a start
  jitter makes every episode its own."""
  cfg, f = gen
  ids = barn.world_id(cfg, np.arange(100))
  np.testing.assert_array_equal(ids, np.asarray(barn.world_index(cfg, jnp.arange(100))))
  w = f(cfg, jax.random.split(jax.random.PRNGKey(3), 100), jnp.arange(100))
  for a, b in [(0, 50), (7, 57)]:   # 50 test worlds: episode e and e + 50 run one world
    assert ids[a] == ids[b]
    for x in jax.tree.leaves(jax.tree.map(lambda t: np.asarray(t[a]) == np.asarray(t[b]), w)):
      assert np.all(x)
  assert barn.world_id(barn.BarnConfig(start_xy_jitter=0.1), np.arange(4)) is None
  assert barn.world_id(barn.BarnConfig(start_yaw_jitter=0.1), np.arange(4)) is None


def test_repeated_worlds_run_the_solver_once(monkeypatch):
  """An evaluation of BARN's repeats computes a world's solvability and
  shortest path once: batches whose worlds all ran before read them, with
  the values the solver gives every episode's world."""
  from eval.pipeline import envs, evaluation, rollout
  from eval.pipeline import spec as config_lib
  spec = config_lib.resolve("barn", "state_machine", None,
                            ["env.backend=planar", "env.time_limit=0.5", "scenario.worlds=0:2"])
  calls = []
  real = envs.solvability_columns
  monkeypatch.setattr(envs, "solvability_columns", lambda *a, **k: calls.append(1) or real(*a, **k))
  eps = np.arange(6)
  rec, _ = evaluation.run_episodes(spec, eps, 0, batch_size=2)
  assert len(calls) == 1
  env = envs.env_for(spec)
  ok, length = envs.solver(env)[1](envs.worlds_of(env, rollout.episode_keys(0, eps), eps), spec.scenario_config)
  np.testing.assert_array_equal(rec["solvable"], np.asarray(ok))
  np.testing.assert_array_equal(rec["shortest_path_m"], np.asarray(length))
  assert rec["shortest_path_m"].dtype == np.float32 and rec["solvable"].dtype == bool
