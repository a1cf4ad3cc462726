"""The default batch on an accelerator is checked against the device's
memory with XLA's analysis of the compiled programs (the rollout and the
shortest-path columns), and shrunk where they would not fit
(eval/pipeline/evaluation.py fit_batch): a BARN world needs ten times the
clutter figure."""
import types

import numpy as np
import pytest

from eval.pipeline import evaluation
from eval.pipeline import spec as config_lib


class _Fake:
  def __init__(self, n, per_world):
    self.n, self.per_world = n, per_world

  def memory_analysis(self):
    return types.SimpleNamespace(temp_size_in_bytes=self.n * self.per_world, argument_size_in_bytes=0,
                                 output_size_in_bytes=0, alias_size_in_bytes=0)


def _fit(bs, per_world, limit, ndev=1):
  sizes = []

  def compile_at(n):
    sizes.append(n)
    return _Fake(n, per_world)
  got, prog = evaluation.fit_batch(compile_at, bs, limit, ndev)
  return got, prog, sizes


def test_a_batch_that_fits_is_compiled_once():
  got, prog, sizes = _fit(1024, 1000, limit=10_000_000)
  assert got == 1024 and sizes == [1024] and prog.n == 1024


def test_a_batch_too_large_shrinks_to_a_bucket_that_fits():
  got, prog, sizes = _fit(30_000, 39_000_000, limit=140 * 2**30)
  budget = 140 * 2**30 * evaluation.MEMORY_FRACTION
  assert got * 39_000_000 <= budget < 2 * got * 39_000_000      # fits, and not needlessly small
  assert got == evaluation.batch_bucket_floor(got) and prog.n == got and sizes == [30_000, got]


def test_a_first_guess_too_small_grows_to_what_the_measured_bytes_allow():
  """The first guess comes from a fixed per-world figure; worlds that need
  less than it (the lidar after its per-axis rewrite) get the batch their
  measured program allows, never more than the run wants."""
  sizes = []

  def compile_at(n):
    sizes.append(n)
    return _Fake(n, 1000)
  limit = 4096 * 1000 * 4          # room for 8,192 worlds at the half of memory a batch may take
  got, prog = evaluation.fit_batch(compile_at, 512, limit, most=30_000)
  assert sizes == [512, 8192] and got == 8192 and prog.n == 8192
  sizes.clear()
  got, _ = evaluation.fit_batch(compile_at, 512, limit, most=2048)
  assert got == 2048 and sizes == [512, 2048]
  sizes.clear()
  got, _ = evaluation.fit_batch(compile_at, 512, limit)          # no `most`: the guess stands
  assert got == 512 and sizes == [512]


def test_whole_worlds_per_device_and_a_floor_of_eight():
  got, _, _ = _fit(4096, 10**9, limit=10**9, ndev=4)
  assert got == 32            # 8 per device, though even that does not fit
  got, _, _ = _fit(4096, 1000, limit=4 * 1000 * 100, ndev=4)
  assert got % 4 == 0 and got * 1000 <= 4 * 1000 * 100 * evaluation.MEMORY_FRACTION


def test_no_analysis_keeps_the_batch():
  class NoAnalysis:
    def memory_analysis(self):
      return None
  assert evaluation.fit_batch(lambda n: NoAnalysis(), 512, 1)[0] == 512


@pytest.mark.parametrize("n", [8, 9, 15, 16, 17, 100, 1000, 30_000])
def test_bucket_floor_is_a_bucket_not_above_n(n):
  f = evaluation.batch_bucket_floor(n)
  assert f <= max(n, 8) and evaluation.batch_bucket(f) == f and evaluation.batch_bucket(f + 1) > f


