"""Your own controller (docs/your_controller.md): loading FILE.py:NAME and
module:NAME, one-line errors for bad controllers before any rollout, --set and
--grid on a loaded policy's params, host-side controllers (policies/host.py).
The page's commands run in tests/test_docs_commands.py."""
from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import re
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import policies
from eval import cli
from eval.pipeline import rollout
from eval.pipeline import spec as spec_lib
from mjx_env import robots
from mjx_env.env import NUMERICAL_FAILURE, EnvConfig, NavEnv, Observation
from mjx_env.sensors import LaserScan
from mjx_env.struct import ConfigError
from policies import checks, host, loading

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CHEAP = ["--set", "env.backend=planar", "--set", "env.time_limit=5"]

GOOD = '''
from __future__ import annotations
import jax.numpy as jnp
from mjx_env import struct
from policies.base import Policy, twist

@struct.dataclass
class Params:
  speed: float = struct.param(0.1, lo=0.0, hi=1.0, doc="forward speed [m/s]")
  turn: float = struct.param(0.0, lo=-3.0, hi=3.0, doc="turn rate [rad/s]")

def default_params(robot):
  return Params()

def init(params):
  return jnp.zeros((), jnp.int32)

def act(params, memory, obs):
  return twist(params.speed, params.turn), memory + 1

POLICY = Policy(name="straight", params_cls=Params, default_params=default_params, init=init, act=act)

def make():
  return POLICY

NUMBER = 3
'''


def _write(tmp_path, name, text):
  p = tmp_path / name
  p.write_text(text)
  return str(p)


def test_load_from_file_registers_under_spelling(tmp_path):
  path = _write(tmp_path, "straight.py", GOOD)
  name = f"{path}:POLICY"
  pol = policies.get(name)
  assert pol.name == name and pol.trace_check
  assert policies.get(name) is pol                     # registered: no second import
  prov = loading.provenance(name)
  assert prov == {"source": "file", "path": os.path.abspath(path), "attribute": "POLICY",
                  "sha256": hashlib.sha256(open(path, "rb").read()).hexdigest()}
  assert loading.provenance("state_machine") is None
  assert loading.provenance(f"subsumption({name})") == prov
  assert not policies.get("state_machine").trace_check
  spec = spec_lib.resolve("clutter", name, sets=["env.backend=planar", "policy.speed=0.2"])
  assert spec.policy == name and spec.params.speed == 0.2


SUMS = GOOD.replace("""def act(params, memory, obs):
  return twist(params.speed, params.turn), memory + 1""", """import jax
from policies import fixed_sum
MODE = "MODE_HERE"

def act(params, memory, obs):
  r = jnp.minimum(obs.scan.ranges, 3.5)
  if MODE == "sum":
    w = jnp.sum(r) * 1e-3
  elif MODE == "dot_in_cond":     # inside a lax.cond: found in the sub-jaxpr
    w = jax.lax.cond(obs.time > 1.0, lambda: jnp.dot(r[:3], obs.odom), lambda: 0.0)
  else:                            # fixed_sum, and sums the order of which cannot matter
    w = fixed_sum(r) * 1e-3 + jnp.sum(obs.goal) + jnp.sum(r < 1.0)
  return twist(params.speed, w), memory + 1""")


@pytest.mark.parametrize("mode, flagged", [("sum", "over 360 values; 1 such sum"),
                                           ("dot_in_cond", "over 3 values; 1 such sum"), ("fixed", None)])
