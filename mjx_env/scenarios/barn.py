"""`barn`: the 300 static worlds of the BARN benchmark, exactly, and its score.

Worlds (assets/barn/barn_worlds.npz, converted by assets/barn/convert.py from
Daffan/the-barn-challenge @ bf5a226, MIT licence): every obstacle is a
vertical cylinder of radius 0.075 m and height 1 m on a 0.15 m lattice, the
field's walls included (181 to 365 per world). Each world is one pillar slot
per cylinder, 365 slots (the largest world), the rest invalid and parked; no
boxes. Protocol (docs/barn.md): start (x, y, yaw) = (-2.25, 3.0, 1.57), goal
(-2.25, 13.0) = start + (0, 10) with a 1 m success radius, 100 s time limit,
a collision ends the episode (ENV_DEFAULTS), robot: the Jackal preset.

The episode index selects the world: episode i runs world
selection[i % len(selection)], where `worlds` is parsed by `parse_worlds`;
repeats (i // len(selection)) differ only in what is drawn from the key (the
start jitter here, sensor noise in the env). With the default zero jitter the
key is unused and every repeat of a world starts at BARN's exact pose.

Score (barn_score): per episode 1[success] * OT / clip(t, 2 OT, 8 OT), OT =
path_length / 2 s, path_length the world's reference path length in metres
(start -> every path cell -> goal, as BARN computes it).
"""
from __future__ import annotations

import functools
import math
import os
from importlib import resources

import jax
import jax.numpy as jnp
import numpy as np

from mjx_env import geometry, planning, struct
from mjx_env.struct import ConfigError
from mjx_env.world import World, park

P, S = struct.param, struct.static
f32 = jnp.float32

EPISODE_INDEXED = True     # generate() takes the episode index (selects the world)
ROBOT_DEFAULT = "jackal"
# BARN has no stuck rule: an episode that stops moving runs to its timeout.
ENV_DEFAULTS = {"time_limit": 100.0, "terminate_on_collision": True, "stuck_time": 3600.0}

NUM_WORLDS = 300
MAX_CYLINDERS = 365        # the largest world (world 250)
CYLINDER_RADIUS = 0.075    # [m]
CYLINDER_HEIGHT = 1.0      # [m]
START = (-2.25, 3.0, 1.57)
GOAL = (-2.25, 13.0)
OPTIMAL_SPEED = 2.0        # [m/s] OT = path_length / 2
PRESETS = {"test": "0:300:6",   # BARN's 50 test worlds 0, 6, ..., 294
           "all": "0:300"}
# Bounding box of the grid search in shortest_path [m]: the field (x in
# [-4.5, 0], walls included) from below its bottom wall to past the goal disc.
FIELD_LO = (-4.6, -0.1)
FIELD_HI = (0.1, GOAL[1] + 1.1)


@functools.lru_cache(maxsize=None)
def data() -> dict:
  """The converted asset as numpy arrays (see assets/barn/convert.py)."""
  path = str(resources.files("assets").joinpath("barn", "barn_worlds.npz"))
  if not os.path.isfile(path):
    raise ConfigError(f"scenario=barn: missing asset {path} (run assets/barn/convert.py)")
  with np.load(path) as z:
    return {k: z[k] for k in z.files}


