"""batchnav tune (docs/tuning.md): the CMA-ES core on plain functions (a known
optimum, bounds, resume after an exception and after a real kill -9), the
objective and constraint rule, disjoint training and held-out episodes,
one-line refusals before any compile (exit status 2 through the CLI), every
controller's float fields accepted, and one small real tune of state_machine
on clutter end to end, interrupted and resumed."""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys

import jax
import numpy as np
import pytest

import policies
from eval import cli
from eval.output import results
from eval.pipeline import evaluation, rollout
from eval.pipeline import spec as config_lib
from eval.stats import compare
from eval.tune import command, objective, search
from mjx_env import world_key
from mjx_env.outcomes import COLLISION, NUMERICAL_FAILURE, SUCCESS, TIMEOUT
from mjx_env.struct import ConfigError

# As tests/test_sweep.py (4 cells x 4 episodes, evaluations of 4 episodes):
# the same compiled programs serve both files.
SHORT = ["time_limit=3", "env.backend=planar"]
P, K, G, N, SEED = 3, 4, 2, 4, 5


class Interrupted(Exception):
  pass


# ---------------------------------------------------------------------------- the ES core


def toy_space(default=(0.0, 9.0)):
  return search.Space(params=(search.Param("policy.a", -1.0, 2.0, default[0]),
                              search.Param("policy.b", 0.0, 10.0, default[1])))


def quadratic(space, opt, seen=None):
  opt = np.asarray(opt, float)

  def evaluate(g, X):
    if seen is not None:
      seen.append(np.array(X))
    return -np.sum(((X - opt) / (space.hi - space.lo)) ** 2, axis=1), {"g": g}
  return evaluate


def test_toy_optimum_found():
  sp = toy_space()
  r = search.optimize(quadratic(sp, (0.7, 3.0)), sp, population=8, generations=30, seed=1)
  np.testing.assert_allclose(sp.normalize(r.centre), sp.normalize([0.7, 3.0]), atol=0.01)
  assert len(r.rows) == 30 and r.rows[-1]["sigma"] < r.rows[0]["sigma"]
  assert r.best_seen["score"] <= 0 and r.rows[0]["g"] == 0


def test_bounds_hold_for_every_candidate():
  """An optimum outside the box: every candidate stays inside [lo, hi] (as
  float64 and as the float32 the controller sees), the result at the bound."""
  sp = toy_space()
  seen = []
  r = search.optimize(quadratic(sp, (0.5, 14.0), seen), sp, population=8, generations=30, seed=2)
  X = np.concatenate(seen)
  assert X.shape == (30 * 9, 2)
  assert (X >= sp.lo).all() and (X <= sp.hi).all()
  x32 = X.astype(np.float32)
  assert (x32 >= sp.lo.astype(np.float32)).all() and (x32 <= sp.hi.astype(np.float32)).all()
  assert (X[:, 1] == sp.hi[1]).any()          # the bound itself is reachable
  assert r.centre[1] == pytest.approx(10.0, abs=0.05) and r.centre[1] <= 10.0
  assert r.centre[0] == pytest.approx(0.5, abs=0.05)


def _same_rows(a, b):
  strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]  # noqa: E731
  assert strip(a) == strip(b)


