"""`map`: a ROS map_server occupancy grid (YAML + PGM / PNG) as the world.

The map's blocked cells (occupied, and unknown unless unknown_is_occupied is
false) plus a one-cell blocked border around the image are covered exactly
by axis-aligned rectangles (rotated by the map's origin yaw), which become
the world's box slots, `box_height` tall; there are no other walls. See
mjx_env/maps/ for the parser, the cover and the cache, docs/maps.md for the
format.

Starts and goals are cell centres of admissible cells: the robot's footprint
(radius r) there keeps at least `clearance_margin` from every blocked cell,
and the cell lies in the drivable space (cells of clearance >= r + res / 2,
4-neighbour connected), where the goal's cell shares the start's component,
so the goal is reachable around the map's obstacles. Distributions:

  start cell ~ uniform over the admissible cells that have an admissible
    cell of their component at least min_goal_distance away (straight line,
    so every path is at least that long); start yaw ~ U(-pi, pi);
  goal cell ~ uniform over the admissible cells of the start's component, by
    rejection (GOAL_TRIES tries) of those closer than min_goal_distance;
    when every try fails, the component's cell farthest from the start;
  fixed `start` ("x,y,yaw") / `goal` ("x,y") replace the draws (a random
    counterpart is then drawn from the fixed one's component, as above).

Extra pillars (on top of the map, for variety): count ~ U{pillars_min ..
pillars_max} (<= max_pillars slots), radius ~ U(pillar_radius_min,
pillar_radius_max), centre ~ uniform over the drivable cells (all
components), rejected (PILLAR_TRIES tries, then the pillar is left out) when
its surface would come within keep_clear + r of the start or the goal. They
may block the way: `shortest_path` then reports the world unsolvable.
"""
from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from mjx_env import maps, planning, struct
from mjx_env.maps import lidar_index
from mjx_env.scenarios import common
from mjx_env.world import World, park

P, S = struct.param, struct.static
GOAL_TRIES = 64
PILLAR_TRIES = 16
f32 = jnp.float32


def parse_pose(text: str, n: int, name: str) -> tuple[float, ...] | None:
  """'' -> None; 'x,y[,yaw]' -> floats (n of them; yaw defaults to 0)."""
  t = str(text).strip()
  if not t:
    return None
  parts = [p for p in t.replace(" ", ",").split(",") if p]
  try:
    v = [float(p) for p in parts]
  except ValueError:
    v = []
  form = "x,y,yaw" if n == 3 else "x,y"
  if not (len(v) == n or (n == 3 and len(v) == 2)) or not all(math.isfinite(x) for x in v):
    raise struct.ConfigError(f"{name}={text!r}: expected {form!r} (metres{', radians' if n == 3 else ''})")
  return tuple(v + [0.0] * (n - len(v)))


