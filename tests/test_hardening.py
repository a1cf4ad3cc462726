"""What a careless day of use must never do: mix two runs in one results
directory, wrap a seed onto another, compare unlike runs as if alike, or end
in a traceback. None of these compiles anything."""
import json
import os
import re

import jax
import numpy as np
import pytest

from eval import cli
from eval.output import results
from mjx_env.struct import ConfigError


def _one_line_exit_2(argv, field, capsys):
  rc = cli.main(argv)
  err = capsys.readouterr().err.strip()
  assert rc == 2, err
  assert len(err.splitlines()) == 1 and field in err, err
  return err


@pytest.mark.parametrize("argv,field", [
    (["eval", "--seed", "-1"], "--seed"),
    (["eval", "--seed", str(2**32)], "--seed"),
    (["eval", "--seed", "1" * 20], "--seed"),
    (["sweep", "--grid", "r_safe=0.3,0.5", "--seed", "-1"], "--seed"),
    (["export", "--episode", str(2**32)], "--episode"),
    (["export", "--seed", str(2**32 + 5)], "--seed"),
    (["eval", "--num-episodes", str(2**32 + 1)], "--num-episodes"),
])
def test_seeds_and_episode_indices_never_wrap(argv, field, tmp_path, capsys):
  err = _one_line_exit_2(argv + ["--out", str(tmp_path / "o"), "--quiet"], field, capsys)
  assert "4294967295" in err


def test_x64_is_one_line(tmp_path, capsys):
  """batchnav's programs are float32: with jax's x64 on (a test suite's
  setting), a run says so instead of failing deep in the rollout's trace."""
  with jax.enable_x64(True):
    _one_line_exit_2(["eval", "--out", str(tmp_path / "o"), "--quiet"], "jax_enable_x64", capsys)


@pytest.mark.parametrize("n", ["0", "-3"])
def test_plot_episode_count_must_be_positive(n, tmp_path, capsys):
  _one_line_exit_2(["plot", str(tmp_path), "--episodes", n], "--episodes", capsys)


def _fake_run(d, time_limit=60.0, seed=0, n=6, outcome=None, policy="state_machine"):
  os.makedirs(d, exist_ok=True)
  outcome = np.arange(n) % 5 if outcome is None else outcome
  env = {"robot": "turtlebot3_burger", "time_limit": time_limit, "control_period": 0.1}
  results.write_json(os.path.join(d, "summary.json"), {
      "scenario": "clutter", "policy": policy, "robot": "turtlebot3_burger", "seed": seed,
      "num_episodes": n, "config": {"scenario": {"num": 3}, "env": env, "policy": {}}})
  results.write_parquet(os.path.join(d, "episodes.parquet"), {
      "episode": np.arange(n), "outcome": outcome, "start_x": np.zeros(n), "start_y": np.zeros(n),
      "goal_x": np.ones(n), "goal_y": np.ones(n), "time_to_goal_s": np.linspace(1, 2, n),
      "path_length_m": np.ones(n), "min_clearance_m": np.ones(n), "spl": np.ones(n) * 0.5,
      "has_trap": np.ones(n, bool), "escaped": np.arange(n) % 2 == 0})
  return d


def test_compare_refuses_runs_whose_settings_differ(tmp_path, capsys):
  a = _fake_run(str(tmp_path / "a"), time_limit=60.0)
  b = _fake_run(str(tmp_path / "b"), time_limit=30.0, outcome=np.arange(6) % 4)
  err = _one_line_exit_2(["compare", a, b], "env.time_limit: 60.0 vs 30.0", capsys)
  assert "--allow-different" in err
  assert cli.main(["compare", a, b, "--allow-different"]) == 0
  out = capsys.readouterr().out
  assert "settings differ" in out and "env.time_limit" in out
  for m in ("escaped", "spl", "time_to_goal_s"):
    assert m in out


