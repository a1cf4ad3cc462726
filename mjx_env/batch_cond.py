"""A cond that stays lazy under vmap.

`jax.lax.cond` with a batched predicate becomes a select: both branches run
for every world of the batch. `where_needed(pred, value, fn, *args)` is
`fn(*args) if pred else value`, and under vmap it runs `fn` for the whole
batch only when some world's pred holds (one cond on the batch's any), at
every level of nested vmaps. It is for an exact fast path with a rare
fallback (planning's pillar windows): the
values are the fallback's wherever pred holds, and the fallback costs
nothing in a batch where it holds nowhere. (A while loop with the batched
predicate is lazy in jax as well, but XLA hoists a loop-invariant fallback
out of it, so it runs always.)
"""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jax import custom_batching


def where_needed(pred, value, fn, *args):
  """fn(*args) where pred (a bool scalar per world), else value: both
  pytrees of the same structure, shapes and dtypes. `fn` must be a
  function jax can vmap; its result per world is used only where pred."""
  return _lazy(fn)(pred, value, *args)


@functools.lru_cache(maxsize=None)
def _lazy(fn):
  @custom_batching.custom_vmap
  def lazy(pred, value, *args):
    return jax.lax.cond(pred, lambda: fn(*args), lambda: value)

  @lazy.def_vmap
  def lazy_batched(axis_size, in_batched, pred, value, *args):
    pred_b, value_b, *args_b = in_batched
    value = jax.tree.map(lambda v, b: v if b else jnp.broadcast_to(v, (axis_size,) + jnp.shape(v)),
                         value, value_b)
    if not pred_b:
      pred = jnp.broadcast_to(pred, (axis_size,))
    axes = tuple(jax.tree.map(lambda b: 0 if b else None, a) for a in args_b)
    none = lambda x: x is None
    batched = _batched(fn, axis_size, tuple(jax.tree.leaves(axes, is_leaf=none)),
                       jax.tree.structure(axes, is_leaf=none))
    # one cond for the batch (itself lazy under an enclosing vmap); inside
    # it, each world takes fn's value only where its own pred holds
    out = where_needed(jnp.any(pred), value, batched, pred, value, *args)
    return out, jax.tree.map(lambda _: True, value)

  return lazy


@functools.lru_cache(maxsize=None)
def _batched(fn, axis_size, axes_leaves, axes_tree):
  """(pred (B,), value, *args) -> fn(*args) vmapped over the batch where
  pred, value elsewhere. Cached, so that a program's traces share one
  function (and where_needed's cache stays small)."""
  axes = jax.tree.unflatten(axes_tree, axes_leaves)

  def batched(pred, value, *args):
    out = jax.vmap(fn, in_axes=axes, axis_size=axis_size)(*args)
    pick = lambda a, b: jnp.where(pred.reshape((-1,) + (1,) * (jnp.ndim(a) - 1)), a, b)
    return jax.tree.map(pick, out, value)

  return batched
