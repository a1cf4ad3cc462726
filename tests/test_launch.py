"""The `batchnav` process (eval/launch.py): the device started beside the
imports only for one process, the memory not reserved unless asked, and an
exit that loses no output."""
import json
import os
import subprocess
import sys

from eval import launch
from eval.pipeline import distributed

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MULTI = ("coordinator", "num_processes", "process_id", "detect")


def test_the_multi_process_flags_and_settings_are_distributeds():
  assert launch.DISTRIBUTED_FLAGS == tuple(distributed.FLAGS[k] for k in MULTI)
  assert launch.DISTRIBUTED_ENV == tuple(distributed.ENV[k] for k in MULTI)


def test_the_device_starts_early_only_for_one_process():
  env = {}
  assert launch.starts_device_early(["eval", "--num-episodes", "8"], env)
  assert launch.starts_device_early(["sweep", "--grid", "policy.x=1,2"], env)
  assert not launch.starts_device_early(["keys", "--scenario", "clutter"], env)   # never touches a device
  assert not launch.starts_device_early([], env)
  for flags in (["--num-processes", "2"], ["--num-processes=2"], ["--coordinator", "h:1234"],
                ["--process-id", "0"], ["--distributed", "auto"]):
    assert not launch.starts_device_early(["eval", *flags], env), flags
  for k in launch.DISTRIBUTED_ENV:
    assert not launch.starts_device_early(["eval"], {k: "2"}), k
  assert launch.starts_device_early(["eval"], {"BATCHNAV_COORDINATOR": " "})   # blank: not set


def test_memory_is_not_reserved_nor_gl_loaded_unless_the_environment_says(monkeypatch):
  monkeypatch.delenv("XLA_PYTHON_CLIENT_PREALLOCATE", raising=False)
  monkeypatch.delenv("MUJOCO_GL", raising=False)
  assert launch.start(["keys"]) is None
  assert os.environ["XLA_PYTHON_CLIENT_PREALLOCATE"] == "false" and os.environ["MUJOCO_GL"] == "disable"
  monkeypatch.setenv("XLA_PYTHON_CLIENT_PREALLOCATE", "true")
  monkeypatch.setenv("MUJOCO_GL", "egl")
  launch.start(["keys"])
  assert os.environ["XLA_PYTHON_CLIENT_PREALLOCATE"] == "true" and os.environ["MUJOCO_GL"] == "egl"


def test_the_prompt_exit_keeps_the_output_and_the_status(tmp_path):
  """Through a pipe (block-buffered), everything printed before the exit
  arrives, and the status is main's: 0 for a listing, 2 for a bad field."""
  env = dict(os.environ, PYTHONPATH=ROOT)
  ok = subprocess.run([sys.executable, "-m", "eval.cli", "keys", "--scenario", "clutter", "--policy", "dwa"],
                      cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
  assert ok.returncode == 0, ok.stderr
  lines = ok.stdout.strip().splitlines()
  assert any(ln.startswith("scenario.") for ln in lines) and lines[-1].strip().startswith("policy."), ok.stdout[-500:]
  bad = subprocess.run([sys.executable, "-m", "eval.cli", "eval", "--set", "policy.nope=1", "--num-episodes", "8"],
                       cwd=tmp_path, env=dict(env, BATCHNAV_MARKS="1"), capture_output=True, text=True, timeout=300)
  assert bad.returncode == 2
  err = bad.stderr.strip().splitlines()
  assert err[-2].startswith("batchnav: error: ") and "nope" in bad.stderr
  # BATCHNAV_MARKS: where the process went, as one JSON line after everything else it said
  assert err[-1].startswith(launch.marks.MARKS_PREFIX)
  marks = json.loads(err[-1][len(launch.marks.MARKS_PREFIX):])
  assert list(marks) == sorted(marks, key=marks.get) and marks["main_at_s"] <= marks["exit_at_s"], marks
  assert "device_thread_at_s" in marks and "run_episodes_at_s" not in marks   # refused before any evaluation
