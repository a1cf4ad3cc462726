"""Leaderboard: every controller x scenario on common worlds, the ranking
rule on hand-made success records, resume and refusal, bad input before any
compile."""
import argparse
import json
import os
import shutil

import numpy as np
import pytest

from eval.experiments import leaderboard
from eval.output import results
from eval.stats import statistics
from mjx_env.struct import ConfigError

POLICIES = "state_machine,reactive"
SCENARIOS = "open,clutter"
N = 3
SETS = ["env.backend=planar", "env.time_limit=3", "clutter:scenario.goal_line=false"]


def _args(out, **kw):
  ap = argparse.ArgumentParser()
  sub = ap.add_subparsers(dest="cmd")
  leaderboard.add_leaderboard_parser(sub)
  argv = ["leaderboard", "--policies", kw.get("policies", POLICIES), "--scenarios",
          kw.get("scenarios", SCENARIOS), "--num-episodes", str(kw.get("n", N)), "--out", str(out),
          "--quiet", "--seed", str(kw.get("seed", 0))]
  for s in kw.get("sets", SETS):
    argv += ["--set", s]
  if "rerun" in kw:
    argv += ["--rerun", kw["rerun"]]
  return ap.parse_args(argv)


@pytest.fixture(scope="module")
def board_dir(tmp_path_factory):
  out = tmp_path_factory.mktemp("lb")
  assert leaderboard.cmd_leaderboard(_args(out)) == 0
  return out


def test_files_and_tables(board_dir):
  board = results.read_json(os.path.join(board_dir, "leaderboard.json"))
  assert list(board["scenarios"]) == ["open", "clutter"]
  for s in ("open", "clutter"):
    sc = board["scenarios"][s]
    assert sorted(e["policy"] for e in sc["entries"]) == ["reactive", "state_machine"]
    for e in sc["entries"]:
      d = os.path.join(board_dir, "entries", f"{s}__{e['policy']}")
      summ = results.read_json(os.path.join(d, "summary.json"))
      eps = results.read_parquet(os.path.join(d, "episodes.parquet"))
      assert summ["num_episodes"] == N and list(eps["episode"]) == [0, 1, 2]
      assert summ["config"]["env"]["time_limit"] == 3.0
      assert e["success"]["rate"] == summ["outcomes"]["success"]["rate"]
      assert e["success"]["ci95"] == summ["outcomes"]["success"]["ci95"]
      assert e["rank"] == 1 + len(e["beaten_by"])
    assert board["scenarios"]["clutter"]["config"]["goal_line"] is False
    # Common random numbers: both controllers started from the same poses.
    a, b = (results.read_parquet(os.path.join(board_dir, "entries", f"{s}__{p}", "episodes.parquet"))
            for p in ("state_machine", "reactive"))
    np.testing.assert_array_equal(a["start_x"], b["start_x"])
    np.testing.assert_array_equal(a["goal_y"], b["goal_y"])
  md = open(os.path.join(board_dir, "leaderboard.md")).read()
  assert "## open (turtlebot3_burger, N = 3)" in md and "| rank | controller | success |" in md
  e = board["scenarios"]["open"]["entries"][0]
  lo, hi = e["success"]["ci95"]
  assert f"| {e['rank_text']} | {e['policy']} | {e['success']['rate']:.2f} [{lo:.2f}, {hi:.2f}]" in md


def test_resume_skips_done_entries_and_refuses_changes(board_dir):
  stamp = {p: os.stat(p).st_mtime_ns for p in
           (os.path.join(board_dir, "entries", n, "summary.json")
            for n in os.listdir(os.path.join(board_dir, "entries")))}
  # One entry lost (as if killed before its summary was written): only it runs again.
  lost = os.path.join(board_dir, "entries", "open__reactive", "summary.json")
  os.unlink(lost)
  pl = leaderboard.plan(POLICIES, SCENARIOS, None, N, 0, SETS)
  assert [k for k in pl.entries if not leaderboard.entry_done(str(board_dir), *k)] == [("open", "reactive")]
  assert leaderboard.cmd_leaderboard(_args(board_dir)) == 0
  for p, t in stamp.items():
    if p != lost:
      assert os.stat(p).st_mtime_ns == t, f"{p} was rewritten"
  assert os.path.isfile(lost)
  for kw, what in (({"n": N + 1}, "num_episodes"), ({"seed": 1}, "seed"),
                   ({"sets": SETS[:2] + ["env.time_limit=4"]}, "config of")):
    with pytest.raises(ConfigError, match=what):
      leaderboard.cmd_leaderboard(_args(board_dir, **kw))