def test_toy_resume_equals_uninterrupted(tmp_path):
  sp = toy_space()
  ev = quadratic(sp, (0.7, 3.0))
  full = search.optimize(ev, sp, 8, 5, seed=3, checkpoint=str(tmp_path / "a.npz"))

  def kill_after_1(g, rows):
    if g == 1:
      raise Interrupted
  with pytest.raises(Interrupted):
    search.optimize(ev, sp, 8, 5, seed=3, checkpoint=str(tmp_path / "b.npz"), on_generation=kill_after_1)
  assert search.load_checkpoint(str(tmp_path / "b.npz"))[1] == 2
  again = search.optimize(ev, sp, 8, 5, seed=3, checkpoint=str(tmp_path / "b.npz"))
  assert again.resumed_from == 2 and again.ran == 3
  _same_rows(full.rows, again.rows)
  np.testing.assert_array_equal(full.centre, again.centre)
  for k, v in search.state_arrays(full.state).items():
    np.testing.assert_array_equal(v, search.state_arrays(again.state)[k], err_msg=k)
  # Extending a finished search equals running the longer one at once.
  longer = search.optimize(ev, sp, 8, 7, seed=3, checkpoint=str(tmp_path / "b.npz"))
  direct = search.optimize(ev, sp, 8, 7, seed=3)
  _same_rows(longer.rows, direct.rows)
  np.testing.assert_array_equal(longer.centre, direct.centre)
  with pytest.raises(ConfigError, match="sigma"):
    search.optimize(ev, sp, 8, 7, seed=3, sigma=0.3, checkpoint=str(tmp_path / "b.npz"))
  with pytest.raises(ConfigError, match="already holds 7"):
    search.optimize(ev, sp, 8, 3, seed=3, checkpoint=str(tmp_path / "b.npz"))


KILLED_RUN = """
import os, signal, sys
import numpy as np
sys.path.insert(0, {root!r})
from eval.tune import search
sp = search.Space(params=(search.Param("policy.a", -1.0, 2.0, 0.0), search.Param("policy.b", 0.0, 10.0, 9.0)))
opt = np.array([0.7, 3.0])

def evaluate(g, X):
  if g == 3:                                   # mid-generation, as a kill during a rollout
    os.kill(os.getpid(), signal.SIGKILL)
  return -np.sum(((X - opt) / (sp.hi - sp.lo)) ** 2, axis=1), {{"g": g}}

search.optimize(evaluate, sp, 8, 6, seed=3, checkpoint={ckpt!r})
"""


def test_toy_resume_after_kill_9(tmp_path):
  """A process killed with SIGKILL inside generation 3 leaves generations
  0..2 checkpointed; resuming gives exactly the uninterrupted result."""
  ckpt = str(tmp_path / "es_state.npz")
  root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
  p = subprocess.run([sys.executable, "-c", KILLED_RUN.format(root=root, ckpt=ckpt)], cwd=root,
                     capture_output=True, text=True, timeout=300)
  assert p.returncode == -signal.SIGKILL, p.stderr[-2000:]
  assert search.load_checkpoint(ckpt)[1] == 3
  assert not [f for f in os.listdir(tmp_path) if f != "es_state.npz"]   # no partial temp file left
  sp = toy_space()
  again = search.optimize(quadratic(sp, (0.7, 3.0)), sp, 8, 6, seed=3, checkpoint=ckpt)
  full = search.optimize(quadratic(sp, (0.7, 3.0)), sp, 8, 6, seed=3)
  assert again.resumed_from == 3 and again.ran == 3
  _same_rows(full.rows, again.rows)
  np.testing.assert_array_equal(full.centre, again.centre)
  assert again.best_seen == full.best_seen


def test_refused_candidates_rank_last():
  """NaN scores (candidates the controller refuses) never win and do not
  stop the search."""
  sp = toy_space()
  base = quadratic(sp, (0.7, 3.0))

  def evaluate(g, X):
    s, info = base(g, X)
    return np.where(X[:, 0] > 1.2, np.nan, s), info
  r = search.optimize(evaluate, sp, 8, 20, seed=4)
  assert r.best_seen["params"]["a"] <= 1.2
  assert r.centre[0] == pytest.approx(0.7, abs=0.1)


# ---------------------------------------------------------------------------- objective


