"""Multi-process runs through jax.distributed: one `batchnav` process per host
(or per GPU), all of them one global device mesh (docs/scaling.md).

Every process runs the same command. The world batch of each compiled call is
split over the global mesh along the world axis (`shard`): process p holds the
contiguous rows `share(n)` of it, keys and all, and episode i keeps its key
fold_in(PRNGKey(seed), i) whatever the process count. The jitted runner is the
one-process runner, partitioned by XLA over the global mesh (its only
collectives are 1-byte all-reduces of while_loop conditions); its
per-episode records are gathered onto every process at the end of each call
(`gather`, one all-gather). Process 0 (`is_coordinator`) alone reads and
writes the results directory and prints; decisions taken from that
directory (whether the run may go on, which sweep cells or leaderboard
entries are left) are broadcast from it (`coordinator_first`), so the
processes never disagree about the work.

Start-up (`setup_from`, `initialize`), in order of precedence:
- `--coordinator HOST:PORT --num-processes N --process-id I`, else the
  environment variables BATCHNAV_COORDINATOR, BATCHNAV_NUM_PROCESSES,
  BATCHNAV_PROCESS_ID (JAX's launcher detection off);
- `--distributed auto` (or BATCHNAV_DISTRIBUTED=auto): jax.distributed
  detects the cluster launcher (SLURM's srun, Open MPI's mpirun; `mpi4py`
  for other MPI launchers, `slurm` / `ompi` to name one); flags given beside
  it win over what is detected.
Neither, or N = 1: one process, exactly as without this module. What is
missing or malformed is one ConfigError line before anything starts; so is a
taken coordinator port on process 0, and no coordinator answering a process
other than 0 within `--init-timeout` (JAX would crash or abort the process
in both cases). A peer silent for `--heartbeat-timeout` seconds, or one
whose connection drops in a collective, fails the run on every process
(`abort`: one line, exit status 1).

CPU processes talk through gloo (JAX's default CPU collectives; gloo prints
one "[Gloo] Rank ... connected" line on stdout per process).
"""
from __future__ import annotations

import dataclasses
import functools
import os
import sys

import numpy as np

from mjx_env.struct import ConfigError

ENV = {"coordinator": "BATCHNAV_COORDINATOR", "num_processes": "BATCHNAV_NUM_PROCESSES",
       "process_id": "BATCHNAV_PROCESS_ID", "detect": "BATCHNAV_DISTRIBUTED",
       "heartbeat_timeout": "BATCHNAV_HEARTBEAT_TIMEOUT", "init_timeout": "BATCHNAV_INIT_TIMEOUT"}
FLAGS = {"coordinator": "--coordinator", "num_processes": "--num-processes",
         "process_id": "--process-id", "detect": "--distributed",
         "heartbeat_timeout": "--heartbeat-timeout", "init_timeout": "--init-timeout"}
# jax.distributed's cluster_detection_method names ("auto": whichever is present).
DETECT = ("auto", "slurm", "ompi", "mpi4py")
HEARTBEAT_TIMEOUT = 30    # [s] a peer silent this long is dead (JAX's default: 100)
INIT_TIMEOUT = 300        # [s] every process must have connected by then (JAX's default)
AXIS = "worlds"


@dataclasses.dataclass(frozen=True)
class Setup:
  """What jax.distributed.initialize is called with. None fields are left to
  cluster detection (`detect`)."""
  coordinator: str | None
  num_processes: int | None
  process_id: int | None
  detect: str | None                 # one of DETECT, or None: explicit setup only
  heartbeat_timeout: int = HEARTBEAT_TIMEOUT
  init_timeout: int = INIT_TIMEOUT


def add_arguments(p) -> None:
  """The multi-process flags of a verb (eval, sweep, leaderboard)."""
  g = p.add_argument_group("multi-process (jax.distributed; docs/scaling.md)")
  g.add_argument("--coordinator", default=None, metavar="HOST:PORT",
                 help="process 0's address, the same on every process (env BATCHNAV_COORDINATOR)")
  g.add_argument("--num-processes", type=int, default=None, metavar="N",
                 help="processes in the run (env BATCHNAV_NUM_PROCESSES)")
  g.add_argument("--process-id", type=int, default=None, metavar="I",
                 help="this process, 0 .. N-1; 0 writes the results (env BATCHNAV_PROCESS_ID)")
  g.add_argument("--distributed", default=None, choices=DETECT,
                 help="take the unset values above from the cluster launcher (SLURM, Open MPI; "
                      "mpi4py for other MPI launchers) (env BATCHNAV_DISTRIBUTED)")
  g.add_argument("--heartbeat-timeout", type=int, default=None, metavar="S",
                 help=f"a peer silent this long fails the run (default {HEARTBEAT_TIMEOUT}; "
                      "env BATCHNAV_HEARTBEAT_TIMEOUT)")
  g.add_argument("--init-timeout", type=int, default=None, metavar="S",
                 help=f"every process must connect within this (default {INIT_TIMEOUT}; "
                      "env BATCHNAV_INIT_TIMEOUT)")


