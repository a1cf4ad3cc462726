"""ROS map_server maps: parser, rectangle cover, the `map` scenario's worlds,
the lidar on them against C MuJoCo, and both backends on a shipped map."""
import math
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from PIL import Image

from mjx_env import maps, mjcf, robots, sensors, world as world_lib
from mjx_env.maps import rectangles, ros_map
from mjx_env.maps.ros_map import FREE, OCCUPIED, UNKNOWN
from mjx_env.scenarios import occupancy_map as om
from mjx_env.struct import ConfigError
from mujoco_rays import mj_ranges

R = robots.get("turtlebot3_burger").radius
HEADER = "resolution: 0.1\norigin: [1.0, 2.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"


def _pgm_pixels(path):
  """An independent reader of binary (P5) 8-bit PGM files: (rows, cols) uint8."""
  data = open(path, "rb").read()
  tokens, i = [], 0
  while len(tokens) < 4:
    while data[i:i + 1].isspace():
      i += 1
    if data[i:i + 1] == b"#":
      i = data.index(b"\n", i) + 1
      continue
    j = i
    while not data[j:j + 1].isspace():
      j += 1
    tokens.append(data[i:j])
    i = j
  assert tokens[0] == b"P5" and int(tokens[3]) == 255
  w, h = int(tokens[1]), int(tokens[2])
  return np.frombuffer(data[i + 1:i + 1 + w * h], np.uint8).reshape(h, w)


def _write_map(tmp_path, pixels, yaml_extra=HEADER, fmt="pgm", name="m", image=None):
  pixels = np.asarray(pixels, np.uint8)
  img = image or f"{name}.{fmt}"
  p = tmp_path / img
  p.parent.mkdir(parents=True, exist_ok=True)
  if fmt == "p2":
    h, w = pixels.shape
    p.write_text("P2\n# ascii\n%d %d\n255\n%s\n" % (w, h, "\n".join(" ".join(map(str, r)) for r in pixels)))
  else:
    Image.fromarray(pixels).save(p)
  y = tmp_path / f"{name}.yaml"
  y.write_text(f"image: {img}\n" + yaml_extra)
  return str(y)


# ---- parser ------------------------------------------------------------------

@pytest.mark.parametrize("name,shape,origin,counts", [
    ("turtlebot3_world", (384, 384), (-10.0, -10.0, 0.0), {FREE: 7939, OCCUPIED: 795, UNKNOWN: 138722}),
    ("depot", (307, 604), (0.0, 0.0, 0.0), {FREE: 179481, OCCUPIED: 5947, UNKNOWN: 0}),
])
def test_shipped_maps_parse(name, shape, origin, counts):
  m = ros_map.load(maps.resolve(name))
  assert m.shape == shape and m.resolution == 0.05 and m.origin == origin and m.mode == "trinary"
  for k, n in counts.items():
    assert int((m.state == k).sum()) == n
  # every cell against an independent PGM reader, image row 0 at the top (map y max)
  px = _pgm_pixels(m.image_path)
  p = (255.0 - px) / 255.0
  want = np.where(p > m.occupied_thresh, OCCUPIED, np.where(p < m.free_thresh, FREE, UNKNOWN))
  np.testing.assert_array_equal(m.state, want[::-1])
  # a known cell: the lower-left pixel's centre lies at origin + res / 2
  np.testing.assert_allclose(m.cell_centers()[0, 0], np.array(origin[:2]) + 0.025)
  assert m.state[0, 0] == want[-1, 0]


def test_trinary_thresholds_p5_p2_png(tmp_path):
  # p = (255 - v) / 255: 0 -> 1 occupied, 254 -> 0.004 free, 205 -> 0.196 (not < 0.196: unknown),
  # 89 -> 0.651 occupied (> 0.65), 90 -> 0.647 unknown
  px = np.array([[0, 254, 205], [89, 90, 255]])
  want = np.array([[OCCUPIED, UNKNOWN, FREE], [OCCUPIED, FREE, UNKNOWN]])   # map frame: rows flipped
  for fmt in ("pgm", "p2", "png"):
    m = ros_map.load(_write_map(tmp_path, px, fmt=fmt, name=f"m_{fmt}"))
    np.testing.assert_array_equal(m.state, want, err_msg=fmt)
    assert m.resolution == 0.1 and m.origin == (1.0, 2.0, 0.0)


