"""Threefry-2x32, the hash behind every jax.random draw, lowered unrolled on CPU.

jax lowers the `threefry2x32` primitive on CPU as a rolled loop (a
while_loop of five iterations, four rounds each), so that every draw site in
a program becomes a loop of its own. XLA:CPU compiles each such loop
separately, about half a second per draw site on this project's machines; a
world generator has a dozen draw sites (`clutter`'s: split, start, goal,
yaw, counts, sizes, yaws, placement), and its worlds are generated in the
prelude and again in the solvability program. On GPU jax already lowers it
unrolled (or to a kernel of its own), and this module leaves GPU alone.

`install()` registers, for the CPU platform only, the same 20 rounds
unrolled: the same uint32 additions, rotations and exclusive ors, so every
random bit is the same (tests/test_cpu_threefry.py: Random123's known
answers, and jax's own rolled lowering on random inputs), while programs
with many draw sites compile in a fraction of the time and run faster too
(`python -m eval.experiments.cpu_threefry`, BENCHMARKS.md). `import mjx_env`
calls it. `BATCHNAV_CPU_THREEFRY=jax` in the environment keeps jax's own
lowering instead (the benchmark's baseline, and an escape hatch should a
later jax change the primitive).
"""
from __future__ import annotations

import os

import numpy as np

MODES = ("unrolled", "jax")
ENV = "BATCHNAV_CPU_THREEFRY"
_ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))
_PARITY = np.uint32(0x1BD11BDA)   # Threefry's key-schedule constant
_installed: str | None = None


def threefry2x32(k1, k2, x1, x2):
  """Threefry-2x32 with 20 rounds (Salmon et al., 2011), unrolled: the
  hashes (y1, y2) of the counter pairs (x1, x2) under the key (k1, k2), all
  uint32 and broadcast together. The rounds and key schedule of jax's
  `threefry2x32` primitive, in the same order."""
  import jax.numpy as jnp
  from jax import lax

  shape = jnp.broadcast_shapes(*(jnp.shape(a) for a in (k1, k2, x1, x2)))
  u32 = lambda v: jnp.asarray(v, jnp.uint32)   # noqa: E731
  ks = (u32(k1), u32(k2), u32(k1) ^ u32(k2) ^ _PARITY)
  a = u32(x1) + ks[0]
  b = u32(x2) + ks[1]
  for i in range(5):
    for r in _ROTATIONS[i % 2]:
      a = a + b
      b = lax.shift_left(b, np.uint32(r)) | lax.shift_right_logical(b, np.uint32(32 - r))
      b = a ^ b
    a = a + ks[(i + 1) % 3]
    b = b + ks[(i + 2) % 3] + np.uint32(i + 1)
  return jnp.broadcast_to(a, shape), jnp.broadcast_to(b, shape)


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
    mlir.register_lowering(primitives.threefry2x32_p,
                           mlir.lower_fun(threefry2x32, multiple_results=True), platform="cpu")
    _installed = "unrolled"
  elif _installed is None:
    _installed = "jax"
  return _installed


def installed() -> str | None:
  """The mode install() put in effect in this process (None before it ran)."""
  return _installed