def _int(name: str, value, source: str) -> int:
  if isinstance(value, int):
    return value
  try:
    return int(str(value).strip())
  except ValueError:
    raise ConfigError(f"{source}={value}: expected an integer ({name.replace('_', ' ')})") from None


def setup_from(coordinator=None, num_processes=None, process_id=None, detect=None,
               heartbeat_timeout=None, init_timeout=None, environ=None) -> Setup | None:
  """The multi-process setup asked for by flags (these arguments) or else the
  environment (ENV); None for a one-process run. An incomplete or invalid
  setup is a ConfigError naming what is missing or wrong, before anything
  starts."""
  environ = os.environ if environ is None else environ
  given = {"coordinator": coordinator, "num_processes": num_processes, "process_id": process_id,
           "detect": detect, "heartbeat_timeout": heartbeat_timeout, "init_timeout": init_timeout}
  vals, src = {}, {}
  for k, v in given.items():
    if v is None and environ.get(ENV[k], "").strip():
      v, s = environ[ENV[k]].strip(), ENV[k]
    else:
      s = FLAGS[k]
    vals[k], src[k] = v, s
  for k in ("num_processes", "process_id", "heartbeat_timeout", "init_timeout"):
    if vals[k] is not None:
      vals[k] = _int(k, vals[k], src[k])
  if vals["detect"] is not None and vals["detect"] not in DETECT:
    raise ConfigError(f"{src['detect']}={vals['detect']}: one of {', '.join(DETECT)}")
  for k in ("heartbeat_timeout", "init_timeout"):
    if vals[k] is not None and vals[k] < 1:
      raise ConfigError(f"{src[k]}={vals[k]}: must be >= 1 (seconds)")
  asked = [k for k in ("coordinator", "num_processes", "process_id") if vals[k] is not None]
  if not asked and vals["detect"] is None:
    return None
  n, pid, coord = vals["num_processes"], vals["process_id"], vals["coordinator"]
  if n is not None and n < 1:
    raise ConfigError(f"{src['num_processes']}={n}: must be >= 1")
  if pid is not None and (pid < 0 or (n is not None and pid >= n)):
    raise ConfigError(f"{src['process_id']}={pid}: must be >= 0" if n is None else
                      f"{src['process_id']}={pid}: must be in 0 .. {n - 1}, one of the {n} processes")
  if coord is not None:
    host, _, port = coord.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
      raise ConfigError(f"{src['coordinator']}={coord}: expected HOST:PORT (process 0's address)")
  if vals["detect"] is None:
    if n == 1:
      return None
    missing = [k for k in ("coordinator", "num_processes", "process_id") if vals[k] is None]
    if missing:
      have = ", ".join(f"{src[k]}" for k in asked)
      need = ", ".join(f"{FLAGS[k]} (or {ENV[k]})" for k in missing)
      raise ConfigError(f"multi-process setup: {have} given without {need}; or pass "
                        "--distributed auto under a cluster launcher")
  return Setup(coordinator=coord, num_processes=n, process_id=pid, detect=vals["detect"],
               heartbeat_timeout=vals["heartbeat_timeout"] or HEARTBEAT_TIMEOUT,
               init_timeout=vals["init_timeout"] or INIT_TIMEOUT)


def setup_from_args(a) -> Setup | None:
  """setup_from over an argparse namespace that has add_arguments' flags."""
  return setup_from(a.coordinator, a.num_processes, a.process_id, a.distributed,
                    a.heartbeat_timeout, a.init_timeout)


def _wait_for_coordinator(address: str, timeout: int) -> None:
  """Until process 0's port at `address` accepts a connection, for at most
  `timeout` s; else a ConfigError. (JAX itself ends a process that cannot
  reach the coordinator with a fatal error after its timeout, not a line.)"""
  import socket
  import time
  host, _, port = address.rpartition(":")
  host = host.strip("[]")
  end = time.monotonic() + timeout
  while True:
    try:
      socket.create_connection((host, int(port)), timeout=2).close()
      return
    except socket.gaierror as e:
      raise ConfigError(f"coordinator {address}: unknown host {host} ({e.strerror})") from None
    except OSError:
      if time.monotonic() >= end:
        raise ConfigError(f"coordinator {address}: nothing answers there within --init-timeout="
                          f"{timeout} s (is process 0 started, with the same --coordinator, and "
                          "is the port open?)") from None
      time.sleep(0.25)