def test_objective_values_and_constraint_rule():
  rec = {"outcome": np.array([SUCCESS, COLLISION, NUMERICAL_FAILURE, TIMEOUT]),
         "spl": np.array([0.8, 0.0, np.nan, np.nan]), "solvable": np.array([True, True, True, False]),
         "barn_score": np.array([0.25, 0.0, np.nan, 0.0])}
  assert objective.value(rec, "success") == 0.25
  assert objective.value(rec, "collision") == 0.5          # numerical_failure counts as one
  assert objective.value(rec, "spl") == pytest.approx(0.8 / 3)   # over the 3 solvable worlds
  assert objective.value(rec, "barn_score") == pytest.approx(0.0625)
  ob = objective.parse_objective("success")
  c = objective.parse_constraint("collision<=0.1")
  vals = {"success": np.array([0.9, 0.6, 0.95, 0.99]), "collision": np.array([0.05, 0.1, 0.3, 0.2])}
  obj, pen, viol = objective.score(ob, [c], vals)
  np.testing.assert_allclose(viol, [0, 0, 0.2, 0.1])
  np.testing.assert_allclose(pen, [0.9, 0.6, -0.2, -0.1])
  assert list(np.argsort(-pen)) == [0, 1, 3, 2]   # feasible first, then the smaller violation
  neg = objective.parse_objective("-collision")
  assert neg.low == -1.0 and objective.score(neg, [], vals)[0][0] == -0.05


# ---------------------------------------------------------------------------- honest numbers


def test_training_and_held_out_episodes_never_overlap():
  g_max, k, n = 50, 40, 1000
  train = np.concatenate([search.training_episodes(g, k) for g in range(g_max)])
  held = search.held_out_episodes(n)
  assert len(np.unique(train)) == len(train) and not np.intersect1d(train, held).size
  assert train.min() >= search.TRAIN_FIRST and train.max() < search.TRAIN_END and held.max() < search.TRAIN_FIRST
  tk = np.asarray(rollout.episode_keys(SEED, train))
  hk = np.asarray(rollout.episode_keys(SEED, held))
  as_set = lambda a: {tuple(r) for r in a.tolist()}  # noqa: E731
  assert not as_set(tk) & as_set(hk) and len(as_set(tk)) == len(tk)
  wk = lambda keys: np.asarray(jax.vmap(world_key)(keys))  # noqa: E731
  assert not as_set(wk(tk)) & as_set(wk(hk))
  es = np.stack([np.asarray(search.es_key(SEED, g)) for g in range(g_max)])
  assert not as_set(es) & (as_set(tk) | as_set(hk))
  with pytest.raises(ConfigError, match="training episode indices"):
    search.build(sets=SHORT, params=["r_safe=0.3:1"], generations=2**20, episodes=2**11)


# ---------------------------------------------------------------------------- refusals


INT_POLICY = '''
import jax.numpy as jnp
from mjx_env import struct
from policies.base import Policy, twist

@struct.dataclass
class Params:
  speed: float = struct.param(0.1, lo=0.0, hi=1.0, doc="forward speed [m/s]")
  steps: int = struct.param(3, lo=0, hi=10, doc="an integer")
  flag: bool = struct.param(False, doc="a switch")

def default_params(robot):
  return Params()

def init(params):
  return jnp.zeros((), jnp.int32)

def act(params, memory, obs):
  return twist(params.speed, 0.0), memory + 1

POLICY = Policy(name="p", params_cls=Params, default_params=default_params, init=init, act=act)
'''


@pytest.fixture(scope="module")
def int_policy(tmp_path_factory):
  path = tmp_path_factory.mktemp("pol") / "int_policy.py"
  path.write_text(INT_POLICY)
  return f"{path}:POLICY"


