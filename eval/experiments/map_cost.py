"""Wall time of one control step (env.step, vmapped over worlds, jitted) for
map worlds against the default clutter world, on this machine's JAX device.

  .venv/bin/python -m eval.experiments.map_cost [--worlds 64] [--steps 20] [--backends planar,mjx] [--contact-slots K]
  .venv/bin/python -m eval.experiments.map_cost --lidar-check [--poses 50]
  .venv/bin/python -m eval.experiments.map_cost --parts [--worlds 16]
  .venv/bin/python -m eval.experiments.map_cost --index [--worlds 16] [--seconds 20] [--repeats 5] [--backends planar,mjx] [--contact-slots K] [--out FILE.json]

Prints one line per (scenario, backend): box / pillar slots, lidar ray-box
pairs per scan, and milliseconds per control step of the batch (median of
--repeats timed runs of --steps steps each, after one warm-up run).
--lidar-check instead compares the lidar on map worlds with C MuJoCo's
mj_multiRay on the exported world (mjcf.export_world) at --poses random
admissible poses per shipped map, and prints the hit/miss agreement and the
largest range difference.
--index times evaluation rollouts on each map (and on depot tiled 2 x 2)
with the tile index (the default, mjx_env/maps/lidar_index.py) and without
it (every box slot), alternately in one process, and checks that their
episode records are bitwise the same.
"""
from __future__ import annotations

import argparse
import os
import statistics
import time

import jax
import jax.numpy as jnp

import mjx_env
from mjx_env import scenarios
from eval import experiments

CASES = (("clutter", {}), ("map", {"map": "turtlebot3_world"}), ("map", {"map": "depot"}))


def time_step(scenario: str, overrides: dict, backend: str, worlds: int, steps: int, repeats: int,
              contact_slots: int = 0):
  cls, _ = scenarios.get(scenario)
  cfg = mjx_env.EnvConfig(backend=backend, contact_slots=contact_slots if backend == "mjx" else 0)
  cfg.check()
  env = mjx_env.NavEnv(scenario, cls(**overrides), cfg)
  reset = jax.jit(jax.vmap(env.reset))
  step = jax.jit(jax.vmap(env.step))
  s = reset(jax.random.split(jax.random.PRNGKey(0), worlds))
  act = jnp.tile(jnp.array([0.1, 0.3], jnp.float32), (worlds, 1))

  def run(s):
    for _ in range(steps):
      s = step(s, act)
    return jax.block_until_ready(s)

  s = run(s)                      # compile + warm-up
  times = []
  for _ in range(repeats):
    t = time.perf_counter()
    s = run(s)
    times.append((time.perf_counter() - t) / steps)
  sc = env.scenario_config
  return sc.num_boxes, sc.num_pillars, env.robot.lidar.num_rays, 1e3 * statistics.median(times)


def _tiled_depot(d: str) -> str:
  """A map four times depot's area (its image tiled 2 x 2, 4,524
  rectangles), written into directory d: the index's case of a building-
  sized map. Returns its YAML path."""
  import numpy as np
  from PIL import Image

  from mjx_env import maps
  src = maps.resolve("depot")
  img = np.asarray(Image.open(os.path.join(os.path.dirname(src), "depot.pgm")))
  Image.fromarray(np.block([[img, img], [img, img]])).save(os.path.join(d, "depot_2x2.pgm"))
  text = open(src).read().replace("image: depot.pgm", "image: depot_2x2.pgm")
  path = os.path.join(d, "depot_2x2.yaml")
  with open(path, "w") as f:
    f.write(text)
  return path


