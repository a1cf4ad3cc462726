"""The solvability check on worlds built by hand with known answers."""
import math

import jax.numpy as jnp
import numpy as np
import pytest

from mjx_env import planning as solvability
from mjx_env import world as world_lib

R = 0.105
L, W = 4.0, 2.0
NX, NY = solvability.grid_shape(L, W, 0.05)


def _arena(start=(-1.5, 0.0), goal=(1.5, 0.0), gap=None, gap_y=0.0):
  """Walled 4 x 2 m arena; optionally a wall across x = 0 with a gap of width `gap`."""
  w = world_lib.empty(6, 1)
  walls_pos = [[0.0, W / 2 + 0.05], [0.0, -W / 2 - 0.05], [L / 2 + 0.05, 0.0], [-L / 2 - 0.05, 0.0]]
  walls_half = [[L / 2 + 0.1, 0.05], [L / 2 + 0.1, 0.05], [0.05, W / 2 + 0.1], [0.05, W / 2 + 0.1]]
  valid = [True] * 4 + [False, False]
  pos, half = walls_pos + [[500, 500], [503, 500]], walls_half + [[0.1, 0.1], [0.1, 0.1]]
  if gap is not None:
    top = W / 2 - (gap_y + gap / 2)      # length of the upper segment
    bot = (gap_y - gap / 2) + W / 2
    pos[4], half[4] = [0.0, W / 2 - top / 2], [0.05, top / 2]
    pos[5], half[5] = [0.0, -W / 2 + bot / 2], [0.05, bot / 2]
    valid[4] = top > 0
    valid[5] = bot > 0
  pos = jnp.asarray(pos, jnp.float32)
  return w.replace(box_pos=pos, box_pos_to=pos, box_half=jnp.asarray(half, jnp.float32),
                   box_valid=jnp.asarray(valid), start=jnp.asarray([*start, 0.0], jnp.float32),
                   goal=jnp.asarray(goal, jnp.float32), goal_radius=jnp.asarray(0.2, jnp.float32))


def _solve(w):
  ok, length = solvability.shortest_path(w, R, NX, NY, 0.05)
  return bool(ok), float(length)


def test_open_world_straight_line():
  ok, length = _solve(_arena())
  assert ok
  # straight 3.0 m to the goal centre, minus the 0.2 m goal radius
  assert 2.8 - 0.06 <= length <= 2.8 * 1.01 + 0.06


def test_blocked():
  ok, length = _solve(_arena(gap=0.0))
  assert not ok and math.isinf(length)


def test_gap_narrower_than_robot_is_blocked():
  ok, _ = _solve(_arena(gap=2 * R - 0.04))
  assert not ok


def test_gap_wider_than_robot_is_open():
  ok, length = _solve(_arena(gap=2 * R + 0.1, gap_y=0.5))
  assert ok
  detour = math.hypot(1.5, 0.5) + math.hypot(1.5, 0.5) - 0.2
  assert detour - 0.06 <= length <= detour * 1.085 + 0.06


def test_goal_inside_obstacle_unsolvable():
  w = _arena()
  w = w.replace(pillar_pos=jnp.array([[1.5, 0.0]]), pillar_radius=jnp.array([0.4]),
                pillar_valid=jnp.array([True]))
  assert not _solve(w)[0]


def test_finish_line_goal():
  w = _arena().replace(goal=jnp.array([1.0, 0.0]), goal_is_line=jnp.asarray(True))
  ok, length = _solve(w)
  assert ok and 2.5 - 0.06 <= length <= 2.5 + 0.06


