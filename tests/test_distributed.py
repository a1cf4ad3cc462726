"""`batchnav eval` and `batchnav sweep` over several processes
(jax.distributed; here CPU processes on localhost with one CPU device each)
write the files of a one-process run, byte for byte, for an episode count
that does not split evenly over the processes; a killed process fails the
run at once on every survivor, leaving no result it did not finish, and the
same command resumes it; an incomplete setup is one line and exit status 2.

Compiles dominate: a process other than 0 never reads CPU programs from the
compile cache (JAX keys them by process), so every launch compiles there.
So there are two launches: the eval on 2 processes and the sweep on 3
start together, and the one-process references run in this process
meanwhile. The killed sweep is resumed in this process, on one process: a
resume need not use the killed run's process count, and its program is the
reference's, already compiled.
"""
import concurrent.futures
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import types

import pytest

from eval import cli
from eval.output import results

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CHEAP = ["--set", "env.backend=planar", "--set", "env.time_limit=5", "--quiet"]
EVAL = ["eval", "--scenario", "clutter", "--num-episodes", "7", "--no-plots", *CHEAP]
# One cell per compiled call (7 worlds), so the kill can land between cells.
SWEEP = ["sweep", "--scenario", "clutter", "--grid", "r_safe=0.3,0.4,0.5,0.6", "--num-episodes", "7",
         "--max-worlds", "7", "--no-plots", *CHEAP]
LAUNCHERS = ("SLURM_", "OMPI_", "PMI_", "PMIX_", "BATCHNAV_COORDINATOR", "BATCHNAV_NUM_PROCESSES",
             "BATCHNAV_PROCESS_ID", "BATCHNAV_DISTRIBUTED", "JAX_COORDINATOR")
RUN_LIMIT = 1800   # [s] per launch, and how long a process waits for the others: compiles on shared cores


def _port() -> int:
  with socket.socket() as s:
    s.bind(("127.0.0.1", 0))
    return s.getsockname()[1]


def _env() -> dict:
  """CPU, one device per process, no cluster launcher in sight."""
  flags = [f for f in os.environ.get("XLA_FLAGS", "").split()
           if not f.startswith("--xla_force_host_platform_device_count")]
  env = {k: v for k, v in os.environ.items() if not k.startswith(LAUNCHERS)}
  return dict(env, JAX_PLATFORMS="cpu",
              XLA_FLAGS=" ".join(flags + ["--xla_force_host_platform_device_count=1"]))


LAUNCHED = []   # every Run of this module, killed at its end whatever happened


class Run:
  """`python -m eval.cli ARGV --out OUT` on n processes, process i's output in LOGS/pI.{out,err}."""

  def __init__(self, n: int, argv: list[str], out: str, logs, extra=()):
    LAUNCHED.append(self)
    self.logs = logs
    logs.mkdir(parents=True, exist_ok=True)
    port = _port()
    self.procs = []
    for i in range(n):
      cmd = [sys.executable, "-m", "eval.cli", *argv, "--out", out, *extra, "--init-timeout", str(RUN_LIMIT),
             "--coordinator", f"127.0.0.1:{port}", "--num-processes", str(n), "--process-id", str(i)]
      with open(logs / f"p{i}.out", "w") as o, open(logs / f"p{i}.err", "w") as e:
        self.procs.append(subprocess.Popen(cmd, cwd=ROOT, env=_env(), stdout=o, stderr=e))

  def err(self, i: int) -> str:
    return (self.logs / f"p{i}.err").read_text()

  def out(self, i: int) -> str:
    return (self.logs / f"p{i}.out").read_text()

  def wait(self, timeout: float = RUN_LIMIT, procs=None) -> list[int]:
    end = time.monotonic() + timeout
    try:
      return [p.wait(max(0.1, end - time.monotonic())) for p in (procs or self.procs)]
    except subprocess.TimeoutExpired:
      self.kill()
      raise AssertionError("hung:\n" + "\n".join(self.err(i)[-2000:] for i in range(len(self.procs))))

  def kill(self):
    for p in self.procs:
      if p.poll() is None:
        p.kill()
        p.wait()

  def check(self):
    rcs = self.wait()
    assert rcs == [0] * len(rcs), "\n".join(f"process {i}: rc {r}\n{self.err(i)[-3000:]}"
                                            for i, r in enumerate(rcs))


def _bytes(path) -> bytes:
  with open(path, "rb") as f:
    return f.read()


