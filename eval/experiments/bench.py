"""`batchnav bench`: throughput of full episodes and of the lidar alone, by
batch size and backend, against C MuJoCo on the same host in the same run.

Workload clutter-24: TurtleBot3 kinematic, 24 obstacles (12 boxes, 12
pillars) + 4 walls in an 8 x 6 m arena, 360-ray lidar, 10 Hz control,
physics dt 0.01 s, state_machine, full episodes (60 s limit; an episode ends
at its own success / stuck / timeout, the batch when all have ended).

Reported per row: compile time (first call minus a warm call), episode
control steps/s (steps of episodes still running: the useful work),
batch control steps/s (batch size x steps the batch ran, finished episodes
included), physics steps/s (10 per control step), episodes/s, and on GPU
the peak device memory per world. Ratios against C MuJoCo are of episode
control steps/s, measured side by side.
"""
from __future__ import annotations

import dataclasses
import json
import os
import platform
import time

import jax
import numpy as np

from eval.pipeline import spec as config_lib
from eval.output import results
from eval.pipeline import rollout
from eval.pipeline import envs, evaluation, marks as marks_lib
from eval.pipeline.envs import env_for
from mjx_env import sensors

WORKLOADS = {
    "clutter-24": {"scenario.max_boxes": 12, "scenario.max_pillars": 12, "scenario.boxes_min": 12,
                   "scenario.boxes_max": 12, "scenario.pillars_min": 12, "scenario.pillars_max": 12,
                   "scenario.arena_length": 8.0, "scenario.arena_width": 6.0,
                   "env.time_limit": 60.0, "env.physics_dt": 0.01, "env.control_period": 0.1},
}


def spec_for(workload: str, backend: str, extra: dict | None = None) -> config_lib.RunSpec:
  sets = dict(WORKLOADS[workload], **{"env.backend": backend}, **(extra or {}))
  return config_lib.resolve("clutter", "state_machine", "turtlebot3_burger", sets)


def _peak_bytes() -> int | None:
  try:
    st = jax.devices()[0].memory_stats()
  except Exception:
    return None
  return None if not st else st.get("peak_bytes_in_use")


def rollout_row(spec: config_lib.RunSpec, batch: int, reps: int = 1,
                devices: int = 1) -> tuple[dict, np.ndarray]:
  """One timed row and the episodes' outcomes; with `devices` > 1 the batch
  is sharded over the first `devices` local devices (eval's shard_worlds)."""
  env = env_for(spec)
  run = envs.runner(env, spec.policy)
  keys = rollout.episode_keys(0, np.arange(batch))
  if devices > 1:
    keys = envs.shard_worlds(keys, jax.local_devices()[:devices])
  t0 = time.perf_counter()
  rec = jax.block_until_ready(run(spec.params, keys, spec.scenario_config, spec.env_config)).columns()
  first = time.perf_counter() - t0
  walls = []
  for _ in range(reps):
    t0 = time.perf_counter()
    rec = jax.block_until_ready(run(spec.params, keys, spec.scenario_config, spec.env_config)).columns()
    walls.append(time.perf_counter() - t0)
  wall = float(np.median(walls))
  dur = np.asarray(rec["duration_s"])
  cp = spec.env_config.control_period
  useful = float(dur.sum() / cp)
  batch_steps = float(batch * np.ceil(dur.max() / cp / rollout.CHUNK) * rollout.CHUNK)
  sub = spec.env_config.substeps
  peak = _peak_bytes()
  outcome = np.asarray(rec["outcome"])
  row = {"backend": spec.env_config.backend, "batch": batch, "devices": devices, "compile_s": first - wall,
         "wall_s": wall, "episode_control_steps_per_s": useful / wall,
         "batch_control_steps_per_s": batch_steps / wall,
         "physics_steps_per_s": useful * sub / wall, "episodes_per_s": batch / wall,
         "peak_bytes": peak, "peak_bytes_per_world": None if peak is None else peak / batch,
         "outcomes": np.bincount(outcome, minlength=5).tolist()}
  return row, outcome