@functools.lru_cache(maxsize=None)
def parse_worlds(text: str, prefix: str = "scenario.") -> tuple[int, ...]:
  """World indices of a selection, in order (repeats kept).

  `text` is a preset name ("test" = 0:300:6, BARN's 50 test worlds; "all" =
  0:300) or comma-separated items, each an index "k" or a Python-style range
  "a:b" / "a:b:s" (b exclusive, s > 0). Raises ConfigError (one line) for a
  malformed item, an index outside 0..299 or an empty selection."""
  name = f"{prefix}worlds"
  spec = PRESETS.get(text.strip(), text)
  out: list[int] = []
  for item in spec.split(","):
    item = item.strip()
    if not item:
      continue
    parts = item.split(":")
    try:
      nums = [int(p) for p in parts]
    except ValueError:
      raise ConfigError(f"{name}={text!r}: {item!r} is not an index or a:b[:s] range "
                        f"(or a preset: {', '.join(PRESETS)})") from None
    if len(nums) == 1:
      sel = nums
    elif len(nums) in (2, 3):
      a, b, s = nums[0], nums[1], nums[2] if len(nums) == 3 else 1
      if s <= 0:
        raise ConfigError(f"{name}={text!r}: step of {item!r} must be > 0")
      if not (0 <= a <= NUM_WORLDS and 0 <= b <= NUM_WORLDS):
        raise ConfigError(f"{name}={text!r}: range {item!r} outside 0:{NUM_WORLDS}")
      sel = list(range(a, b, s))
    else:
      raise ConfigError(f"{name}={text!r}: {item!r} is not an index or a:b[:s] range")
    for k in sel:
      if not 0 <= k < NUM_WORLDS:
        raise ConfigError(f"{name}={text!r}: world {k} outside 0..{NUM_WORLDS - 1}")
    out.extend(sel)
  if not out:
    raise ConfigError(f"{name}={text!r}: selects no world")
  return tuple(out)


@struct.dataclass
class BarnConfig:
  worlds: str = S("test", doc="world selection: 'test' (0:300:6), 'all' (0:300), or indices / "
                  "a:b[:s] ranges, comma-separated; episode i runs the (i mod n)-th")
  max_pillars: int = S(MAX_CYLINDERS, lo=MAX_CYLINDERS, hi=4096,
                       doc="pillar slot budget (static shape), >= 365 (the largest world)")
  start_xy_jitter: float = P(0.0, lo=0.0, hi=1.0,
                             doc="start x, y each ~ BARN's + U(-j, j) [m]; 0: BARN's exact start")
  start_yaw_jitter: float = P(0.0, lo=0.0, hi=3.1416, doc="start yaw ~ 1.57 + U(-j, j) [rad]")
  goal_radius: float = P(1.0, lo=0.01, hi=5.0, doc="success within this distance of the goal [m]")

  def check(self, prefix="scenario."):
    struct.validate(self, prefix)
    parse_worlds(self.worlds, prefix)

  @property
  def num_boxes(self) -> int:
    return 0

  @property
  def num_pillars(self) -> int:
    return self.max_pillars

  @property
  def selection(self) -> tuple[int, ...]:
    return parse_worlds(self.worlds)


def world_index(cfg: BarnConfig, episode_index) -> jax.Array:
  """The BARN world (0..299) episode `episode_index` runs. int32, traceable."""
  sel = jnp.asarray(cfg.selection, jnp.int32)
  return sel[jnp.asarray(episode_index, jnp.int32) % len(cfg.selection)]


def world_id(cfg: BarnConfig, episodes) -> np.ndarray | None:
  """The world index of each episode where the start has no jitter (then an
  episode's world, start and goal are its world index's, bit for bit: the
  jitter draws are multiplied by 0), else None."""
  if cfg.start_xy_jitter or cfg.start_yaw_jitter:
    return None
  return np.asarray(world_index(cfg, np.asarray(episodes)), np.int64)