def test_a_float_sum_in_an_order_xla_picks_is_a_warning(tmp_path, mode, flagged):
  """A loaded controller that adds more than two floats with jnp.sum / mean /
  dot (XLA orders them by the batch's shape: the record may depend on
  --batch-size) gets one line in the run's warnings; fixed_sum, a sum of two
  and an integer count do not. Found by make_jaxpr, no compile."""
  from eval.pipeline import evaluation
  name = _write(tmp_path, f"sums_{mode}.py", SUMS.replace("MODE_HERE", mode)) + ":POLICY"
  spec = spec_lib.resolve("clutter", name, sets=["env.backend=planar"])
  line = checks.order_dependent_sums(policies.get(name), spec.params, robots.get(spec.robot))
  if flagged is None:
    assert line is None
  else:
    assert line.startswith(f"policy={name}: act adds up floats in an order XLA chooses") and flagged in line
    assert "policies.fixed_sum" in line
  rec = {k: np.zeros(2) for k in ("start_x", "start_y")} | {"goal_x": np.full(2, 2.0), "goal_y": np.zeros(2),
                                                            "num_obstacles": np.full(2, 9)}
  assert (line in evaluation.warnings(spec, rec)) if line else not evaluation.warnings(spec, rec)


def test_load_from_module_and_factory(tmp_path, monkeypatch):
  _write(tmp_path, "userpol_mod_x1.py", GOOD)
  monkeypatch.syspath_prepend(str(tmp_path))
  pol = policies.get("userpol_mod_x1:make")            # a zero-argument function returning a Policy
  assert pol.name == "userpol_mod_x1:make"
  prov = loading.provenance("userpol_mod_x1:make")
  assert prov["source"] == "module" and prov["module"] == "userpol_mod_x1" and prov["attribute"] == "make"
  assert prov["sha256"] == hashlib.sha256((tmp_path / "userpol_mod_x1.py").read_bytes()).hexdigest()
  with pytest.raises(ConfigError, match=r"^policy=userpol_no_such_zz:P: no module named 'userpol_no_such_zz'"):
    policies.get("userpol_no_such_zz:P")


