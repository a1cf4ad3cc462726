"""Sweeps: grid parsing, equality with separate evaluations, kill -9 and resume,
refusal to resume a different sweep, and the compare command."""
import json
import os
import random
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from eval import cli
from eval.stats import compare
from eval.pipeline import evaluation
from eval.output import results
from eval.pipeline import sweep
from eval.pipeline import spec as config_lib
from mjx_env.struct import ConfigError

# The sweep machinery is backend-independent; the planar backend keeps the
# compiles (one per process in the kill test) short.
SHORT = ["time_limit=3", "env.backend=planar"]
N = 4


@pytest.mark.parametrize("grid,msg", [
    (["r_safe="], "empty axis"),
    (["r_safe=0.3:0.7"], "lo:hi:n"),
    (["r_safe=0.3:0.7:0"], "positive integer"),
    (["r_safe=0.3,,0.5"], "empty value"),
    (["r_safe=a,b"], "r_safe"),
    (["nope=1,2"], "nope"),
    (["physics_dt=0.01,0.005"], "static"),
    (["r_safe=0.3,0.3"], "repeated"),
    (["r_safe=0.3,0.5", "r_safe=0.4,0.6"], "twice"),
    (["r_stop=0.1,0.6"], "r_stop"),          # a cell violating r_stop < r_safe
    ([], "at least one axis"),
])
def test_bad_grids(grid, msg):
  with pytest.raises(ConfigError, match=msg):
    sweep.build("clutter", "state_machine", None, SHORT, grid)


def test_bad_grid_cli_exit_2(tmp_path, capsys):
  rc = cli.main(["sweep", "--grid", "r_safe=", "--out", str(tmp_path / "s"), "--quiet"])
  err = capsys.readouterr().err.strip()
  assert rc == 2 and len(err.splitlines()) == 1 and "r_safe" in err


def test_axis_values():
  sw = sweep.build("clutter", "state_machine", None, SHORT, ["r_safe=0.3:0.7:5", "beta=0,0.2,0.4"])
  assert sw.axes[0].values == pytest.approx((0.3, 0.4, 0.5, 0.6, 0.7))
  assert len(sw.cells) == 15 and sw.values[1] == (0.3, 0.2)
  assert sw.cells[1].params.r_safe == 0.3 and sw.cells[1].params.beta == 0.2


@pytest.fixture(scope="module")
def small_sweep(tmp_path_factory):
  out = str(tmp_path_factory.mktemp("sweep"))
  sw = sweep.build("clutter", "state_machine", None, SHORT, ["r_safe=0.3,0.6", "beta=0,0.4"])
  s = sweep.run(sw, N, 5, out, progress=False)
  return sw, s, out


def test_sweep_equals_separate_evals(small_sweep):
  """Each 2 x 2 cell equals an `eval` of the same parameters, episode by episode."""
  sw, s, out = small_sweep
  table = results.read_parquet(os.path.join(out, "sweep.parquet"))
  assert len(table["cell"]) == 4 * N
  for i, values in enumerate(sw.values):
    sets = SHORT + [f"r_safe={values[0]}", f"beta={values[1]}"]
    ev = evaluation.evaluate(num_episodes=N, seed=5, sets=sets)
    rows = table["cell"] == i
    for col in ("outcome", "path_length_m", "min_clearance_m", "duration_s", "collisions"):
      np.testing.assert_array_equal(table[col][rows], ev.episodes[col], err_msg=f"cell {i} {col}")
    assert s["cells"][i]["outcomes"]["success"]["count"] == ev.summary["outcomes"]["success"]["count"]