def generate(cfg: BarnConfig, key: jax.Array, robot_radius: float,
             episode_index: jax.Array) -> World:
  """World selection[episode_index % n]: its cylinders in pillar slots
  0..count-1 (in the file's order, exact float32 centres), the other slots
  invalid and parked. Start = BARN's + jitter (see BarnConfig), goal fixed at
  (-2.25, 13.0). episode_index: int32 scalar, may be traced."""
  del robot_radius   # the worlds are BARN's; start clearance does not depend on it
  d = data()
  sel = np.asarray(cfg.selection, np.int64)
  n_slots = cfg.max_pillars
  cyl = np.zeros((len(sel), n_slots, 2), np.float32)
  cyl[:, :MAX_CYLINDERS] = d["cylinders"][sel]
  counts = d["num_cylinders"][sel].astype(np.int32)
  j = jnp.asarray(episode_index, jnp.int32) % len(sel)
  pos = jnp.asarray(cyl)[j]
  valid = jnp.arange(n_slots) < jnp.asarray(counts)[j]
  k_xy, k_yaw = jax.random.split(key)
  dxy = jax.random.uniform(k_xy, (2,), f32, -1.0, 1.0) * cfg.start_xy_jitter
  dyaw = jax.random.uniform(k_yaw, (), f32, -1.0, 1.0) * cfg.start_yaw_jitter
  start = jnp.asarray(START, f32) + jnp.concatenate([dxy, dyaw[None]])
  world = World(
      box_pos=jnp.zeros((0, 2), f32), box_half=jnp.zeros((0, 2), f32),
      box_yaw=jnp.zeros((0,), f32), box_height=jnp.zeros((0,), f32),
      box_valid=jnp.zeros((0,), bool), box_pos_to=jnp.zeros((0, 2), f32),
      box_move_t0=jnp.zeros((0,), f32), box_move_time=jnp.ones((0,), f32),
      pillar_pos=pos, pillar_radius=jnp.full((n_slots,), CYLINDER_RADIUS, f32),
      pillar_height=jnp.full((n_slots,), CYLINDER_HEIGHT, f32), pillar_valid=valid,
      start=start, goal=jnp.asarray(GOAL, f32), goal_radius=jnp.asarray(cfg.goal_radius, f32),
      goal_is_line=jnp.asarray(False), goal_normal=jnp.array([0.0, 1.0], f32),
      trap=jnp.zeros((4, 2), f32), trap_valid=jnp.asarray(False))
  return park(world)


# ---- reference path, optimal time, score ------------------------------------------

def path_cells_to_metres(cells):
  """BARN's path_coord_to_gazebo_coord: cell (column, row) -> (x, y) [m],
  x = 0.15 col - 4.575, y = 0.15 row + 5.075. Shape (..., 2)."""
  c = np.asarray(cells, np.float64)
  return np.stack([c[..., 0] * 0.15 - 0.075 - 4.5, c[..., 1] * 0.15 + 0.075 + 5.0], -1)


@functools.lru_cache(maxsize=None)
def _reference_paths() -> tuple[np.ndarray, np.ndarray]:
  """(300, K, 2) float32 start, cells in metres, goal, padded with the goal;
  (300,) int32 number of valid points (cells + 2)."""
  d = data()
  n = d["num_path_cells"]
  k = int(n.max()) + 2
  out = np.empty((NUM_WORLDS, k, 2), np.float64)
  for i in range(NUM_WORLDS):
    pts = np.concatenate([[START[:2]], path_cells_to_metres(d["path_cells"][i, :n[i]]), [GOAL]])
    out[i, :len(pts)] = pts
    out[i, len(pts):] = GOAL
  return out.astype(np.float32), (n + 2).astype(np.int32)


def reference_path(cfg: BarnConfig | None, world_idx) -> jax.Array:
  """BARN's reference path of world `world_idx` (0..299, may be traced or an
  array): (..., K, 2) float32 [m], K = 49: BARN's start, every path cell in
  metres, the goal, then the goal repeated. The polyline from BARN's nominal
  start whatever the jitter. `cfg` is accepted for a uniform signature."""
  del cfg
  paths, _ = _reference_paths()
  return jnp.asarray(paths)[jnp.asarray(world_idx, jnp.int32)]


def reference_path_count(world_idx) -> jax.Array:
  """Valid points of reference_path (path cells + 2). int32, (...)."""
  _, n = _reference_paths()
  return jnp.asarray(n)[jnp.asarray(world_idx, jnp.int32)]


def path_length(world_idx) -> np.ndarray:
  """BARN's path length [m] of world(s) `world_idx` (numpy, float64)."""
  return data()["path_length"][np.asarray(world_idx)]


def optimal_time(world_idx) -> np.ndarray:
  """OT = path_length / 2 m/s [s] of world(s) `world_idx` (numpy, float64)."""
  return path_length(world_idx) / OPTIMAL_SPEED