BAD = {
    "missing_file": (None, "POLICY", r"no such file"),
    "import_error": (GOOD + "\nfoo\n", "POLICY", r"cannot import .*\(NameError: name 'foo' is not defined\)"),
    "no_name": (GOOD, "NOPE", r"has no attribute 'NOPE'; Policy objects there: POLICY"),
    "not_policy": (GOOD, "NUMBER", r"NUMBER is a int, not a policies.base.Policy"),
    "factory_not_policy": (GOOD + "\ndef bad():\n  return 3\n", "bad", r"bad\(\) returned int"),
    "plain_dataclass": (GOOD.replace("@struct.dataclass", "import dataclasses\n@dataclasses.dataclass(frozen=True)"),
                        "POLICY", r"plain dataclass, not a JAX pytree"),
    "string_leaf": (GOOD.replace('  turn: float', '  mode: str = struct.param("fast")\n  turn: float'),
                    "POLICY", r"policy.mode='fast': not a number"),
    "twist_shape": (GOOD.replace("twist(params.speed, params.turn)", "jnp.zeros(3)"),
                    "POLICY", r"twist must be float32\[2\] \(v, w\), got float32\[3\]"),
    "twist_dtype": (GOOD.replace("twist(params.speed, params.turn)", "jnp.zeros(2, jnp.int32)"),
                    "POLICY", r"got int32\[2\]"),
    "memory_dtype": (GOOD.replace("memory + 1", "memory + 1.5"), "POLICY",
                     r"memory is float32\[\], init's is int32\[\]"),
    "untraceable": (GOOD.replace("  return twist(params.speed",
                                 "  if obs.time > 1.0:\n    return twist(0.0, 0.0), memory\n  return twist(params.speed"),
                    "POLICY", r"act cannot be traced by JAX at untraceable.py:\d+ \(TracerBoolConversionError"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_controller_is_one_line(tmp_path, case):
  text, attr, pattern = BAD[case]
  path = str(tmp_path / f"{case}.py") if text is None else _write(tmp_path, f"{case}.py", text)
  with pytest.raises(ConfigError) as e:
    spec_lib.resolve("clutter", f"{path}:{attr}", sets=["env.backend=planar"])
  msg = str(e.value)
  assert "\n" not in msg and re.search(pattern, msg), msg


def test_bad_controller_cli_exit_2(tmp_path, capsys):
  path = _write(tmp_path, "cli_bad.py", BAD["twist_shape"][0])
  rc = cli.main(["eval", "--policy", f"{path}:POLICY", "--num-episodes", "2", "--out",
                 str(tmp_path / "out"), *CHEAP])
  err = capsys.readouterr().err
  assert rc == 2
  assert err.count("\n") == 1 and err.startswith("batchnav: error: policy=") and "float32[3]" in err
  assert not (tmp_path / "out" / "summary.json").exists()


def test_builtins_skip_the_trace(monkeypatch):
  def boom(*a, **k):
    raise AssertionError("built-in policies must not be traced at resolution")
  monkeypatch.setattr(checks, "check_traceable", boom)
  spec_lib.resolve("clutter", "state_machine", sets=["env.backend=planar"])


def test_abstract_observation_matches_env():
  env = NavEnv("clutter", None, EnvConfig(backend="planar"))
  obs = jax.eval_shape(env.reset, jax.random.PRNGKey(0)).pipeline_state.observation
  ab = checks.abstract_observation(env.robot)
  sd = lambda t: jax.tree.map(lambda x: (x.shape, jnp.dtype(x.dtype)), t)
  assert jax.tree.structure(obs) == jax.tree.structure(ab)   # same static scan layout too
  assert sd(obs) == sd(ab)


def test_set_and_sweep_on_loaded_params(tmp_path, capsys):
  path = _write(tmp_path, "straight_cli.py", GOOD)
  out = tmp_path / "sweep"
  rc = cli.main(["sweep", "--policy", f"{path}:POLICY", "--grid", "policy.speed=0.05,0.2",
                 "--set", "policy.turn=0.5", "--num-episodes", "2", "--out", str(out), "--no-plots",
                 "--quiet", *CHEAP])
  assert rc == 0, capsys.readouterr().err
  from eval.output import results
  rows = results.read_parquet(str(out / "sweep.parquet"))
  speed = np.asarray(rows["policy.speed"], float)
  length = np.asarray(rows["path_length_m"], float)
  assert sorted(set(speed.tolist())) == [0.05, 0.2]
  # Constant twist for 5 s: the path is about speed * 5 m (arc, no obstacle within 1 m of the start).
  assert np.all(length[speed == 0.2] > 2.5 * length[speed == 0.05])
  cell = json.load(open(out / "cells" / "cell_0000" / "summary.json"))
  assert cell["policy"] == f"{path}:POLICY"
  assert json.dumps(cell).count('"turn": 0.5') >= 1


# ---------------------------------------------------------------- host-side controllers


def _host_example():
  sys.path.insert(0, os.path.join(ROOT, "docs", "examples"))
  try:
    import host_controller
  finally:
    sys.path.pop(0)
  return host_controller


def _random_obs(key, robot, n):
  k = jax.random.split(key, 4)
  R = robot.lidar.num_rays
  r = jax.random.uniform(k[0], (n, R), minval=0.15, maxval=4.0)
  r = jnp.where(r > robot.lidar.range_max, jnp.inf, r)
  scan = LaserScan(ranges=r, angle_min=robot.lidar.angle_min, angle_increment=robot.lidar.angle_increment,
                   range_min=robot.lidar.range_min, range_max=robot.lidar.range_max)
  odom = jax.random.uniform(k[1], (n, 3), minval=-2.0, maxval=2.0)
  goal = jax.random.uniform(k[2], (n, 2), minval=-3.0, maxval=3.0)
  z = jnp.zeros((n,))
  obs = Observation(scan=scan, ranges=jnp.zeros((n, 0)), imu_yaw=odom[:, 2], odom=odom, odom_distance=z,
                    goal=goal, twist=jnp.zeros((n, 2)), time=z)
  given = {"scan", "ranges", "imu_yaw", "odom", "odom_distance", "goal", "twist", "time"}
  rest = {f.name: jnp.broadcast_to(jnp.asarray(getattr(obs, f.name)), (n,) + np.shape(getattr(obs, f.name)))
          for f in dataclasses.fields(obs) if f.name not in given}   # defaulted fields, batched
  return obs.replace(**rest)


def test_host_policy_matches_its_jax_twin():
  hc = _host_example()
  robot = robots.get("turtlebot3_burger")
  base = hc.default_params(robot)
  cells = jax.tree.map(lambda a, b: jnp.stack([a, b]), base, base.replace(r_safe=0.8))   # 2 cells
  n = 4

  def steps(pol):
    act = jax.jit(jax.vmap(jax.vmap(pol.act, in_axes=(None, 0, 0)), in_axes=(0, 0, None)))
    mem = jax.vmap(lambda p: jax.vmap(lambda _: pol.init(p))(jnp.arange(n)))(cells)
    out = []
    for t in range(6):
      tw, mem = act(cells, mem, _random_obs(jax.random.PRNGKey(t), robot, n))
      out.append(np.asarray(tw))
    return np.stack(out)

  a, b = steps(hc.POLICY), steps(hc.JAX_TWIN)
  assert a.shape == (6, 2, n, 2)
  np.testing.assert_allclose(a, b, atol=1e-5)
  assert np.any(a[:, 0] != a[:, 1])          # the cells' params reach the host function


def test_host_array_state_and_batched():
  robot = robots.get("turtlebot3_burger")
  n = 3

  def counting(obs, state):           # state: this world's int32 counter, updated in place
    state += 1
    return 0.01 * int(state), float(obs["goal"][0])

  def vectorized(obs, state):         # batched: every array has a leading world axis
    state["k"] += 1
    return 0.01 * state["k"], obs["goal"][:, 0]

  for pol in (host.host_policy(counting, "h_arr", init_state=np.zeros((), np.int32)),
              host.host_policy(vectorized, "h_vec", init_state={"k": np.zeros((), np.int32)}, batched=True)):
    act = jax.jit(jax.vmap(pol.act, in_axes=(None, 0, 0)))
    params = pol.default_params(robot)
    mem = jax.vmap(lambda _: pol.init(params))(jnp.arange(n))
    for t in range(3):
      obs = _random_obs(jax.random.PRNGKey(t), robot, n)
      tw, mem = act(params, mem, obs)
      np.testing.assert_allclose(np.asarray(tw[:, 0]), 0.01 * (t + 1), rtol=1e-6)
      np.testing.assert_allclose(np.asarray(tw[:, 1]), np.asarray(obs.goal[:, 0]), rtol=1e-6)


def test_host_failure_ends_only_that_world(capsys):
  made = []

  class Ctl:
    def __init__(self):
      self.index = len(made)
      made.append(self)

  mode = {"fail": False}

  def fn(obs, ctl):
    if mode["fail"] and obs["time"] > 0.5:
      if ctl.index % 3 == 0:
        raise RuntimeError("sensor driver crashed")
      if ctl.index % 3 == 2:
        return float("nan"), 0.0
    return 0.1, 0.3

  pol = host.host_policy(fn, "host_fail_test", init_state=Ctl)
  env = NavEnv("clutter", None, EnvConfig(backend="planar", time_limit=2.0))
  run = rollout.make_runner(env, pol)
  keys = rollout.episode_keys(0, np.arange(3))
  params = pol.default_params(env.robot)
  cols = lambda r: r if isinstance(r, dict) else r.columns()   # rollout record -> {column: array}
  ok = jax.tree.map(np.asarray, cols(run(params, keys)))
  made.clear()
  mode["fail"] = True
  bad = jax.tree.map(np.asarray, cols(run(params, keys)))
  assert np.all(ok["outcome"] != NUMERICAL_FAILURE)
  assert bad["outcome"][0] == NUMERICAL_FAILURE and bad["outcome"][2] == NUMERICAL_FAILURE
  assert bad["outcome"][1] == ok["outcome"][1]
  assert bad["path_length_m"][1] == ok["path_length_m"][1]
  assert 0.5 <= bad["duration_s"][0] <= 0.8 and 0.5 <= bad["duration_s"][2] <= 0.8
  err = capsys.readouterr().err
  assert err.count("sensor driver crashed") == 1
