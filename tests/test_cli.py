"""The CLI end to end on a small N, and bad input failing fast with exit 2."""
import json
import os
import subprocess
import sys
import time

import mujoco
import numpy as np
import pytest

from eval import cli
from eval.output import results

N = 6


@pytest.fixture(scope="module")
def eval_dir(tmp_path_factory):
  out = str(tmp_path_factory.mktemp("eval"))
  rc = cli.main(["eval", "--num-episodes", str(N), "--seed", "3", "--out", out, "--no-plots",
                 "--quiet", "--set", "time_limit=20", "--set", "env.backend=planar"])
  assert rc == 0
  return out


def test_eval_writes_results(eval_dir):
  s = results.read_json(os.path.join(eval_dir, "summary.json"))
  for k in ("scenario", "policy", "robot", "num_episodes", "seed", "outcomes", "metrics",
            "config", "versions"):
    assert k in s
  assert s["scenario"] == "clutter" and s["policy"] == "state_machine" and s["seed"] == 3
  assert set(s["outcomes"]) == {"numerical_failure", "collision", "success", "stuck", "timeout"}
  assert sum(o["count"] for o in s["outcomes"].values()) == N
  for o in s["outcomes"].values():
    lo, hi = o["ci95"]
    assert 0.0 <= lo <= o["rate"] <= hi <= 1.0
  for m in ("time_to_goal_s", "path_length_m", "min_clearance_m"):
    assert set(s["metrics"][m]) >= {"mean", "ci95"}
  for v in ("batchnav", "jax", "mujoco", "mujoco-mjx"):
    assert s["versions"][v]
  assert s["config"]["env"]["time_limit"] == 20.0
  assert s["config"]["policy"]["r_safe"] == 0.5
  ep = results.read_parquet(os.path.join(eval_dir, "episodes.parquet"))
  assert list(ep["episode"]) == list(range(N))
  for col in ("outcome", "time_to_goal_s", "path_length_m", "min_clearance_m", "collisions"):
    assert len(ep[col]) == N
  assert os.path.exists(os.path.join(eval_dir, "outcomes.png"))
  # No temporary files are left behind by the atomic writes.
  assert not [f for f in os.listdir(eval_dir) if f.endswith(".tmp")]


def test_timing_says_where_the_wall_went(eval_dir):
  """summary.json's timing splits the evaluation's wall into its phases."""
  t = results.read_json(os.path.join(eval_dir, "summary.json"))["timing"]
  phases = [t[k] for k in ("programs_s", "prelude_s", "rollout_s", "solvability_s", "annotate_s")]
  assert all(p >= 0 for p in phases) and t["rollout_s"] > 0 and t["programs_s"] > 0, t
  assert abs(sum(phases) - t["wall_s"]) <= 0.01 * t["wall_s"] + 0.01, t


def test_figures_replay_the_evaluation_in_its_own_worlds(eval_dir, monkeypatch):
  """The figures' episodes (EvalResult.figures: simulated beside the
  evaluation, from its first batch's worlds and plans) are the
  evaluation's: their records equal eval_dir's run of the same episodes,
  and the summary holds none of it."""
  from eval.pipeline import evaluation
  from eval.pipeline import spec as config
  spec = config.resolve(sets=["time_limit=20", "env.backend=planar"])
  r = evaluation.evaluate(spec=spec, num_episodes=N, seed=3, figures=N)
  idx, tr = r.figures.result()
  assert list(idx) == list(range(N))
  json.dumps(r.summary)   # plain data: the worlds went to the figures, not into the summary
  ep = results.read_parquet(os.path.join(eval_dir, "episodes.parquet"))
  for c in ("outcome", "path_length_m", "duration_s", "start_x", "goal_y"):
    np.testing.assert_array_equal(tr["record"][c], ep[c], err_msg=c)
  assert tr["traj"]["pose"].shape[:2] == (N, spec.env_config.num_control_steps + 1)
  assert evaluation.evaluate(spec=spec, num_episodes=N, seed=3).figures is None
  # Compiled one after another (BATCHNAV_COMPILE_AHEAD=0): the figures simulate after the
  # evaluation, and are the same.
  monkeypatch.setenv("BATCHNAV_COMPILE_AHEAD", "0")
  r0 = evaluation.evaluate(spec=spec, num_episodes=N, seed=3, figures=N)
  assert r0.figures._thread is None
  idx0, tr0 = r0.figures.result()
  assert list(idx0) == list(idx)
  for k in ("pose", "twist", "ranges"):
    np.testing.assert_array_equal(tr0["traj"][k], tr["traj"][k], err_msg=k)