def barn_score(success, time_s, optimal_time_s) -> np.ndarray:
  """BARN's per-episode score: 1[success] * OT / clip(t, 2 OT, 8 OT), in
  [0, 0.5]. success: bool array; time_s: episode time [s] (any value where
  success is False); optimal_time_s: OT [s] of each episode's world."""
  ok = np.asarray(success, bool)
  ot = np.asarray(optimal_time_s, np.float64)
  t = np.where(ok, np.asarray(time_s, np.float64), 8.0 * ot)
  return np.where(ok, ot / np.clip(t, 2.0 * ot, 8.0 * ot), 0.0)


# ---- footprint and solvability ----------------------------------------------------

def rect_clearance(world: World, pose: jax.Array, half) -> jax.Array:
  """Exact signed distance from the rectangle footprint [-hx, hx] x [-hy, hy]
  of a robot at pose (x, y, yaw) to the nearest valid pillar surface [m]
  (negative: overlap). BARN worlds have pillars only; boxes are ignored.
  Shape: ()."""
  h = jnp.asarray(half, f32)
  # Pillar centres in the robot frame, as points against the footprint box.
  d = geometry.dist_boxes(world.pillar_pos, pose[None, :2], h[None], pose[2][None])[..., 0]
  d = jnp.where(world.pillar_valid, d - world.pillar_radius, jnp.inf)
  return jnp.min(d, initial=jnp.inf)


def _grid(cell: float):
  nx = int(math.ceil((FIELD_HI[0] - FIELD_LO[0]) / cell))
  ny = int(math.ceil((FIELD_HI[1] - FIELD_LO[1]) / cell))
  return nx, ny


def shortest_path(cfg: BarnConfig, world: World, robot_radius: float,
                  cell: float = 0.05):
  """(solvable (), length () [m], +inf if not) of a BARN world for a disc
  footprint of radius robot_radius: mjx_env.planning's 8-neighbour grid
  search (exact clearance at cell centres, no corner cutting) at `cell`
  metres over the field's bounding box FIELD_LO..FIELD_HI, which it centres
  on the origin by translating the world. Jittable.

  With robot_radius a number (not traced), each cylinder is tested only
  against the cells within its reach (planning._grid's pillar window: the
  same free cells, 121 cells a cylinder for the Jackal, not 26,696)."""
  del cfg
  nx, ny = _grid(cell)
  c = jnp.asarray([(FIELD_LO[0] + FIELD_HI[0]) / 2, (FIELD_LO[1] + FIELD_HI[1]) / 2], f32)
  w = _translate(world, -c)
  window = None
  if isinstance(robot_radius, (int, float, np.integer, np.floating)):
    window = max(1, math.ceil((CYLINDER_RADIUS + float(robot_radius)) / cell))
  return planning.shortest_path(w, robot_radius, nx, ny, cell, pillar_window=window)


def _translate(world: World, d: jax.Array) -> World:
  return world.replace(
      box_pos=world.box_pos + d, box_pos_to=world.box_pos_to + d,
      pillar_pos=world.pillar_pos + d, goal=world.goal + d, trap=world.trap + d,
      start=world.start.at[:2].add(d))


