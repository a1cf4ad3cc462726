"""eval/pipeline/program_cache.py: a program kept on disk is read, not
traced, by a later process; what it computes is what the traced program
computes, bit for bit; its key changes with anything the trace depends on
(a user's map's bytes included) and holds across processes; a torn file is
traced again; programs batchnav cannot fingerprint (a user's controller
file, a robot MJCF of the user's, host callbacks) are not kept."""
import json
import os
import shutil
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pyarrow.parquet as pq
import pytest

import policies
from eval.pipeline import evaluation, program_cache
from eval.pipeline import spec as spec_lib

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SMALL = ["--num-episodes", "2", "--set", "env.backend=planar", "--set", "env.time_limit=5", "--no-plots", "--quiet"]


@pytest.fixture
def kept(tmp_path):
  d = tmp_path / "programs"
  program_cache.set_dir(str(d))
  yield d
  program_cache.set_dir(None)


def _args(n=4):
  return ({"a": jnp.float32(2.0), "b": (jnp.arange(n, dtype=jnp.int32),)}, jnp.arange(n, dtype=jnp.float32))


def test_a_kept_program_is_read_not_traced(kept):
  traces = []

  @jax.jit
  def f(cfg, x):
    traces.append("f")
    return {"y": x * cfg["a"] + cfg["b"][0], "n": jnp.sum(x)}

  @jax.jit
  def g(cfg, x):   # another process's function of the same recipe: must not be traced
    traces.append("g")
    return {"y": x, "n": jnp.sum(x) + 1}

  args = _args()
  p1 = program_cache.compiled(f, args, ["test", 1])
  assert traces == ["f"] and len(list(kept.iterdir())) == 1
  p2 = program_cache.compiled(g, args, ["test", 1])
  assert traces == ["f"]                       # read from the file
  want = f(*args)
  for p in (p1, p2):
    out = p(*args)
    assert set(out) == {"y", "n"}
    np.testing.assert_array_equal(out["y"], want["y"])
    assert float(out["n"]) == float(want["n"])
  assert program_cache.output_shapes(args, ["test", 1])["y"].shape == (4,)
  assert program_cache.output_shapes(args, ["test", 2]) is None   # nothing kept under another recipe


def test_a_command_s_programs_are_compiled_ahead_from_its_hint(kept, monkeypatch):
  """What `batchnav` does for a command it ran before (eval/launch.py): the
  programs it compiled are listed under its arguments' hint, read back
  without a device, compiled ahead, and handed to `compiled` as they are,
  with the same results; another command's arguments have no hint."""
  monkeypatch.setattr(program_cache, "_USED", [])
  monkeypatch.setattr(program_cache, "_LOADING", {})

  @jax.jit
  def f(cfg, x):
    return {"y": x * cfg["a"] + cfg["b"][0], "n": jnp.sum(x)}

  args = _args()
  want = program_cache.compiled(f, args, ["hint", 1])(*args)
  argv = ["eval", "--num-episodes", "4"]
  program_cache.write_hint(argv)
  hint = program_cache.hint_path(argv)
  written = os.stat(hint).st_mtime_ns
  program_cache.write_hint(argv)               # the same programs again: the file is left as it is
  assert os.stat(hint).st_mtime_ns == written
  assert program_cache.read_hint(["eval", "--num-episodes", "5"]) == []
  programs = program_cache.read_hint(argv)
  assert [p for p, _ in programs] == program_cache._USED and len(programs) == 1
  assert program_cache.preload(programs) == [programs[0][0]]
  ahead = program_cache._LOADING[programs[0][0]].result()
  p = program_cache.compiled(f, args, ["hint", 1])
  assert p._compiled is ahead                  # taken, not compiled again
  got = p(*args)
  np.testing.assert_array_equal(got["y"], want["y"])
  assert float(got["n"]) == float(want["n"])


def test_the_key_follows_what_the_trace_depends_on():
  args = _args()
  k = program_cache.key(["r"], args)
  assert program_cache.key(["r"], _args()) == k
  assert program_cache.key(["other"], args) != k                        # what built the function
  assert program_cache.key(["r"], _args(5)) != k                        # a shape
  cfg, x = args
  assert program_cache.key(["r"], (cfg, x.astype(jnp.int32))) != k      # a dtype
  assert program_cache.key(["r"], ({**cfg, "a": 2.0}, x)) != k          # a weak type (a Python float)
  assert program_cache.key(["r"], ({"a": cfg["a"], "c": cfg["b"]}, x)) != k   # the argument tree


