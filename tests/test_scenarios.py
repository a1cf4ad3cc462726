"""Invariants of every scenario generator, over N seeds each (vmapped).

Worlds are generated for the larger robot footprint (ROSbot 2, r = 0.12 m)
once per config variant and shared by the tests through a module-scoped
cache; each NavEnv smoke test compiles one reset + 3 steps, batch of 2, on the
planar backend and traces the same on MJX."""
import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import mjx_env
from mjx_env import mjcf, robots, sensors, world as world_lib
from mjx_env.scenarios import SCENARIOS, common
from mjx_env.scenarios.clutter import ClutterConfig
from mjx_env.scenarios.corner import CornerConfig
from mjx_env.scenarios.door import DoorConfig
from mjx_env.scenarios.low_obstacle import LowObstacleConfig
from mjx_env.scenarios.sudden import SuddenConfig
from mjx_env.scenarios.two_obstacles import TwoObstaclesConfig
from mjx_env.scenarios.u_trap import UTrapConfig
from mjx_env.struct import ConfigError

N = 64
R = 0.12          # ROSbot 2 footprint, the larger of the two robots
SAFE = 0.01       # [m] start / goal clearance every world must keep
TOL = 1e-4        # [m] / [rad] float32 geometry tolerance

# variant -> (scenario, config); the first of each scenario is its default.
VARIANTS = {
    "clutter": ("clutter", ClutterConfig()),
    "clutter_density": ("clutter", ClutterConfig(density=0.4, max_boxes=10, max_pillars=10)),
    "u_trap": ("u_trap", UTrapConfig()),
    "u_trap_fixed": ("u_trap", UTrapConfig(depth_min=0.8, depth_max=0.8, mouth_min=0.6, mouth_max=0.6,
                                           start_inset_min=-0.2, start_inset_max=0.1)),
    "corner": ("corner", CornerConfig()),
    "corner_sharp_behind": ("corner", CornerConfig(alpha=0.7, wall_length=2.0, gap_max=0.2, vertex_x=1.5,
                                                   goal_mode="behind_corner", goal_distance=1.0)),
    "corner_wide": ("corner", CornerConfig(alpha=2.6)),
    "door": ("door", DoorConfig()),
    "door_narrow": ("door", DoorConfig(door_min=0.15, door_max=0.15, goal_line=True)),
    "two_obstacles": ("two_obstacles", TwoObstaclesConfig()),
    "low_obstacle": ("low_obstacle", LowObstacleConfig()),
    "low_obstacle_tall": ("low_obstacle", LowObstacleConfig(tall_min=1, tall_max=3)),
    "sudden": ("sudden", SuddenConfig()),
    "sudden_clutter": ("sudden", SuddenConfig(max_pillars=4, pillars_min=2, pillars_max=4)),
}


def _compile(fn, *args):
  """jit-compiles fn for args at XLA's lowest backend optimisation level:
  these tests check values, not speed, and it roughly halves compile time."""
  return jax.jit(fn).lower(*args).compile(compiler_options={"xla_backend_optimization_level": 0})


def _of(scenario):
  return [v for v, (s, _) in VARIANTS.items() if s == scenario]


@pytest.fixture(scope="module")
def batch():
  """variant -> (cfg, jitted vmapped generator, keys, numpy worlds)."""
  cache, fns = {}, {}

  def get(variant):
    if variant not in cache:
      name, cfg = VARIANTS[variant]
      gen = SCENARIOS[name][1]
      # The config is an argument, so its floats are traced (as in a sweep) and
      # variants that differ only in them share one compile.
      keys = jax.random.split(jax.random.PRNGKey(2024), N)
      sig = (name, jax.tree.structure(cfg))
      if sig not in fns:
        fns[sig] = _compile(jax.vmap(lambda c, k: gen(c, k, R), in_axes=(None, 0)), cfg, keys)
      f = fns[sig]
      cache[variant] = (cfg, f, keys, jax.tree.map(np.asarray, f(cfg, keys)))
    return cache[variant]

  return get