def test_colour_png_and_relative_image_path(tmp_path):
  rgb = np.zeros((2, 2, 3), np.uint8)
  rgb[0, 0] = (255, 255, 252)      # mean 254 -> free
  rgb[1, 1] = (0, 30, 0)           # mean 10 -> occupied
  os.makedirs(tmp_path / "img", exist_ok=True)
  Image.fromarray(rgb).save(tmp_path / "img" / "c.png")
  y = tmp_path / "c.yaml"
  y.write_text("image: img/c.png\n" + HEADER)
  m = ros_map.load(str(y))
  assert m.state[1, 0] == FREE and m.state[0, 1] == OCCUPIED
  assert m.image_path == str(tmp_path / "img" / "c.png")


def test_negate(tmp_path):
  px = np.array([[0, 254]])
  m = ros_map.load(_write_map(tmp_path, px, HEADER.replace("negate: 0", "negate: 1")))
  np.testing.assert_array_equal(m.state, [[FREE, OCCUPIED]])


def test_scale_mode_values_and_alpha(tmp_path):
  rgba = np.zeros((1, 4, 4), np.uint8)
  rgba[0, :, :3] = np.array([0, 254, 150, 0])[:, None]
  rgba[0, :, 3] = [255, 255, 255, 100]          # the last pixel is transparent
  Image.fromarray(rgba).save(tmp_path / "s.png")
  (tmp_path / "s.yaml").write_text("image: s.png\nmode: scale\n" + HEADER)
  m = ros_map.load(str(tmp_path / "s.yaml"))
  p = (255 - 150) / 255
  want = round(99 * (p - 0.196) / (0.65 - 0.196))
  assert m.value.tolist() == [[100, 0, want, -1]]
  assert m.state.tolist() == [[OCCUPIED, FREE, UNKNOWN, UNKNOWN]]


def test_raw_mode_ignores_negate(tmp_path):
  px = np.array([[0, 50, 100, 101, 255]])
  for neg in (0, 1):
    m = ros_map.load(_write_map(tmp_path, px, "mode: raw\n" + HEADER.replace("negate: 0", f"negate: {neg}")))
    assert m.value.tolist() == [[0, 50, 100, -1, -1]]
    assert m.state.tolist() == [[FREE, UNKNOWN, OCCUPIED, UNKNOWN, UNKNOWN]]


def test_origin_yaw_rotates_the_map(tmp_path):
  px = np.array([[254, 254, 254], [0, 254, 254]])   # occupied: bottom-left cell
  y = _write_map(tmp_path, px, HEADER.replace("[1.0, 2.0, 0.0]", "[1.0, 2.0, 1.5707963267948966]"))
  m = ros_map.load(y)
  np.testing.assert_allclose(m.cell_centers()[0, 2], [1.0 - 0.05, 2.0 + 0.25], atol=1e-9)
  np.testing.assert_array_equal(m.world_to_cell(np.array([0.95, 2.25])), [2, 0])
  geo = maps.geometry(y)
  assert geo.box_yaw == pytest.approx(math.pi / 2)
  # the rectangle holding map cell (0, 0) (padded (1, 1)) is centred on its world centre
  w = world_lib.empty(len(geo.rects), 0).replace(
      box_pos=jnp.asarray(geo.box_pos), box_half=jnp.asarray(geo.box_half),
      box_yaw=jnp.full(len(geo.rects), geo.box_yaw), box_valid=jnp.ones(len(geo.rects), bool))
  assert float(world_lib.clearance(w, jnp.asarray(m.cell_centers()[0, 0], jnp.float32), 0.0)) < -0.04
  assert float(world_lib.clearance(w, jnp.asarray(m.cell_centers()[1, 1], jnp.float32), 0.0)) > 0.04