@struct.dataclass
class MapConfig:
  map: str = S("turtlebot3_world", doc="a shipped map name (turtlebot3_world, depot) or a path "
               "to a map_server YAML file")
  unknown_is_occupied: bool = S(True, doc="unknown cells block the robot and the lidar; false: "
                                "unknown cells are free space")
  clearance_margin: float = S(0.1, lo=0.0, hi=10.0, doc="start / goal footprint clearance from "
                              "every blocked cell beyond the robot radius [m]")
  min_goal_distance: float = S(1.0, lo=0.0, hi=1000.0, doc="straight-line start-goal distance "
                               "(a lower bound on the path) [m]")
  start: str = S("", doc="fixed start pose 'x,y,yaw' [m, m, rad]; empty: random")
  goal: str = S("", doc="fixed goal 'x,y' [m]; empty: random")
  goal_radius: float = P(0.25, lo=0.01, hi=10.0, doc="success radius [m]")
  box_height: float = P(0.5, lo=0.01, hi=5.0, doc="height of the map's obstacles [m], above "
                        "every lidar")
  max_boxes: int = S(4096, lo=1, hi=65536, doc="geometry budget: most rectangles a map may need "
                     "(static shape; cost per step grows linearly)")
  max_cells: int = S(1_000_000, lo=1, hi=100_000_000, doc="budget on the map's cell count "
                     "(width x height, for sampling and the shortest-path grid)")
  max_pillars: int = S(0, lo=0, hi=256, doc="extra pillar slot budget (static shape)")
  pillars_min: int = P(0, lo=0, hi=256, doc="extra pillars per world ~ U{pillars_min..pillars_max}")
  pillars_max: int = P(0, lo=0, hi=256, doc="")
  pillar_radius_min: float = P(0.05, lo=0.01, hi=5.0, doc="pillar radius ~ U(min, max) [m]")
  pillar_radius_max: float = P(0.15, lo=0.01, hi=5.0, doc="")
  pillar_height: float = P(0.5, lo=0.01, hi=5.0, doc="extra pillars' height [m]")
  keep_clear: float = P(0.5, lo=0.0, hi=10.0, doc="pillar-free gap around the start and goal "
                        "footprints [m]")

  def check(self, prefix="scenario."):
    struct.validate(self, prefix)
    if not isinstance(self.map, str):
      raise struct.ConfigError(f"{prefix}map: expected a map name or path, got {self.map!r}")
    start = parse_pose(self.start, 3, f"{prefix}start")
    goal = parse_pose(self.goal, 2, f"{prefix}goal")
    if not common.has_arrays(self):
      common.check_order(self, prefix, ("pillars_min", "pillars_max"),
                         ("pillar_radius_min", "pillar_radius_max"))
      struct.require(self.pillars_max <= self.max_pillars,
                     f"{prefix}pillars_max={self.pillars_max} exceeds the slot budget "
                     f"{prefix}max_pillars={self.max_pillars}")
    geo = self.geometry(prefix)
    h, w = geo.omap.shape
    struct.require(h * w <= self.max_cells,
                   f"{prefix}map: {w} x {h} cells exceed the budget {prefix}max_cells={self.max_cells}; "
                   f"raise it with --set {prefix}max_cells={h * w}")
    k = len(geo.rects)
    struct.require(k <= self.max_boxes,
                   f"{prefix}map: needs {k} rectangles, more than the geometry budget "
                   f"{prefix}max_boxes={self.max_boxes}; raise it with --set {prefix}max_boxes={k} "
                   "(cost per step grows linearly with it)")
    r = common.max_robot_radius()
    smp = maps.sampling(geo, r, self.clearance_margin, self.min_goal_distance)
    struct.require(len(smp.cells) > 0,
                   f"{prefix}map: no free cell keeps a robot of radius {r} m "
                   f"{self.clearance_margin} m ({prefix}clearance_margin) from every obstacle")
    ends = {}
    for name, pose in (("start", start), ("goal", goal)):
      if pose is None:
        continue
      px, py = (int(v) for v in geo.cell_of(np.asarray(pose[:2])))
      H, W = geo.shape
      struct.require(1 <= px < W - 1 and 1 <= py < H - 1,
                     f"{prefix}{name}={getattr(self, name)!r}: off the map "
                     f"({geo.omap.size_m[0]:.2f} x {geo.omap.size_m[1]:.2f} m from origin {list(geo.omap.origin)})")
      struct.require(not geo.blocked[py, px],
                     f"{prefix}{name}={getattr(self, name)!r}: inside an obstacle (a blocked cell)")
      struct.require(smp.label[py, px] > 0,
                     f"{prefix}{name}={getattr(self, name)!r}: closer than {r} m + half a cell to an "
                     "obstacle (robots up to that radius must fit there)")
      ends[name] = (smp.label[py, px], np.asarray(pose[:2]))
    if "start" in ends and "goal" in ends:
      struct.require(ends["start"][0] == ends["goal"][0],
                     f"{prefix}goal={self.goal!r}: unreachable from {prefix}start={self.start!r}")
    elif ends:
      name, (lab, xy) = next(iter(ends.items()))
      sel = smp.label[smp.cells[:, 1], smp.cells[:, 0]] == lab
      dist = np.linalg.norm(smp.xy[sel] - xy, axis=-1) if sel.any() else np.zeros(0)
      struct.require(dist.size > 0 and dist.max() >= self.min_goal_distance,
                     f"{prefix}{name}={getattr(self, name)!r}: no admissible "
                     f"{'goal' if name == 'start' else 'start'} at least {prefix}min_goal_distance="
                     f"{self.min_goal_distance} m away in its part of the map")
    else:
      struct.require(len(smp.start_ids) > 0,
                     f"{prefix}min_goal_distance={self.min_goal_distance}: no two admissible cells "
                     "of one connected free region are that far apart")

  def geometry(self, prefix="scenario.") -> maps.MapGeometry:
    return maps.geometry(self.map, self.unknown_is_occupied, prefix)

  @property
  def num_boxes(self) -> int:
    return len(self.geometry().rects)

  @property
  def num_pillars(self) -> int:
    return self.max_pillars


