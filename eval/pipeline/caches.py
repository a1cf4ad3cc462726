"""Where compiled and traced programs persist between runs: JAX's
persistent compilation cache and, in its programs/ directory, the program
cache (program_cache.py). Set up by the `batchnav` process (eval/launch.py)
before anything compiles, and by eval.cli.main for a command called
in-process."""
from __future__ import annotations

import os

_OFF = ("0", "off", "none", "false")


def compile_cache_dir() -> str | None:
  """Where compiled programs persist between runs, so a second identical
  command does not compile again: $BATCHNAV_COMPILE_CACHE (off: none), else
  JAX's own $JAX_COMPILATION_CACHE_DIR, else ~/.cache/batchnav/jax (under
  $XDG_CACHE_HOME when set). The traced programs (eval/pipeline/program_cache.py)
  are kept in its `programs/`, unless $BATCHNAV_PROGRAM_CACHE is off."""
  d = os.environ.get("BATCHNAV_COMPILE_CACHE")
  if d is not None:
    return None if d.strip().lower() in ("", *_OFF) else d
  if os.environ.get("JAX_COMPILATION_CACHE_DIR"):
    return os.environ["JAX_COMPILATION_CACHE_DIR"]
  base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
  return os.path.join(base, "batchnav", "jax")


def enable_compile_cache() -> None:
  """JAX's persistent compilation cache in compile_cache_dir() and the
  program cache in its programs/ (each unless the embedding program chose
  a directory already, or a setting turns it off). Before the process's
  first compile: JAX decides once per process whether it uses the cache."""
  d = compile_cache_dir()
  if d is None:
    return
  import jax
  if jax.config.jax_compilation_cache_dir not in (None, "", d) and \
     not os.environ.get("BATCHNAV_COMPILE_CACHE"):
    return   # the embedding program chose one already
  try:
    os.makedirs(d, exist_ok=True)
  except OSError:
    return   # a read-only home: run without the cache
  jax.config.update("jax_compilation_cache_dir", d)
  jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
  from eval.pipeline import program_cache   # the traced programs beside the compiled ones
  if os.environ.get("BATCHNAV_PROGRAM_CACHE", "").strip().lower() not in _OFF and \
     program_cache.directory() is None:   # (unless the embedding program chose a directory)
    program_cache.set_dir(os.path.join(d, "programs"))
