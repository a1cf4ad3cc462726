"""The world batch sharded over 4 (forced host) devices gives the same
per-episode results as one device."""
import os
import subprocess
import sys

import jax
import numpy as np
import pytest

from eval.pipeline import evaluation
from eval.pipeline import spec as config

SETS = ["time_limit=3", "env.backend=planar"]
SCRIPT = f"""
import sys, numpy as np, jax
from eval.pipeline import spec as config
from eval.pipeline import evaluation
spec = config.resolve(sets={SETS!r})
rec, _ = evaluation.run_episodes(spec, np.arange(8), 0, solvable=False)
assert jax.device_count() == int(sys.argv[2]), jax.devices()
np.savez(sys.argv[1], **{{k: v for k, v in rec.items() if v.dtype.kind != "U"}})
from eval import cli
assert cli.main(["bench", "--devices", "1,2", "--backends", "planar", "--batch-sizes", "4",
                 "--lidar-batches", "4", "--baseline-episodes", "0", "--time-limit", "2",
                 "--set", "env.physics_dt=0.05", "--out", sys.argv[3], "--quiet"]) == 0
"""


def _records(rec) -> dict:
  return {k: np.asarray(v) for k, v in rec.items() if np.asarray(v).dtype.kind != "U"}


@pytest.fixture(scope="module")
def four_devices(tmp_path_factory):
  """One subprocess with 4 devices (the device count is fixed at start-up)
  runs SCRIPT: the 8 episodes' records, then `batchnav bench --devices 1,2`
  (the first 2 of its devices). Returns the directory of both files."""
  d = tmp_path_factory.mktemp("four_devices")
  env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count=4 {os.environ.get('XLA_FLAGS', '')}")
  subprocess.run([sys.executable, "-c", SCRIPT, str(d / "rec4.npz"), "4", str(d / "bench.json")],
                 env=env, check=True, capture_output=True)
  return d


def test_four_devices_match_one(four_devices):
  """The records on four devices against one device in this process, the
  program test_guarantees runs for the same spec."""
  assert jax.device_count() == 1
  one = _records(evaluation.run_episodes(config.resolve(sets=SETS), np.arange(8), 0, solvable=False)[0])
  four = dict(np.load(four_devices / "rec4.npz"))
  assert sorted(one) == sorted(four)
  for k in one:
    np.testing.assert_array_equal(one[k], four[k], err_msg=k)
  assert len(one["outcome"]) == 8


def test_bench_scaling_run_on_two_devices(four_devices):
  """`batchnav bench --devices 1,2` (SCRIPT, on 2 of 4 devices): batch per
  device, the 2-device row has its efficiency and the same outcomes as one
  device for the shared episodes; `--set` reaches the rows (a physics dt of
  0.05 s: 2 physics steps per control step)."""
  import json
  rep = json.loads((four_devices / "bench.json").read_text())
  rows = rep["rollout"]
  assert rep["extra"]["env.physics_dt"] == "0.05"
  assert rows[0]["physics_steps_per_s"] == pytest.approx(2 * rows[0]["episode_control_steps_per_s"])
  assert [(r["devices"], r["batch"]) for r in rows] == [(1, 4), (2, 8)]
  assert rows[1]["outcomes_match_one_device"] is True
  assert rows[1]["scaling_efficiency"] > 0
