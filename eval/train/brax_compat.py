"""brax 0.14.2 on JAX 0.10: a replacement for the removed `jax.device_put_replicated`.

brax's PPO trainer (brax/training/agents/ppo/train.py, and brax/training/pmap.py)
replicates its training state over the local devices with
`jax.device_put_replicated(tree, devices)`. JAX 0.10 removed that function
(accessing it raises AttributeError "deprecated; use jax.device_put instead"),
so `ppo.train` stops right after compiling the reset. brax 0.14.2 is the newest
release, so until brax itself is fixed `install()` puts back a function with the
old contract: every leaf stacked once per device along a new leading axis and
placed with one slice on each device, sharded as jax.pmap shards its own
outputs, which is what the trainer's `jax.pmap` calls and its `_unpmap`
(shard 0, squeeze(0)) expect. The rest of brax's pmap use still works on JAX 0.10.2.

`install()` also places brax's evaluator state (acting.Evaluator) where its
unroll's outputs land before the first evaluation: otherwise that first
evaluation (the untrained policy's row) and every later one compile the
eval unroll twice, once for the fresh state and once for the state as the
unroll returns it (`_place_first_eval_state`).
"""
from __future__ import annotations

import functools
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np


# brax's trainers pmap over this axis name (brax/training/agents/ppo/train.py
# _PMAP_AXIS_NAME); on JAX 0.10 a pmap's outputs are sharded over a mesh whose
# axis carries the pmap's axis name.
BRAX_AXIS_NAME = "i"


@functools.lru_cache(maxsize=None)
def _pmap_sharding(devices: tuple, axis_name: str) -> jax.sharding.Sharding:
  """The sharding jax.pmap(axis_name=axis_name) gives its outputs over
  `devices`, read off a trivial pmap. The trainer's pmapped epoch then gets the
  same input sharding on its first call (the replicated state) as on later
  ones (its own outputs), so it compiles once instead of twice; likewise its
  evaluator (seen on JAX 0.10.2: a jit recompiles when only the mesh axis name
  of an input's sharding differs)."""
  out = jax.pmap(lambda x: x, axis_name=axis_name, devices=list(devices))(
      jnp.zeros((len(devices),), jnp.float32))
  s = out.sharding
  if isinstance(s, jax.sharding.NamedSharding):
    return s
  mesh = jax.sharding.Mesh(np.asarray(devices), ("replica",))   # any 1-D mesh works, slower only
  return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("replica"))


def device_put_replicated(tree: Any, devices: Sequence[Any], axis_name: str = BRAX_AXIS_NAME) -> Any:
  """Each leaf x -> array (len(devices), *x.shape), slice i on devices[i];
  Python scalars and weak-typed leaves become strongly typed arrays."""
  devices = tuple(devices)
  if not devices:
    raise ValueError("device_put_replicated: empty device list")
  sharding = _pmap_sharding(devices, axis_name)

  def put(x):
    x = jnp.asarray(x)
    x = x.astype(x.dtype)   # not weak-typed: as brax's epochs return it, so evaluations compile once
    return jax.device_put(jnp.stack([x] * len(devices)), sharding)

  return jax.tree.map(put, tree)


def needed() -> bool:
  """True when this JAX lacks a working `jax.device_put_replicated`."""
  try:
    jax.device_put_replicated  # noqa: B018 - JAX 0.10 raises on access
  except AttributeError:
    return True
  return False


def _place_first_eval_state(run_evaluation):
  """Evaluator.run_evaluation that, on its first call, puts the evaluator's
  fresh state with the policy parameters' (replicated) sharding, the
  sharding the eval unroll gives the state it returns, so the unroll's
  later calls match the first one's compiled program. On JAX 0.10.2 the
  fresh state has no sharding of its own (UnspecifiedValue in the compile
  log) and later ones NamedSharding over brax's pmap mesh: two compiles."""
  @functools.wraps(run_evaluation)
  def wrapped(self, policy_params, *args, **kwargs):
    if not getattr(self, "_batchnav_state_placed", False):
      self._batchnav_state_placed = True
      leaves = jax.tree.leaves(policy_params)
      sharding = getattr(leaves[0], "sharding", None) if leaves else None
      if sharding is not None and sharding.is_fully_replicated:
        self._eval_state_to_donate = jax.device_put(self._eval_state_to_donate, sharding)
    return run_evaluation(self, policy_params, *args, **kwargs)
  wrapped._batchnav = True
  return wrapped


def install() -> None:
  """Makes `jax.device_put_replicated` available (idempotent; a JAX that still
  has its own keeps it) and brax's evaluator compile its unroll once
  (`_place_first_eval_state`). Call before brax's trainer runs."""
  if needed():
    jax.device_put_replicated = device_put_replicated
  from brax.training import acting
  if not getattr(acting.Evaluator.run_evaluation, "_batchnav", False):
    acting.Evaluator.run_evaluation = _place_first_eval_state(acting.Evaluator.run_evaluation)