def _without_timing(path) -> dict:
  return {k: v for k, v in json.loads(open(path).read()).items() if k != "timing"}


def _killed(d, stop) -> dict:
  """The sweep on 3 processes; process 1 killed once the first cell is
  written; what the survivors did and left (the test resumes it)."""
  out = d / "out"
  first = out / "cells" / "cell_0000" / "summary.json"
  r = Run(3, SWEEP, str(out), d / "killed")
  got = {"out": out, "killed": r}
  try:
    end = time.monotonic() + RUN_LIMIT
    while not first.exists():
      assert all(p.poll() is None for p in r.procs), [r.err(i)[-2000:] for i in range(3)]
      assert time.monotonic() < end and not stop.is_set(), "no cell finished"
      time.sleep(0.02)
    r.procs[1].send_signal(signal.SIGKILL)
    t_kill = time.monotonic()
    got["rcs"] = r.wait(timeout=120, procs=[r.procs[0], r.procs[2]])
    got["took"] = time.monotonic() - t_kill
  finally:
    r.kill()
  got["summary_written"] = (out / "sweep.json").exists() or (out / "sweep.parquet").exists()
  got["done"] = sorted(c for c in os.listdir(out / "cells") if (out / "cells" / c / "summary.json").exists())
  got["done_bytes"] = {c: _bytes(out / "cells" / c / "episodes.parquet") for c in got["done"]}
  got["first"] = first.stat()
  return got


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
  """The eval on 2 processes and the killed sweep on 3, started
  together, and the one-process eval and sweep through the same CLI in this
  process meanwhile (the compiles overlap on the cores)."""
  d = tmp_path_factory.mktemp("runs")
  ns = types.SimpleNamespace(one=d / "one", eval_out=d / "eval2" / "out")
  ns.eval = Run(2, EVAL, str(ns.eval_out), d / "eval2" / "logs")
  pool, stop = concurrent.futures.ThreadPoolExecutor(1), threading.Event()
  ns.sweep = pool.submit(_killed, d / "sweep3", stop)
  try:
    for argv, name in ((EVAL, "eval"), (SWEEP, "sweep")):
      assert cli.main(argv + ["--out", str(ns.one / name)]) == 0
    yield ns
  finally:
    stop.set()
    for r in LAUNCHED:
      r.kill()
    pool.shutdown(wait=True)


def test_eval_on_two_processes_writes_the_one_process_files(runs):
  runs.eval.check()
  one, two = runs.one / "eval", runs.eval_out
  assert sorted(os.listdir(two)) == sorted(os.listdir(one))
  assert _bytes(two / "episodes.parquet") == _bytes(one / "episodes.parquet")
  assert _bytes(two / "run.json") == _bytes(one / "run.json")
  assert _without_timing(two / "summary.json") == _without_timing(one / "summary.json")
  assert len(results.read_parquet(str(two / "episodes.parquet"))["episode"]) == 7
  assert "success" in runs.eval.out(0) and "success" not in runs.eval.out(1)   # process 0 alone prints


def test_killed_sweep_fails_at_once_and_resumes(runs):
  got = runs.sweep.result(timeout=3 * RUN_LIMIT)
  r, out, ref = got["killed"], got["out"], runs.one / "sweep"
  assert all(rc != 0 for rc in got["rcs"]), got["rcs"]
  assert got["took"] < 60, f"the survivors took {got['took']:.0f} s to fail"
  for i in (0, 2):
    assert f"batchnav: error: process {i} of 3: the run failed" in r.err(i), r.err(i)[-2000:]
  # Nothing unfinished looked finished: no sweep summary; a cell is done only with its summary.
  assert not got["summary_written"]
  assert got["done"] and len(got["done"]) < 4, got["done"]
  for c, b in got["done_bytes"].items():
    assert b == _bytes(ref / "cells" / c / "episodes.parquet"), c

  assert cli.main(SWEEP + ["--out", str(out)]) == 0    # resumed on one process
  assert _bytes(out / "sweep.parquet") == _bytes(ref / "sweep.parquet")
  for c in sorted(os.listdir(ref / "cells")):
    assert _bytes(out / "cells" / c / "episodes.parquet") == _bytes(ref / "cells" / c / "episodes.parquet")
  assert _without_timing(out / "sweep.json") == _without_timing(ref / "sweep.json")
  assert json.loads((out / "sweep.json").read_text())["timing"]["cells_run"] == 4 - len(got["done"])
  first = out / "cells" / "cell_0000" / "summary.json"   # resumed: the finished cells were kept
  assert (first.stat().st_mtime_ns, first.stat().st_ino) == (got["first"].st_mtime_ns, got["first"].st_ino)