def test_scenario_and_env_axes(tmp_path):
  """Scenario and environment floats are grid axes too, in the same program."""
  sw = sweep.build("clutter", "state_machine", None, SHORT,
                   ["scenario.min_gap=0,0.4", "env.lidar_sigma_abs=0,0.05"])
  s = sweep.run(sw, 2, 1, str(tmp_path), progress=False)
  assert [c["values"] for c in s["cells"]][3] == {"scenario.min_gap": 0.4, "env.lidar_sigma_abs": 0.05}
  table = results.read_parquet(os.path.join(str(tmp_path), "sweep.parquet"))
  # A different min_gap draws different obstacle positions on the same keys.
  a = [results.read_json(os.path.join(sweep.cell_dir(str(tmp_path), i), "summary.json"))
       for i in (0, 2)]
  assert a[0]["config"]["scenario"]["min_gap"] == 0.0 and a[1]["config"]["scenario"]["min_gap"] == 0.4
  assert len(table["cell"]) == 8


def test_compare_on_sweep_cells(small_sweep, capsys):
  sw, s, out = small_sweep
  a, b = sweep.cell_dir(out, 0), sweep.cell_dir(out, 3)
  c = compare.compare(a, b)
  for name, d in c["outcomes"].items():
    assert d["both"] + d["only_a"] + d["only_b"] + d["neither"] == N
  assert cli.main(["compare", a, b]) == 0
  assert "McNemar" in capsys.readouterr().out


def test_compare_counts_what_differs_episode_by_episode(small_sweep, capsys):
  """A run against itself is identical in every column; two cells differ
  where, and by as much as, their tables do."""
  sw, s, out = small_sweep
  a, b = sweep.cell_dir(out, 0), sweep.cell_dir(out, 3)
  same = compare.compare(a, a)["agreement"]
  assert same["identical_episodes"] == N and same["differing"] == {} and same["columns"] > 20
  ag = compare.compare(a, b)["agreement"]
  ea, eb = compare.load(a)[1], compare.load(b)[1]
  moved = np.asarray(ea["path_length_m"]) != np.asarray(eb["path_length_m"])
  assert moved.any(), "cells r_safe 0.3/beta 0 and r_safe 0.6/beta 0.4 should not drive the same paths"
  assert ag["differing"]["path_length_m"]["episodes"] == int(moved.sum())
  assert ag["differing"]["path_length_m"]["max_abs_difference"] == pytest.approx(
      float(np.abs(np.asarray(ea["path_length_m"]) - np.asarray(eb["path_length_m"])).max()))
  assert "episode" not in ag["differing"] and ag["identical_episodes"] <= N - int(moved.sum())
  assert cli.main(["compare", a, a]) == 0
  assert f"identical in all {same['columns']} columns: {N} of {N} episodes" in capsys.readouterr().out


def test_compare_refuses_different_worlds(tmp_path, capsys):
  a, b = str(tmp_path / "a"), str(tmp_path / "b")
  base = ["eval", "--num-episodes", str(N), "--no-plots", "--quiet", "--set", SHORT[0], "--set", SHORT[1]]
  assert cli.main(base + ["--seed", "1", "--out", a]) == 0
  assert cli.main(base + ["--seed", "2", "--out", b]) == 0
  assert cli.main(["compare", a, b]) == 2
  assert "seed" in capsys.readouterr().err


def test_refuses_to_resume_a_different_sweep(small_sweep):
  sw, s, out = small_sweep
  other = sweep.build("clutter", "state_machine", None, SHORT, ["r_safe=0.3,0.6", "beta=0,0.4"])
  with pytest.raises(ConfigError, match="seed"):
    sweep.run(other, N, 6, out, progress=False)
  with pytest.raises(ConfigError, match="num_episodes"):
    sweep.run(other, N + 1, 5, out, progress=False)
  other = sweep.build("clutter", "state_machine", None, SHORT, ["r_safe=0.3,0.5", "beta=0,0.4"])
  with pytest.raises(ConfigError, match="grid"):
    sweep.run(other, N, 5, out, progress=False)
  # a manifest written before a field existed: its default matches, a changed value does not
  path = os.path.join(out, sweep.MANIFEST)
  keep = open(path).read()
  try:
    man = json.loads(keep)
    man["base_config"]["env"].pop("lidar_chunk")
    man["base_config"]["env"].pop("time_limit")             # SHORT sets it: not the default
    with open(path, "w") as f:
      json.dump(man, f)
    with pytest.raises(ConfigError, match="base_config"):
      sweep.run(sw, N, 5, out, progress=False)
    man["base_config"]["env"]["time_limit"] = json.loads(keep)["base_config"]["env"]["time_limit"]
    with open(path, "w") as f:
      json.dump(man, f)
    sweep._check_resume(out, sweep.manifest(sw, N, 5), sw.base)
  finally:
    with open(path, "w") as f:
      f.write(keep)