def _check_port_free(address: str) -> None:
  """Process 0: the coordinator's port is free on this host, else a
  ConfigError (JAX's coordination service crashes the process on a taken
  port)."""
  import socket
  port = int(address.rpartition(":")[2])
  for family, host in ((socket.AF_INET6, "::"), (socket.AF_INET, "0.0.0.0")):
    try:
      s = socket.socket(family, socket.SOCK_STREAM)
    except OSError:
      continue   # no IPv6 here: try IPv4
    try:
      s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)   # as the service binds it
      s.bind((host, port))
      return
    except OSError as e:
      raise ConfigError(f"coordinator {address}: port {port} is taken on this host ({e.strerror}); "
                        "choose another for every process") from None
    finally:
      s.close()


def initialize(setup: Setup | None) -> None:
  """jax.distributed.initialize for `setup` (nothing for None). Must come
  before any JAX computation or device query in the process. A setup JAX
  cannot complete (no cluster launcher detected; for a process other than
  0, no coordinator answering within the init timeout) is a ConfigError of
  one line.

  An explicit setup (no `detect`) turns JAX's launcher detection off, so a
  process started by hand sees every local device, even inside a SLURM
  allocation; under `detect`, JAX gives each process the one local device of
  its launcher rank (SLURM_LOCALID, OMPI_COMM_WORLD_LOCAL_RANK) unless
  JAX_LOCAL_DEVICE_IDS says otherwise.

  CPU collectives (gloo) time out after --xla_cpu_collective_timeout_seconds
  (XLA's default: 30 s); processes reach their first collectives as far apart
  as their compile times differ (only process 0 reads CPU programs from the
  compile cache), so the timeout is raised to `init_timeout` unless XLA_FLAGS
  sets it. A dead peer is noticed by the heartbeat, not by this timeout."""
  if setup is None:
    return
  import logging
  if setup.coordinator is not None and setup.process_id is not None:
    if setup.process_id > 0:
      _wait_for_coordinator(setup.coordinator, setup.init_timeout)
    elif "JAX_COORDINATOR_BIND_ADDRESS" not in os.environ:
      _check_port_free(setup.coordinator)
  flags = os.environ.get("XLA_FLAGS", "")
  if "--xla_cpu_collective_timeout_seconds" not in flags:   # read when the backend starts
    os.environ["XLA_FLAGS"] = f"{flags} --xla_cpu_collective_timeout_seconds={setup.init_timeout}".strip()
  import jax
  method = "deactivate" if setup.detect is None else None if setup.detect == "auto" else setup.detect
  how = f"--distributed {setup.detect}" if setup.detect else "multi-process setup"
  # JAX logs a named launcher it cannot find before failing; the ConfigError says it in one line.
  log = logging.getLogger("jax._src.clusters.cluster")
  level = log.level
  log.setLevel(logging.CRITICAL)
  try:
    jax.distributed.initialize(
        coordinator_address=setup.coordinator, num_processes=setup.num_processes,
        process_id=setup.process_id, cluster_detection_method=method,
        initialization_timeout=setup.init_timeout, heartbeat_timeout_seconds=setup.heartbeat_timeout)
  except (ValueError, KeyError, ImportError) as e:   # what neither the flags nor the launcher gave
    launcher = {"auto": "no cluster launcher detected (SLURM srun, Open MPI mpirun)",
                "slurm": "not started by SLURM's srun", "ompi": "not started by Open MPI's mpirun",
                "mpi4py": "mpi4py is not installed, or no MPI launcher started this"}.get(setup.detect)
    unset = isinstance(e, (KeyError, ImportError)) or "defined" in str(e)
    if launcher is None or not unset:
      raise ConfigError(f"{how}: {str(e).strip().splitlines()[0]}") from None
    raise ConfigError(f"{how}: {launcher}; give --coordinator, --num-processes and --process-id "
                      "instead") from None
  except RuntimeError as e:
    first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
    who = ("this process" if setup.process_id is None else
           f"process {setup.process_id} of {setup.num_processes or 'N'}")
    raise ConfigError(f"{how}: {who} could not start: {first[:300]}") from None
  finally:
    log.setLevel(level)