BAD = [
    ("image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\n", "free_thresh"),
    ("resolution: 0.1\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.2\n", "image"),
    ("image: m.pgm\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.2\n", "resolution"),
    ("image: m.pgm\nresolution: 0.1\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.2\n", "origin"),
    ("image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0]\noccupied_thresh: 0.65\nfree_thresh: 0.2\n", "negate"),
    ("image: m.pgm\nresolution: abc\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.2\n", "resolution"),
    ("image: m.pgm\nresolution: 0\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.2\n", "resolution"),
    ("image: m.pgm\nresolution: -0.05\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.2\n", "resolution"),
    ("image: m.pgm\nresolution: .nan\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.2\n", "resolution"),
    ("image: m.pgm\nresolution: 0.1\norigin: [0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.2\n", "origin"),
    ("image: m.pgm\nresolution: 0.1\norigin: [0, x, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.2\n", "origin"),
    ("image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 2\noccupied_thresh: 0.65\nfree_thresh: 0.2\n", "negate"),
    ("image: 5\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.2\n", "image"),
    ("image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 1.5\nfree_thresh: 0.2\n", "occupied_thresh"),
    ("image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: -0.1\n", "free_thresh"),
    ("image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.3\nfree_thresh: 0.3\n", "free_thresh"),
    ("image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.2\nmode: fancy\n", "mode"),
    ("image: missing.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.2\n", "image"),
    ("image: junk.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.2\n", "image"),
    ("[1, 2, 3]\n", "yaml"),
    ("image: [m.pgm\n", "yaml"),
]


@pytest.mark.parametrize("text,field", BAD)
def test_bad_map_one_line_naming_the_field(tmp_path, text, field):
  Image.fromarray(np.full((20, 20), 254, np.uint8)).save(tmp_path / "m.pgm")
  (tmp_path / "junk.pgm").write_bytes(b"P5\n garbage")
  y = tmp_path / "bad.yaml"
  y.write_text(text)
  with pytest.raises(ConfigError) as e:
    om.MapConfig(map=str(y)).check()
  msg = str(e.value)
  assert "\n" not in msg and msg.startswith("scenario.map") and f"{field}" in msg, msg


def test_missing_map_and_no_room_and_budgets(tmp_path):
  with pytest.raises(ConfigError, match=r"^scenario.map='nowhere.yaml': no such map file"):
    om.MapConfig(map="nowhere.yaml").check()
  px = np.zeros((20, 20), np.uint8)
  px[8:12, 8:12] = 254                   # a 0.4 m free square: no room for r = 0.12 + 0.1 m
  with pytest.raises(ConfigError, match=r"^scenario.map: no free cell keeps a robot"):
    om.MapConfig(map=_write_map(tmp_path, px)).check()
  with pytest.raises(ConfigError) as e:
    om.MapConfig(map="turtlebot3_world", max_boxes=100).check()
  assert "geometry budget scenario.max_boxes=100" in str(e.value)
  assert "--set scenario.max_boxes=153" in str(e.value)
  with pytest.raises(ConfigError, match="max_cells=1000"):
    om.MapConfig(map="depot", max_cells=1000).check()
  with pytest.raises(ConfigError, match=r"^scenario.min_goal_distance=50.0"):
    om.MapConfig(map="turtlebot3_world", min_goal_distance=50.0).check()


# ---- rectangles ----------------------------------------------------------------

@pytest.mark.parametrize("name,count", [("turtlebot3_world", 153), ("depot", 1134)])
def test_rectangle_cover_exact_on_shipped_maps(name, count):
  geo = maps.geometry(name)
  assert len(geo.rects) == count          # the figure docs/maps.md reports
  np.testing.assert_array_equal(rectangles.rasterize(geo.rects, geo.shape), geo.blocked)
  assert geo.blocked[0].all() and geo.blocked[-1].all() and geo.blocked[:, 0].all()
  # the boxes in the world span exactly their rectangles' cells (padded cell p: map cell p - 1)
  x0, y0, _ = geo.omap.origin
  lo = (geo.box_pos - geo.box_half - [x0, y0]) / geo.resolution + 1
  hi = (geo.box_pos + geo.box_half - [x0, y0]) / geo.resolution + 1
  np.testing.assert_allclose(np.concatenate([lo, hi], -1), geo.rects, atol=1e-3)