def _cross(a, b):
  return a[0] * b[1] - a[1] * b[0]


def _one(w, i):
  return jax.tree.map(lambda x: x[i], w)


def _corners(pos, half, yaw):
  """(K, 4, 2) corners of K boxes."""
  loc = np.array([[-1.0, -1], [1, -1], [1, 1], [-1, 1]])[None] * half[:, None, :]
  c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
  x = c * loc[..., 0] - s * loc[..., 1]
  y = s * loc[..., 0] + c * loc[..., 1]
  return np.stack([x, y], -1) + pos[:, None, :]


def test_registry_names():
  assert set(SCENARIOS) == {"open", "clutter", "u_trap", "corner", "door", "two_obstacles", "low_obstacle",
                            "sudden", "map", "barn"}
  for cls, _ in SCENARIOS.values():
    cls().check()


# ---- reproducibility, shapes, parking ---------------------------------------

@pytest.mark.parametrize("variant", list(VARIANTS))
def test_reproducible_and_distinct(batch, variant):
  cfg, f, keys, w = batch(variant)
  # The same key gives a bitwise identical world, wherever it sits in a batch.
  w2 = jax.tree.map(np.asarray, f(cfg, keys[::-1]))
  for a, b in zip(jax.tree.leaves(w), jax.tree.leaves(w2)):
    np.testing.assert_array_equal(a, b[::-1])
  # Different keys give different worlds.
  flat = np.concatenate([np.asarray(x, np.float64).reshape(N, -1)
                         for x in jax.tree.leaves(w) if np.issubdtype(x.dtype, np.floating)], 1)
  flat = np.where(np.isfinite(flat), flat, 1e9)
  assert len(np.unique(flat, axis=0)) == N


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_shapes_and_parking(batch, variant):
  cfg, _, _, w = batch(variant)
  B, P = cfg.num_boxes, cfg.num_pillars
  assert w.box_pos.shape == (N, B, 2) and w.box_half.shape == (N, B, 2) and w.box_valid.shape == (N, B)
  assert w.box_pos_to.shape == (N, B, 2) and w.box_move_t0.shape == (N, B)
  assert w.pillar_pos.shape == (N, P, 2) and w.pillar_valid.shape == (N, P)
  assert w.start.shape == (N, 3) and w.goal.shape == (N, 2) and w.trap.shape == (N, 4, 2)
  assert w.box_valid[:, :4].all()                       # the arena walls
  np.testing.assert_array_equal(w.box_height[:, :4], 0.5)
  assert np.all(w.box_move_time > 0) and np.all(w.box_half > 0)
  # Unused slots are parked far away and never move.
  assert np.all(w.box_pos[~w.box_valid] >= world_lib.PARK_XY)
  assert np.all(w.box_pos_to[~w.box_valid] == w.box_pos[~w.box_valid])
  assert np.all(w.pillar_pos[~w.pillar_valid] >= world_lib.PARK_XY)
  # Used slots lie in the arena (walls included).
  L, W = cfg.arena_length, cfg.arena_width
  for pos in (w.box_pos, w.box_pos_to):
    p = pos[w.box_valid]
    assert np.all(np.abs(p[:, 0]) <= L / 2 + 0.1) and np.all(np.abs(p[:, 1]) <= W / 2 + 0.1)
  p = w.pillar_pos[w.pillar_valid]
  assert np.all(np.abs(p[:, 0]) <= L / 2) and np.all(np.abs(p[:, 1]) <= W / 2)
  # Static boxes have t0 = inf; only `sudden` moves one.
  moving = np.isfinite(w.box_move_t0)
  assert moving.any() == (VARIANTS[variant][0] == "sudden")


# ---- start, goal, trap --------------------------------------------------------