def test_the_key_holds_across_processes():
  """An evaluation's prelude key, here and in a fresh interpreter: nothing
  in it is an address or a process's own state."""
  spec = spec_lib.resolve("clutter", "state_machine", None, {"env.backend": "planar"})
  from eval.pipeline import rollout
  args = (rollout.episode_keys(0, np.arange(8)), jnp.arange(8, dtype=jnp.int32), spec.scenario_config)
  here = program_cache.key(program_cache.evaluation_recipe("prelude", spec), args)
  code = ("import numpy as np, jax.numpy as jnp; from eval.pipeline import program_cache, rollout; "
          "from eval.pipeline import spec as s; "
          "sp = s.resolve('clutter', 'state_machine', None, {'env.backend': 'planar'}); "
          "a = (rollout.episode_keys(0, np.arange(8)), jnp.arange(8, dtype=jnp.int32), sp.scenario_config); "
          "print(program_cache.key(program_cache.evaluation_recipe('prelude', sp), a))")
  r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
  assert r.returncode == 0, r.stderr[-2000:]
  assert r.stdout.split()[-1] == here


def test_a_torn_file_is_traced_again_and_replaced(kept):
  traces = []

  @jax.jit
  def f(cfg, x):
    traces.append(1)
    return x * cfg["a"]

  args = _args()
  kept.mkdir()
  path = kept / (program_cache.key(["torn"], args) + ".exported")
  path.write_bytes(b"not a program")
  p = program_cache.compiled(f, args, ["torn"])
  assert traces == [1]
  np.testing.assert_array_equal(p(*args), f(*args))
  assert path.stat().st_size > 100 and program_cache.output_shapes(args, ["torn"]).shape == (4,)


def test_a_host_callback_is_not_kept(kept):
  @jax.jit
  def f(cfg, x):
    return jax.pure_callback(lambda v: np.asarray(v) * 2, jax.ShapeDtypeStruct(x.shape, x.dtype), x)

  assert program_cache.compiled(f, _args(), ["host"]) is None   # the caller compiles it itself
  assert not kept.exists() or not list(kept.iterdir())


def test_only_what_batchnav_can_fingerprint_is_kept(tmp_path):
  for name in ("state_machine", "dwa", "subsumption(state_machine)", "ppo:assets/policies/ppo_clutter"):
    assert program_cache.cacheable_policy(name), name
  user = "docs/examples/follow_the_gap.py:POLICY"
  policies.get(os.path.join(ROOT, user))      # registered under its spelling, its code the user's
  assert not program_cache.cacheable_policy(os.path.join(ROOT, user))
  shutil.copytree(os.path.join(ROOT, "assets", "policies", "ppo_clutter"), tmp_path / "ppo")
  assert not program_cache.cacheable_policy(f"ppo:{tmp_path / 'ppo'}")
  spec = spec_lib.resolve("map", "state_machine", None, {"scenario.map": "turtlebot3_world"})
  assert program_cache.evaluation_recipe("runner", spec) is not None
  maps = os.path.join(ROOT, "assets", "maps", "turtlebot3_world")
  for f in os.listdir(maps):
    shutil.copy(os.path.join(maps, f), tmp_path / f)
  yaml = next(f for f in os.listdir(maps) if f.endswith(".yaml"))
  spec = spec_lib.resolve("map", "state_machine", None, {"scenario.map": str(tmp_path / yaml)})
  mine = program_cache.evaluation_recipe("prelude", spec)   # a user's map: its bytes are in the key
  assert mine is not None and mine[-1][0][1]
  pgm = next(f for f in os.listdir(maps) if f.endswith(".pgm"))
  img = bytearray((tmp_path / pgm).read_bytes())
  img[-1] ^= 0xFF                                           # the same path, another map
  (tmp_path / pgm).write_bytes(bytes(img))
  assert program_cache.evaluation_recipe("prelude", spec) != mine
  shutil.copy(os.path.join(ROOT, "assets", "turtlebot3_burger.xml"), tmp_path / "robot.xml")
  spec = spec_lib.resolve("clutter", "state_machine", None, {"env.robot_asset": str(tmp_path / "robot.xml")})
  assert program_cache.evaluation_recipe("prelude", spec) is None   # an MJCF may include other files


