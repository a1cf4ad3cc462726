"""Shared fixtures. JIT compiles dominate the suite's time on CPU, so compiled
functions are shared at module or session scope and batch sizes stay small."""
import os

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")

import jax  # noqa: E402
import pytest  # noqa: E402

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