def test_export_scan_matches_mujoco(tmp_path):
  out = str(tmp_path)
  assert cli.main(["export", "--scenario", "clutter", "--seed", "5", "--episode", "2", "--out", out]) == 0
  m = mujoco.MjModel.from_xml_path(os.path.join(out, "world.xml"))
  d = mujoco.MjData(m)
  mujoco.mj_forward(m, d)
  body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "robot")
  assert body >= 0
  scan = json.load(open(os.path.join(out, "scan.json")))
  n = len(scan["ranges"])
  ang = scan["yaw"] + scan["angle_increment"] * np.arange(n)
  vec = np.stack([np.cos(ang), np.sin(ang), np.zeros(n)], -1).reshape(-1)
  dist = np.zeros(n)
  mujoco.mj_multiRay(m, d, np.asarray(scan["origin"], float), vec, None, 1, body,
                     np.zeros(n, np.int32), dist, None, n, mujoco.mjMAXVAL)
  ref = np.where((dist >= scan["range_min"]) & (dist <= scan["range_max"]), dist, np.inf)
  ours = np.array([np.inf if r is None else r for r in scan["ranges"]])
  assert np.mean(np.isfinite(ours) == np.isfinite(ref)) >= 0.99
  both = np.isfinite(ours) & np.isfinite(ref)
  assert both.sum() > 100
  assert np.abs(ours[both] - ref[both]).max() < 1e-3
  # The robot sits at the world's start pose.
  np.testing.assert_allclose(d.xpos[body][:2], np.asarray(scan["origin"][:2]) -
                             np.array([np.cos(scan["yaw"]), np.sin(scan["yaw"])]) * -0.032, atol=1e-6)


BAD = [
    (["eval", "--scenario", "nope"], "scenario"),
    (["eval", "--policy", "nope"], "policy"),
    (["eval", "--robot", "nope"], "robot"),
    (["eval", "--set", "r_saef=0.3"], "r_saef"),
    (["eval", "--set", "r_safe=abc"], "r_safe"),
    (["eval", "--set", "r_stop=0.6"], "r_stop"),
    (["eval", "--set", "beta=-0.1"], "beta"),
    (["eval", "--set", "r_safe=nan"], "r_safe"),
    (["eval", "--set", "scenario.boxes_min=9", "--set", "scenario.boxes_max=3"], "boxes_min"),
    (["eval", "--set", "noequals"], "noequals"),
    (["eval", "--set", "env.control_period=0.015"], "control_period"),
    (["eval", "--num-episodes", "0"], "num-episodes"),
    (["eval", "--set", "wrongns.x=1"], "wrongns"),
    (["eval", "--set", "scenario.boxes_min=2.5"], "boxes_min"),
    (["eval", "--set", "scenario.box_half_max=3.0"], "box_half_max"),
    (["eval", "--set", "env.robot_asset=/nonexistent/robot.xml"], "robot asset"),
    (["eval", "--set", "env.drive=hover"], "drive"),
    (["eval", "--set", "env.time_limit=-5"], "time_limit"),
    (["eval", "--set", "scenario.max_boxes=2", "--set", "scenario.boxes_max=5"], "max_boxes"),
    (["export", "--episode", "-1"], "episode"),
    (["eval", "--set", "env.solver_iterations=2", "--set", "env.backend=planar"], "solver_iterations"),
    (["bench", "--drive", "wheeled", "--backends", "mjx,planar"], "backends"),
    (["bench", "--backends", "gpu"], "backends"),
    (["bench", "--devices", "1,64"], "devices"),
    (["bench", "--set", "env.physics_dtt=0.05"], "physics_dtt"),
    (["eval", "--set", "env.contact_slots=8", "--set", "env.backend=planar"], "contact_slots"),
    (["eval", "--set", "env.contact_slots=-1"], "contact_slots"),
    (["bench", "--set", "env.physics_dt=-1"], "physics_dt"),
]


@pytest.mark.parametrize("argv,field", BAD)
def test_bad_input_one_line_exit_2(argv, field, tmp_path, capsys):
  t = time.perf_counter()
  rc = cli.main(argv + ["--out", str(tmp_path / "o"), "--quiet"])
  err = capsys.readouterr().err.strip()
  assert rc == 2
  assert len(err.splitlines()) == 1 and field in err, err
  assert time.perf_counter() - t < 5.0   # nothing compiled


def test_out_dir_is_a_file(tmp_path, capsys):
  f = tmp_path / "file"
  f.write_text("x")
  assert cli.main(["eval", "--out", str(f), "--quiet"]) == 2
  assert "--out" in capsys.readouterr().err


def test_console_script_usage_error():
  r = subprocess.run([sys.executable, "-m", "eval.cli", "eval", "--num-episodes", "x"],
                     capture_output=True, text=True)
  assert r.returncode == 2 and "num-episodes" in r.stderr