def _eval(out, cache):
  env = dict(os.environ, BATCHNAV_COMPILE_CACHE=str(cache))
  env.pop("BATCHNAV_PROGRAM_CACHE", None)   # (the suite's conftest turns it off for every other test)
  r = subprocess.run([sys.executable, "-m", "eval.cli", "eval", *SMALL, "--out", str(out)], cwd=ROOT, env=env,
                     capture_output=True, text=True, timeout=900)
  assert r.returncode == 0, r.stderr[-3000:]
  return pq.read_table(out / "episodes.parquet").to_pydict()


def test_a_warm_eval_reads_every_program_and_writes_the_same_records(tmp_path):
  """Two identical `batchnav eval` processes on one cache: the second finds
  every program the first kept (no file is written again) and writes the
  same records, which are also those of the programs traced in this process."""
  cache = tmp_path / "cache"
  cold = _eval(tmp_path / "a", cache)
  kept = {p.name: p.stat().st_mtime_ns for p in (cache / "programs").iterdir() if p.is_file()}
  assert len(kept) == 3, kept                  # prelude, rollout, shortest paths
  hints = list((cache / "programs" / "hints").iterdir())   # what the next identical command compiles ahead
  assert len(hints) == 1 and sorted(json.loads(hints[0].read_text())["programs"]) == sorted(kept)
  warm = _eval(tmp_path / "b", cache)
  assert {p.name: p.stat().st_mtime_ns for p in (cache / "programs").iterdir() if p.is_file()} == kept
  summary = json.loads((tmp_path / "b" / "summary.json").read_text())
  assert summary["timing"]["first_rollout_at_s"] > 0
  # where the warm start went, in the order the process reached each mark
  marks = summary["timing"]["marks"]
  assert list(marks) == sorted(marks, key=marks.get) and marks["first_rollout_at_s"] > 0
  assert {"device_thread_at_s", "main_at_s", "backend_ready_at_s",   # (no hint: another --out)
          "run_episodes_at_s", "programs_at_s"} <= set(marks), marks
  assert marks["main_at_s"] <= marks["run_episodes_at_s"] <= marks["programs_at_s"] <= marks["first_rollout_at_s"]
  rec, _ = evaluation.run_episodes(spec_lib.resolve("clutter", "state_machine", None,
                                                    {"env.backend": "planar", "env.time_limit": "5"}),
                                   np.arange(2), 0)
  for col in ("outcome", "duration_s", "path_length_m", "min_clearance_m", "shortest_path_m"):
    assert cold[col] == warm[col], col
    np.testing.assert_array_equal(np.asarray(cold[col]), np.asarray(rec[col]), err_msg=col)


def test_sweep_and_tune_keep_their_programs(kept, tmp_path):
  """`batchnav sweep` and `batchnav tune` with programs kept: both run and
  write their programs, and a sweep cell's records (its grid program read
  through the exported module) are the evaluation's of that cell."""
  from eval import cli
  base = ["--scenario", "clutter", "--policy", "state_machine", "--set", "env.backend=planar",
          "--set", "env.time_limit=5", "--quiet"]
  assert cli.main(["sweep", *base, "--grid", "policy.r_safe=0.3:0.7:2", "--num-episodes", "2",
                   "--out", str(tmp_path / "sw")]) == 0
  n_sweep = len(list(kept.iterdir()))
  assert n_sweep >= 2                          # the grid runner and the prelude at least
  cells = pq.read_table(tmp_path / "sw" / "sweep.parquet").to_pydict()
  spec = spec_lib.resolve("clutter", "state_machine", None,
                          {"env.backend": "planar", "env.time_limit": "5", "policy.r_safe": "0.7"})
  rec, _ = evaluation.run_episodes(spec, np.arange(2), 0, solvable=False)
  last = [i for i, r in enumerate(cells["policy.r_safe"]) if abs(r - 0.7) < 1e-6]
  for col in ("outcome", "duration_s", "path_length_m", "min_clearance_m"):
    np.testing.assert_array_equal(np.asarray(cells[col])[last], np.asarray(rec[col]), err_msg=col)
  assert cli.main(["tune", *base[:-1], "--param", "r_safe=0.3:1.0", "--generations", "2", "--population", "2",
                   "--episodes-per-candidate", "2", "--held-out", "2", "--held-out-every", "0",
                   "--out", str(tmp_path / "tu")]) == 0
  assert len(list(kept.iterdir())) > n_sweep   # tune's grid program (K = 2 worlds) joins them