def test_rerun_replaces_one_controllers_entries(board_dir, tmp_path):
  """A retrained or re-parametrized controller: refused as changed, then
  replaced with --rerun, the other controllers' entries kept as they were."""
  out = tmp_path / "lb"
  shutil.copytree(board_dir, out)
  sets = SETS + ["policy.r_safe=0.6"]
  with pytest.raises(ConfigError, match=r"config of .*reactive.*--rerun reactive"):
    leaderboard.cmd_leaderboard(_args(out, policies="reactive", sets=sets))
  with pytest.raises(ConfigError, match="--rerun vfh: not one of"):
    leaderboard.cmd_leaderboard(_args(out, policies="reactive", sets=sets, rerun="vfh"))
  kept = {f: os.stat(f).st_mtime_ns for f in (os.path.join(out, "entries", f"{s}__{p}", "summary.json")
                                               for s in ("open", "clutter") for p in ("state_machine", "reactive"))}
  assert leaderboard.cmd_leaderboard(_args(out, policies="reactive", sets=sets, rerun="reactive")) == 0
  man = results.read_json(os.path.join(out, leaderboard.MANIFEST))["entries"]
  for s in ("open", "clutter"):
    assert man[f"{s}__reactive"]["config"]["policy"]["r_safe"] == 0.6
    assert man[f"{s}__state_machine"]["config"]["policy"]["r_safe"] == 0.5
    assert results.read_json(os.path.join(out, "entries", f"{s}__reactive", "summary.json")
                             )["config"]["policy"]["r_safe"] == 0.6
  for f, t in kept.items():
    assert (os.stat(f).st_mtime_ns == t) == ("state_machine" in f), f
  # The replaced entries now resume as done under the new config.
  assert leaderboard.cmd_leaderboard(_args(out, policies="reactive", sets=sets)) == 0


def test_resume_a_manifest_that_predates_a_field(board_dir):
  """A manifest written before a config field existed resumes where the
  command leaves that field at its default, and only there."""
  path = os.path.join(board_dir, leaderboard.MANIFEST)
  keep = open(path).read()

  def edit(fn):
    man = json.loads(keep)
    for e in man["entries"].values():
      fn(e["config"])
    with open(path, "w") as f:
      json.dump(man, f)

  try:
    edit(lambda c: (c["env"].pop("lidar_chunk"), c["scenario"].pop("min_gap", None)))   # defaults here
    pl = leaderboard.plan(POLICIES, SCENARIOS, None, N, 0, SETS)
    leaderboard.check_resume(str(board_dir), pl)
    assert "lidar_chunk" in json.load(open(path))["entries"]["open__reactive"]["config"]["env"]
    edit(lambda c: c["env"].pop("time_limit"))           # this command sets 3 s: not the default
    with pytest.raises(ConfigError, match="config of"):
      leaderboard.cmd_leaderboard(_args(board_dir))
    edit(lambda c: c["env"].update(retired_field=1))     # a field this version does not have
    with pytest.raises(ConfigError, match="config of"):
      leaderboard.cmd_leaderboard(_args(board_dir))
  finally:
    with open(path, "w") as f:
      f.write(keep)


@pytest.mark.parametrize("kw,msg", [
    ({"policies": "state_machine,nope"}, "unknown policy"),
    ({"scenarios": "open,nowhere"}, "unknown scenario"),
    ({"n": 0}, "--num-episodes=0"),
    ({"policies": "state_machine,state_machine"}, "twice"),
    ({"sets": ["door:scenario.goal_line=false"]}, "not one of this leaderboard's scenarios"),
    ({"sets": ["scenario.no_such_field=1"]}, "no_such_field"),
    ({"policies": "rosbot_ranges"}, "range sensors"),             # named: an error, not a skip
])
def test_bad_input_is_one_line_before_compile(tmp_path, kw, msg):
  with pytest.raises(ConfigError, match=msg) as e:
    leaderboard.cmd_leaderboard(_args(tmp_path / "x", **kw))
  assert "\n" not in str(e.value)
  assert not os.path.exists(tmp_path / "x")


def test_default_controllers_skip_failing_checks():
  pl = leaderboard.plan(None, "open", None, 2, 0, ["env.backend=planar"])
  skipped = {x["policy"] for x in pl.skipped}
  assert "rosbot_ranges" in skipped and all("range sensors" in x["reason"] for x in pl.skipped)
  ran = {p for _, p in pl.entries}
  assert {"state_machine", "reactive", "vfh", "dwa"} <= ran
  assert not ran & set(leaderboard.OPEN_LOOP)     # fixed paths, no goal: not navigation controllers
  assert not ran & skipped