@pytest.mark.parametrize("argv, env, says", [
    (["eval", "--coordinator", "127.0.0.1:1234", "--process-id", "0"], {},
     "given without --num-processes (or BATCHNAV_NUM_PROCESSES)"),
    (["eval", "--num-processes", "2", "--process-id", "1"], {}, "without --coordinator"),
    (["sweep", "--grid", "r_safe=0.3,0.4", "--coordinator", "127.0.0.1:1234", "--num-processes", "2",
      "--process-id", "2"], {}, "--process-id=2: must be in 0 .. 1"),
    (["leaderboard", "--coordinator", "node0", "--num-processes", "2", "--process-id", "0"], {},
     "--coordinator=node0: expected HOST:PORT"),
    (["eval", "--coordinator", "127.0.0.1:99999", "--num-processes", "2", "--process-id", "0"], {},
     "expected HOST:PORT"),
    (["eval"], {"BATCHNAV_NUM_PROCESSES": "two", "BATCHNAV_PROCESS_ID": "0"},
     "BATCHNAV_NUM_PROCESSES=two: expected an integer"),
    (["eval", "--process-id", "1"], {"BATCHNAV_NUM_PROCESSES": "2"},
     "without --coordinator (or BATCHNAV_COORDINATOR)"),
])
def test_incomplete_setup_is_one_line(argv, env, says, tmp_path, monkeypatch, capsys):
  for k in list(os.environ):
    if k.startswith(LAUNCHERS):
      monkeypatch.delenv(k)
  for k, v in env.items():
    monkeypatch.setenv(k, v)
  assert cli.main(argv + ["--out", str(tmp_path / "r")]) == 2
  err = capsys.readouterr().err
  assert err.startswith("batchnav: error: ") and err.count("\n") == 1 and says in err, err
  assert not (tmp_path / "r").exists()


def test_unreachable_coordinator_is_one_line(tmp_path, monkeypatch, capsys):
  """A process other than 0 waits --init-timeout for the coordinator, then
  says so (before JAX starts, which would end the process without a line)."""
  monkeypatch.setenv("XLA_FLAGS", os.environ.get("XLA_FLAGS", ""))   # as it was, whatever happens
  argv = ["eval", "--coordinator", f"127.0.0.1:{_port()}", "--num-processes", "2", "--process-id", "1",
          "--init-timeout", "1", "--out", str(tmp_path / "r")]
  assert cli.main(argv) == 2
  err = capsys.readouterr().err
  assert err.startswith("batchnav: error: coordinator 127.0.0.1:") and err.count("\n") == 1, err
  assert "nothing answers there within --init-timeout=1 s" in err
  assert not (tmp_path / "r").exists()


def test_taken_port_is_one_line(tmp_path, monkeypatch, capsys):
  """Process 0 finds the coordinator's port taken (JAX's service would crash)."""
  monkeypatch.setenv("XLA_FLAGS", os.environ.get("XLA_FLAGS", ""))
  with socket.socket() as s:
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    s.bind(("0.0.0.0", 0))
    s.listen(1)
    port = s.getsockname()[1]
    argv = ["sweep", "--grid", "r_safe=0.3,0.4", "--coordinator", f"localhost:{port}", "--num-processes",
            "2", "--process-id", "0", "--out", str(tmp_path / "r")]
    assert cli.main(argv) == 2
  err = capsys.readouterr().err
  assert err == (f"batchnav: error: coordinator localhost:{port}: port {port} is taken on this host "
                 "(Address already in use); choose another for every process\n"), err
  assert not (tmp_path / "r").exists()


def test_no_launcher_is_one_line(tmp_path):
  """--distributed auto with no cluster launcher (a fresh process: JAX
  refuses jax.distributed once its backend runs, as it does in this one)."""
  p = subprocess.run([sys.executable, "-m", "eval.cli", "eval", "--distributed", "auto", "--out",
                      str(tmp_path / "r")], cwd=ROOT, env=_env(), capture_output=True, text=True,
                     timeout=120)
  assert p.returncode == 2 and p.stderr.count("\n") == 1, p.stderr
  assert p.stderr.startswith("batchnav: error: --distributed auto: no cluster launcher detected")
  assert not (tmp_path / "r").exists()
