"""The CPU lowering of jax's threefry2x32 that mjx_env installs draws every
random bit jax's own lowering draws (mjx_env/cpu_threefry.py)."""
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.extend.core import primitives

import mjx_env  # noqa: F401  (installs the lowering)
from mjx_env import cpu_threefry

# Random123's known-answer tests for Threefry-2x32, 20 rounds: key, counter -> hash.
KNOWN = [((0x00000000, 0x00000000), (0x00000000, 0x00000000), (0x6B200159, 0x99BA4EFE)),
         ((0xFFFFFFFF, 0xFFFFFFFF), (0xFFFFFFFF, 0xFFFFFFFF), (0x1CB996FC, 0xBB002BE7)),
         ((0x13198A2E, 0x03707344), (0x243F6A88, 0x85A308D3), (0xC4923A9C, 0x483DF7A0))]


@jax.jit
def _primitive(k1, k2, x1, x2):
  return primitives.threefry2x32_p.bind(k1, k2, x1, x2)


def test_installed_on_cpu_by_importing_mjx_env():
  assert cpu_threefry.installed() == "unrolled"
  hlo = jax.jit(lambda k: jax.random.bits(k, (16,))).lower(jax.random.PRNGKey(3)).compile().as_text()
  assert "while" not in hlo     # jax's own CPU lowering is a five-iteration while loop
  small = jax.jit(lambda k: jax.random.bits(k, (4,))).lower(jax.random.PRNGKey(3)).compile().as_text()
  assert "while" in small       # fewer than SMALL numbers: the rolled form


@pytest.mark.parametrize("key,counter,expected", KNOWN)
def test_known_answers(key, counter, expected):
  """Both forms, and the primitive as installed (a draw of one number: the
  rolled form; of 8 or more: the unrolled one)."""
  u = lambda v: jnp.asarray(v, jnp.uint32)   # noqa: E731
  args = (u(key[0]), u(key[1]), u(counter[0]), u(counter[1]))
  for fn in (cpu_threefry.threefry2x32, cpu_threefry.threefry2x32_rolled, _primitive):
    assert [int(g) for g in jax.jit(fn)(*args)] == list(expected), fn
  wide = _primitive(*args[:2], jnp.full(8, args[2]), jnp.full(8, args[3]))
  assert [int(g) for g in wide[0]] == [expected[0]] * 8 and [int(g) for g in wide[1]] == [expected[1]] * 8


def test_bits_are_jax_own_lowering_bits():
  """On random keys and counters, with a scalar key broadcast over the
  counters as jax.random binds it, the installed lowering gives the bits of
  jax's own rolled lowering (its Python rule, traced here as jnp ops)."""
  rolled = pytest.importorskip("jax._src.random.threefry2x32")._threefry2x32_lowering
  rng = np.random.default_rng(0)
  keys = rng.integers(0, 2**32, (8, 2), dtype=np.uint64).astype(np.uint32)
  for (k1, k2), n in zip(keys, (1, 3, 7, 8, 9, 64, 1000, 4096)):   # both sides of SMALL
    x1, x2 = (jnp.asarray(rng.integers(0, 2**32, n, dtype=np.uint64).astype(np.uint32)) for _ in range(2))
    want = jax.jit(lambda a, b: rolled(jnp.uint32(k1), jnp.uint32(k2), a, b, use_rolled_loops=True))(x1, x2)
    got = _primitive(jnp.uint32(k1), jnp.uint32(k2), x1, x2)
    np.testing.assert_array_equal(np.asarray(got[0]), np.asarray(want[0]))
    np.testing.assert_array_equal(np.asarray(got[1]), np.asarray(want[1]))


def test_draws_are_pinned():
  """jax.random's streams are jax's: PRNGKey(0)'s first uniforms and its
  split, and PRNGKey(7)'s first bits, as this jax version draws them with
  its own lowering (BATCHNAV_CPU_THREEFRY=jax, or without mjx_env)."""
  u = np.asarray(jax.random.uniform(jax.random.PRNGKey(0), (3,))).view(np.uint32)
  assert [hex(x) for x in u] == ["0x3f729a4e", "0x3f7a8436", "0x3eaa221c"]
  k = np.asarray(jax.random.key_data(jax.random.split(jax.random.PRNGKey(0))))
  assert [[hex(x) for x in r] for r in k] == [["0x6b200159", "0x99ba4efe"], ["0x375f238f", "0xcddb151d"]]
  b = np.asarray(jax.random.bits(jax.random.PRNGKey(7), (5,)))
  assert [hex(x) for x in b] == ["0xac91290b", "0xf9807e00", "0x4d8729aa", "0x71a74530", "0xbb1b6386"]


def test_a_bad_mode_is_one_line():
  with pytest.raises(ValueError, match="BATCHNAV_CPU_THREEFRY='rolled'"):
    cpu_threefry.install("rolled")
  # set in the environment: importing mjx_env warns in one line and keeps jax's lowering
  env = dict(os.environ, BATCHNAV_CPU_THREEFRY="rolled", JAX_PLATFORMS="cpu")
  out = subprocess.run([sys.executable, "-W", "always", "-c",
                        "import mjx_env; from mjx_env import cpu_threefry; print(cpu_threefry.installed())"],
                       env=env, capture_output=True, text=True, timeout=300)
  assert out.returncode == 0 and out.stdout.strip() == "None", out.stderr
  assert "BATCHNAV_CPU_THREEFRY='rolled': one of unrolled, jax; keeping jax's own lowering" in out.stderr