def _cell_xy(frame, cell):
  """World centre (2,) of padded-grid cell (px, py) (traced int (2,))."""
  x0, y0, c, s, r = frame
  lx = (cell[0].astype(f32) + 0.5) * r
  ly = (cell[1].astype(f32) + 0.5) * r
  return jnp.stack([x0 + c * lx - s * ly, y0 + s * lx + c * ly]).astype(f32)


def generate(cfg: MapConfig, key: jax.Array, robot_radius: float) -> World:
  geo = cfg.geometry()
  smp = maps.sampling(geo, robot_radius, cfg.clearance_margin, cfg.min_goal_distance)
  k_start, k_yaw, k_goal, k_np, k_pr, k_pc = jax.random.split(key, 6)
  fixed_start = parse_pose(cfg.start, 3, "scenario.start")
  fixed_goal = parse_pose(cfg.goal, 2, "scenario.goal")
  xy = jnp.asarray(smp.xy)
  far = jnp.asarray(smp.far)
  dmin = cfg.min_goal_distance

  def draw_near(k, anchor, lo, n, fallback):
    """A cell of [lo, lo + n) at >= dmin from anchor, by rejection; else fallback."""
    u = jax.random.randint(k, (GOAL_TRIES,), 0, 1 << 30) % jnp.maximum(n, 1)
    cand = lo + u
    ok = jnp.linalg.norm(xy[cand] - anchor, axis=-1) >= dmin
    return jnp.where(jnp.any(ok), cand[jnp.argmax(ok)], fallback)

  def comp_range_of(label):
    """[lo, lo + n) of the admissible cells (sorted by component) of a component."""
    sel = np.flatnonzero(smp.label[smp.cells[:, 1], smp.cells[:, 0]] == label)
    return (int(sel[0]), len(sel)) if len(sel) else (0, 0)

  def farthest(anchor, lo, n):
    d = np.linalg.norm(smp.xy[lo:lo + n] - np.asarray(anchor), axis=-1)
    return lo + int(np.argmax(d)) if n else 0

  if fixed_start is not None:
    start = jnp.asarray(fixed_start, f32)
  else:
    if fixed_goal is not None:
      gcell = geo.cell_of(np.asarray(fixed_goal))
      lo, n = comp_range_of(smp.label[gcell[1], gcell[0]])
      i = draw_near(k_start, jnp.asarray(fixed_goal, f32), lo, n, farthest(fixed_goal, lo, n))
    else:
      ids = jnp.asarray(smp.start_ids)
      i = ids[jax.random.randint(k_start, (), 0, max(len(smp.start_ids), 1))]
    yaw = jax.random.uniform(k_yaw, (), f32, -jnp.pi, jnp.pi)
    start = jnp.concatenate([xy[i], yaw[None]]).astype(f32)
  if fixed_goal is not None:
    goal = jnp.asarray(fixed_goal, f32)
  elif fixed_start is not None:
    scell = geo.cell_of(np.asarray(fixed_start[:2]))
    lo, n = comp_range_of(smp.label[scell[1], scell[0]])
    goal = xy[draw_near(k_goal, start[:2], lo, n, farthest(fixed_start[:2], lo, n))]
  else:
    goal = xy[draw_near(k_goal, xy[i], jnp.asarray(smp.comp_lo)[i], jnp.asarray(smp.comp_n)[i],
                        far[i])]

  # extra pillars
  npil = cfg.max_pillars
  if npil:
    dpy, dpx = np.nonzero(smp.label > 0)
    dcells = jnp.asarray(np.stack([dpx, dpy], -1).astype(np.int32))
    n_pil = jax.random.randint(k_np, (), cfg.pillars_min, cfg.pillars_max + 1)
    prad = jax.random.uniform(k_pr, (npil,), f32, cfg.pillar_radius_min, cfg.pillar_radius_max)
    frame = geo.frame()
    idx = jax.random.randint(k_pc, (npil, PILLAR_TRIES), 0, len(dpx))
    cxy = jax.vmap(jax.vmap(lambda c: _cell_xy(frame, c)))(dcells[idx])     # (P, T, 2)
    need = prad[:, None] + cfg.keep_clear + robot_radius
    ok = ((jnp.linalg.norm(cxy - start[:2], axis=-1) >= need)
          & (jnp.linalg.norm(cxy - goal, axis=-1) >= need))
    ppos = cxy[jnp.arange(npil), jnp.argmax(ok, 1)]
    pvalid = jnp.any(ok, 1) & (jnp.arange(npil) < n_pil)
  else:
    ppos, prad, pvalid = jnp.zeros((0, 2), f32), jnp.zeros((0,), f32), jnp.zeros((0,), bool)

  k = len(geo.rects)
  world = World(
      box_pos=jnp.asarray(geo.box_pos), box_half=jnp.asarray(geo.box_half),
      box_yaw=jnp.full((k,), geo.box_yaw, f32),
      box_height=jnp.broadcast_to(jnp.asarray(cfg.box_height, f32), (k,)),
      box_valid=jnp.ones((k,), bool), box_pos_to=jnp.asarray(geo.box_pos),
      box_move_t0=jnp.full((k,), jnp.inf, f32), box_move_time=jnp.ones((k,), f32),
      pillar_pos=ppos.astype(f32), pillar_radius=prad.astype(f32),
      pillar_height=jnp.broadcast_to(jnp.asarray(cfg.pillar_height, f32), (npil,)),
      pillar_valid=pvalid,
      start=start, goal=goal.astype(f32), goal_radius=jnp.asarray(cfg.goal_radius, f32),
      goal_is_line=jnp.asarray(False), goal_normal=jnp.array([1.0, 0.0], f32),
      trap=jnp.zeros((4, 2), f32), trap_valid=jnp.asarray(False))
  return park(world)


