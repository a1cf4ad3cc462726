"""Planning on a world's grid: is it solvable, how long is its shortest
path, and the path itself (a global plan for controllers that follow one).

The arena is rasterised at `cell` metres; a cell is free when the robot's
footprint disc centred there overlaps no obstacle (exact clearance, so every
obstacle, low ones included, blocks). Shortest path lengths from the start
cell are computed by relaxation over the 8-neighbour grid (moves of h and
h*sqrt(2); a diagonal move needs both side cells free, so paths never cut a
corner), in plain JAX and batched over worlds, to convergence: Gauss-Seidel
passes along the grid's four directions, each cell updated from the cells
already updated before it in the pass, so one pass carries a distance
across the whole grid.

The world is solvable when some free cell reached from the start lies in the
goal (the goal disc, or past the finish line). The grid path is an upper bound
on the true shortest path: 8-neighbour paths are at most 8.2% longer than the
straight line (1 / cos(22.5 deg)), typically ~4% on open ground, and the
footprint test is exact at cell centres only (gaps within a cell of the
robot's diameter may be misjudged).
"""
from __future__ import annotations

import contextlib
import functools
import math

import jax
import jax.numpy as jnp

from mjx_env import batch_cond, geometry, world as world_lib
from mjx_env.world import World

INF = jnp.inf
PLAN_CELL = 0.05   # [m] grid of the global plan and of solvability
# The relaxation `distance_field` traces (the same values in every form):
# "sweeps"  Gauss-Seidel passes to convergence (the current form);
# "jacobi"  every cell from its neighbours' previous values, sweep after sweep,
#           stopped once the target's distance is final (the form before the
#           passes; shifts by one pad);
# "roll"    Jacobi sweeps to convergence, shifts by roll and overwrite (the form
#           before 8d6d6bf).
# The older forms are the baselines eval/experiments/planning_cost.py times.
RELAXATIONS = ("sweeps", "jacobi", "roll")
RELAXATION = "sweeps"
# Whether _grid uses a caller's pillar window (False: every cell against
# every pillar, the test before the window; the same free cells).
PILLAR_WINDOWS = True


@contextlib.contextmanager
def relaxation(form: str):
  """Programs traced inside relax in `form` (one of RELAXATIONS; same values).
  A function jax has already traced keeps its form: clear jax's caches
  (jax.clear_caches()) before tracing it here."""
  global RELAXATION
  if form not in RELAXATIONS:
    raise ValueError(f"relaxation: {form!r} is none of {RELAXATIONS}")
  old, RELAXATION = RELAXATION, form
  try:
    yield
  finally:
    RELAXATION = old


@contextlib.contextmanager
def pillar_windows(on: bool):
  """Programs traced inside test the free cells with the callers' pillar
  windows (on, the default) or every cell against every pillar (off); the
  same values. As with `relaxation`, clear jax's caches before tracing a
  function again here."""
  global PILLAR_WINDOWS
  old, PILLAR_WINDOWS = PILLAR_WINDOWS, bool(on)
  try:
    yield
  finally:
    PILLAR_WINDOWS = old


def arena_extent(scenario_config):
  """(length, width) of the scenario's arena, centred on the origin, when it
  has concrete ones; None for scenarios without (maps, barn)."""
  L = getattr(scenario_config, "arena_length", None)
  W = getattr(scenario_config, "arena_width", None)
  if isinstance(L, (int, float)) and isinstance(W, (int, float)):
    return float(L), float(W)
  return None


def grid_shape(length: float, width: float, cell: float, pad: float = 0.2):
  nx = int(math.ceil((length + 2 * pad) / cell))
  ny = int(math.ceil((width + 2 * pad) / cell))
  return nx, ny


