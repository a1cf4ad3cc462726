"""Shared fixtures. JIT compiles dominate the suite's time on CPU, so compiled
functions are shared at module or session scope and batch sizes stay small."""
import os

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")

import jax  # noqa: E402
import pytest  # noqa: E402

# Identical programs compiled in different tests (or test subprocesses) are
# compiled once: compiles, not runs, dominate this suite on CPU.
CACHE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), ".pytest_cache", "jax")
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", CACHE)
jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)

import mjx_env  # noqa: E402


@pytest.fixture(scope="session")
def clutter_env():
  return mjx_env.make("clutter")


@pytest.fixture(scope="session")
def robot(clutter_env):
  return clutter_env.robot


@pytest.fixture(scope="session")
def jit_reset(clutter_env):
  return jax.jit(clutter_env.reset)
