"""batch_cond.where_needed: fn's value exactly where pred holds, and fn run
only for a batch where some world needs it, at every level of vmap."""
import jax
import jax.numpy as jnp
import numpy as np

from mjx_env import batch_cond

RUNS = []


def _fallback(x, scale):
  jax.debug.callback(lambda: RUNS.append(1))
  return {"a": x * scale, "b": -x}


def _where(pred, x, scale):
  return batch_cond.where_needed(pred, {"a": x, "b": x}, _fallback, x, scale)


def test_values_where_pred_and_runs_only_when_needed():
  one = jax.jit(_where)
  batched = jax.jit(jax.vmap(_where, in_axes=(0, 0, None)))      # scale unbatched
  nested = jax.jit(jax.vmap(jax.vmap(_where, in_axes=(0, 0, None)), in_axes=(0, 0, None)))
  x = jnp.arange(1.0, 7.0)
  cases = [(one, jnp.asarray(False), jnp.asarray(2.0)), (one, jnp.asarray(True), jnp.asarray(2.0)),
           (batched, jnp.zeros(6, bool), x), (batched, jnp.zeros(6, bool).at[4].set(True), x),
           (nested, jnp.zeros((2, 3), bool), x.reshape(2, 3)),
           (nested, jnp.zeros((2, 3), bool).at[1, 2].set(True), x.reshape(2, 3))]
  for fn, pred, arg in cases:
    RUNS.clear()
    out = jax.tree.map(np.asarray, fn(pred, arg, 3.0))
    p, v = np.asarray(pred), np.asarray(arg)
    np.testing.assert_array_equal(out["a"], np.where(p, 3.0 * v, v))
    np.testing.assert_array_equal(out["b"], np.where(p, -v, v))
    # the fallback ran (once for the whole batch) exactly when some world needed it
    assert len(RUNS) == int(p.any()), (p, len(RUNS))