@functools.partial(jax.jit, static_argnames=("cell", "headings"))
def shortest_path_rect(world: World, half, cell: float = 0.05, headings: int = 32):
  """(solvable (), length () [m]) for the exact rectangle footprint: a grid
  search over (x, y, yaw), `headings` yaw bins; at a fixed yaw, 8-neighbour
  moves (no corner cutting) cost their length; turning by one bin in place
  is free. A state is free when rect_clearance > 0 at its cell centre and
  yaw (the sweep between neighbouring yaws is not checked: at 32 bins a
  corner of the 0.42 x 0.33 m Jackal moves 0.05 m between them). Any
  collision-free (x, y, yaw) path can be tracked by a differential drive
  (it turns in place), so this is the rectangle's solvability."""
  nx, ny = _grid(cell)
  xs = FIELD_LO[0] + (jnp.arange(nx) + 0.5) * cell
  ys = FIELD_LO[1] + (jnp.arange(ny) + 0.5) * cell
  th = jnp.arange(headings) * (2 * math.pi / headings)
  pts = jnp.stack(jnp.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)
  def col(t):
    poses = jnp.concatenate([pts, jnp.full((pts.shape[0], 1), t)], -1)
    return jax.vmap(lambda p: rect_clearance(world, p, half))(poses)
  free = (jax.lax.map(col, th) > 0.0).reshape(headings, nx, ny).transpose(1, 2, 0)
  goal = (jnp.linalg.norm(pts - world.goal, axis=-1) <= world.goal_radius).reshape(nx, ny)
  s = world.start
  si = jnp.clip(jnp.floor((s[0] - FIELD_LO[0]) / cell).astype(jnp.int32), 0, nx - 1)
  sj = jnp.clip(jnp.floor((s[1] - FIELD_LO[1]) / cell).astype(jnp.int32), 0, ny - 1)
  sk = jnp.round(jnp.mod(s[2], 2 * math.pi) / (2 * math.pi / headings)).astype(jnp.int32) % headings
  inf = jnp.inf
  c0 = jnp.stack([xs[si], ys[sj]])
  d0 = jnp.full((nx, ny, headings), inf).at[si, sj, sk].set(jnp.linalg.norm(c0 - s[:2]))
  d0 = jnp.where(free, d0, inf)

  hd = cell * math.sqrt(2.0)

  def relax(d):
    best = jnp.minimum(d, jnp.minimum(jnp.roll(d, 1, 2), jnp.roll(d, -1, 2)))
    for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
      best = jnp.minimum(best, planning.shift(d, di, dj, inf) + cell)
    for di, dj in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
      side = planning.shift(free, di, 0, False) & planning.shift(free, 0, dj, False)
      best = jnp.minimum(best, jnp.where(side, planning.shift(d, di, dj, inf) + hd, inf))
    return jnp.where(free, best, inf)

  def cond(c):
    return c[1] & (c[2] < nx * ny * headings)

  def body(c):
    d, _, it = c
    d2 = relax(d)
    return d2, jnp.any(d2 < d), it + 1

  d, _, _ = jax.lax.while_loop(cond, body, (d0, jnp.asarray(True), 0))
  best = jnp.min(jnp.where(goal[..., None], d, inf))
  ok = jnp.isfinite(best) & free[si, sj, sk]
  return ok, jnp.where(ok, best, inf)


# ---- hooks read by mjx_env.scenarios.info ------------------------------------------

def global_path(cfg: BarnConfig, world: World, robot_radius: float, num_points: int,
                episode_index) -> jax.Array:
  """The episode's plan for path-following controllers: BARN's reference
  path of the episode's world (reference_path) resampled to `num_points`
  points equally spaced by arc length, first = BARN's start, last = the
  goal. (num_points, 2) float32, world frame; episode_index may be traced."""
  del world, robot_radius
  k = world_index(cfg, episode_index)
  path = reference_path(cfg, k)                                   # (49, 2), goal-padded
  seg = jnp.linalg.norm(path[1:] - path[:-1], axis=-1)
  s = jnp.concatenate([jnp.zeros((1,), f32), jnp.cumsum(seg)])    # arc length at each point
  t = jnp.linspace(0.0, 1.0, num_points, dtype=f32) * s[-1]
  j = jnp.clip(jnp.searchsorted(s, t, side="right") - 1, 0, path.shape[0] - 2)
  a = jnp.where(seg[j] > 0, (t - s[j]) / jnp.where(seg[j] > 0, seg[j], 1.0), 0.0)
  return (path[j] + a[:, None] * (path[j + 1] - path[j])).astype(f32)


def annotate(cfg: BarnConfig, episodes, rec: dict) -> dict:
  """Per-episode columns: barn_world (the world run), optimal_time_s (OT)
  and barn_score (BARN's score, success = the goal reached, time = when it
  was first reached: rec["time_to_goal_s"], NaN unless successful)."""
  k = np.asarray(cfg.selection)[np.asarray(episodes) % len(cfg.selection)]
  ot = optimal_time(k)
  t = np.asarray(rec["time_to_goal_s"], np.float64)
  return {"barn_world": k.astype(np.int32), "optimal_time_s": ot,
          "barn_score": barn_score(np.isfinite(t), t, ot)}