@jax.jit
@jax.vmap
def _clearances(x):
  """Start footprint at t = 0; robot at the goal and the goal disc, at t = 0
  and after every motion; whether the start already reaches the goal."""
  cs = world_lib.clearance(x, x.start[:2], R, 0.0)
  cg = jnp.minimum(world_lib.clearance(x, x.goal, R, 0.0), world_lib.clearance(x, x.goal, R, 1e4))
  cd = jnp.minimum(world_lib.clearance(x, x.goal, x.goal_radius, 0.0),
                   world_lib.clearance(x, x.goal, x.goal_radius, 1e4))
  return cs, cg, cd, world_lib.goal_reached(x, x.start[:2])


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_start_and_goal_clear(batch, variant):
  cfg, _, _, w = batch(variant)
  cs, cg, cd, reached = map(np.asarray, _clearances(jax.tree.map(jnp.asarray, w)))
  assert cs.min() > SAFE and cg.min() > SAFE, variant
  assert np.all(cd[~w.goal_is_line] > SAFE), variant       # point goals: the goal disc is free
  assert not reached.any()                                 # the start is not at the goal


@pytest.mark.parametrize("variant", _of("u_trap") + _of("corner"))
def test_trap_region(batch, variant):
  cfg, _, _, w = batch(variant)
  assert w.trap_valid.all()
  # CCW and convex (every turn non-negative; a repeated vertex turns by 0).
  e = np.roll(w.trap, -1, axis=1) - w.trap
  turn = e[:, :, 0] * np.roll(e, -1, axis=1)[:, :, 1] - e[:, :, 1] * np.roll(e, -1, axis=1)[:, :, 0]
  assert np.all(turn >= -1e-6)
  area = 0.5 * np.sum(w.trap[:, :, 0] * np.roll(w.trap[:, :, 1], -1, 1)
                      - np.roll(w.trap[:, :, 0], -1, 1) * w.trap[:, :, 1], 1)
  assert np.all(area > 0)
  inside = jax.vmap(lambda x: world_lib.in_polygon(x.trap, x.start[:2]))(jax.tree.map(jnp.asarray, w))
  assert np.all(inside)
  # The region contains the trap's walls (it is their hull grown by the margin).
  corners = jnp.asarray(_corners(w.box_pos[:, 4:].reshape(-1, 2), w.box_half[:, 4:].reshape(-1, 2),
                                 w.box_yaw[:, 4:].reshape(-1)).reshape(N, -1, 2))
  inside = jax.vmap(jax.vmap(world_lib.in_polygon, (None, 0)))(jnp.asarray(w.trap), corners)
  assert np.all(inside)


@pytest.mark.parametrize("variant", [v for v in VARIANTS if v not in _of("u_trap") + _of("corner")])
def test_no_trap_elsewhere(batch, variant):
  assert not batch(variant)[3].trap_valid.any()


# ---- geometry of each scenario ------------------------------------------------

def _u_frame(w, i):
  """The U's walls in its own frame: (pos, half) of back, left, right."""
  yaw = w.box_yaw[i, 4]
  assert np.allclose(w.box_yaw[i, 4:7], yaw)
  c, s = math.cos(yaw), math.sin(yaw)
  rot = np.array([[c, s], [-s, c]])
  return (w.box_pos[i, 4:7] @ rot.T), w.box_half[i, 4:7], yaw