def test_fitted_run_has_the_records_of_the_default_batch(monkeypatch):
  """A device whose memory holds fewer worlds than the default batch: the
  run uses a smaller batch, measured from the compiled program, and every
  episode's record is the one the default batch gives."""
  spec = config_lib.resolve("clutter", "state_machine", None, {"env.backend": "planar", "env.time_limit": "5"})
  eps = np.arange(24)
  ref, t_ref = evaluation.run_episodes(spec, eps, 0, batch_size=24, solvable=False)
  seen = {}
  real = evaluation.program_bytes

  def measured(c):
    seen.setdefault("bytes", []).append(real(c))
    return seen["bytes"][-1]
  monkeypatch.setattr(evaluation, "program_bytes", measured)
  monkeypatch.setattr(evaluation, "device_memory_limit", lambda: 10**12)   # fits: no change
  rec, t = evaluation.run_episodes(spec, eps, 0, solvable=False)
  assert t["batch_size"] == 24 and len(seen["bytes"]) == 1
  per_world = seen["bytes"][0] / 24
  limit = int(per_world * 12 / evaluation.MEMORY_FRACTION)            # room for about 12 worlds
  monkeypatch.setattr(evaluation, "device_memory_limit", lambda: limit)
  rec, t = evaluation.run_episodes(spec, eps, 0, solvable=False)
  assert 8 <= t["batch_size"] < 24 and t["num_batches"] == -(-24 // t["batch_size"])
  assert seen["bytes"][-1] <= limit * evaluation.MEMORY_FRACTION
  np.testing.assert_array_equal(rec["outcome"], ref["outcome"])
  # Bitwise: the program fitted is the one an explicit --batch-size of that size runs. (Against the
  # 24-world batch, this suite's XLA:CPU loop emitters may round a float column differently at
  # another batch size; XLA's default emitters, the CLI's, do not.)
  same, _ = evaluation.run_episodes(spec, eps, 0, batch_size=t["batch_size"], solvable=False)
  for k in same:
    np.testing.assert_array_equal(rec[k], same[k], err_msg=k)


def test_the_fitted_batch_holds_the_solvability_program_too(monkeypatch):
  """The shortest-path columns run at the rollout's batch after it: where
  their program needs more per world than the rollout, it is the one the
  batch is fitted to."""
  spec = config_lib.resolve("clutter", "state_machine", None, {"env.backend": "planar", "env.time_limit": "5"})
  eps = np.arange(24)
  seen = []
  real = evaluation.program_bytes

  def measured(c):
    seen.append(real(c))
    return seen[-1]
  monkeypatch.setattr(evaluation, "program_bytes", measured)
  monkeypatch.setattr(evaluation, "device_memory_limit", lambda: 10**12)
  ref, t = evaluation.run_episodes(spec, eps, 0)
  rollout_bytes, solver_bytes = seen
  assert t["batch_size"] == 24 and solver_bytes > rollout_bytes        # clutter's grid outweighs its rollout
  limit = int((rollout_bytes + solver_bytes) / 2 / evaluation.MEMORY_FRACTION)   # the rollout fits, the grid not
  monkeypatch.setattr(evaluation, "device_memory_limit", lambda: limit)
  rec, t = evaluation.run_episodes(spec, eps, 0)
  assert t["batch_size"] < 24 and max(seen[-2:]) <= limit * evaluation.MEMORY_FRACTION
  for k in ("outcome", "solvable", "shortest_path_m"):
    np.testing.assert_array_equal(rec[k], ref[k], err_msg=k)


def test_a_batch_size_the_device_cannot_hold_is_one_line(monkeypatch, capsys, tmp_path):
  """An explicit --batch-size is kept as given, but one whose compiled
  program needs more than the device has fails in one line naming it, not
  in the allocator."""
  from eval import cli
  monkeypatch.setattr(evaluation, "device_memory_limit", lambda: 100_000)
  rc = cli.main(["eval", "--scenario", "clutter", "--num-episodes", "8", "--batch-size", "8", "--no-plots",
                 "--set", "env.backend=planar", "--set", "env.time_limit=5", "--quiet", "--out", str(tmp_path / "o")])
  err = capsys.readouterr().err.strip().splitlines()
  assert rc == 2 and len(err) == 1
  assert err[0].startswith("batchnav: error: --batch-size=8: its program needs") and "GiB per device" in err[0]
  assert not (tmp_path / "o" / "summary.json").exists()


def test_barn_shortest_path_needs_little_memory_per_world():
  """The solvability columns (the grid shortest path of every world) run
  outside the fitted rollout, at its batch: their program must not need
  more per world than the rollout does. Vmapped over every cell at once,
  BARN's 26k cells x 365 pillars needed 39.5 MB a world, and 30,000 worlds
  asked an H200 for 1.06 TiB."""
  import jax.numpy as jnp

  from eval.pipeline import envs, rollout
  spec = config_lib.resolve("barn", "dwa", None, ["env.backend=planar", "scenario.worlds=all"])
  env = envs.env_for(spec)
  idx = np.arange(8)
  worlds = envs.worlds_of(env, rollout.episode_keys(0, idx), idx)
  _, of_worlds = envs.solver(env)
  per_world = evaluation.program_bytes(of_worlds.lower(worlds, spec.scenario_config).compile()) / 8
  assert per_world < 4e6, f"{per_world / 1e6:.1f} MB per world"
  ok, length = of_worlds(worlds, spec.scenario_config)
  assert np.all(np.asarray(ok)) and np.all((np.asarray(length) > 8.0) & (np.asarray(length) < 15.0))


def test_the_lidar_cast_holds_no_more_than_one_rays_by_slots_array():
  """The lidar's memory per world bounds the batch. Its box test is
  elementwise per axis (no (rays, slots, 2) stack reduced over the axis)
  and its circle test has no dot, so nothing but the final minimum over
  the slots reads an intermediate back: XLA:CPU keeps one (rays x slots)
  array of the masked distances, and a GPU fuses even that into the
  minimum. The stacked form held 5.7 of them on clutter (147 kB a world)."""
  import jax

  from eval.pipeline import envs, rollout
  from mjx_env import sensors
  spec = config_lib.resolve("clutter", "state_machine", None, {"env.backend": "planar"})
  env = envs.env_for(spec)
  lid = env.robot.lidar
  worlds = envs.worlds_of(env, rollout.episode_keys(0, np.arange(8)))

  def scan(w):
    origin, ang = sensors.lidar_geometry(lid, w.start)
    return sensors.cast(w, origin, lid.mount[2], ang)
  mem = jax.jit(jax.vmap(scan)).lower(worlds).compile().memory_analysis()
  slots = worlds.box_valid.shape[-1] + worlds.pillar_valid.shape[-1]
  one_array = lid.num_rays * slots * 4
  assert mem.temp_size_in_bytes / 8 <= 1.25 * one_array, f"{mem.temp_size_in_bytes / 8 / 1e3:.1f} kB per world"