def test_named_controller_failing_checks_refused_or_skipped():
  with pytest.raises(ConfigError, match="rosbot_ranges on open"):
    leaderboard.plan("state_machine,rosbot_ranges", "open", None, 2, 0, ["env.backend=planar"])
  pl = leaderboard.plan("state_machine,rosbot_ranges", "open", None, 2, 0, ["env.backend=planar"],
                        skip_incompatible=True)
  assert set(pl.entries) == {("open", "state_machine")}
  assert [x["policy"] for x in pl.skipped] == ["rosbot_ranges"]


def test_map_default_and_scenario_sets():
  pl = leaderboard.plan("state_machine", "map,clutter", None, 2, 0,
                        ["env.backend=planar", "clutter:scenario.goal_line=false"])
  assert pl.entries[("map", "state_machine")].scenario_config.map == "turtlebot3_world"
  assert pl.entries[("clutter", "state_machine")].scenario_config.goal_line is False


def _succ(*ks, n=40):
  """Success indicators of n episodes, the first k of them successes."""
  return [np.arange(n) < k for k in ks]


def test_rank_rule_on_hand_made_records():
  a, b, c = _succ(36, 34, 10)   # a ~ b, both far above c
  r = leaderboard.rank({"a": a, "b": b, "c": c})["ranks"]
  assert (r["a"]["rank_text"], r["b"]["rank_text"], r["c"]["rank_text"]) == ("1=", "1=", "3")
  assert r["c"]["beaten_by"] == ["a", "b"] and r["a"]["beats"] == ["c"]
  # The rule agrees with paired_difference's interval.
  d = statistics.paired_difference(a, c)
  assert d["ci95"][0] > 0
  d = statistics.paired_difference(a, b)
  assert d["ci95"][0] <= 0 <= d["ci95"][1]


def test_rank_rule_is_not_transitive_closure():
  # x beats z significantly, y is between and beats neither, nor is beaten.
  x, y, z = _succ(30, 20, 10, n=40)
  pairs = {(p, q): statistics.paired_difference(u, v)["ci95"]
           for (p, u), (q, v) in [(("x", x), ("y", y)), (("y", y), ("z", z)), (("x", x), ("z", z))]}
  assert pairs[("x", "z")][0] > 0
  r = leaderboard.rank({"x": x, "y": y, "z": z})["ranks"]
  want = {k: 1 + sum(1 for (p, q), ci in pairs.items() if (q == k and ci[0] > 0) or (p == k and ci[1] < 0))
          for k in "xyz"}
  assert {k: r[k]["rank"] for k in "xyz"} == want
  assert r["z"]["rank"] >= 2 and r["x"]["rank"] == 1


def test_rank_pairs_by_episode_not_by_count():
  # Same success count, disjoint episodes: a difference of 0, a tie.
  n = 30
  a = np.arange(n) < 15
  b = ~a
  r = leaderboard.rank({"a": a, "b": b})
  assert r["pairs"][0]["diff"] == 0.0
  assert r["ranks"]["a"]["rank_text"] == r["ranks"]["b"]["rank_text"] == "1="
  # All identical except one controller that always fails: it alone is last, written "3".
  r = leaderboard.rank({"a": np.ones(n, bool), "b": np.ones(n, bool), "c": np.zeros(n, bool)})["ranks"]
  assert [r[k]["rank_text"] for k in "abc"] == ["1=", "1=", "3"]
  # Numerically failed episodes are left out of the pair.
  valid = {"a": np.ones(n, bool), "b": np.arange(n) >= 10}
  r = leaderboard.rank({"a": np.ones(n, bool), "b": np.arange(n) >= 10}, valid)
  assert r["pairs"][0]["n"] == 20 and r["pairs"][0]["diff"] == 0.0


def test_json_is_strict(board_dir):
  text = open(os.path.join(board_dir, "leaderboard.json")).read()
  json.loads(text, parse_constant=lambda c: pytest.fail(f"non-finite {c} in leaderboard.json"))


def test_loaded_controllers_get_one_flat_entry_directory(tmp_path):
  """A controller named by a path (FILE.py:NAME, ppo:DIR) is one directory
  under entries/, not a tree the path's slashes would make."""
  pols = ("docs/examples/follow_the_gap.py:POLICY", "ppo:results/train/ppo",
          "subsumption(state_machine)", "state_machine")
  assert len({leaderboard.entry_name("clutter", p) for p in pols}) == len(pols)
  for p in pols:
    d = leaderboard.entry_dir(str(tmp_path), "clutter", p)
    assert os.path.dirname(d) == os.path.join(str(tmp_path), "entries"), p
  assert leaderboard.entry_name("clutter", "subsumption(state_machine)") == \
      "clutter__subsumption(state_machine)"   # unchanged: existing directories resume