@pytest.mark.parametrize("variant", _of("u_trap"))
def test_u_trap_geometry(batch, variant):
  cfg, _, _, w = batch(variant)
  for i in range(N):
    pos, half, yaw = _u_frame(w, i)
    back, left, right = range(3)
    # Mouth width between the side walls' inner faces; depth from the mouth
    # plane (the side walls' open ends) to the closed end's inner face.
    mouth = (pos[left, 1] - half[left, 1]) - (pos[right, 1] + half[right, 1])
    mouth_plane = pos[left, 0] - half[left, 0]
    assert abs(mouth_plane - (pos[right, 0] - half[right, 0])) < TOL
    depth = (pos[back, 0] - half[back, 0]) - mouth_plane
    assert cfg.mouth_min - TOL <= mouth <= cfg.mouth_max + TOL
    assert cfg.depth_min - TOL <= depth <= cfg.depth_max + TOL
    for k in range(3):
      assert abs(2 * min(half[k]) - cfg.wall_thickness) < TOL
    # Connected: each side wall reaches into the back wall, which spans both.
    for side in (left, right):
      assert pos[side, 0] + half[side, 0] >= pos[back, 0] - half[back, 0] - 1e-3
      assert abs(pos[side, 1]) + half[side, 1] <= abs(pos[back, 1]) + half[back, 1] + 1e-3
    # The U opens toward the robot's side: the closed end lies beyond the start
    # along the robot's heading, the goal beyond the closed end.
    c, s = math.cos(yaw), math.sin(yaw)
    to_u = lambda p: np.array([c * p[0] + s * p[1], -s * p[0] + c * p[1]])  # noqa: E731
    st = to_u(w.start[i, :2])
    assert st[0] < pos[back, 0]
    assert cfg.start_inset_min - TOL <= st[0] - mouth_plane <= cfg.start_inset_max + TOL
    assert abs(math.remainder(w.start[i, 2] - yaw, 2 * math.pi)) <= cfg.heading_jitter + TOL
    assert w.goal[i, 0] > (_corners(w.box_pos[i, 4:7], w.box_half[i, 4:7], w.box_yaw[i, 4:7])[..., 0]).max()
  if variant == "u_trap_fixed":
    assert abs(mouth - 0.6) < TOL and abs(depth - 0.8) < TOL


def _inner_line(pos, half, yaw, toward):
  """Point and unit direction of a wall box's face nearer `toward`."""
  e = np.array([math.cos(yaw), math.sin(yaw)])
  n = np.array([-math.sin(yaw), math.cos(yaw)])
  sgn = np.sign(np.dot(toward - pos, n))
  return pos + sgn * half[1] * n, e


@pytest.mark.parametrize("variant", _of("corner"))
def test_corner_geometry(batch, variant):
  cfg, _, _, w = batch(variant)
  for i in range(N):
    start = w.start[i, :2]
    (p1, e1), (p2, e2) = [_inner_line(w.box_pos[i, k], w.box_half[i, k], w.box_yaw[i, k], start)
                          for k in (4, 5)]
    # Vertex: intersection of the two inner faces.
    a = np.stack([e1, -e2], 1)
    s1, _ = np.linalg.solve(a, p2 - p1)
    v = p1 + s1 * e1
    # Each face runs from the vertex (the box covers it) out to wall_length.
    for k, (p, e) in zip((4, 5), ((p1, e1), (p2, e2))):
      u = np.dot(v - w.box_pos[i, k], e)
      assert abs(u) <= w.box_half[i, k, 0] + 1e-3          # the vertex is on the box's face
      far = w.box_half[i, k, 0] - u if np.dot(w.box_pos[i, k] - v, e) > 0 else w.box_half[i, k, 0] + u
      assert abs(far - cfg.wall_length) < 1e-3
    # The opening angle (the wedge holding the start) is alpha.
    d1 = e1 * np.sign(np.dot(w.box_pos[i, 4] - v, e1))
    d2 = e2 * np.sign(np.dot(w.box_pos[i, 5] - v, e2))
    ang = math.acos(np.clip(np.dot(d1, d2), -1, 1))
    assert abs(ang - cfg.alpha) < TOL
    # The start is on the bisector, the footprint `gap` from both walls, facing the vertex.
    g1 = abs(_cross(e1, start - p1)) - R
    g2 = abs(_cross(e2, start - p2)) - R
    assert abs(g1 - g2) < 1e-3 and cfg.gap_min - 1e-3 <= g1 <= cfg.gap_max + 1e-3
    to_v = math.atan2(*(v - start)[::-1])
    assert abs(math.remainder(w.start[i, 2] - to_v, 2 * math.pi)) <= cfg.heading_jitter + TOL
    # Goal: behind the robot, or behind the vertex, on the bisector.
    bis = (d1 + d2) / np.linalg.norm(d1 + d2)
    off = w.goal[i] - v
    assert abs(_cross(bis, off)) < 1e-3
    if cfg.goal_mode == "behind_robot":
      assert np.dot(off, bis) > np.dot(start - v, bis) + cfg.goal_distance - 1e-3
    else:
      assert abs(np.dot(off, bis) + cfg.goal_distance) < 1e-3