def test_relaxation_stops_at_the_target_with_the_converged_distances():
  """distance_field's passes (its current form) give the converged field of
  the Jacobi sweeps bitwise, and the Jacobi form with a target stops once
  the target's distance is final: every cell at most that far holds the
  converged value bitwise (random mazes, several seeds and targets), and a
  cell far beyond it has not been reached yet, which is what saved sweeps."""
  import jax
  rng = np.random.default_rng(3)
  passes = jax.jit(lambda d, f: solvability.distance_field(d, f, 0.05))   # the current form
  # the form whose stop at the target this test holds to; the passes were not traced yet
  with solvability.relaxation("jacobi"):
    field = jax.jit(solvability.distance_field, static_argnames="cell")
    for trial in range(12):
      free = rng.random((40, 30)) > 0.3
      seeds = rng.integers(0, (40, 30), (4, 2))      # several seeds, offsets up to 12 cells (as the goal cells of a plan)
      free[seeds[:, 0], seeds[:, 1]] = True
      d0 = jnp.full(free.shape, jnp.inf).at[seeds[:, 0], seeds[:, 1]].set(rng.uniform(0, 0.6, 4).astype(np.float32))
      full = np.asarray(field(d0, jnp.asarray(free), cell=0.05))
      with solvability.relaxation("sweeps"):
        np.testing.assert_array_equal(np.asarray(passes(d0, jnp.asarray(free))), full)
      if trial == 0:   # so does the form before 8d6d6bf (planning_cost's older baseline)
        with solvability.relaxation("roll"):
          # a function of its own, so that jax traces it here, not reusing field's trace
          before = jax.jit(lambda d, f: solvability.distance_field(d, f, 0.05))(d0, jnp.asarray(free))
        np.testing.assert_array_equal(np.asarray(before), full)
      reached = np.argwhere(np.isfinite(full))
      i, j = reached[rng.integers(len(reached))]
      target = jnp.zeros(free.shape, bool).at[i, j].set(True)
      part = np.asarray(field(d0, jnp.asarray(free), cell=0.05, target=target))
      near = full <= full[i, j]
      assert part[i, j] == full[i, j]
      np.testing.assert_array_equal(part[near], full[near])
      assert np.all(part >= full)
    # a seed 3 moves away (0 m) against one next to the target with a 2.5-cell
    # offset: the target's first value (3.5 cells, after 1 sweep) is not its
    # distance (3 cells, after 3 sweeps)
    line = np.zeros((12, 3), bool)
    line[:, 1] = True
    d0 = jnp.full((12, 3), jnp.inf).at[0, 1].set(0.0).at[4, 1].set(0.125)
    at3 = jnp.zeros((12, 3), bool).at[3, 1].set(True)
    assert abs(float(field(d0, jnp.asarray(line), cell=0.05, target=at3)[3, 1]) - 0.15) < 1e-6
    corridor = np.zeros((200, 3), bool)
    corridor[:, 1] = True
    d0 = jnp.full((200, 3), jnp.inf).at[0, 1].set(0.0)
    target = jnp.zeros((200, 3), bool).at[10, 1].set(True)
    part = np.asarray(field(d0, jnp.asarray(corridor), cell=0.05, target=target))
    assert abs(part[10, 1] - 0.5) < 1e-6
    assert np.isinf(part[100, 1])


def _pillar_worlds():
  """Worlds for the pillar window: pillars on cell centres and half-cells
  (distances that tie with the footprint's radius in exact arithmetic),
  random ones, some invalid, one box wall, and a world whose last pillar
  reaches beyond the window (the whole test for the batch). One world has
  no walls and a pillar in the grid's corner."""
  rng = np.random.default_rng(5)
  worlds = []
  for k in range(4):
    base = _arena()
    grid = np.stack(np.meshgrid(np.arange(-1.5, 1.6, 0.25), np.arange(-0.75, 0.8, 0.25)), -1).reshape(-1, 2)
    pos = np.concatenate([grid + 0.025 * (k % 2), rng.uniform([-2.1, -1.1], [2.1, 1.1], (20, 2))])
    rad = np.concatenate([np.full(len(grid), 0.05 * (1 + k % 2)), rng.uniform(0.01, 0.1, 20)])
    valid = rng.random(len(pos)) > 0.2
    if k == 2:          # no walls, a pillar at the grid's corner: windows past its first row and column
      base = base.replace(box_valid=jnp.zeros_like(base.box_valid))
      pos[-1], valid[-1] = (-2.17, -1.17), True
    if k == 3:
      rad[-1], valid[-1] = 0.6, True          # reaches past a 4-cell window with R
    w = world_lib.empty(6, len(pos)).replace(
        box_pos=base.box_pos, box_pos_to=base.box_pos_to, box_half=base.box_half, box_valid=base.box_valid,
        pillar_pos=jnp.asarray(pos, jnp.float32), pillar_radius=jnp.asarray(rad, jnp.float32),
        pillar_valid=jnp.asarray(valid), start=base.start, goal=base.goal, goal_radius=base.goal_radius)
    worlds.append(world_lib.park(w))
  return worlds


def test_pillar_window_gives_the_same_free_cells():
  """planning._grid with a pillar window: every cell's free flag bitwise
  that of the whole test, alone and in batches (with and without a world
  that needs the whole test), and unbatched."""
  import jax
  ws = _pillar_worlds()
  radius = 0.1                       # 0.1 + 0.1 <= 4 cells of 0.05 m: the window suffices but for world 3
  whole = jax.jit(jax.vmap(lambda w: solvability._grid(w, radius, NX, NY, 0.05)[1]))
  windowed = jax.jit(jax.vmap(lambda w: solvability._grid(w, radius, NX, NY, 0.05, 4)[1]))
  batch = jax.tree.map(lambda *a: jnp.stack(a), *ws)
  narrow = jax.tree.map(lambda *a: jnp.stack(a), *ws[:3], ws[0])
  for b in (batch, narrow):
    np.testing.assert_array_equal(np.asarray(windowed(b)), np.asarray(whole(b)))
  ref = np.asarray(whole(batch))
  assert 0.3 < 1 - ref[:3].mean() < 0.95            # a field with both kinds of cell
  one = jax.jit(lambda w: solvability._grid(w, radius, NX, NY, 0.05, 4)[1])   # not batched: a plain cond
  for k in (0, 3):
    np.testing.assert_array_equal(np.asarray(one(ws[k])), ref[k])
  with solvability.pillar_windows(False):            # the switch planning_cost times (a fresh trace)
    off = jax.jit(jax.vmap(lambda w: solvability._grid(w, radius, NX, NY, 0.05, 4)[1]))
    np.testing.assert_array_equal(np.asarray(off(batch)), ref)