@pytest.mark.parametrize("kw,msg", [
    (dict(params=["nope=0:1"]), "--param nope: unknown key"),
    (dict(params=["r_safe=1.0:0.3"]), "inverted bounds"),
    (dict(params=["r_safe=0.5:0.5"]), "empty bounds"),
    (dict(params=["r_safe=0.5"]), "LO:HI"),
    (dict(params=["r_safe=a:b"]), "must be numbers"),
    (dict(params=["beta=0:2"]), "allowed range"),
    (dict(params=["env.lidar_dropout=0:0.5"]), "not a controller parameter"),
    (dict(params=["r_safe=0.3:1", "r_safe=0.4:0.9"]), "given twice"),
    (dict(params=[]), "at least one"),
    (dict(policy="vfh", params=["num_sectors=8:72"]), "static"),
    (dict(params=["r_safe=0.3:1"], population=1), "--population=1"),
    (dict(params=["r_safe=0.3:1"], population=0), "--population=0"),
    (dict(params=["r_safe=0.3:1"], episodes=0), "--episodes-per-candidate=0"),
    (dict(params=["r_safe=0.3:1"], generations=0), "--generations=0"),
    (dict(params=["r_safe=0.3:1"], held_out=0), "--held-out=0"),
    (dict(params=["r_safe=0.3:1"], sigma=0.0), "--sigma"),
    (dict(params=["r_safe=0.3:1"], objective="speed"), "unknown objective"),
    (dict(params=["r_safe=0.3:1"], objective="barn_score"), "no barn_score"),
    (dict(params=["r_safe=0.3:1"], constraints=["collision<0.1"]), "METRIC<=BOUND"),
    (dict(params=["r_safe=0.3:1"], constraints=["speed<=0.1"]), "unknown metric"),
    (dict(params=["r_safe=0.3:1"], constraints=["collision<=2"]), "in \\[0, 1\\]"),
    (dict(params=["r_safe=0.3:1"], held_out_sets=["env.time_limit=5"]), "scenario.\\* fields only"),
    (dict(params=["r_safe=0.3:1"], population=200, episodes=64), "max-worlds"),
])
def test_bad_input_is_one_line(kw, msg):
  with pytest.raises(ConfigError, match=msg) as e:
    search.build(sets=SHORT, **kw)
  assert "\n" not in str(e.value)


@pytest.mark.parametrize("argv,msg", [
    (["--param", "nope=0:1"], "--param nope: unknown key"),
    (["--param", "r_safe=1.0:0.3"], "inverted bounds"),
    (["--param", "r_safe=0.3:1", "--population", "0"], "--population=0"),
    (["--param", "r_safe=0.3:1", "--episodes-per-candidate", "0"], "--episodes-per-candidate=0"),
    (["--policy", "vfh", "--param", "num_sectors=8:72"], "static field"),
    (["--param", "r_safe=0.3:1", "--held-out-every", "-1"], "--held-out-every=-1"),
])
def test_bad_input_exits_2_with_one_line(argv, msg, tmp_path, capsys):
  out = tmp_path / "o"
  assert cli.main(["tune", *argv, "--out", str(out), "--quiet"]) == 2
  err = capsys.readouterr().err
  assert err.startswith("batchnav: error: ") and msg in err and err.count("\n") == 1, err
  assert not out.exists()                     # refused before anything is written


def test_non_float_field_exits_2(int_policy, tmp_path, capsys):
  assert cli.main(["tune", "--policy", int_policy, "--param", "steps=0:5", "--out", str(tmp_path / "o"),
                   "--quiet"]) == 2
  err = capsys.readouterr().err
  assert "policy.steps: an integer field" in err and err.count("\n") == 1, err


@pytest.mark.parametrize("field,msg", [("steps", "an integer field"), ("flag", "a bool field")])
def test_non_float_fields_refused(int_policy, field, msg):
  with pytest.raises(ConfigError, match=msg):
    search.build(policy=int_policy, sets=SHORT, params=[f"{field}=0:1"])


def test_user_policy_from_a_file(int_policy):
  t = search.build(policy=int_policy, sets=SHORT, params=["speed=0.05:0.5"])
  assert t.space.names == ["speed"] and t.space.params[0].default == 0.1
  params, why = t.candidate([0.3])
  assert why is None and params.speed == 0.3 and params.steps == 3
  ftg = search.build(policy="docs/examples/follow_the_gap.py:POLICY", sets=SHORT,
                     params=["alpha=0.1:10", "d_free=0.3:2"])
  assert ftg.space.names == ["alpha", "d_free"]