@pytest.mark.parametrize("variant", _of("door"))
def test_door_geometry(batch, variant):
  cfg, _, _, w = batch(variant)
  W = cfg.arena_width
  for i in range(N):
    pos, half = w.box_pos[i, 4:6], w.box_half[i, 4:6]
    np.testing.assert_allclose(pos[:, 0], cfg.wall_x, atol=TOL)
    np.testing.assert_allclose(2 * half[:, 0], cfg.wall_thickness, atol=TOL)
    assert np.all(w.box_yaw[i, 4:6] == 0)
    up, lo = (0, 1) if pos[0, 1] > pos[1, 1] else (1, 0)
    gap = (pos[up, 1] - half[up, 1]) - (pos[lo, 1] + half[lo, 1])
    assert cfg.door_min - TOL <= gap <= cfg.door_max + TOL
    centre = ((pos[up, 1] - half[up, 1]) + (pos[lo, 1] + half[lo, 1])) / 2
    assert abs(centre) <= cfg.door_offset + TOL
    # The wall closes the arena but for the door: both boxes reach the side walls.
    assert pos[up, 1] + half[up, 1] >= W / 2 and pos[lo, 1] - half[lo, 1] <= -W / 2
    assert w.start[i, 0] < cfg.wall_x < w.goal[i, 0]
  if variant == "door_narrow":
    assert abs(gap - 0.15) < TOL and gap < 2 * R      # narrower than either robot


def test_door_width_is_sweepable():
  """door width is a traced field: one compile serves several widths."""
  gen = SCENARIOS["door"][1]
  traces = []

  def g(cfg, k):
    traces.append(1)                      # runs once per trace, not per call
    return gen(cfg, k, R)

  f = jax.jit(g)
  key = jax.random.PRNGKey(3)
  for wd in (0.1, 0.5):
    w = f(DoorConfig(door_min=wd, door_max=wd), key)
    gap = (w.box_pos[4, 1] - w.box_half[4, 1]) - (w.box_pos[5, 1] + w.box_half[5, 1])
    assert abs(float(gap) - wd) < TOL
  assert len(traces) == 1


@pytest.mark.parametrize("variant", _of("two_obstacles"))
def test_two_obstacles_geometry(batch, variant):
  cfg, _, _, w = batch(variant)
  xs = -cfg.arena_length / 2 + cfg.start_margin
  np.testing.assert_allclose(w.start[:, :2], np.array([[xs, 0.0]]).repeat(N, 0), atol=TOL)
  np.testing.assert_allclose(w.goal[:, 1], 0.0, atol=TOL)
  # Exactly one slot (box or pillar) per obstacle, both shapes occur.
  assert np.all(w.box_valid[:, 4:] ^ w.pillar_valid)
  assert w.box_valid[:, 4:].any() and w.pillar_valid.any()
  xy = np.where(w.box_valid[:, 4:, None], w.box_pos[:, 4:], w.pillar_pos)
  d1 = xy[:, 0, 0] - xs
  d2 = xy[:, 1, 0] - xy[:, 0, 0]
  assert np.all((d1 >= cfg.first_min - TOL) & (d1 <= cfg.first_max + TOL))
  assert np.all((d2 >= cfg.spacing_min - TOL) & (d2 <= cfg.spacing_max + TOL))
  # Obstacle 1 left of the path, obstacle 2 right of it, each by the lateral offset.
  assert np.all((xy[:, 0, 1] >= cfg.lateral_min - TOL) & (xy[:, 0, 1] <= cfg.lateral_max + TOL))
  assert np.all((-xy[:, 1, 1] >= cfg.lateral_min - TOL) & (-xy[:, 1, 1] <= cfg.lateral_max + TOL))
  # Both obstacles block the straight path for the robot.
  wj = jax.tree.map(jnp.asarray, w)
  for k in range(2):
    c = jax.vmap(lambda x, p: world_lib.clearance(x, jnp.stack([p[0], 0.0]), R))(wj, jnp.asarray(xy[:, k]))
    assert np.all(np.asarray(c) < 0)


