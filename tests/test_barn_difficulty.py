"""BARN success against difficulty (eval/experiments/barn_difficulty.py): the
per-world rates and the measures a reader sets them against."""
import json
import os

import numpy as np
import pytest

from eval.experiments import barn_difficulty as bd
from eval.output import results
from mjx_env.outcomes import OUTCOMES, SUCCESS
from mjx_env.scenarios import barn

TIMEOUT = OUTCOMES.index("timeout")


@pytest.fixture(scope="module")
def difficulty():
  return bd.world_difficulty()


def test_measures_follow_the_worlds(difficulty):
  np.testing.assert_allclose(difficulty["path_length_m"], barn.path_length(np.arange(300)))
  assert (difficulty["path_length_m"] >= 10.0 - 1e-9).all()   # start to goal is 10 m
  assert (difficulty["closest_obstacle_m"] <= difficulty["mean_clearance_m"]).all()
  assert (difficulty["closest_obstacle_m"] > 0).all()          # the reference path is free
  d = barn.data()
  assert (difficulty["obstacles"] == d["num_cylinders"]).all()
  # brute force at the path cells themselves: the resampled path passes through
  # them, so its least gap is at most theirs
  i = 17
  cells = barn.path_cells_to_metres(d["path_cells"][i, :d["num_path_cells"][i]])
  cyl = d["cylinders"][i, :d["num_cylinders"][i]]
  gap = np.sqrt(((cells[:, None] - cyl[None]) ** 2).sum(-1)).min() - barn.CYLINDER_RADIUS
  assert difficulty["closest_obstacle_m"][i] <= gap + 1e-9


def _fake_run(path, policy, worlds, success):
  os.makedirs(path)
  n = len(worlds)
  results.write_parquet(os.path.join(path, "episodes.parquet"), {
      "episode": np.arange(n), "barn_world": np.asarray(worlds, np.int32),
      "outcome": np.where(success, SUCCESS, TIMEOUT).astype(np.int32),
      "barn_score": np.where(success, 0.25, 0.0)})
  results.write_json(os.path.join(path, "summary.json"), {"policy": policy, "scenario": "barn"})
  return str(path)


def test_per_world_rates_and_files(tmp_path):
  worlds = np.tile([0, 6, 12, 18], 5)                       # 4 worlds x 5 repeats
  a = _fake_run(tmp_path / "a", "dwa", worlds, worlds < 12)  # worlds 0, 6 always, the rest never
  b = _fake_run(tmp_path / "b", "vfh", worlds, np.arange(20) % 2 == 0)
  out = str(tmp_path / "fig" / "barn")
  assert bd.main([a, b, "--out", out]) == 0
  res = json.load(open(out + ".json"))
  assert os.path.getsize(out + ".png") > 0
  rows = {r["world"]: r for r in res["worlds"]}
  assert sorted(rows) == [0, 6, 12, 18]
  c = rows[0]["controllers"]["dwa"]
  assert (c["episodes"], c["successes"], c["success_rate"], c["barn_score"]) == (5, 5, 1.0, 0.25)
  assert 0.5 < c["success_ci"][0] < 0.6 and c["success_ci"][1] == pytest.approx(1.0)  # Wilson, 5 of 5
  assert rows[12]["controllers"]["dwa"]["success_rate"] == 0.0
  lo, hi = rows[12]["controllers"]["dwa"]["success_ci"]
  assert lo == 0.0 and 0.3 < hi < 0.6                       # Wilson, 0 of 5
  # world 0 is the episodes 0, 4, 8, 12, 16: all even, so vfh always succeeds there
  assert rows[0]["controllers"]["vfh"]["successes"] == 5
  assert rows[6]["controllers"]["vfh"]["successes"] == 0
  assert set(res["spearman_success"]["path_length_m"]) == {"dwa", "vfh"}
  assert "versions" in res


def test_a_run_that_is_not_barn_is_one_line(tmp_path, capsys):
  d = tmp_path / "clutter"
  os.makedirs(d)
  results.write_parquet(os.path.join(d, "episodes.parquet"), {"episode": np.arange(3)})
  assert bd.main([str(d), "--out", str(tmp_path / "x")]) == 2
  err = capsys.readouterr().err.strip().splitlines()
  assert len(err) == 1 and "barn_world" in err[0]