def index_compare(worlds: int, seconds: float, repeats: int, backends, out_path: str | None,
                  contact_slots: int = 0) -> int:
  """Evaluation rollouts (state_machine, the runner `batchnav eval` runs, a
  `seconds` time limit) on each map with and without the tile index: both
  compiled, then run alternately (every box, index, every box, ...) so
  that the machine's drift falls on both alike; medians of `repeats` runs
  each, and the episode records of both compared bitwise."""
  import tempfile

  import numpy as np

  import policies
  from eval.output import results
  from eval.pipeline import rollout
  from mjx_env.scenarios import occupancy_map as om
  rows = []
  pol = policies.get("state_machine")
  print(f"device: {jax.devices()[0].device_kind}, {worlds} worlds, state_machine, {seconds:g} s episodes")
  with tempfile.TemporaryDirectory() as tmp:
    maps_ = {"turtlebot3_world": "turtlebot3_world", "depot": "depot", "depot 2x2": _tiled_depot(tmp)}
    for be in backends:
      cfg = mjx_env.EnvConfig(backend=be, time_limit=seconds, contact_slots=contact_slots if be == "mjx" else 0)
      for label, m in maps_.items():
        sc = om.MapConfig(map=m, max_boxes=8192)
        got = {}
        eps = np.arange(worlds)
        keys, ep = rollout.episode_keys(0, eps), jnp.asarray(eps, jnp.int32)
        w = plans = None   # the worlds do not depend on the index: made once, run by both
        for on in (False, True):
          env = mjx_env.NavEnv("map", sc, cfg, lidar_index=on)
          if w is None:
            w, plans = rollout.make_prelude(env)(keys, ep, sc)
          args = (pol.default_params(env.robot), keys, sc, cfg, w, ep, plans)
          t0 = time.perf_counter()
          prog = rollout.make_runner(env, pol).lower(*args).compile()
          got[on] = {"env": env, "prog": prog, "args": args, "compile": time.perf_counter() - t0, "times": []}
        for _ in range(repeats):
          for on in (False, True):
            g = got[on]
            t = time.perf_counter()
            g["rec"] = jax.block_until_ready(g["prog"](*g["args"]))
            g["times"].append(time.perf_counter() - t)
        s_ = {on: statistics.median(got[on]["times"]) for on in got}
        same = all(np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)
                   for a, b in zip(jax.tree.leaves(got[False]["rec"]), jax.tree.leaves(got[True]["rec"])))
        env = got[True]["env"]
        idx = env.box_index
        row = {"backend": be, "map": label, "worlds": worlds, "episode_s": seconds,
               "boxes": env.scenario_config.num_boxes, "rays": env.robot.lidar.num_rays,
               "contact_slots": cfg.contact_slots, "index_width": idx.width if idx is not None else None,
               "rollout_s_every_box": s_[False], "rollout_s_index": s_[True], "speedup": s_[False] / s_[True],
               "runs_s_every_box": got[False]["times"], "runs_s_index": got[True]["times"],
               "compile_s_every_box": got[False]["compile"], "compile_s_index": got[True]["compile"],
               "records_bitwise_same": bool(same)}
        rows.append(row)
        print(f"{be:7s} {label:18s} boxes {row['boxes']:5d} tile list {row['index_width'] or '-':>5}"
              f"  every box {s_[False]:7.2f} s, index {s_[True]:7.2f} s ({row['speedup']:.2f}x);"
              f" compile {row['compile_s_every_box']:.1f} s / {row['compile_s_index']:.1f} s;"
              f" same records: {same}", flush=True)
  if out_path:
    results.write_json(out_path, {"rows": rows, "repeats": repeats, "policy": "state_machine",
                                  "device": str(jax.devices()[0]), "versions": results.versions()})
  return 0 if all(r["records_bitwise_same"] for r in rows) else 1


def parts(worlds: int, repeats: int = 10) -> None:
  """Times the per-world pieces alone: one lidar scan (sensors.cast), the
  planar contact query (planar_drive._nearest) and the clearance."""
  from mjx_env import planar_backend, robots, sensors, world as world_lib
  rob = robots.get("turtlebot3_burger")
  ang = jnp.asarray(rob.lidar.angles())
  for scenario, ov in CASES:
    cls, gen = scenarios.get(scenario)
    cfg = cls(**ov)
    ws = jax.jit(jax.vmap(lambda k: gen(cfg, k, rob.radius)))(jax.random.split(jax.random.PRNGKey(0), worlds))
    fns = {"lidar scan": jax.jit(jax.vmap(lambda w: sensors.cast(w, w.start[:2], rob.lidar.mount[2], ang + w.start[2]))),
           "planar contact query": jax.jit(jax.vmap(lambda w: planar_backend._nearest(w, w.start[:2], 0.0))),
           "clearance": jax.jit(jax.vmap(lambda w: world_lib.clearance(w, w.start[:2], rob.radius, 0.0)))}
    out = []
    for label, fn in fns.items():
      jax.block_until_ready(fn(ws))
      t = time.perf_counter()
      for _ in range(repeats):
        jax.block_until_ready(fn(ws))
      out.append(f"{label} {1e3 * (time.perf_counter() - t) / repeats:.2f} ms")
    name = scenario + (f"({ov['map']})" if ov else "")
    print(f"{name:24s} {worlds} worlds: " + ", ".join(out), flush=True)