@pytest.mark.parametrize("variant", _of("sudden"))
def test_sudden_motion(batch, variant):
  cfg, _, _, w = batch(variant)
  b = 4
  assert np.all(np.isfinite(w.box_move_t0[:, b])) and np.all(np.isinf(w.box_move_t0[:, :4]))
  assert np.all((w.box_move_t0[:, b] >= cfg.t_min) & (w.box_move_t0[:, b] <= cfg.t_max))
  np.testing.assert_allclose(w.box_move_time[:, b], cfg.move_time)
  xs = -cfg.arena_length / 2 + cfg.start_margin
  to, frm = w.box_pos_to[:, b], w.box_pos[:, b]
  assert np.all(np.abs(to[:, 1]) <= cfg.block_lateral + TOL)
  d = to[:, 0] - xs
  assert np.all((d >= cfg.block_min - TOL) & (d <= cfg.block_max + TOL))
  side = np.abs(frm[:, 1] - to[:, 1])
  assert np.all((side >= cfg.side_min - TOL) & (side <= cfg.side_max + TOL))
  np.testing.assert_allclose(frm[:, 0], to[:, 0], atol=TOL)
  assert (frm[:, 1] > to[:, 1]).any() and (frm[:, 1] < to[:, 1]).any()   # both sides occur
  # The box is off the robot's straight corridor before, on it after its slide.
  wj = jax.tree.map(jnp.asarray, w)
  only_box = wj.replace(box_valid=wj.box_valid.at[:, :4].set(False), pillar_valid=wj.pillar_valid & False)
  path = jnp.stack([jnp.linspace(xs, cfg.arena_length / 2 - cfg.start_margin, 60), jnp.zeros(60)], -1)
  def corridor(x, t):
    return jnp.min(jax.vmap(lambda p: world_lib.clearance(x, p, R, t))(path))
  before = jax.vmap(lambda x: corridor(x, x.box_move_t0[b] - 1e-3))(only_box)
  after = jax.vmap(lambda x: corridor(x, x.box_move_t0[b] + x.box_move_time[b]))(only_box)
  assert np.all(np.asarray(before) > 0) and np.all(np.asarray(after) < 0)
  if variant == "sudden_clutter":
    assert w.pillar_valid.sum(1).min() >= 1


@pytest.mark.parametrize("variant", _of("low_obstacle"))
def test_low_obstacle_heights(batch, variant):
  cfg, _, _, w = batch(variant)
  h = np.concatenate([w.box_height[:, 4:], w.pillar_height], 1)
  valid = np.concatenate([w.box_valid[:, 4:], w.pillar_valid], 1)
  low = np.isclose(h, cfg.obstacle_height)
  tall = np.isclose(h, cfg.tall_height)
  assert np.all(low ^ tall)
  n_tall = (tall & valid).sum(1)
  n_valid = valid.sum(1)
  assert np.all(n_tall <= cfg.tall_max) and np.all(n_tall >= np.minimum(cfg.tall_min, n_valid))
  assert np.all(n_valid - n_tall >= 1)                     # some low ones in every world here
  # Below both lidar planes, above the IR sensors.
  for name in robots.ROBOTS:
    spec = robots.get(name)
    assert cfg.obstacle_height < spec.lidar.mount[2]
    if spec.ranges is not None:
      assert all(m[2] < cfg.obstacle_height for m in spec.ranges.mounts)
  # The lidar at either height sees exactly the world without the low obstacles.
  wj = jax.tree.map(jnp.asarray, w)
  ang = jnp.linspace(-math.pi, math.pi, 90, endpoint=False)
  tall_only = wj.replace(box_valid=wj.box_valid & (wj.box_height > 0.15),
                         pillar_valid=wj.pillar_valid & (wj.pillar_height > 0.15))
  cast = jax.jit(jax.vmap(lambda x, z: sensors.cast(x, x.start[:2], z, ang), (0, None)))
  for z in (0.172, 0.20):
    np.testing.assert_array_equal(np.asarray(cast(wj, z)), np.asarray(cast(tall_only, z)))