def lidar_row(spec: config_lib.RunSpec, batch: int, reps: int = 5, chunk: int = 0) -> dict:
  """Lidar alone on `batch` worlds of the spec: rays/s of sensors.cast
  (chunk 0: every ray against every slot at once; > 0: a scan over the slots
  keeping the running minimum)."""
  env = env_for(spec)
  keys = rollout.episode_keys(0, np.arange(batch))
  worlds = envs.worlds_of(env, keys)
  lid = env.robot.lidar
  prims = worlds.box_valid.shape[-1] + worlds.pillar_valid.shape[-1]

  @jax.jit
  def scan(worlds, yaw):
    def one(w):
      o, a = sensors.lidar_geometry(lid, w.start.at[2].add(yaw))
      return sensors.cast(w, o, lid.mount[2], a, 0.0, chunk)
    return jax.vmap(one)(worlds)

  jax.block_until_ready(scan(worlds, 0.0))
  walls = []
  for i in range(reps):
    t0 = time.perf_counter()
    jax.block_until_ready(scan(worlds, 0.01 * (i + 1)))
    walls.append(time.perf_counter() - t0)
  wall = float(np.median(walls))
  return {"scenario": spec.scenario, "chunk": chunk, "batch": batch, "rays": lid.num_rays,
          "primitives": prims, "wall_s": wall, "peak_bytes": _peak_bytes(),
          "rays_per_s": batch * lid.num_rays / wall,
          "ray_primitive_tests_per_s": batch * lid.num_rays * prims / wall}


def baseline(spec: config_lib.RunSpec, episodes: int, control_steps: int, processes=None) -> dict:
  if spec.env_config.drive == "wheeled":
    # Full episodes of the wheeled model in C MuJoCo (mj_step, mj_multiRay,
    # the state machine), cut at control_steps.
    from eval.cmujoco import episodes as cmujoco_episodes
    c = spec.env_config
    spec = dataclasses.replace(spec, env_config=dataclasses.replace(
        c, time_limit=control_steps * c.control_period))
    timing: dict = {}
    cmujoco_episodes.run(spec, 0, np.arange(episodes), processes, timing=timing)
    return timing
  from eval.cmujoco import baseline as baseline_cmujoco
  env = env_for(spec)
  keys = rollout.episode_keys(0, np.arange(episodes))
  worlds = envs.worlds_of(env, keys)
  w = jax.tree.map(np.asarray, worlds)
  ws = [{k: np.asarray(getattr(w, k))[i] for k in ("box_half", "box_pos", "box_yaw", "pillar_radius",
                                                   "pillar_pos", "start")} for i in range(episodes)]
  params = baseline_cmujoco.state_machine_params(spec.params)
  sc = spec.scenario_config
  return baseline_cmujoco.run(env.robot, sc.num_boxes, sc.num_pillars, spec.env_config.physics_dt,
                              spec.env_config.substeps, control_steps, ws, params, processes)


def _secs(x) -> str:
  return "n/a" if x is None else f"{x:.1f} s"