def _grid(world: World, radius: float, nx: int, ny: int, cell: float,
          pillar_window: int | None = None):
  """Cell centres (nx, ny, 2), free cells and goal cells of the centred grid.

  A cell is free when its footprint clears every obstacle:
  `world.clearance(world, centre, radius) > 0`. With `pillar_window` (an int
  w, static) the pillars are tested only against the (2w+1)^2 cells around
  each (_pillar_blocked), where the free cells are bitwise the same while
  every valid pillar's radius + `radius` is at most (w + 1/4) * cell; a
  world with a larger one is computed as without the window."""
  xs = (jnp.arange(nx) - (nx - 1) / 2) * cell
  ys = (jnp.arange(ny) - (ny - 1) / 2) * cell
  pts = jnp.stack(jnp.meshgrid(xs, ys, indexing="ij"), -1)          # (nx, ny, 2)
  flat = pts.reshape(-1, 2)
  goal = jax.vmap(lambda p: world_lib.goal_reached(world, p))(flat).reshape(nx, ny)
  if pillar_window is None or not PILLAR_WINDOWS:
    return pts, _free_everywhere(world, radius, pts), goal
  free = ~_pillar_blocked(world, radius, xs, ys, cell, pillar_window)
  if world.box_pos.shape[0]:   # the boxes as before, every cell against every box
    no_pillars = world.replace(pillar_pos=world.pillar_pos[:0], pillar_radius=world.pillar_radius[:0],
                               pillar_valid=world.pillar_valid[:0])
    free = free & _free_everywhere(no_pillars, radius, pts)
  wide = jnp.any(world.pillar_valid & (world.pillar_radius + radius > (pillar_window + 0.25) * cell))
  # a pillar past the window: the whole test (for the batch, only where some world needs it)
  return pts, batch_cond.where_needed(wide, free, _free_everywhere, world, jnp.asarray(radius, pts.dtype), pts), goal


def _free_everywhere(world: World, radius, pts):
  """(nx, ny) bool: clearance > 0 at every cell centre, against every obstacle."""
  # one row of cells at a time: vmapped over every cell at once, the cell x
  # obstacle distances are materialized (BARN's 26k cells x 365 pillars,
  # 39 MB a world), which a batch of thousands of worlds cannot hold
  row = jax.vmap(lambda p: world_lib.clearance(world, p, radius))
  return jax.lax.map(row, pts) > 0.0


def _pillar_blocked(world: World, radius, xs, ys, cell: float, w: int):
  """(nx, ny) bool: the cells within w cells (either axis) of a valid
  pillar's cell whose footprint overlaps that pillar, by the same float test
  as world.clearance: min_k d_k - radius > 0 holds exactly when every
  d_k > radius (a float difference is positive exactly when a > b), d_k the
  footprint centre's distance to pillar k's surface (geometry.dist_circles).
  A cell outside every window lies more than (w + 0.4) * cell from each
  pillar's centre (its index at least w + 1 from the centre's rounded one),
  so no pillar with radius + `radius` <= (w + 1/4) * cell blocks it. Work
  per world: pillars x (2w+1)^2 cells, not pillars x cells (BARN with the
  Jackal, w = 5: 365 x 121 against 365 x 26,696), scattered into the grid."""
  nx, ny = xs.shape[0], ys.shape[0]
  pos = world.pillar_pos
  off = jnp.arange(-w, w + 1)
  ic = jnp.round(pos[:, 0] / cell + (nx - 1) / 2).astype(jnp.int32)
  jc = jnp.round(pos[:, 1] / cell + (ny - 1) / 2).astype(jnp.int32)
  i = jnp.broadcast_to(ic[:, None, None] + off[None, :, None], (pos.shape[0], 2 * w + 1, 2 * w + 1))
  j = jnp.broadcast_to(jc[:, None, None] + off[None, None, :], i.shape)
  p = jnp.stack([xs[jnp.clip(i, 0, nx - 1)], ys[jnp.clip(j, 0, ny - 1)]], -1)   # (P, 2w+1, 2w+1, 2)
  d = geometry.dist_circles(p, pos[:, None, None, :], world.pillar_radius[:, None, None])   # world.clearance's
  hit = (d <= radius) & world.pillar_valid[:, None, None]
  # out-of-grid window cells are dropped (a negative index moved past the
  # end first: indexing would count it from the end); a miss adds nothing
  i, j = jnp.where(i < 0, nx, i), jnp.where(j < 0, ny, j)
  blocked = jnp.zeros((nx, ny), jnp.int32).at[i, j].max(hit.astype(jnp.int32), mode="drop")
  return blocked > 0