def test_rectangle_cover_exact_on_random_grids():
  rng = np.random.default_rng(0)
  for _ in range(20):
    g = rng.random((rng.integers(1, 30), rng.integers(1, 30))) < rng.random()
    r = rectangles.cover(g)
    np.testing.assert_array_equal(rectangles.rasterize(r, g.shape), g)


def test_geometry_cached_per_file_content(tmp_path):
  px = np.full((30, 30), 254, np.uint8)
  y = _write_map(tmp_path, px)
  a, b = maps.geometry(y), maps.geometry(y)
  assert a is b and maps.geometry(y, unknown_is_occupied=False) is not a
  px[10, 10] = 0
  Image.fromarray(px).save(tmp_path / "m.pgm")
  c = maps.geometry(y)
  assert c is not a and len(c.rects) == len(a.rects) + 1


# ---- generated worlds -----------------------------------------------------------

@pytest.fixture(scope="module")
def tb_worlds():
  cfg = om.MapConfig(map="turtlebot3_world", max_pillars=3, pillars_min=1, pillars_max=3)
  cfg.check()
  gen = jax.jit(jax.vmap(lambda k: om.generate(cfg, k, R)))
  keys = jax.random.split(jax.random.PRNGKey(0), 8)
  return cfg, gen, keys, gen(keys)


def test_starts_goals_free_with_clearance_and_far_apart(tb_worlds):
  cfg, _, _, ws = tb_worlds
  geo = cfg.geometry()
  assert ws.box_pos.shape == (8, len(geo.rects), 2) and ws.pillar_pos.shape == (8, 3, 2)
  map_only = ws.replace(pillar_valid=jnp.zeros_like(ws.pillar_valid))
  cs = jax.vmap(lambda w: world_lib.clearance(w, w.start[:2], R))(map_only)
  cg = jax.vmap(lambda w: world_lib.clearance(w, w.goal, R))(map_only)
  assert float(cs.min()) >= cfg.clearance_margin - 1e-5 and float(cg.min()) >= cfg.clearance_margin - 1e-5
  d = np.linalg.norm(np.asarray(ws.start[:, :2] - ws.goal), axis=-1)
  assert d.min() >= cfg.min_goal_distance
  # extra pillars stay keep_clear away from both footprints
  for w in jax.tree.map(np.asarray, [jax.tree.map(lambda x: x[i], ws) for i in range(8)]):
    for p, r, ok in zip(w.pillar_pos, w.pillar_radius, w.pillar_valid):
      if ok:
        assert np.linalg.norm(p - w.start[:2]) - r - R >= cfg.keep_clear - 1e-5
        assert np.linalg.norm(p - w.goal) - r - R >= cfg.keep_clear - 1e-5
  assert int(ws.pillar_valid.sum()) >= 8


def test_plots_draw_the_map_under_the_trajectories(tb_worlds, tmp_path):
  """`batchnav plot` of a map run: the occupancy grid is the background of
  every panel (its occupied cells dark), the view fits the map's free area,
  the extra pillars and the goal are drawn on top, and the map's boxes are
  not drawn again."""
  import matplotlib.pyplot as plt
  from matplotlib import patches
  from eval.output import figures
  from mjx_env import scenarios
  cfg, _, _, ws = tb_worlds
  back = scenarios.info("map").backdrop(cfg)
  geo = cfg.geometry()
  x0, y0, _ = geo.omap.origin
  assert back["extent"] == (x0, x0 + geo.omap.size_m[0], y0, y0 + geo.omap.size_m[1])
  assert back["image"].shape[:2] == geo.omap.state.shape
  assert back["image"].min() == pytest.approx(0.3) and back["image"].max() == 1.0
  world = jax.tree.map(np.asarray, vars(ws))
  fig, ax = plt.subplots()
  figures.draw_world(ax, world, 0, back)
  assert len(ax.images) == 1
  assert not any(isinstance(p, patches.Rectangle) for p in ax.patches)
  circles = [p for p in ax.patches if isinstance(p, patches.Circle)]
  assert len(circles) == int(world["pillar_valid"][0].sum()) + 1       # pillars + goal disc
  plt.close(fig)
  T = 5
  traj = {"pose": np.repeat(world["start"][:2, None], T, 1), "done": np.zeros((2, T), bool)}
  rec = {"outcome": np.zeros(2, np.int32), "duration_s": np.ones(2), "episode": np.arange(2)}
  path = figures.trajectories(str(tmp_path / "t.png"), traj, rec, world, R, backdrop=back)
  img = plt.imread(path)[..., :3]
  dark = np.all(np.abs(img - 0.3) < 0.02, axis=-1).mean()
  assert dark > 0.02            # the map's walls are in the picture