def box_index(cfg: MapConfig, range_max: float):
  """The lidar's tile index of the map's box slots (every world's are the
  map's rectangles): mjx_env/maps/lidar_index.py."""
  return lidar_index.of_map(cfg.geometry(), float(range_max))


# ---- shortest path on the map's own grid ------------------------------------

@functools.lru_cache(maxsize=32)
def _static_free(geo: maps.MapGeometry, r: float) -> np.ndarray:
  """(H + 2, W + 2) bool: cell centres where a footprint of radius r touches
  no blocked cell (exact clearance > r)."""
  return maps.clearance_grid(geo.blocked, geo.resolution, r + geo.resolution) > r


def shortest_path(cfg: MapConfig, world: World, robot_radius: float):
  """(solvable () bool, length () float32 [m], +inf when unsolvable) of one
  world of this scenario, on the map's own grid (its resolution, the padded
  grid): a cell is free when the footprint disc (radius robot_radius) at its
  centre touches no blocked cell and no valid extra pillar; lengths by
  repeated relaxation over the 8-neighbour grid (a diagonal move needs both
  side cells free), from the start's cell (plus the start-to-centre
  distance) to the nearest free cell whose centre is inside the goal disc.
  Jittable and vmappable over worlds (cfg and robot_radius static). An upper
  bound on the true shortest path (8-neighbour paths are at most 8.2 %
  longer than straight lines)."""
  geo = cfg.geometry()
  r = float(robot_radius)
  free0 = jnp.asarray(_static_free(geo, r))
  H, W = geo.shape
  pts = jnp.asarray(geo.centers(), f32)                 # (H, W, 2), [py, px]
  free = free0
  if world.num_pillars:
    dp = jnp.linalg.norm(pts[:, :, None, :] - world.pillar_pos, axis=-1) - world.pillar_radius
    dp = jnp.where(world.pillar_valid, dp, jnp.inf)
    free = free & (jnp.min(dp, -1) > r)
  goal = jnp.linalg.norm(pts - world.goal, axis=-1) <= world.goal_radius
  x0, y0, c, s, res = geo.frame()
  d = world.start[:2] - jnp.asarray([x0, y0], f32)
  lx, ly = c * d[0] + s * d[1], -s * d[0] + c * d[1]
  si = jnp.clip(jnp.floor(ly / res).astype(jnp.int32), 0, H - 1)   # row (py)
  sj = jnp.clip(jnp.floor(lx / res).astype(jnp.int32), 0, W - 1)   # column (px)
  inf = jnp.asarray(jnp.inf, f32)
  d0 = jnp.full((H, W), inf).at[si, sj].set(jnp.linalg.norm(pts[si, sj] - world.start[:2]))
  d0 = jnp.where(free, d0, inf)
  dist = planning.distance_field(d0, free, res, target=goal & free)
  best = jnp.min(jnp.where(goal & free, dist, inf))
  ok = jnp.isfinite(best) & free[si, sj]
  return ok, jnp.where(ok, best, inf).astype(f32)