def _cell_of(p, nx: int, ny: int, cell: float):
  i = jnp.clip(jnp.round(p[0] / cell + (nx - 1) / 2).astype(jnp.int32), 0, nx - 1)
  j = jnp.clip(jnp.round(p[1] / cell + (ny - 1) / 2).astype(jnp.int32), 0, ny - 1)
  return i, j


def shift(a, di, dj, fill):
  """a moved by (di, dj) cells along its first two axes, `fill` shifted in
  (one pad with a negative edge: no copy of the whole array per edge)."""
  a = jnp.asarray(a)
  if RELAXATION == "roll":
    return _shift_by_roll(a, di, dj, fill)
  cfg = [(di, -di, 0), (dj, -dj, 0)] + [(0, 0, 0)] * (a.ndim - 2)
  return jax.lax.pad(a, jnp.asarray(fill, a.dtype), cfg)


def _shift_by_roll(a, di, dj, fill):
  """shift as the previous build computed it (the same values)."""
  a = jnp.roll(a, (di, dj), (0, 1))
  a = a.at[:di].set(fill) if di > 0 else a.at[di:].set(fill) if di < 0 else a
  return a.at[:, :dj].set(fill) if dj > 0 else a.at[:, dj:].set(fill) if dj < 0 else a


NEIGHBOURS = ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1))


def distance_field(d0, free, cell: float, target=None):
  """Grid distances (nx, ny) from the seeded cells of d0 (0 or a start
  offset there, +inf elsewhere and on every blocked cell) over the free
  cells: the least float sum over the 8-neighbour walks from a seed (a
  diagonal move needs both side cells free: no corner cutting), each walk
  summed in its own order, seed value first.

  Every form of RELAXATIONS gives that field bitwise. A relaxation's values
  are always such walk sums, never below the least, and where no cell can
  improve, each cell is at most every walk's sum (by induction over the
  walk, rounding being monotone): so any relaxation run until nothing
  changes ends on the same floats, whatever its order of updates. The
  passes (the default form) get there in a few sweeps of the grid where
  Jacobi sweeps need as many as the farthest distance has cells.

  `target` (an (nx, ny) bool mask) lets the "jacobi" form stop once the
  distance of the nearest target cell is final: every cell at most that
  far away then holds the converged value, bitwise; cells farther away may
  hold larger values. The other forms return the converged field, which
  meets that too. Why the stop is exact: after k sweeps every cell holds
  the least float sum over the walks of at most k moves, and a walk of more
  moves, each at least `cell` long, sums to more than
  k * cell * (1 - 4 k u), u = 2**-24 the float32 rounding, which the
  stopping test compares against."""
  if RELAXATION == "sweeps":
    return _passes_to_convergence(d0, free, cell)
  nx, ny = free.shape
  h, hd = cell, cell * math.sqrt(2.0)

  # the move from (i-di, j-dj) to (i, j) needs (i-di, j) and (i, j-dj) free
  sides = [shift(free, di, 0, False) & shift(free, 0, dj, False) for di, dj in NEIGHBOURS[4:]]

  def relax(d):
    best = d
    for di, dj in NEIGHBOURS[:4]:
      best = jnp.minimum(best, shift(d, di, dj, INF) + h)
    now = sides if RELAXATION == "jacobi" else [   # the form before 8d6d6bf: every sweep
        shift(free, di, 0, False) & shift(free, 0, dj, False) for di, dj in NEIGHBOURS[4:]]
    for (di, dj), side in zip(NEIGHBOURS[4:], now):
      best = jnp.minimum(best, jnp.where(side, shift(d, di, dj, INF) + hd, INF))
    return jnp.where(free, best, INF)

  def settled(d, it):
    near = jnp.min(jnp.where(target, d, INF))
    k = it.astype(jnp.float32)
    return near <= k * h * (1.0 - 4.0 * k * 2.0 ** -24)

  stop = settled if target is not None and RELAXATION == "jacobi" else None
  return _until_unchanged(relax, d0, nx * ny, stop)