def is_multiprocess() -> bool:
  """Whether this process is one of several (jax.distributed with N > 1).
  In a one-process run this starts no backend."""
  import jax
  return jax.distributed.is_initialized() and jax.process_count() > 1


def process_index() -> int:
  import jax
  return jax.process_index() if jax.distributed.is_initialized() else 0


def process_count() -> int:
  import jax
  return jax.process_count() if jax.distributed.is_initialized() else 1


def is_coordinator() -> bool:
  """Process 0, the one that writes results and prints (True in a
  one-process run)."""
  return process_index() == 0


def mesh():
  """The 1-D mesh over every device of every process, process by process (so
  each process's rows of a batch are contiguous)."""
  import jax
  devs = sorted(jax.devices(), key=lambda d: (d.process_index, d.id))
  return jax.sharding.Mesh(np.asarray(devs), (AXIS,))


def batch_sharding():
  import jax
  return jax.sharding.NamedSharding(mesh(), jax.sharding.PartitionSpec(AXIS))


def share(n: int) -> tuple[int, int]:
  """(start, stop): the rows of an n-world batch this process holds on the
  global mesh. n must be a multiple of the global device count."""
  import jax
  if n % jax.device_count():
    raise ValueError(f"share: a batch of {n} worlds does not split over {jax.device_count()} devices")
  rows = sorted(idx[0].indices(n)[:2] for idx in batch_sharding().addressable_devices_indices_map((n,)).values())
  for (_, b), (a, _) in zip(rows, rows[1:]):
    assert a == b, rows
  return rows[0][0], rows[-1][1]


def shard(x):
  """The global batch of the whole-batch array `x` (the same on every
  process): this process places its rows `share(len(x))` on its devices of
  the global mesh; the result is one jax.Array over every process."""
  import jax
  x = np.asarray(x)
  a, b = share(x.shape[0])
  return jax.make_array_from_process_local_data(batch_sharding(), x[a:b], x.shape)


@functools.lru_cache(maxsize=4)
def _replicator(devices: int):
  """jit of the identity whose output is replicated on every device of the
  global mesh: one all-gather for a whole pytree (one compile per program
  shape, cached like any other)."""
  import jax
  rep = jax.sharding.NamedSharding(mesh(), jax.sharding.PartitionSpec())
  return jax.jit(lambda t: t, out_shardings=rep)


def gather(tree):
  """A pytree of global arrays (e.g. an EpisodeRecord over the global
  batch) as numpy arrays holding every process's rows, on every process:
  one all-gather. One process: the arrays as numpy."""
  import jax
  if not is_multiprocess():
    out = jax.tree.map(np.asarray, tree)
  else:
    out = jax.tree.map(lambda x: np.asarray(x.addressable_data(0)),
                       _replicator(jax.device_count())(tree))
  return {k: out[k] for k in tree} if isinstance(tree, dict) else out   # a dict keeps its order


def coordinator_first(fn, size: int = 0) -> list[int] | None:
  """fn() on process 0 only (it reads or writes the results directory); its
  result, `size` ints (None for size 0), is returned on every process. A
  ConfigError of fn is raised on process 0 as is, and on every other process
  as a one-line ConfigError pointing to process 0's. One process: fn()."""
  if not is_multiprocess():
    out = fn()
    return [int(v) for v in out] if size else None
  from jax.experimental import multihost_utils
  payload = np.zeros(size + 1, np.int32)
  err = None
  if is_coordinator():
    try:
      out = fn()
      payload[0] = 1
      if size:
        payload[1:] = np.asarray(out, np.int32)
    except ConfigError as e:
      err = e
  payload = np.asarray(multihost_utils.broadcast_one_to_all(payload))
  if err is not None:
    raise err
  if not payload[0]:
    raise ConfigError(f"process {process_index()} of {process_count()}: process 0 refused the run "
                      "(its error says why)")
  return [int(v) for v in payload[1:]] if size else None


def abort(e: BaseException) -> None:
  """A multi-process run that failed (a peer died, a collective broke): one
  line on stderr and exit status 1 at once, without waiting for the shutdown
  of peers that may be gone. Process 0 never writes results after a failed
  gather, so the results directory holds no file of this run but run.json
  (and, for sweeps and leaderboards, the cells / entries finished before)."""
  msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
  sys.stderr.write(f"batchnav: error: process {process_index()} of {process_count()}: the run failed "
                   f"({type(e).__name__}: {msg[:300]}); rerun the same command on every process\n")
  sys.stderr.flush()
  sys.stdout.flush()
  os._exit(1)