def _float_fields(params):
  out = []
  for path in config_lib.leaf_paths(params):
    _, f = config_lib.field_of(params, path)
    v = config_lib.get_path(params, path)
    if isinstance(v, float) and not f.metadata.get("static"):
      out.append((path, v, f.metadata.get("lo"), f.metadata.get("hi")))
  return out


@pytest.mark.parametrize("name", [*policies.names(), "subsumption(state_machine)",
                                  "docs/examples/host_controller.py:POLICY"])
def test_every_controller_with_float_fields(name):
  """Each controller's every traced float field is accepted within its own
  declared range, and a candidate sets exactly that field."""
  robot = "rosbot2" if name in ("rosbot_ranges", "lidar_regions") else None
  base = config_lib.resolve("clutter", name, robot, SHORT)
  fields = _float_fields(base.params)
  assert fields, name
  for path, v, flo, fhi in fields:
    lo = flo if flo is not None else v - 1.0
    hi = fhi if fhi is not None else v + 1.0
    if lo == hi:
      continue
    t = search.build(policy=name, robot=robot, sets=SHORT, params=[f"policy.{path}={lo}:{hi}"])
    assert t.space.params[0].key == f"policy.{path}" and t.space.params[0].default == v
    x = v if lo <= v <= hi else (lo + hi) / 2
    params, why = t.candidate([x])
    if why is None:
      assert config_lib.get_path(params, path) == x


def test_refused_candidate():
  """state_machine refuses r_safe <= r_turn: such a candidate is no controller."""
  t = search.build(sets=SHORT, params=["r_safe=0.1:1.0"])
  assert t.candidate([0.2])[0] is None and "r_turn" in t.candidate([0.2])[1]
  assert t.candidate([0.6])[1] is None


# ---------------------------------------------------------------------------- end to end


def parse(out, *extra):
  ap = argparse.ArgumentParser(prog="batchnav")
  command.add_tune_parser(ap.add_subparsers(dest="cmd"))
  argv = ["tune", "--param", "r_safe=0.3:1.0", "--param", "beta=0:1", "--population", str(P),
          "--episodes-per-candidate", str(K), "--generations", str(G), "--held-out", str(N),
          "--seed", str(SEED), "--held-out-every", "1", "--out", str(out), "--quiet"]
  for s in SHORT:
    argv += ["--set", s]
  return ap.parse_args(argv + list(extra))


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
  out = tmp_path_factory.mktemp("tune")
  assert command.cmd_tune(parse(out)) == 0
  return str(out), results.read_json(os.path.join(out, "tune.json"))


def test_end_to_end_files(tuned):
  out, s = tuned
  for f in ("tune.json", "progress.csv", "progress.json", "tuning.png", "es_state.npz", "tune_manifest.json",
            "run.json"):
    assert os.path.isfile(os.path.join(out, f)), f
  rows = results.read_json(os.path.join(out, "progress.json"))["rows"]
  assert [r["generation"] for r in rows] == list(range(G))
  for r in rows:
    assert search.TRAIN_FIRST <= r["episodes_first"] <= r["episodes_last"] < search.TRAIN_END
  for p in s["params"]:
    assert p["lo"] <= p["tuned"] <= p["hi"]
  h = s["held_out"]
  for name in ("tuned", "default"):
    ep = results.read_parquet(os.path.join(out, "held_out", name, "episodes.parquet"))
    np.testing.assert_array_equal(ep["episode"], np.arange(N))
  c = compare.compare(h["dirs"]["tuned"], h["dirs"]["default"])
  assert c["paired_episodes"] == N
  assert h["objective"]["difference"]["n"] == N
  assert s["objective"]["name"] == "success" and s["search"]["population"] == P
  assert s["versions"]["evosax"] == "0.3.2"
  sd = results.read_json(os.path.join(out, "held_out", "default", "summary.json"))
  assert sd["seed"] == SEED and sd["config"]["policy"]["r_safe"] == 0.5
  st = results.read_json(os.path.join(out, "held_out", "tuned", "summary.json"))
  assert st["config"]["policy"]["r_safe"] == pytest.approx(s["tuned"]["r_safe"])
  assert "held-out" in command.format_summary(s)
  # The held-out worlds are those of `batchnav eval --seed S --num-episodes N`.
  ev = evaluation.evaluate(num_episodes=N, seed=SEED, sets=SHORT)
  ep = results.read_parquet(os.path.join(out, "held_out", "default", "episodes.parquet"))
  for k in ("start_x", "start_y", "goal_x", "goal_y", "outcome", "path_length_m", "min_clearance_m"):
    np.testing.assert_array_equal(ep[k], ev.episodes[k], err_msg=k)
  # Every generation's distribution mean was checked on the same N held-out
  # episodes; generation 0's is the defaults.
  assert all(r["held_out"] is not None and "held_out_success" in r for r in rows)
  assert len(s["training"]["held_out_checks"]) == G
  assert rows[0]["centre.r_safe"] == pytest.approx(0.5) and rows[0]["centre.beta"] == pytest.approx(0.4)
  assert rows[0]["held_out_success"] == h["objective"]["default"]["value"]