def test_clutter_density(batch):
  cfg, _, _, w = batch("clutter_density")
  area = cfg.arena_length * cfg.arena_width
  n = w.box_valid[:, 4:].sum(1) + w.pillar_valid.sum(1)
  # Poisson(0.4 * 24 = 9.6) per world, less the few that find no place.
  assert 7.0 <= n.mean() <= 10.5, n.mean()
  assert n.std() > 1.0                       # a random count, not a fixed one
  # density = 0: an empty arena; density < 0 (default): the counts as before.
  _, f, keys, _ = batch("clutter_density")
  w0 = f(cfg.replace(density=0.0), keys)                 # same compile: density is traced
  assert not np.any(w0.box_valid[:, 4:]) and not np.any(w0.pillar_valid)
  # density < 0 (default): the uniform counts; a plain negative density (not
  # traced, Poisson draws skipped) gives bit for bit the traced path's worlds.
  d, _, keys, wd = batch("clutter")
  n_b, n_p = wd.box_valid[:, 4:].sum(1), wd.pillar_valid.sum(1)
  assert np.all(n_b <= d.boxes_max) and np.all(n_p <= d.pillars_max)
  gen = SCENARIOS["clutter"][1]
  plain = _compile(jax.vmap(lambda k: gen(d, k, R)), keys[:4])(keys[:4])
  for a, b in zip(jax.tree.leaves(plain), jax.tree.leaves(wd)):
    np.testing.assert_array_equal(np.asarray(a), b[:4])
  assert area == 24.0


# ---- export ---------------------------------------------------------------------

@pytest.mark.parametrize("variant", list(VARIANTS))
def test_export_loads_in_mujoco(batch, robot, variant):
  cfg, _, _, w = batch(variant)
  for i in (0, 1):
    wi = _one(w, i)
    for t in ((0.0, 1e4) if VARIANTS[variant][0] == "sudden" else (0.0,)):
      xml = mjcf.export_world(wi, robot, t=t)
      m = mujoco.MjModel.from_xml_string(xml)
      names = [m.geom(g).name for g in range(m.ngeom)]
      nb = sum(n.startswith(mjcf.BOX_PREFIX) for n in names)
      npil = sum(n.startswith(mjcf.PILLAR_PREFIX) for n in names)
      assert nb == wi.box_valid.sum() and npil == wi.pillar_valid.sum()


# ---- config checks ----------------------------------------------------------------

