"""The world batch sharded over 4 (forced host) devices gives the same
per-episode results as one device."""
import os
import subprocess
import sys

import numpy as np

SCRIPT = """
import sys, numpy as np, jax
from eval.pipeline import spec as config
from eval.pipeline import evaluation
spec = config.resolve(sets=["time_limit=3", "env.backend=planar"])
rec, _ = evaluation.run_episodes(spec, np.arange(8), 0, solvable=False)
assert jax.device_count() == int(sys.argv[2]), jax.devices()
np.savez(sys.argv[1], **{k: v for k, v in rec.items() if v.dtype.kind != "U"})
"""


def _run(tmp_path, devices):
  out = str(tmp_path / f"rec{devices}.npz")
  # One device keeps the suite's XLA flags (part of the compile cache key), so
  # it reuses the program test_guarantees compiles for the same spec and batch.
  env = dict(os.environ)
  if devices > 1:
    env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={devices} {env.get('XLA_FLAGS', '')}"
  subprocess.run([sys.executable, "-c", SCRIPT, out, str(devices)], env=env, check=True,
                 capture_output=True)
  return dict(np.load(out))


def test_four_devices_match_one(tmp_path):
  one, four = _run(tmp_path, 1), _run(tmp_path, 4)
  assert sorted(one) == sorted(four)
  for k in one:
    np.testing.assert_array_equal(one[k], four[k], err_msg=k)
  assert len(one["outcome"]) == 8


def test_bench_scaling_run_on_two_devices(tmp_path):
  """`batchnav bench --devices 1,2`: batch per device, the 2-device row has
  its efficiency and the same outcomes as one device for the shared episodes."""
  import json
  out = tmp_path / "bench.json"
  env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count=2 {os.environ.get('XLA_FLAGS', '')}")
  subprocess.run([sys.executable, "-m", "eval.cli", "bench", "--devices", "1,2", "--backends", "planar",
                  "--batch-sizes", "4", "--lidar-batches", "4", "--baseline-episodes", "0",
                  "--time-limit", "2", "--out", str(out), "--quiet"], env=env, check=True,
                 capture_output=True)
  rows = json.loads(out.read_text())["rollout"]
  assert [(r["devices"], r["batch"]) for r in rows] == [(1, 4), (2, 8)]
  assert rows[1]["outcomes_match_one_device"] is True
  assert rows[1]["scaling_efficiency"] > 0