def test_end_to_end_resume_equals_uninterrupted(tuned, tmp_path):
  out, s = tuned
  a = parse(tmp_path)

  def kill_after_0(g, rows):
    if g == 0:
      raise Interrupted
  with pytest.raises(Interrupted):
    search.run(command.task_from_args(a), a.out, on_generation=kill_after_0, plots=False)
  assert search.done_generations(a.out) == 1
  assert command.cmd_tune(a) == 0
  r = results.read_json(os.path.join(a.out, "tune.json"))
  assert r["timing"]["resumed_from"] == 1 and r["timing"]["generations_run"] == 1
  _same_rows(results.read_json(os.path.join(out, "progress.json"))["rows"],
             results.read_json(os.path.join(a.out, "progress.json"))["rows"])
  assert r["tuned"] == s["tuned"]
  assert r["held_out"]["objective"] == s["held_out"]["objective"]
  # A damaged checkpoint is one line; --overwrite starts over (here with 1 generation).
  with open(os.path.join(a.out, "es_state.npz"), "wb") as f:
    f.write(b"not a checkpoint")
  with pytest.raises(ConfigError, match="not a complete tune checkpoint") as e:
    command.cmd_tune(a)
  assert "\n" not in str(e.value)
  assert command.cmd_tune(parse(tmp_path, "--overwrite", "--generations", "1")) == 0
  r = results.read_json(os.path.join(a.out, "tune.json"))
  assert r["timing"]["resumed_from"] == 0 and r["timing"]["generations_run"] == 1
  assert len(results.read_json(os.path.join(a.out, "progress.json"))["rows"]) == 1


def test_rerun_continues_and_other_command_refuses(tuned):
  out, s = tuned
  assert command.cmd_tune(parse(out)) == 0       # the same command: nothing left to search
  r = results.read_json(os.path.join(out, "tune.json"))
  assert r["timing"]["generations_run"] == 0 and r["tuned"] == s["tuned"]
  with pytest.raises(ConfigError, match="population") as e:
    command.cmd_tune(parse(out, "--population", "4"))
  assert "\n" not in str(e.value)
  with pytest.raises(ConfigError, match="objective"):
    command.cmd_tune(parse(out, "--objective=-collision"))
  with json_unchanged(os.path.join(out, "tune_manifest.json")):
    with pytest.raises(ConfigError, match="already holds"):
      command.cmd_tune(parse(out, "--generations", "1"))


class json_unchanged:
  def __init__(self, path):
    self.path = path

  def __enter__(self):
    with open(self.path) as f:
      self.before = json.load(f)

  def __exit__(self, *exc):
    with open(self.path) as f:
      assert json.load(f) == self.before
    return False


def test_overwrite_clears_what_a_tune_run_wrote():
  """`--overwrite` by any verb into a tune directory removes every tune file."""
  from eval.output import results
  assert set(search.TUNE_FILES) <= set(results.RUN_FILES)
  assert set(search.TUNE_DIRS) <= set(results.RUN_DIRS)