def _until_unchanged(update, d0, limit: int, settled=None):
  """`update` applied to d0 until a round lowers no cell (at most `limit`
  rounds), or until settled(d, rounds done) where given."""
  def cond(c):
    d, changed, it = c
    go = changed & (it < limit)
    return go if settled is None else go & ~settled(d, it)

  def body(c):
    d, _, it = c
    d2 = update(d)
    return d2, jnp.any(d2 < d), it + 1

  return jax.lax.while_loop(cond, body, (d0, jnp.asarray(True), 0))[0]


def _pass(d, free, h: float, hd: float, reverse: bool):
  """One Gauss-Seidel pass along axis 0 (towards higher indices, or lower
  with `reverse`): each column takes the straight and both diagonal moves
  from the column before it in the pass, already updated."""
  ny = d.shape[1]
  inf1 = jnp.full((1,), INF, d.dtype)
  no1 = jnp.zeros((1,), bool)

  def step(carry, x):
    p, pfree = carry                       # the column before, updated, and its free cells
    col, cfree = x
    p_lo = jnp.concatenate([inf1, p[:-1]])           # p[j - 1]
    p_hi = jnp.concatenate([p[1:], inf1])            # p[j + 1]
    f_lo = jnp.concatenate([no1, cfree[:-1]])        # free[i, j - 1]
    f_hi = jnp.concatenate([cfree[1:], no1])         # free[i, j + 1]
    best = jnp.minimum(col, p + h)
    best = jnp.minimum(best, jnp.where(pfree & f_lo, p_lo + hd, INF))
    best = jnp.minimum(best, jnp.where(pfree & f_hi, p_hi + hd, INF))
    new = jnp.where(cfree, best, INF)
    return (new, cfree), new

  start = (jnp.full((ny,), INF, d.dtype), jnp.zeros((ny,), bool))
  return jax.lax.scan(step, start, (d, free), reverse=reverse)[1]


def _passes_to_convergence(d0, free, cell: float):
  """distance_field by passes along +x, -x, +y, -y, repeated until one
  round changes nothing."""
  h, hd = cell, cell * math.sqrt(2.0)
  free_t = free.T

  def round_(d):
    d = _pass(_pass(d, free, h, hd, False), free, h, hd, True)
    return _pass(_pass(d.T, free_t, h, hd, False), free_t, h, hd, True).T

  return _until_unchanged(round_, jnp.where(free, d0, INF), free.size)


@functools.partial(jax.jit, static_argnames=("nx", "ny", "cell", "pillar_window"))
def shortest_path(world: World, radius: float, nx: int, ny: int, cell: float,
                  pillar_window: int | None = None):
  """Returns (solvable (), shortest path length () [m], +inf if unsolvable).

  The grid (nx, ny) is centred on the origin with spacing `cell`.
  `pillar_window`: _grid's (the same result, less work where pillars are
  small and many)."""
  pts, free, goal = _grid(world, radius, nx, ny, cell, pillar_window)
  s = world.start[:2]
  si, sj = _cell_of(s, nx, ny, cell)
  d0 = jnp.full((nx, ny), INF).at[si, sj].set(jnp.linalg.norm(pts[si, sj] - s))
  d0 = jnp.where(free, d0, INF)
  d = distance_field(d0, free, cell, target=goal & free)
  reach_goal = jnp.where(goal & free, d, INF)
  best = jnp.min(reach_goal)
  start_free = free[si, sj]
  ok = jnp.isfinite(best) & start_free
  return ok, jnp.where(ok, best, INF)