BAD = [
    ("u_trap", dict(depth_min=1.0, depth_max=0.6), "depth_min"),
    ("u_trap", dict(depth_min=5.0, depth_max=8.0), "depth_max"),          # deeper than the arena
    ("u_trap", dict(yaw_jitter=2.0), "yaw_jitter"),
    ("u_trap", dict(mouth_min=0.2, mouth_max=0.3), "mouth_min"),          # robot does not fit
    ("u_trap", dict(mouth_max=3.8), "mouth_max"),
    ("u_trap", dict(start_inset_min=-0.5), "start_inset_min"),            # start outside the trap
    ("u_trap", dict(wall_thickness=float("nan")), "wall_thickness"),
    ("corner", dict(alpha=3.0), "alpha"),
    ("corner", dict(gap_min=0.5, gap_max=0.2), "gap_min"),
    ("corner", dict(alpha=0.3), "gap_max"),                               # start beyond the walls
    ("corner", dict(wall_length=3.0), "wall_length"),                     # does not fit
    ("corner", dict(goal_mode="sideways"), "goal_mode"),
    ("corner", dict(goal_mode="behind_corner", goal_distance=0.05), "goal_distance"),
    ("door", dict(door_min=0.9, door_max=0.5), "door_min"),
    ("door", dict(door_max=4.5), "door_max"),
    ("door", dict(door_min=-0.1), "door_min"),
    ("door", dict(wall_x=2.8), "wall_x"),
    ("two_obstacles", dict(first_min=2.5), "first_min"),
    ("two_obstacles", dict(spacing_min=3.0, spacing_max=4.0), "spacing_max"),
    ("two_obstacles", dict(shape="cube"), "shape"),
    ("two_obstacles", dict(lateral_max=1.9), "lateral_max"),
    ("low_obstacle", dict(tall_min=3, tall_max=1), "tall_min"),
    ("low_obstacle", dict(tall_max=100), "tall_max"),
    ("low_obstacle", dict(obstacle_height=0.0), "obstacle_height"),
    ("low_obstacle", dict(boxes_min=9, boxes_max=3), "boxes_min"),
    ("sudden", dict(t_min=6.0, t_max=3.0), "t_min"),
    ("sudden", dict(side_min=0.2), "side_min"),
    ("sudden", dict(pillars_max=2), "pillars_max"),
    ("sudden", dict(move_time=0.0), "move_time"),
    ("sudden", dict(block_max=4.8), "block_max"),
    ("clutter", dict(density=-2.0), "density"),
    ("clutter", dict(density=5.0), "density"),                            # more than the slots
    ("clutter", dict(box_fraction=1.5), "box_fraction"),
]


@pytest.mark.parametrize("name,kw,field", BAD)
def test_bad_config_raises_one_line(name, kw, field):
  cls, _ = SCENARIOS[name]
  with pytest.raises(ConfigError) as e:
    cls(**kw).check()
  msg = str(e.value)
  assert len(msg.splitlines()) == 1 and field in msg, msg
  with pytest.raises(ConfigError):       # NavEnv checks before building anything
    mjx_env.NavEnv(name, cls(**kw))


# ---- each scenario through NavEnv ------------------------------------------------------

SMOKE_ROBOT = {"low_obstacle": "rosbot2"}   # exercises the IR range sensors on low obstacles
SMOKE_CONFIG = {"clutter": ClutterConfig(density=0.3, max_boxes=10, max_pillars=10)}  # the Poisson path


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_navenv_smoke(name):
  """Reset and 3 control steps through NavEnv: values of a 2-world batch on
  the planar backend (one compile per scenario), and one world's program
  traced on MJX, where an unsupported collision pair or a shape error of the
  scenario's slots fails at trace time (tracing it unbatched costs a third
  less; MJX batches run on clutter and maps in test_backends, test_maps)."""
  def program(backend):
    env = mjx_env.NavEnv(name, SMOKE_CONFIG.get(name),
                         mjx_env.EnvConfig(robot=SMOKE_ROBOT.get(name, "turtlebot3_burger"), time_limit=5.0,
                                           backend=backend))

    def run(key):
      s0 = env.reset(key, forward=False)   # as the rollouts: the step's forward is traced

      def body(s, _):
        return env.step(s, jnp.array([0.1, 0.2])), None

      s, _ = jax.lax.scan(body, s0, None, length=3)
      return s0.pipeline_state.episode, s.pipeline_state.episode, s.obs
    return run

  keys = jax.random.split(jax.random.PRNGKey(5), 2)
  ep0, ep, obs = _compile(jax.vmap(program("planar")), keys)(keys)
  shapes = jax.eval_shape(program("mjx"), keys[0])
  assert jax.tree.map(lambda a: (a.shape, a.dtype), shapes) == \
      jax.tree.map(lambda a: (a.shape[1:], a.dtype), (ep0, ep, obs))
  assert np.all(np.asarray(ep.outcome) == mjx_env.RUNNING)     # 0.3 s in: nothing hit, nothing ended
  assert not np.any(ep.collided) and np.all(ep.min_clearance > 0)
  np.testing.assert_allclose(ep.time, 0.3, atol=1e-5)
  assert np.all(np.isfinite(obs))
  assert not np.any(ep0.escaped) and not np.any(ep.escaped)    # trap scenarios start inside