def lidar_check(poses: int) -> None:
  import math

  import mujoco
  import numpy as np

  from mjx_env import maps, mjcf, robots, sensors
  from mjx_env.scenarios import occupancy_map as om
  for name, robot in (("turtlebot3_world", "turtlebot3_burger"), ("depot", "rosbot2")):
    rob = robots.get(robot)
    spec = rob.lidar
    cfg = om.MapConfig(map=name)
    smp = maps.sampling(cfg.geometry(), rob.radius, cfg.clearance_margin, cfg.min_goal_distance)
    w = jax.tree.map(np.asarray, jax.jit(lambda k: om.generate(cfg, k, rob.radius))(jax.random.PRNGKey(0)))
    cast = jax.jit(lambda o, a: sensors.cast(w, o, spec.mount[2], a))
    rng = np.random.default_rng(0)
    ours, ref = [], []
    for j in rng.choice(len(smp.xy), poses, replace=False):
      pose = np.array([*smp.xy[j], rng.uniform(-math.pi, math.pi)], np.float32)
      origin, ang = sensors.lidar_geometry(spec, jnp.asarray(pose))
      ours.append(np.asarray(cast(origin, ang)))
      m = mujoco.MjModel.from_xml_string(mjcf.export_world(w.replace(start=pose), rob))
      d = mujoco.MjData(m)
      mujoco.mj_forward(m, d)
      a = np.asarray(ang, np.float64)
      vec = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], -1).reshape(-1)
      gid, dist = np.zeros(len(a), np.int32), np.zeros(len(a))
      body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "robot")
      mujoco.mj_multiRay(m, d, np.array([float(origin[0]), float(origin[1]), spec.mount[2]]), vec,
                         None, 1, body, gid, dist, None, len(a), mujoco.mjMAXVAL)
      ref.append(np.where(dist < 0, np.inf, dist))
    o, r = np.concatenate(ours), np.concatenate(ref)
    both = np.isfinite(o) & np.isfinite(r)
    print(f"{name} ({robot}, {len(cfg.geometry().rects)} boxes): {poses} poses, {o.size} rays, "
          f"hit/miss agreement {np.mean(np.isfinite(o) == np.isfinite(r)) * 100:.3f} %, "
          f"max |ours - mj_multiRay| {np.abs(o[both] - r[both]).max():.2e} m, "
          f"median {np.median(np.abs(o[both] - r[both])):.1e} m", flush=True)


def parser() -> argparse.ArgumentParser:
  ap = experiments.argument_parser("python -m eval.experiments.map_cost", __doc__)
  ap.add_argument("--worlds", type=int, default=64, help="worlds per vmapped step (default 64)")
  ap.add_argument("--steps", type=int, default=20, help="control steps per timing (default 20)")
  ap.add_argument("--repeats", type=int, default=3, help="timed runs after a warm-up; the median is reported (default 3)")
  ap.add_argument("--backends", default="planar,mjx", help="comma list of backends (default planar,mjx)")
  ap.add_argument("--contact-slots", type=int, default=0,
                  help="env.contact_slots of the mjx rows (0: every slot)")
  ap.add_argument("--lidar-check", action="store_true", help="also check the lidar against mj_multiRay on both shipped maps")
  ap.add_argument("--poses", type=int, default=50, help="--lidar-check: sampled poses per map (default 50)")
  ap.add_argument("--parts", action="store_true", help="time the lidar scan and contact query alone")
  ap.add_argument("--index", action="store_true",
                  help="the map rows with and without the lidar's tile index, back to back")
  ap.add_argument("--seconds", type=float, default=20.0, help="--index: episode time limit [s]")
  ap.add_argument("--out", default=None, help="JSON file for --index's rows, with versions and device")
  return ap


def main(argv=None) -> int:
  a = parser().parse_args(argv)
  if a.parts:
    parts(a.worlds)
    return 0
  if a.lidar_check:
    lidar_check(a.poses)
    return 0
  if a.index:
    return index_compare(a.worlds, a.seconds, a.repeats, a.backends.split(","), a.out, a.contact_slots)
  print(f"device: {jax.devices()[0].device_kind}, {a.worlds} worlds, control step = 10 physics steps")
  for be in a.backends.split(","):
    for scenario, ov in CASES:
      nb, npil, rays, ms = time_step(scenario, ov, be, a.worlds, a.steps, a.repeats, a.contact_slots)
      name = scenario + (f"({ov['map']})" if ov else "")
      print(f"{be:7s} {name:24s} boxes {nb:5d} pillars {npil:3d} ray-box pairs/scan {rays * nb:8d}"
            f"  {ms:8.2f} ms / control step ({ms / a.worlds * 1e3:7.1f} us per world)", flush=True)
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