def view_extent(cfg: MapConfig, pad: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
  """(lo (2,), hi (2,)) world-frame bounds of the map's free cells plus pad
  [m]: plot limits that skip large blocked or unknown margins."""
  geo = cfg.geometry()
  free = ~geo.blocked
  c = geo.centers()[free] if free.any() else geo.centers().reshape(-1, 2)
  return c.min(0) - pad, c.max(0) + pad


def map_image(cfg: MapConfig) -> tuple[np.ndarray, tuple[float, float, float, float]]:
  """(rgb (H, W, 3) float in [0, 1], extent (left, right, bottom, top) [m])
  of the map for `ax.imshow(rgb, origin="lower", extent=extent)`: free
  white, occupied dark grey, unknown light grey. Exact for maps without
  origin yaw (imshow cannot rotate; with yaw, draw the world's boxes)."""
  geo = cfg.geometry()
  st = geo.omap.state
  rgb = np.ones(st.shape + (3,))
  rgb[st == maps.ros_map.OCCUPIED] = 0.3
  rgb[st == maps.ros_map.UNKNOWN] = 0.8
  x0, y0, _ = geo.omap.origin
  w, h = geo.omap.size_m
  return rgb, (x0, x0 + w, y0, y0 + h)


def backdrop(cfg: MapConfig) -> dict | None:
  """The occupancy grid as the plots' background (ScenarioInfo.backdrop):
  {image, extent, lo, hi} from map_image and view_extent; None for a map
  with an origin yaw, whose plots draw the world's boxes instead."""
  if float(cfg.geometry().omap.origin[2]) != 0.0:
    return None
  image, extent = map_image(cfg)
  lo, hi = view_extent(cfg)
  return {"image": image, "extent": extent, "lo": lo, "hi": hi}