@pytest.mark.parametrize("damage", ["empty", "truncated"])
@pytest.mark.parametrize("victim", ["summary.json", "episodes.parquet"])
def test_damaged_results_files_are_one_line(victim, damage, tmp_path, capsys):
  a = _fake_run(str(tmp_path / "a"))
  b = _fake_run(str(tmp_path / "b"))
  path = os.path.join(b, victim)
  data = open(path, "rb").read()
  open(path, "wb").write(b"" if damage == "empty" else data[: len(data) // 2])
  _one_line_exit_2(["compare", a, b], victim, capsys)
  if victim == "summary.json":
    _one_line_exit_2(["plot", b], victim, capsys)


def test_damaged_sweep_json_is_one_line(tmp_path, capsys):
  (tmp_path / "sweep.json").write_text('{"grid": [')
  _one_line_exit_2(["plot", str(tmp_path)], "sweep.json", capsys)


def test_a_results_directory_never_mixes_runs(tmp_path):
  d = str(tmp_path / "r")
  a = results.run_identity("eval", scenario="clutter", policy="state_machine", seed=0)
  b = results.run_identity("eval", scenario="u_trap", policy="reactive", seed=0)
  results.prepare_out_dir(d, a)
  for f in ("summary.json", "trajectories.png", "episodes.gif"):
    open(os.path.join(d, f), "w").write("old")
  open(os.path.join(d, "notes.txt"), "w").write("mine")
  results.prepare_out_dir(d, a)                        # the same run again: allowed
  with pytest.raises(ConfigError, match="another run .*state_machine on clutter.*--overwrite"):
    results.prepare_out_dir(d, b)
  results.prepare_out_dir(d, b, overwrite=True)        # clears what the old run wrote
  assert sorted(os.listdir(d)) == ["notes.txt", "run.json"]
  assert results.read_json(os.path.join(d, "run.json")) == b


def test_results_of_an_unknown_run_are_refused(tmp_path):
  open(tmp_path / "episodes.parquet", "w").write("x")
  with pytest.raises(ConfigError, match="unknown run"):
    results.prepare_out_dir(str(tmp_path), results.run_identity("eval", policy="p"))


def test_keys_lists_every_settable_field(capsys):
  assert cli.main(["keys", "--scenario", "u_trap", "--policy", "state_machine"]) == 0
  out = capsys.readouterr().out
  for k in ("scenario.", "env.time_limit", "policy.r_safe",
            "env.path_points"):
    assert k in out
  assert "sweepable" in out and "static" in out


KEY_ROW = re.compile(r"^  (\S+) = .*  \[(?:static|sweepable|param|array \([\d, ]+\) \w+)"
                     r"(?: in \[[^\]]*\]| one of [^\]]*)?\]  (.*)$")


def test_every_key_of_every_scenario_and_controller_is_described():
  """`batchnav keys` gives each key one line and a description (a range's
  upper field shares its lower field's; an array shows its shape), for every
  scenario, robot and shipped controller."""
  import policies
  from eval.pipeline import spec as config_lib
  from mjx_env import scenarios
  runs = [(sc, "state_machine", None) for sc in scenarios.SCENARIOS]
  shipped = [p for p in policies.names() if not policies.get(p).trace_check]   # not other tests' loaded ones
  runs += [("clutter", p, "rosbot2" if policies.get(p).needs_ranges else None)   # the ROSbot's range sensors
           for p in shipped]
  runs += [("clutter", "state_machine", r) for r in ("rosbot2", "jackal")]
  for sc, pol, robot in runs:
    text = config_lib.describe_keys(config_lib.resolve(sc, pol, robot))
    rows = [KEY_ROW.match(line) for line in text.splitlines() if line.startswith("  ")]
    assert all(rows), text
    bare = [m.group(1) for m in rows if not m.group(2).strip()]
    assert not bare, (sc, pol, robot, bare)


def test_help_lists_names(capsys):
  assert cli.main(["eval", "--help"]) == 0
  out = capsys.readouterr().out
  for name in ("u_trap", "barn", "reactive", "rosbot2", "jackal", "batchnav keys"):
    assert name in out


def test_parquet_carries_run_identity(tmp_path):
  p = str(tmp_path / "e.parquet")
  results.write_parquet(p, {"x": np.arange(3)}, metadata={"policy": "p", "seed": 1})
  assert results.parquet_metadata(p) == {"policy": "p", "seed": 1}
  assert json.loads(json.dumps(results.read_parquet(p)["x"].tolist())) == [0, 1, 2]
