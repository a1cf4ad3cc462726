"""Shared sampling helpers for scenario generators (pure JAX, fixed shapes).

Obstacles are placed one slot after another (lax.scan over slots), each slot
drawing `candidates` positions and keeping the first that respects every
clearance; a slot with no valid candidate is marked invalid (parked), never
forced into an overlap.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp


def arena_walls(length, width, thickness=0.1, height=0.5):
  """Four wall boxes enclosing [-length/2, length/2] x [-width/2, width/2].

  Returns pos (4, 2), half (4, 2), yaw (4,), height (4,)."""
  L, W, t = length, width, thickness
  L, W = jnp.asarray(L, jnp.float32), jnp.asarray(W, jnp.float32)
  z = jnp.zeros((), jnp.float32)
  pos = jnp.stack([jnp.stack([z, W / 2 + t / 2]), jnp.stack([z, -W / 2 - t / 2]),
                   jnp.stack([L / 2 + t / 2, z]), jnp.stack([-L / 2 - t / 2, z])])
  half = jnp.stack([jnp.stack([L / 2 + t, z + t / 2]), jnp.stack([L / 2 + t, z + t / 2]),
                    jnp.stack([z + t / 2, W / 2 + t]), jnp.stack([z + t / 2, W / 2 + t])])
  return (pos.astype(jnp.float32), half.astype(jnp.float32), jnp.zeros((4,), jnp.float32),
          jnp.full((4,), height, jnp.float32))


def place_discs(key, radii, active, lo, hi, keep_out_xy, keep_out_r, min_gap,
                candidates: int = 32, placed_xy=None, placed_r=None):
  """Places discs of `radii` (S,) one by one inside the box [lo, hi] (2,).

  A candidate is valid when the disc lies in [lo, hi], is at least
  keep_out_r (Q,) from each keep_out_xy (Q, 2), and at least min_gap from
  every disc placed before it (and from the optional pre-placed discs).
  Returns xy (S, 2) and valid (S,) = active & a valid candidate was found.
  """
  S = radii.shape[0]
  if S == 0:
    return jnp.zeros((0, 2), jnp.float32), jnp.zeros((0,), bool)
  if placed_xy is None:
    placed_xy = jnp.zeros((0, 2), jnp.float32)
    placed_r = jnp.zeros((0,), jnp.float32)
  xy_all = jnp.concatenate([placed_xy, jnp.zeros((S, 2), jnp.float32)])
  r_all = jnp.concatenate([placed_r, jnp.zeros((S,), jnp.float32)])
  ok_all = jnp.concatenate([jnp.ones(placed_r.shape, bool), jnp.zeros((S,), bool)])
  n0 = placed_r.shape[0]

  def body(carry, inp):
    xy_all, r_all, ok_all = carry
    i, k, r, act = inp
    u = jax.random.uniform(k, (candidates, 2))
    c = lo + r + u * (hi - lo - 2 * r)
    d_keep = jnp.linalg.norm(c[:, None, :] - keep_out_xy[None], axis=-1) - keep_out_r
    ok = jnp.all(d_keep >= r, axis=-1)
    d_other = jnp.linalg.norm(c[:, None, :] - xy_all[None], axis=-1) - r_all - r
    ok &= jnp.all((d_other >= min_gap) | ~ok_all[None], axis=-1)
    ok &= jnp.all(hi - lo - 2 * r > 0)
    first = jnp.argmax(ok)
    found = ok[first] & act
    xy = c[first]
    xy_all = xy_all.at[n0 + i].set(jnp.where(found, xy, 0.0))
    r_all = r_all.at[n0 + i].set(jnp.where(found, r, 0.0))
    ok_all = ok_all.at[n0 + i].set(found)
    return (xy_all, r_all, ok_all), (xy, found)

  keys = jax.random.split(key, S)
  _, (xy, valid) = jax.lax.scan(body, (xy_all, r_all, ok_all),
                                (jnp.arange(S), keys, radii, active))
  return xy, valid