@functools.partial(jax.jit, static_argnames=("nx", "ny", "cell", "num_points"))
def grid_path(world: World, radius: float, nx: int, ny: int, cell: float, num_points: int):
  """The grid shortest path from the start to the goal as a polyline of
  `num_points` points in the world frame: (num_points, 2) float32, from the
  start, following the steepest descent of the goal-rooted grid distance
  (8-neighbour, no corner cutting), subsampled evenly over the cells it
  visits, ending at the goal point; the straight start -> goal line
  (evenly spaced) where no path exists."""
  pts, free, goal = _grid(world, radius, nx, ny, cell)
  si, sj = _cell_of(world.start[:2], nx, ny, cell)
  # the descent from the start reads cells no farther than the start's own distance
  d = distance_field(jnp.where(goal & free, 0.0, INF), free, cell,
                     target=jnp.zeros((nx, ny), bool).at[si, sj].set(True))
  steps = nx + ny + max(nx, ny)       # >= any steepest descent that makes progress each step
  di = jnp.array([n[0] for n in NEIGHBOURS])
  dj = jnp.array([n[1] for n in NEIGHBOURS])
  diag = jnp.array([n[0] != 0 and n[1] != 0 for n in NEIGHBOURS])

  def step(c, _):
    i, j = c
    ni, nj = jnp.clip(i + di, 0, nx - 1), jnp.clip(j + dj, 0, ny - 1)
    ok = free[ni, nj] & (~diag | (free[jnp.clip(i + di, 0, nx - 1), j] & free[i, jnp.clip(j + dj, 0, ny - 1)]))
    dn = jnp.where(ok, d[ni, nj], INF)
    k = jnp.argmin(dn)
    better = dn[k] < d[i, j]
    i, j = jnp.where(better, ni[k], i), jnp.where(better, nj[k], j)
    return (i, j), pts[i, j]

  _, trail = jax.lax.scan(step, (si, sj), None, length=steps)
  trail = jnp.concatenate([world.start[None, :2], trail])          # (steps + 1, 2)
  moved = jnp.concatenate([jnp.array([True]), jnp.any(trail[1:] != trail[:-1], -1)])
  n = jnp.sum(moved)                                                # distinct points, in order
  order = jnp.argsort(~moved, stable=True)                          # moved points first, in order
  trail = trail[order]
  idx = jnp.round(jnp.linspace(0.0, 1.0, num_points) * (n - 1)).astype(jnp.int32)
  path = trail[idx].at[-1].set(world.goal)        # the last cell lies in the goal region: end at its point
  solvable = jnp.isfinite(d[si, sj]) & free[si, sj]
  line = world.start[:2] + jnp.linspace(0.0, 1.0, num_points)[:, None] * (world.goal - world.start[:2])
  return jnp.where(solvable, path, line).astype(jnp.float32)


def batch_shortest_path(worlds: World, radius: float, length: float, width: float,
                        cell: float = 0.05):
  """vmapped over a batch of worlds; returns (solvable (N,), length (N,))."""
  nx, ny = grid_shape(length, width, cell)
  return jax.vmap(lambda w: shortest_path(w, radius, nx, ny, cell))(worlds)


def spl(success, path_length, shortest, solvable):
  """Success weighted by (normalized inverse) path length, per episode:
  S * l / max(p, l) with l the grid shortest path and p the path driven;
  NaN where the world is unsolvable (no reference length). numpy arrays."""
  import numpy as np
  s = np.where(success, shortest / np.maximum(np.maximum(path_length, shortest), 1e-9), 0.0)
  return np.where(solvable, s, np.nan)