def test_reproducible_from_key(tb_worlds):
  _, gen, keys, ws = tb_worlds
  again = gen(keys)
  for a, b in zip(jax.tree.leaves(ws), jax.tree.leaves(again)):
    np.testing.assert_array_equal(a, b)
  other = gen(jax.random.split(jax.random.PRNGKey(1), 8))
  assert not np.array_equal(np.asarray(other.start), np.asarray(ws.start))


def test_shortest_path_on_map_grid(tb_worlds):
  cfg, _, _, ws = tb_worlds
  sp = jax.jit(jax.vmap(lambda w: om.shortest_path(cfg, w, R)))
  map_only = jax.tree.map(lambda x: x[:2], ws.replace(pillar_valid=jnp.zeros_like(ws.pillar_valid)))
  ok, length = sp(map_only)
  d = np.linalg.norm(np.asarray(map_only.start[:, :2] - map_only.goal), axis=-1)
  assert np.all(np.asarray(ok))          # goals share the start's component
  assert np.all(np.asarray(length) >= d - float(cfg.goal_radius) - 0.08)
  assert np.all(np.asarray(length) <= 3.0 * d + 1.0)
  # a goal outside the arena is unsolvable
  far = map_only.replace(goal=jnp.full_like(map_only.goal, 50.0))
  ok2, l2 = sp(far)
  assert not np.any(np.asarray(ok2)) and np.all(np.isinf(np.asarray(l2)))


def test_shortest_path_around_a_wall(tmp_path):
  # 4 x 3 m room (0.1 m cells), a wall at x = 2 m from y = 0 up to y = 2.2 m
  px = np.full((30, 40), 254, np.uint8)
  px[8:, 19:21] = 0            # image rows 8.. are map y < 2.2 m
  y = _write_map(tmp_path, px, HEADER.replace("[1.0, 2.0, 0.0]", "[0.0, 0.0, 0.0]"))
  cfg = om.MapConfig(map=y, start="1.0,1.0,0", goal="3.0,1.0", min_goal_distance=0.5, goal_radius=0.1)
  cfg.check()
  w = om.generate(cfg, jax.random.PRNGKey(0), R)
  np.testing.assert_allclose(np.asarray(w.start), [1.0, 1.0, 0.0])
  np.testing.assert_allclose(np.asarray(w.goal), [3.0, 1.0])
  ok, length = jax.jit(lambda w: om.shortest_path(cfg, w, R))(w)
  # around the wall's end (x 1.9..2.1, top y 2.2) with footprint R: ~ 2 * hypot(1, 1.35) - ~0.1
  assert bool(ok) and 3.0 < float(length) < 3.8


