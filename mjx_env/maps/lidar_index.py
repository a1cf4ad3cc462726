"""Which of a map's boxes a lidar at a given place can see: a tile index.

A map world's box slots are the map's rectangles, the same in every world
(mjx_env/scenarios/occupancy_map.py), and a scan only reads obstacles within
its range. So the host covers the map (and `reach` around it) with square
tiles once and lists, per tile, every box whose bounding square lies within
`reach` of the tile; a scan from a point in that tile then casts against
its tile's list (`sensors.cast_near`) instead of every box of the map.

Exact: a ray from a point o of tile T whose first box hit is at distance
t <= reach hits a box b with dist(o, b) <= t <= reach, so dist(T, b) <=
reach and b is in T's list. Each (ray, box) distance is computed by the same
expression as the full cast, so the minimum over the list is that ray's
full-cast value, bit for bit; where the full cast is beyond reach, so is the
list's minimum. A point outside the tiled square (nothing within reach of
it) uses the nearest edge tile: both casts are then beyond reach.
`sensors.lidar` uses the index only when no reading within range_max can
come from beyond `reach` under the run's noise (`sensors.needed_reach`), and
casts against every box otherwise.
"""
from __future__ import annotations

import dataclasses
import functools
import math

import jax.numpy as jnp
import numpy as np

TILE = 0.5   # [m]: finer tiles shorten the lists by little (within reach of every corner)


@dataclasses.dataclass(frozen=True, eq=False)
class BoxIndex:
  """Tiles of side `tile` from (x0, y0), `nx` x `ny` of them (world frame,
  axis-aligned). ids (ny * nx, L) int32: box slots within `reach` of tile
  (ix, iy) at row iy * nx + ix, padded with 0 where `valid` (same shape) is
  false. `num_boxes`: the slot count it was built for."""
  x0: float
  y0: float
  tile: float
  nx: int
  ny: int
  reach: float
  num_boxes: int
  ids: np.ndarray
  valid: np.ndarray

  @property
  def width(self) -> int:
    """L, the boxes a scan is cast against."""
    return self.ids.shape[1]


def bounds(box_pos: np.ndarray, box_half: np.ndarray, box_yaw: float) -> tuple[np.ndarray, np.ndarray]:
  """World-frame axis-aligned bounding squares (lo, hi), (K, 2) each, of boxes
  of one yaw, a float32 ulp-scale margin outside (a superset is still exact)."""
  c, s = abs(math.cos(box_yaw)), abs(math.sin(box_yaw))
  pos, half = box_pos.astype(np.float64), box_half.astype(np.float64)
  ext = np.stack([c * half[:, 0] + s * half[:, 1], s * half[:, 0] + c * half[:, 1]], -1)
  pad = 1e-5 * (1.0 + np.abs(pos).max(initial=0.0) + ext.max(initial=0.0))
  return pos - ext - pad, pos + ext + pad


def build(box_pos: np.ndarray, box_half: np.ndarray, box_yaw: float, reach: float,
          tile: float = TILE) -> BoxIndex:
  """The index of boxes (K, 2) centres and half extents, one yaw, for scans
  that read at most `reach` [m]."""
  lo, hi = bounds(box_pos, box_half, box_yaw)
  k = len(lo)
  x0, y0 = lo.min(0) - reach - tile
  x1, y1 = hi.max(0) + reach + tile
  nx, ny = int(math.ceil((x1 - x0) / tile)), int(math.ceil((y1 - y0) / tile))
  tx, ty = x0 + tile * np.arange(nx), y0 + tile * np.arange(ny)
  # gap between tile [t, t + tile] and box [lo, hi] along each axis
  gx = np.maximum(0.0, np.maximum(lo[None, :, 0] - (tx[:, None] + tile), tx[:, None] - hi[None, :, 0]))
  gy = np.maximum(0.0, np.maximum(lo[None, :, 1] - (ty[:, None] + tile), ty[:, None] - hi[None, :, 1]))
  r2 = (reach * (1 + 1e-6) + 1e-6) ** 2
  near = (gx[None, :, :] ** 2 + gy[:, None, :] ** 2) <= r2          # (ny, nx, K)
  near = near.reshape(ny * nx, k)
  width = max(1, int(near.sum(1).max(initial=0)))
  order = np.argsort(~near, axis=1, kind="stable")[:, :width]       # each tile's boxes first, in slot order
  valid = np.take_along_axis(near, order, 1)
  ids = np.where(valid, order, 0).astype(np.int32)
  return BoxIndex(x0=float(x0), y0=float(y0), tile=float(tile), nx=nx, ny=ny, reach=float(reach),
                  num_boxes=k, ids=ids, valid=valid)


def rows(index: BoxIndex, xy):
  """In JAX: the box slots (L,) int32 of the tile holding xy (2,) (outside
  the tiled square, the nearest edge tile) and which of them are real (L,)
  bool."""
  ix = jnp.clip(jnp.floor((xy[0] - index.x0) / index.tile), 0, index.nx - 1).astype(jnp.int32)
  iy = jnp.clip(jnp.floor((xy[1] - index.y0) / index.tile), 0, index.ny - 1).astype(jnp.int32)
  row = iy * index.nx + ix
  return jnp.asarray(index.ids)[row], jnp.asarray(index.valid)[row]


def reach_for(range_max: float) -> float:
  """The reach an index is built for: range_max and room for lidar noise of
  a few centimetres (sensors.needed_reach; more falls back to every box)."""
  return 1.1 * float(range_max) + 0.1


@functools.lru_cache(maxsize=16)
def of_map(geo, range_max: float):
  """The index of a map's box slots (a maps.MapGeometry) for a lidar of
  range_max, cached."""
  return build(geo.box_pos, geo.box_half, geo.box_yaw, reach_for(range_max))
