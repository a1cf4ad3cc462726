"""Shared fixtures. JIT compiles dominate the suite's time on CPU, so compiled
functions are shared at module or session scope and batch sizes stay small."""
import os

# XLA:CPU's legacy loop emitters instead of its fusion emitters: the same
# results (episode records compared bitwise on MJX and planar programs) for
# a fifth less compile time in the suite, compiles being most of its time
# (BENCHMARKS.md, "The test suite on 2 CPU cores"). The test subprocesses
# inherit the flags.
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false --xla_cpu_use_fusion_emitters=false")

# The traced programs are not kept (eval/pipeline/program_cache.py) in the suite's CLI calls: on a
# fresh clone every one would be exported, and its exported module compiled, where the tests that call
# the pipeline directly compile the traced program, so the two could not share a compiled executable.
# tests/test_program_cache.py keeps them where it tests that.
os.environ.setdefault("BATCHNAV_PROGRAM_CACHE", "off")

import jax  # noqa: E402
import pytest  # noqa: E402

# Identical programs compiled in different tests (or test subprocesses) are
# compiled once: compiles, not runs, dominate this suite on CPU.
CACHE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), ".pytest_cache", "jax")
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", CACHE)
jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)

import mjx_env  # noqa: E402


# Scheduling (`make test` runs `-n auto --dist loadgroup --no-loadscope-reorder`): each file is one
# group, so its module-scoped compiles happen once, on one worker. The README
# and docs pages share a group: they run many of the same commands, and run
# one after the other in one process they reuse each other's compiles instead
# of compiling them at the same time on two workers. So do the files that run
# the default clutter programs (guarantees, backends, sharding). The longest
# groups are handed out first so that no long file starts last.
SHARED_GROUPS = {"test_readme": "pages", "test_docs_commands": "pages",
                 "test_guarantees": "rollouts", "test_backends": "rollouts", "test_sharding": "rollouts"}
FIRST = ("pages", "test_distributed", "rollouts", "test_wheeled", "test_sweep", "test_learned", "test_env",
         "test_cmujoco_reference", "test_tune", "test_maps", "test_scenarios", "test_dwa")


def pytest_collection_modifyitems(config, items):
  def group(item):
    mod = item.module.__name__.rsplit(".", 1)[-1]
    return SHARED_GROUPS.get(mod, mod)
  for item in items:
    item.add_marker(pytest.mark.xdist_group(group(item)))
  rank = {g: i for i, g in enumerate(FIRST)}
  items.sort(key=lambda it: rank.get(group(it), len(FIRST)))   # stable: file order within a group


@pytest.fixture(scope="session")
def clutter_env():
  return mjx_env.make("clutter")


@pytest.fixture(scope="session")
def robot(clutter_env):
  return clutter_env.robot


@pytest.fixture(scope="session")
def jit_reset(clutter_env):
  return jax.jit(clutter_env.reset)


# `BATCHNAV_COMPILE_LOG=FILE pytest ...` appends one line per XLA compile done
# in the test processes (test id, program, seconds; "hit" for a program read
# from the compile cache), to find the tests that compile what others could share.
_LOG = os.environ.get("BATCHNAV_COMPILE_LOG")
if _LOG:
  import logging
  import re

  _current = {"test": "(collection)"}

  class _CompileLog(logging.Handler):
    _miss = re.compile(r"CACHE MISS for '[^']+' with key '([^']+)'")
    _done = re.compile(r"Finished XLA compilation of (\S+) in ([0-9.]+) sec")
    _hit = re.compile(r"cache hit for '([^']+)' with key '([^']+)'")
    key = "-"

    def emit(self, record):
      msg = record.getMessage()
      if m := self._miss.search(msg):
        self.key = m.group(1)
        return
      if m := self._done.search(msg):
        line, self.key = f"{m.group(1)}\t{m.group(2)}\t{self.key}", "-"
      elif m := self._hit.search(msg):
        line = f"{m.group(1)}\thit\t{m.group(2)}"
      else:
        return
      with open(_LOG, "a") as f:
        f.write(f"{_current['test']}\t{line}\n")

  jax.config.update("jax_log_compiles", True)
  _handler = _CompileLog()
  for name in ("jax._src.dispatch", "jax._src.compiler"):
    lg = logging.getLogger(name)
    lg.addHandler(_handler)
    lg.setLevel(logging.DEBUG)

  def pytest_runtest_logstart(nodeid, location):   # before the test's fixtures are set up
    _current["test"] = nodeid
