"""The `batchnav` process around eval.cli.main: how it starts and how it ends.

A warm `batchnav eval` of 10,000 episodes on one GPU is mostly fixed cost
(BENCHMARKS.md, "Warm starts"): importing batchnav, starting the device,
loading the programs, and after the results are written, tearing the
process down. What this module does about them:

- The device starts while batchnav imports. JAX's backend initialization
  (the CUDA context, the device's allocator) runs in native code that
  releases Python's lock, so it can proceed in a background thread while
  the main thread imports MuJoCo, MJX, brax and batchnav. Only where one
  process runs alone: jax.distributed.initialize must come before any
  backend, so a command with a multi-process flag or setting starts as
  before.
- JAX does not reserve 75% of the accelerator's memory up front
  (XLA_PYTHON_CLIENT_PREALLOCATE=false unless the environment says
  otherwise): its allocator then grows to what the programs use (the
  default batch takes at most half the device, evaluation.MEMORY_FRACTION),
  and the reservation, which took seconds of the start on a 141 GB card, is
  gone.
- MuJoCo loads no OpenGL library (MUJOCO_GL=disable unless the
  environment sets it): batchnav renders nothing with MuJoCo, and
  `import mujoco` otherwise looks up and loads GLFW, 0.3 s of a warm
  start on an H100 host (`-X importtime`, BENCHMARKS.md).
- The programs the same command read last time (the program cache's
  hint) are compiled ahead in that thread too, from their exported
  modules: their executables load while batchnav imports, not after.
- The process ends as soon as main has returned and its output is
  flushed (os._exit): every results file is closed by then (written
  atomically), the persistent caches are written as their programs
  compile, and what is skipped is the teardown of XLA's runtime and of the
  interpreter's objects. One process only: a multi-process run shuts
  jax.distributed down with its peers as before.

`eval.cli.entry` (the console script `batchnav`, and `python -m eval.cli`)
calls `start`, then `eval.cli.main`, then `finish`; `eval.cli.main(argv)`,
called in-process (tests, scripts), does none of it.

Where the start goes is kept in eval/pipeline/marks.py's MARKS: when
`start` handed the device to its thread, when that thread had the backend
up and when it had compiled the hinted programs, and when `main` was
called; an evaluation adds its own. With BATCHNAV_MARKS=1 in the
environment, `finish` prints every mark, those after the summary was
written included (the evaluation's end, the results written, the exit), as
one JSON line on stderr (`batchnav bench --e2e-episodes` reads it).
"""
from __future__ import annotations

import os
import sys
import threading

from eval.pipeline import marks
from eval.pipeline.marks import mark

# Commands that always run programs on the device: worth starting it early.
DEVICE_COMMANDS = ("eval", "sweep", "bench", "tune", "leaderboard", "train", "arm")
# eval/pipeline/distributed.py's flags and environment settings (FLAGS, ENV) that ask for
# several processes (tests/test_launch.py holds the two lists equal).
DISTRIBUTED_FLAGS = ("--coordinator", "--num-processes", "--process-id", "--distributed")
DISTRIBUTED_ENV = ("BATCHNAV_COORDINATOR", "BATCHNAV_NUM_PROCESSES", "BATCHNAV_PROCESS_ID",
                   "BATCHNAV_DISTRIBUTED")


def one_process(argv, environ=None) -> bool:
  """Whether `argv` (the arguments after `batchnav`) runs as one process:
  no multi-process flag given and none of its settings in the environment."""
  environ = os.environ if environ is None else environ
  flags = {a.split("=", 1)[0] for a in argv}
  return not flags & set(DISTRIBUTED_FLAGS) and not any(environ.get(k, "").strip() for k in DISTRIBUTED_ENV)


def starts_device_early(argv, environ=None) -> bool:
  """Whether `start(argv)` starts the device beside the imports."""
  return bool(argv) and argv[0] in DEVICE_COMMANDS and one_process(argv, environ)


_STARTED: list = []   # the argv whose device start() started (finish() writes its programs' hint)


def _start_backend(programs) -> None:
  """The backend, and one small program compiled and run on it: the
  compiler's and the device's first-use set-up (1.5 s on an H200 host,
  BENCHMARKS.md) happens here rather than in the evaluation's first step.
  Then `programs` (program_cache.read_hint: what this command read last
  time) are compiled ahead (program_cache.preload): loading an MJX
  rollout's executable took 1.8-2.6 s on an H200 host, now spent while
  batchnav imports."""
  try:
    import jax
    import numpy as np
    jax.devices()
    jax.block_until_ready(jax.jit(lambda x: x + 1)(np.zeros(8, np.float32)))
    mark("backend_ready_at_s")
    from eval.pipeline import program_cache
    program_cache.preload(programs)
    if programs:
      mark("programs_preloaded_at_s")
  except Exception:   # noqa: BLE001 - the main thread meets the same error where it asks for a device
    pass


def start(argv) -> threading.Thread | None:
  """Before batchnav imports: no up-front reservation of the device's memory
  (unless XLA_PYTHON_CLIENT_PREALLOCATE is set), no OpenGL for MuJoCo (unless
  MUJOCO_GL is set), and for a one-process
  device command, the compilation cache set up (caches.enable_compile_cache, which
  imports JAX in this thread) and the backend started in a background
  thread. Returns that thread (None where nothing started)."""
  os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
  os.environ.setdefault("MUJOCO_GL", "disable")
  if not starts_device_early(argv):
    return None
  from eval.pipeline import caches, program_cache
  caches.enable_compile_cache()   # (imports jax) before the other thread's compile
  # The hint's programs are read and deserialized here: that imports jax's serialization in this
  # thread, and the other then compiles them without importing anything batchnav's imports race.
  programs = program_cache.read_hint(argv)
  t = threading.Thread(target=_start_backend, args=(programs,), name="batchnav-device", daemon=True)
  t.start()
  mark("device_thread_at_s")
  _STARTED[:] = [list(argv)]
  return t


def finish(rc: int) -> None:
  """Ends the process with status `rc` once its output is flushed, without
  the runtime's teardown (one process); a multi-process run exits as usual."""
  dist = sys.modules.get("eval.pipeline.distributed")
  multi = dist is not None and dist.is_multiprocess()
  if rc == 0 and _STARTED and not multi:   # the programs it read, for the next identical command
    from eval.pipeline import program_cache
    program_cache.write_hint(_STARTED[0])
  if os.environ.get("BATCHNAV_MARKS", "").strip() not in ("", "0"):
    mark("exit_at_s")
    sys.stderr.write(marks.line() + "\n")
  for f in (sys.stdout, sys.stderr):
    try:
      f.flush()
    except Exception:   # noqa: BLE001 - a closed pipe: nothing more to say
      pass
  if multi:
    raise SystemExit(rc)
  os._exit(int(rc or 0))