def test_kill_and_resume(tmp_path):
  """kill -9, then Ctrl-C (SIGINT), each inside a run's work (at a random
  moment of the cell after the one it has just written: its compute or its
  write), then finish (in this process): same results as an uninterrupted
  run, no cell lost or duplicated. The Ctrl-C ends the run with one line
  saying the same command resumes it, exit status 130, no traceback.
  A run spends ~10 s starting (imports, programs read from the cache) and
  ~0.06 s a cell here, so a kill timed from the launch would land in the
  start-up; it is timed from the run's last written cell instead. Twelve
  cells leave room on a loaded machine that sees a written cell late.
  The child restores Python's Ctrl-C handler first: a suite started as a
  background job of a shell inherits SIGINT ignored, and Python leaves an
  ignored SIGINT ignored, so the Ctrl-C would never reach the run (as a
  shell's background job should not see the terminal's Ctrl-C either)."""
  env = dict(os.environ, JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0")  # cache dir: conftest
  args = ["sweep", "--grid", "r_safe=0.3,0.45,0.6", "--grid", "beta=0,0.2,0.4,0.6", "--num-episodes", str(N),
          "--seed", "9", "--set", SHORT[0], "--set", SHORT[1], "--max-worlds", str(N), "--no-plots", "--quiet"]
  argv = [sys.executable, "-c", "import signal; signal.signal(signal.SIGINT, signal.default_int_handler); "
          "from eval.cli import entry; entry()", *args]
  ref = str(tmp_path / "ref")
  assert cli.main(args + ["--out", ref]) == 0   # in this process: compiles and fills the cache
  out = str(tmp_path / "killed")
  rng = random.Random(0)
  done = []
  CELLS = 12

  def written() -> int:
    return sum(sweep.cell_done(out, i) for i in range(CELLS))

  for sig in (signal.SIGKILL, signal.SIGINT):
    before = written()
    p = subprocess.Popen(argv + ["--out", out], env=env, stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, text=True)
    end = time.monotonic() + 600
    while written() == before and p.poll() is None:
      assert time.monotonic() < end, "no cell written"
      time.sleep(0.01)
    time.sleep(rng.uniform(0.0, 0.03))   # within the next cell
    assert p.poll() is None, "the run ended before the kill"
    p.send_signal(sig)
    err = p.communicate(timeout=600)[1]
    if sig == signal.SIGINT:
      assert p.returncode == 130 and "Traceback" not in err, err
      assert err.strip().splitlines()[-1] == "batchnav: interrupted (the same command resumes it)", err
    done.append(written())
  assert 1 <= done[0] < done[1] < CELLS   # the resumed run went on; cells were left for the last
  assert not os.path.exists(os.path.join(out, "sweep.json"))
  # The resume that finishes it runs here, on the reference's compiled program:
  # what it reads of the killed runs is on disk.
  assert cli.main(args + ["--out", out]) == 0
  a = results.read_parquet(os.path.join(ref, "sweep.parquet"))
  b = results.read_parquet(os.path.join(out, "sweep.parquet"))
  assert sorted(a) == sorted(b)
  for k in a:
    x, y = np.asarray(a[k]), np.asarray(b[k])
    if x.dtype.kind == "f":
      np.testing.assert_array_equal(x, y)
    else:
      assert list(x) == list(y), k
  assert len(b["cell"]) == CELLS * N and sorted(set(b["cell"])) == list(range(CELLS))
  leftovers = [f for _, _, fs in os.walk(out) for f in fs if f.endswith(".tmp")]
  # A kill mid-write may leave a temporary file behind; it is never read.
  assert all(f.startswith(".") for f in leftovers)