def test_malformed_mjcf_asset(tmp_path, capsys):
  bad = tmp_path / "robot.xml"
  bad.write_text("<mujoco><worldbody><body name='robot'><geom type='sphere' size='0.1'")
  rc = cli.main(["eval", "--set", f"env.robot_asset={bad}", "--out", str(tmp_path / "o"), "--quiet"])
  err = capsys.readouterr().err.strip()
  assert rc == 2 and len(err.splitlines()) == 1 and "robot asset" in err, err
  # Well-formed but missing the names the simulator needs.
  bad.write_text("<mujoco><worldbody><body name='robot'><geom type='sphere' size='0.1'/></body>"
                 "</worldbody></mujoco>")
  rc = cli.main(["eval", "--set", f"env.robot_asset={bad}", "--out", str(tmp_path / "o"), "--quiet"])
  err = capsys.readouterr().err.strip()
  assert rc == 2 and "footprint" in err, err


EXPERIMENTS = ("__main__", "barn_difficulty", "compile_overlap", "cpu_threefry", "gpu_rows", "map_cost",
               "mjx_levers", "lidar_levers", "planning_cost", "reset_forward")


@pytest.mark.parametrize("module", EXPERIMENTS)
def test_experiment_help_says_what_it_measures(module):
  """`python -m eval.experiments.X --help` opens with the module's docstring
  as written, its command lines and lists unwrapped."""
  import importlib
  mod = importlib.import_module(f"eval.experiments.{module}")
  ap = mod.parser()
  text = ap.format_help()
  first = mod.__doc__.strip().splitlines()
  assert "\n".join(first[:2]) in text, text[:300]
  bare = [a.dest for a in ap._actions if not a.help]
  assert not bare, bare


def test_batchnav_help_is_a_sentence_naming_every_subcommand():
  import argparse
  ap = cli._parser()
  description = ap.format_help().split("\n\n")[1]
  assert description.rstrip().endswith("."), description
  sub = next(a for a in ap._actions if isinstance(a, argparse._SubParsersAction))
  listed = cli.__doc__.split("\n\n")[1].split(":", 1)[1].replace("\n", " ").strip(" .").split(", ")
  assert sorted(listed) == sorted(sub.choices), listed


def test_every_option_of_every_subcommand_has_help():
  import argparse
  sub = next(a for a in cli._parser()._actions if isinstance(a, argparse._SubParsersAction))
  bare = {name: [a.option_strings[0] if a.option_strings else a.dest for a in p._actions if not a.help]
          for name, p in sub.choices.items()}
  assert not any(bare.values()), {k: v for k, v in bare.items() if v}


def test_version_names_the_pinned_packages(capsys):
  """`batchnav --version`: the versions a results file records, without a command."""
  from importlib import metadata
  assert cli.main(["--version"]) == 0
  out = capsys.readouterr().out.strip()
  assert out.startswith(f"batchnav {metadata.version('batchnav')} (")
  for p in ("jax", "jaxlib", "mujoco", "mujoco-mjx", "brax"):
    assert f"{p} {metadata.version(p)}" in out, out



def test_lidar_levers_variants(capsys):
  """An unknown variant fails in one line before any program is built; a
  variant swaps the ray test only while a program is traced."""
  from eval.experiments import lidar_levers
  from mjx_env import geometry
  assert lidar_levers.main(["--variants", "default,no_such"]) == 2
  err = capsys.readouterr().err.strip()
  assert len(err.splitlines()) == 1 and "no_such" in err, err
  kept = geometry.ray_boxes
  with lidar_levers.variant("fractions"):
    assert geometry.ray_boxes is lidar_levers.ray_boxes_fractions
  assert geometry.ray_boxes is kept


def test_mjx_levers_reads_every_variant_before_compiling(capsys):
  """A bad variant or field fails with one line before any program is built;
  a model option applies only while the variant's environment is built."""
  import mujoco
  from eval.experiments import mjx_levers
  from mjx_env import mjcf, robots
  assert mjx_levers.main(["--variants", "default,env.no_such_field=1"]) == 2
  err = capsys.readouterr().err.strip()
  assert len(err.splitlines()) == 1 and "no_such_field" in err, err
  assert mjx_levers.main(["--variants", "default,ls_iterations=0"]) == 2
  assert "ls_iterations" in capsys.readouterr().err
  assert mjx_levers.parse_variant("env.physics_dt=0.05+compiler_flags+ls_iterations=4") == (
      {"env.physics_dt": "0.05"}, {"compiler_flags": True, "ls_iterations": 4})
  robot = robots.get("turtlebot3_burger")
  with mjx_levers.model_options({"compiler_flags": True, "ls_iterations": 3}):
    m = mjcf.kinematic_model(robot, 1, 1, 0.01)
    assert m.opt.disableflags == 0 and m.opt.ls_iterations == 3
  m = mjcf.kinematic_model(robot, 1, 1, 0.01)
  assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_EULERDAMP and m.opt.ls_iterations == 8