def end_to_end(num_episodes: int, backend: str, cache_dir: str, extra_args=(), repeats: int = 3) -> dict:
  """`batchnav eval` as a user runs it (a fresh process: import, resolve,
  compile or load from the persistent cache, every batch, annotation,
  results files), cold (an empty compilation cache) and then warm (the same
  command again), and two baselines of the warm run from the same run:
  - plain: the same command through `eval.cli.main` in a bare process, as
    before eval/launch.py (no device started beside the imports, JAX's
    up-front reservation of the device's memory, the interpreter's
    teardown at exit);
  - traced: every program traced again (the program cache off, the
    compilation cache warm: what a warm start cost before the programs
    were kept), once to fill the compilation cache with its executables,
    then warm.
  warm and plain alternate `repeats` times; their figures are the runs'
  medians by wall (each run's wall in *_walls_s). Wall times of the whole
  command, and of the evaluation's phases (programs compiled or read from
  the cache, worlds and plans, rollouts, solvability columns, annotation)."""
  import shutil
  import subprocess
  import sys
  import tempfile
  shutil.rmtree(cache_dir, ignore_errors=True)
  env = dict(os.environ, BATCHNAV_COMPILE_CACHE=cache_dir, BATCHNAV_MARKS="1")
  env.pop("JAX_COMPILATION_CACHE_DIR", None)
  row = {"num_episodes": num_episodes, "backend": backend, "args": list(extra_args)}
  out = tempfile.mkdtemp(prefix="batchnav_e2e_")
  cmd = ["eval", "--num-episodes", str(num_episodes), "--no-plots", "--quiet", "--overwrite",
         "--set", f"env.backend={backend}", "--out", out, *extra_args]
  user = [sys.executable, "-m", "eval.cli", *cmd]
  bare = [sys.executable, "-c", "import sys; from eval.cli import main; sys.exit(main(sys.argv[1:]))", *cmd]
  plain_env = {k: v for k, v in env.items() if k != "XLA_PYTHON_CLIENT_PREALLOCATE"}
  traced = dict(env, BATCHNAV_PROGRAM_CACHE="off")

  def one(argv, e) -> dict:
    t0 = time.perf_counter()
    p = subprocess.run(argv, env=e, check=True, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    s = results.read_json(os.path.join(out, "summary.json"))
    marks = s["timing"].get("marks")
    for line in p.stderr.splitlines():   # every mark, the exit's included (launch.finish)
      if line.startswith(marks_lib.MARKS_PREFIX):
        marks = json.loads(line[len(marks_lib.MARKS_PREFIX):])
    row["batch_size"] = s["timing"]["batch_size"]
    return {"wall_s": wall, "eval_s": s["timing"]["wall_s"],
            "control_steps_per_s": s["timing"]["episode_control_steps"] / wall,
            "phases_s": {k[:-2]: s["timing"].get(k) for k in evaluation.TIMING_PHASES},
            "first_rollout_at_s": s["timing"].get("first_rollout_at_s"),   # since the process started
            "setup_s": s["timing"].get("setup_s"), "marks": marks}

  def keep(label, runs) -> None:
    mid = sorted(runs, key=lambda r: r["wall_s"])[len(runs) // 2]
    row.update({f"{label}_{k}": v for k, v in mid.items()})
    if len(runs) > 1:
      row[f"{label}_walls_s"] = [r["wall_s"] for r in runs]

  keep("cold", [one(user, env)])
  warm, plain = [], []
  for _ in range(max(1, repeats)):
    warm.append(one(user, env))
    plain.append(one(bare, plain_env))
  keep("warm", warm)
  keep("plain_warm", plain)
  keep("traced_first", [one(user, traced)])
  keep("traced_warm", [one(user, traced)])
  shutil.rmtree(out, ignore_errors=True)
  return row


def run(workload: str, backends, batch_sizes, lidar_batches, baseline_episodes: int,
        baseline_steps: int, out: str | None, extra: dict | None = None, log=print,
        devices=None, lidar_chunks=(0,), barn_lidar: bool = False, e2e_episodes: int = 0,
        baseline_runs: int = 1, baseline_min_s: float = 0.0, e2e_args=()) -> dict:
  """`devices` (a list of device counts, e.g. [1, 2, 4]): a scaling run;
  batch_sizes are then per device, each row's batch is size x devices, and
  a row records its scaling efficiency against the 1-device row and whether
  its first `size` episodes end exactly as on one device."""
  dev = jax.devices()[0]
  report = {"workload": workload, "config": WORKLOADS[workload], "extra": extra or {},
            "device": f"{dev.platform}:{getattr(dev, 'device_kind', '')}", "num_devices": jax.device_count(),
            "host": {"cpus": os.cpu_count(), "machine": platform.machine()},
            "versions": results.versions(), "rollout": [], "lidar": [], "baseline": None}
  counts = list(devices) if devices else [1]
  for be in backends:
    spec = spec_for(workload, be, extra)
    one = {}   # per-device size -> the 1-device row
    failed = False
    for b in batch_sizes:
      if failed:
        break
      for n in counts:
        batch = b * n if devices else b
        try:
          row, outcome = rollout_row(spec, batch, devices=n)
        except Exception as e:  # out of memory at the largest sizes: record and stop growing
          report["rollout"].append({"backend": be, "batch": batch, "devices": n,
                                    "error": str(e).splitlines()[0][:200]})
          log(f"{be} batch {batch}: failed ({str(e).splitlines()[0][:120]})")
          failed = True
          break
        if n == 1:
          one[b] = (row, outcome)
        elif b in one:
          ref, ref_outcome = one[b]
          row["scaling_efficiency"] = (row["episode_control_steps_per_s"]
                                       / (n * ref["episode_control_steps_per_s"]))
          row["outcomes_match_one_device"] = bool(np.array_equal(outcome[:len(ref_outcome)], ref_outcome))
        report["rollout"].append(row)
        if out:
          _write(out, report)
        log(f"{be:>7} batch {batch:>7} on {n} device(s): {row['episode_control_steps_per_s']:>12,.0f} "
            f"episode ctrl steps/s, {row['batch_control_steps_per_s']:>12,.0f} batch ctrl steps/s, "
            f"compile {row['compile_s']:.1f} s"
            + (f", {row['peak_bytes_per_world'] / 1e3:.1f} kB/world" if row["peak_bytes_per_world"] else "")
            + (f", efficiency {row['scaling_efficiency']:.2f}, outcomes match 1 device: "
               f"{row['outcomes_match_one_device']}" if "scaling_efficiency" in row else ""))
  spec = spec_for(workload, "mjx", extra)
  lidar_specs = [spec] + ([config_lib.resolve("barn", "state_machine", None, {})] if barn_lidar else [])
  for ls in lidar_specs:
    for chunk in lidar_chunks:
      for b in lidar_batches:
        try:
          row = lidar_row(ls, b, chunk=chunk)
        except Exception as e:
          report["lidar"].append({"scenario": ls.scenario, "chunk": chunk, "batch": b,
                                  "error": str(e).splitlines()[0][:200]})
          log(f"  lidar {ls.scenario} chunk {chunk} batch {b}: failed ({str(e).splitlines()[0][:120]})")
          break
        report["lidar"].append(row)
        if out:
          _write(out, report)
        log(f"  lidar {ls.scenario:>7} chunk {chunk:>3} batch {b:>7}: {row['rays_per_s']:.3e} rays/s "
            f"({row['rays']} rays x {row['primitives']} primitives)")
  if e2e_episodes > 0:
    import tempfile
    for be in backends:
      row = end_to_end(e2e_episodes, be, os.path.join(tempfile.gettempdir(), f"batchnav_e2e_cache_{be}"),
                       e2e_args)
      report.setdefault("end_to_end", []).append(row)
      if out:
        _write(out, report)
      log(f"end to end, {be}, {e2e_episodes} episodes: cold {row['cold_wall_s']:.1f} s, warm "
          f"{row['warm_wall_s']:.1f} s ({row['warm_control_steps_per_s']:,.0f} control steps/s warm), "
          f"warm with the programs traced {row['traced_warm_wall_s']:.1f} s, warm without eval/launch.py "
          f"{row['plain_warm_wall_s']:.1f} s")
  if baseline_episodes > 0:
    runs, eps = [], baseline_episodes
    for _ in range(max(1, baseline_runs)):
      r = baseline(spec, eps, baseline_steps)
      if r["wall_s"] < baseline_min_s:   # too short to time: scale up and time again
        eps = int(np.ceil(eps * baseline_min_s / max(r["wall_s"], 1e-3) * 1.1))
        r = baseline(spec, eps, baseline_steps)
      runs.append(r)
    med = sorted(runs, key=lambda r: r["control_steps_per_s"])[len(runs) // 2]
    report["baseline"] = {**med, "runs": [r["control_steps_per_s"] for r in runs]}
    bl = report["baseline"]
    log(f"C MuJoCo, {bl['processes']} processes, median of {len(runs)}: "
        f"{bl['control_steps_per_s']:,.0f} control steps/s")
    for row in report["rollout"]:
      if "error" not in row:
        row["speedup_vs_cmujoco"] = row["episode_control_steps_per_s"] / bl["control_steps_per_s"]
  if out:
    _write(out, report)
  return report


def _write(out: str, report: dict) -> None:
  os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
  results.write_json(out, report)


def format_table(rep: dict) -> str:
  drive = rep.get("extra", {}).get("env.drive", "kinematic")
  lines = [f"workload {rep['workload']}, {drive} drive, on {rep['device']} ({rep['host']['cpus']} CPU cores)",
           f"{'backend':>8} {'batch':>8} {'compile s':>9} {'episode ctrl/s':>15} {'batch ctrl/s':>14} "
           f"{'physics/s':>13} {'episodes/s':>10} {'kB/world':>9} {'x C MuJoCo':>10}"]
  for r in rep["rollout"]:
    if "error" in r:
      lines.append(f"{r['backend']:>8} {r['batch']:>8}  failed: {r['error'][:60]}")
      continue
    kb = f"{r['peak_bytes_per_world'] / 1e3:.1f}" if r.get("peak_bytes_per_world") else "-"
    sp = f"{r['speedup_vs_cmujoco']:.1f}" if "speedup_vs_cmujoco" in r else "-"
    scale = ""
    if r.get("devices", 1) > 1 or any(x.get("devices", 1) > 1 for x in rep["rollout"]):
      scale = f"  devices {r.get('devices', 1)}"
      if "scaling_efficiency" in r:
        scale += (f", efficiency {r['scaling_efficiency']:.2f}, "
                  f"outcomes {'=' if r['outcomes_match_one_device'] else '!='} 1 device")
    lines.append(f"{r['backend']:>8} {r['batch']:>8} {r['compile_s']:>9.1f} "
                 f"{r['episode_control_steps_per_s']:>15,.0f} {r['batch_control_steps_per_s']:>14,.0f} "
                 f"{r['physics_steps_per_s']:>13,.0f} {r['episodes_per_s']:>10.1f} {kb:>9} {sp:>10}{scale}")
  for r in rep["lidar"]:
    if "error" in r:
      lines.append(f"lidar {r.get('scenario', '')} chunk {r.get('chunk', 0)} batch {r['batch']}: failed")
      continue
    lines.append(f"lidar {r.get('scenario', 'clutter')} ({r['rays']} rays x {r['primitives']} slots), chunk "
                 f"{r.get('chunk', 0)}, batch {r['batch']}: {r['rays_per_s']:.3e} rays/s, "
                 f"{r['ray_primitive_tests_per_s']:.3e} ray-primitive tests/s")
  for r in rep.get("end_to_end", []):
    traced = (f"; first rollout {_secs(r['warm_first_rollout_at_s'])} after the start (traced programs: "
              f"{r['traced_warm_wall_s']:.1f} s wall, first rollout at "
              f"{_secs(r['traced_warm_first_rollout_at_s'])}; warm / traced "
              f"{r['warm_wall_s'] / r['traced_warm_wall_s']:.2f})") if "traced_warm_wall_s" in r else ""
    plain = (f"; without eval/launch.py's start and exit {r['plain_warm_wall_s']:.1f} s (warm / that "
             f"{r['warm_wall_s'] / r['plain_warm_wall_s']:.2f})") if "plain_warm_wall_s" in r else ""
    lines.append(f"batchnav eval --num-episodes {r['num_episodes']} ({r['backend']}, batch {r['batch_size']}): "
                 f"cold {r['cold_wall_s']:.1f} s, warm {r['warm_wall_s']:.1f} s wall; warm "
                 f"{r['warm_control_steps_per_s']:,.0f} control steps/s end to end{traced}{plain}")
    if r.get("warm_marks"):   # where the warm command's start went (eval/launch.py's MARKS)
      lines.append("  warm start, seconds since the process began: " + ", ".join(
          f"{k[:-5] if k.endswith('_at_s') else k} {v:.2f}" for k, v in r["warm_marks"].items())
          + f"; setup {_secs(r.get('warm_setup_s'))}, evaluation {r['warm_eval_s']:.2f} s, "
          f"wall {r['warm_wall_s']:.2f} s")
  if rep["baseline"]:
    b = rep["baseline"]
    runs = b.get("runs")
    lines.append(f"C MuJoCo baseline: {b['processes']} processes, {b['control_steps_per_s']:,.0f} control "
                 f"steps/s ({b['physics_steps_per_s']:,.0f} physics steps/s)"
                 + (f", median of {len(runs)} timings of >= {b['wall_s']:.0f} s" if runs else ""))
  return "\n".join(lines)
