"""Threefry-2x32, the hash behind every jax.random draw, lowered unrolled on CPU.

jax lowers the `threefry2x32` primitive on CPU as a rolled loop (a
while_loop of five iterations, four rounds each), so that every draw site in
a batched program becomes a loop of its own, which XLA:CPU compiles
separately: about half a second per site on this project's machines. A world
generator has a dozen sites (`clutter`'s: split, start, goal, yaw, counts,
sizes, yaws, placement), and its worlds are generated in the prelude and
again in the solvability program. On GPU jax already lowers the hash
unrolled (or to a kernel of its own); this module leaves GPU alone.

`install()` registers, for the CPU platform only, the same 20 rounds
unrolled for draws of `SMALL` (8) numbers or more: the same uint32
additions, rotations and exclusive ors, so every random bit is the same
(tests/test_cpu_threefry.py: Random123's known answers, and jax's own
lowering on random inputs). A draw of fewer numbers (a key derived from a key
in an unbatched program: `env.reset` of one world) keeps the rolled loop:
XLA:CPU fuses a chain of such tiny hashes into every consumer, and LLVM
compiles those fused kernels, unrolled, several times slower. Compiling
clutter's world generation on one core: one world 2.0 s with jax's
lowering, 18 s with every draw unrolled, 2.2 s as installed; 8 and 64
worlds 4.5 and 7.8 s with jax's, 1.5 and 1.8 s as installed.
`python -m eval.experiments.cpu_threefry` measures whole evaluations
(BENCHMARKS.md). `import mjx_env` calls `install()`;
`BATCHNAV_CPU_THREEFRY=jax` in the environment keeps jax's own lowering
instead (the benchmark's baseline, and an escape hatch should a later jax
change the primitive); another value is one warning line at import, and
jax's lowering.
"""
from __future__ import annotations

import math
import os

import numpy as np

MODES = ("unrolled", "jax")
ENV = "BATCHNAV_CPU_THREEFRY"
SMALL = 8   # draws of fewer numbers than this keep the rolled loop
_ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))
_PARITY = np.uint32(0x1BD11BDA)   # Threefry's key-schedule constant
_installed: str | None = None


def _start(k1, k2, x1, x2):
  import jax.numpy as jnp
  shape = jnp.broadcast_shapes(*(jnp.shape(a) for a in (k1, k2, x1, x2)))
  u32 = lambda v: jnp.asarray(v, jnp.uint32)   # noqa: E731
  ks = (u32(k1), u32(k2), u32(k1) ^ u32(k2) ^ _PARITY)
  return shape, ks, u32(x1) + ks[0], u32(x2) + ks[1]


def _round(a, b, r):
  from jax import lax
  a = a + b
  b = lax.shift_left(b, r) | lax.shift_right_logical(b, np.uint32(32) - r)
  return a, a ^ b


def threefry2x32(k1, k2, x1, x2):
  """Threefry-2x32 with 20 rounds (Salmon et al., 2011), unrolled: the
  hashes (y1, y2) of the counter pairs (x1, x2) under the key (k1, k2), all
  uint32 and broadcast together. The rounds and key schedule of jax's
  `threefry2x32` primitive, in the same order."""
  import jax.numpy as jnp
  shape, ks, a, b = _start(k1, k2, x1, x2)
  for i in range(5):
    for r in _ROTATIONS[i % 2]:
      a, b = _round(a, b, np.uint32(r))
    a = a + ks[(i + 1) % 3]
    b = b + ks[(i + 2) % 3] + np.uint32(i + 1)
  return jnp.broadcast_to(a, shape), jnp.broadcast_to(b, shape)


def threefry2x32_rolled(k1, k2, x1, x2):
  """The same hash as a loop of five iterations of four rounds, the form
  jax gives it on CPU (`threefry2x32` unrolls it)."""
  import jax
  import jax.numpy as jnp
  shape, ks, a, b = _start(k1, k2, x1, x2)
  rotations = jnp.asarray(_ROTATIONS, jnp.uint32)

  def body(i, c):
    a, b, k0, k1, k2 = c        # the key words rotated by i
    rot = rotations[i % 2]
    for j in range(4):
      a, b = _round(a, b, rot[j])
    return a + k1, b + k2 + (i + 1).astype(jnp.uint32), k1, k2, k0

  a, b, *_ = jax.lax.fori_loop(0, 5, body, (jnp.broadcast_to(a, shape), jnp.broadcast_to(b, shape), *ks))
  return a, b


def install(mode: str | None = None) -> str:
  """Registers the CPU lowering of jax's threefry2x32 primitive for `mode`
  (default: $BATCHNAV_CPU_THREEFRY, else "unrolled"); "jax" registers
  nothing (and cannot undo an earlier "unrolled"). Programs lowered
  afterwards use it (a program jax has already lowered keeps its form).
  Returns the mode in effect."""
  global _installed
  mode = mode or os.environ.get(ENV) or "unrolled"
  if mode not in MODES:
    raise ValueError(f"{ENV}={mode!r}: one of {', '.join(MODES)}")
  if mode == "unrolled" and _installed != "unrolled":
    from jax.extend.core import primitives
    from jax.interpreters import mlir
    unrolled = mlir.lower_fun(threefry2x32, multiple_results=True)
    rolled = mlir.lower_fun(threefry2x32_rolled, multiple_results=True)

    def rule(ctx, *args):
      shape = ctx.avals_out[0].shape
      small = not all(isinstance(d, int) for d in shape) or math.prod(shape) < SMALL
      return (rolled if small else unrolled)(ctx, *args)

    mlir.register_lowering(primitives.threefry2x32_p, rule, platform="cpu")
    _installed = "unrolled"
  elif _installed is None:
    _installed = "jax"
  return _installed


def installed() -> str | None:
  """The mode install() put in effect in this process (None before it ran)."""
  return _installed