def test_fixed_poses_honoured_and_rejected(tmp_path):
  cfg = om.MapConfig(map="turtlebot3_world", start="-2.0,-0.5,1.0")
  cfg.check()
  ws = jax.jit(jax.vmap(lambda k: om.generate(cfg, k, R)))(jax.random.split(jax.random.PRNGKey(3), 4))
  np.testing.assert_allclose(np.asarray(ws.start), np.tile([-2.0, -0.5, 1.0], (4, 1)), atol=1e-6)
  assert np.linalg.norm(np.asarray(ws.goal) - [-2.0, -0.5], axis=-1).min() >= 1.0
  cfg = om.MapConfig(map="turtlebot3_world", goal="1.5,0.5")
  cfg.check()
  w = jax.jit(lambda k: om.generate(cfg, k, R))(jax.random.PRNGKey(4))
  np.testing.assert_allclose(np.asarray(w.goal), [1.5, 0.5])
  assert np.linalg.norm(np.asarray(w.start[:2]) - [1.5, 0.5]) >= 1.0
  bad = [("start", "40,0,0", "off the map"), ("start", "0,0", "inside an obstacle"),   # (1,1): a pillar
         ("start", "1.1,1.1,0", "inside an obstacle"), ("goal", "1,2,3", "expected 'x,y'"),
         ("start", "a,b,c", "expected 'x,y,yaw'")]
  for field, text, why in bad:
    with pytest.raises(ConfigError) as e:
      om.MapConfig(map="turtlebot3_world", **{field: text}).check()
    assert str(e.value).startswith(f"scenario.{field}=") and why in str(e.value), str(e.value)
  # two rooms with no door: a goal in the other room is unreachable
  px = np.full((20, 40), 254, np.uint8)
  px[:, 19:21] = 0
  y = _write_map(tmp_path, px, HEADER.replace("[1.0, 2.0, 0.0]", "[0.0, 0.0, 0.0]"))
  with pytest.raises(ConfigError, match=r"^scenario.goal='3,1': unreachable"):
    om.MapConfig(map=y, start="1,1,0", goal="3,1").check()


def test_unknown_as_free_changes_the_geometry():
  a = maps.geometry("turtlebot3_world", True)
  b = maps.geometry("turtlebot3_world", False)
  assert a.blocked.sum() > b.blocked.sum()
  assert int(b.blocked[1:-1, 1:-1].sum()) == 795


# ---- the lidar against C MuJoCo -------------------------------------------------

@pytest.mark.parametrize("name,robot", [("turtlebot3_world", "turtlebot3_burger"), ("depot", "rosbot2")])
def test_lidar_matches_mj_multiray(name, robot):
  rob = robots.get(robot)
  spec = rob.lidar
  cfg = om.MapConfig(map=name, max_pillars=2, pillars_min=2, pillars_max=2)
  cast = jax.jit(lambda w, o, a: sensors.cast(w, o, spec.mount[2], a))
  smp = maps.sampling(cfg.geometry(), rob.radius, cfg.clearance_margin, cfg.min_goal_distance)
  rng = np.random.default_rng(0)
  ours, ref = [], []
  gen = jax.jit(lambda k: om.generate(cfg, k, rob.radius))
  for i in range(2):
    w = jax.tree.map(np.asarray, gen(jax.random.PRNGKey(i)))
    for j in rng.choice(len(smp.xy), 3, replace=False):
      pose = np.array([*smp.xy[j], rng.uniform(-math.pi, math.pi)], np.float32)
      origin, ang = sensors.lidar_geometry(spec, jnp.asarray(pose))
      ours.append(np.asarray(cast(w, origin, ang)))
      xml = mjcf.export_world(w.replace(start=pose), rob)
      ref.append(mj_ranges(xml, [float(origin[0]), float(origin[1]), spec.mount[2]], float(ang[0]),
                           spec.num_rays, spec.angle_increment)[0])
  ours, ref = np.concatenate(ours), np.concatenate(ref)
  hit_o, hit_r = np.isfinite(ours), np.isfinite(ref)
  assert np.mean(hit_o == hit_r) >= 0.999
  assert hit_r.all()                     # the map is closed: every ray meets a wall
  err = np.abs(ours[hit_o & hit_r] - ref[hit_o & hit_r])
  assert err.max() <= 1e-3, f"max abs error {err.max():.2e} m"


# ---- both backends through eval -------------------------------------------------

def test_both_backends_on_turtlebot3_world():
  import eval as ev
  out = {}
  for be in ("planar", "mjx"):
    r = ev.evaluate(scenario="map", sets={"scenario.map": "turtlebot3_world", "env.backend": be,
                                          "env.time_limit": "3"}, num_episodes=2)
    out[be] = r.episodes
    assert r.summary["num_episodes"] == 2
    assert np.all(r.episodes["path_length_m"] > 0.1)     # the robots drove
    assert np.all(r.episodes["solvable"])                # the map's own planner ran
  np.testing.assert_array_equal(out["planar"]["outcome"], out["mjx"]["outcome"])
  np.testing.assert_allclose(out["planar"]["path_length_m"], out["mjx"]["path_length_m"], atol=2e-3)
