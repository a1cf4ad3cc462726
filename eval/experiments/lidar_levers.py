"""Lidar levers paired in one process: the bench's clutter-24 lidar alone
(360 rays x 24 obstacle slots and 4 walls) and the planar rollout it bounds,
once per variant of the ray tests, every program compiled first and then
timed in turns (--repeats rounds), so the ratios share the machine's drift.

  python -m eval.experiments.lidar_levers [--lidar-batch 262144]
      [--batch 131072] [--barn-batch 0] [--repeats 5]
      [--variants default,rows,rays_minor,fractions,barriers] [--out FILE.json]

A variant is `default` (mjx_env as it is: the tests laid out per platform,
sensors.RAYS_MINOR), `rows` (the (rays x obstacles) layout on every platform, no chunks: the
lidar of the build before these levers, cd5ca4d, bit for bit), `rays_minor` (the CPU's
(obstacles x rays) layout on every platform), `fractions` (the box test's
slabs compared as fractions, one division per ray and box: tried),
`barriers` (the boxes' frames and the rays' directions behind optimization
barriers on every layout: tried), `dense` (no chunks where the CPU scans
large slot sets CPU_CHUNK at a time), `no_boxes` or `no_pillars` (that half of
the test left out: what it costs, not a lidar anyone should use).
Per variant and row: compile seconds, the median wall,
rays/s (lidar) or episode control steps/s (rollout) and the ratio to the
first variant; against the first: the readings identical bit for bit and
the largest difference (lidar), and the episodes identical in every column,
with the same outcome, and the paired success-rate difference (rollout).
--batch 0 leaves the rollout out; --barn-batch N adds BARN's lidar (720
rays x 365 cylinders) on N worlds.
"""
from __future__ import annotations

import contextlib
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from eval import experiments
from eval.experiments import bench, mjx_levers
from eval.output import results
from eval.pipeline import envs, rollout
from eval.pipeline import spec as config_lib
from mjx_env import NavEnv, geometry, sensors
import policies

VARIANTS = ("default", "rows", "rays_minor", "fractions", "barriers", "dense", "no_boxes", "no_pillars")


def ray_boxes_fractions(origin, dirs, center, half, yaw, rays_minor=False):
  """The box test with each slab's entry and exit kept as fractions over
  |d|, compared by cross-multiplying, and only the returned distance divided
  out: one float32 division per ray and box where the slab quotients take
  four (tried: 0.86-0.99x of them on 2 CPU cores, 0.99x on one H200)."""
  ray, box = geometry._axes(rays_minor)
  o = box(geometry.to_local(origin, center, yaw))
  c, s, half = box(jnp.cos(yaw)), box(jnp.sin(yaw)), box(half)
  dx = ray(dirs[:, 0]) * c + ray(dirs[:, 1]) * s
  dy = -ray(dirs[:, 0]) * s + ray(dirs[:, 1]) * c

  def slab(d, o, half):   # (a, entry, exit, outside): entry / a and exit / a, a = |d| >= 0
    small = jnp.abs(d) < geometry._EPS
    inside = jnp.abs(o) <= half
    so = jnp.where(d < 0.0, -o, o)
    a = jnp.where(small, 0.0, jnp.abs(d))
    return a, jnp.where(small, -1.0, -half - so), jnp.where(small, 1.0, half - so), small & ~inside

  ax, lx, hx, out_x = slab(dx, o[..., 0], half[..., 0])
  ay, ly, hy, out_y = slab(dy, o[..., 1], half[..., 1])
  x_enters = lx * ay > ly * ax
  ln, la = jnp.where(x_enters, lx, ly), jnp.where(x_enters, ax, ay)
  x_exits = hx * ay < hy * ax
  hn, ha = jnp.where(x_exits, hx, hy), jnp.where(x_exits, ax, ay)
  hit = (hn * la >= ln * ha) & (hn >= 0.0) & ~(out_x | out_y)
  ahead = ln >= 0.0
  return jnp.where(hit, jnp.where(ahead, ln, hn) / jnp.where(ahead, la, ha), jnp.inf)


def ray_boxes_barriers(origin, dirs, center, half, yaw, rays_minor=False):
  """geometry.ray_boxes with the boxes' frames computed apart, behind an
  optimization barrier (tried)."""
  frames = jax.lax.optimization_barrier((geometry.to_local(origin, center, yaw), jnp.cos(yaw), jnp.sin(yaw)))
  return geometry.boxes_in_frames(dirs, *frames, half, rays_minor)


def _misses(origin, dirs, center, *rest, rays_minor=False):
  if rest and isinstance(rest[-1], bool):   # the tests' rays_minor, passed by position
    rays_minor = rest[-1]
  shape = (center.shape[0], dirs.shape[0]) if rays_minor else (dirs.shape[0], center.shape[0])
  return jnp.full(shape, jnp.inf, jnp.float32)


@contextlib.contextmanager
def variant(name: str):
  """The lidar's ray tests as the variant has them, while a program is
  traced (sensors.cast looks them up at trace time)."""
  global VARIANT
  if name not in VARIANTS:
    raise ValueError(f"variant {name!r}: expected one of {', '.join(VARIANTS)}")
  kept = geometry.ray_boxes, geometry.ray_circles, sensors.RAYS_MINOR, sensors._directions, sensors.CPU_CHUNK
  VARIANT = name
  if name == "rays_minor":
    sensors.RAYS_MINOR = {"default": True}
  elif name == "dense":
    sensors.CPU_CHUNK = 1 << 30
  elif name == "fractions":
    geometry.ray_boxes = ray_boxes_fractions
  elif name == "barriers":
    geometry.ray_boxes = ray_boxes_barriers
    sensors._directions = lambda angles, barrier=False, d=sensors._directions: d(angles, True)
  elif name == "rows":   # the (rays x obstacles) layout everywhere: cd5ca4d's lidar, bit for bit
    sensors.RAYS_MINOR = {"default": False}
  elif name == "no_boxes":
    geometry.ray_boxes = _misses
  elif name == "no_pillars":
    geometry.ray_circles = _misses
  try:
    yield
  finally:
    geometry.ray_boxes, geometry.ray_circles, sensors.RAYS_MINOR, sensors._directions, sensors.CPU_CHUNK = kept


def _lidar_program(spec: config_lib.RunSpec, batch: int):
  env = envs.env_for(spec)
  worlds = envs.worlds_of(env, rollout.episode_keys(0, np.arange(batch)))
  lid = env.robot.lidar

  @jax.jit
  def scan(worlds, yaw):
    def one(w):
      o, a = sensors.lidar_geometry(lid, w.start.at[2].add(yaw))
      return sensors.cast(w, o, lid.mount[2], a, 0.0)
    return jax.vmap(one)(worlds)

  prims = worlds.box_valid.shape[-1] + worlds.pillar_valid.shape[-1]
  if HLO_DIR:
    os.makedirs(HLO_DIR, exist_ok=True)
    name = f"lidar_{spec.scenario}_{batch}_{VARIANT}.hlo.txt"
    results.write_text(os.path.join(HLO_DIR, name), scan.lower(worlds, 0.0).compile().as_text())
  def call(i=0):   # the readings come back to the host for the first call only, not in a timing
    out = jax.block_until_ready(scan(worlds, 0.01 * i))
    return np.asarray(out) if i == 0 else None
  return call, lid.num_rays, prims


def _rollout_program(spec: config_lib.RunSpec, batch: int):
  env = NavEnv(spec.scenario, spec.scenario_config, spec.env_config)
  run = rollout.make_runner(env, policies.get(spec.policy))
  keys = rollout.episode_keys(0, np.arange(batch))

  def call(i=0):
    cols = jax.block_until_ready(run(spec.params, keys, spec.scenario_config, spec.env_config)).columns()
    return {k: np.asarray(x) for k, x in cols.items()}
  return call


def _timed(label: str, names, make) -> list[dict]:
  """Compile every variant's program (its first call, traced under the
  variant), then time them in turns; medians."""
  progs = []
  for v in names:
    with variant(v):
      call = make()
      t0 = time.perf_counter()
      out = call()
    progs.append((call, out, time.perf_counter() - t0))
    print(f"{label} {v}: compiled and ran once in {progs[-1][2]:.1f} s", file=sys.stderr, flush=True)
  walls = [[] for _ in names]
  for r in range(REPEATS):
    for i, (call, _, _) in enumerate(progs):
      t0 = time.perf_counter()
      call(r + 1)
      walls[i].append(time.perf_counter() - t0)
  return [{"variant": v, "first_s": first, "walls_s": w, "wall_s": float(np.median(w)), "out": out}
          for v, (_, out, first), w in zip(names, progs, walls)]


REPEATS = 5
HLO_DIR = None   # --hlo: each lidar program's optimized HLO written there
VARIANT = "default"


def lidar_rows(spec, batch: int, names) -> list[dict]:
  rays = prims = None

  def make():
    nonlocal rays, prims
    call, rays, prims = _lidar_program(spec, batch)
    return call
  rows = _timed(f"lidar {spec.scenario} {batch}", names, make)
  ref = rows[0]["out"]
  for row in rows:
    out = row.pop("out")
    both = np.isfinite(ref) & np.isfinite(out)
    row.update({"row": "lidar", "scenario": spec.scenario, "batch": batch, "rays": rays, "primitives": prims,
                "compile_s": row["first_s"] - row["wall_s"], "rays_per_s": batch * rays / row["wall_s"],
                "ray_primitive_tests_per_s": batch * rays * prims / row["wall_s"],
                "vs_first": rows[0]["wall_s"] / row["wall_s"],
                "identical_readings": int((out == ref).sum()), "readings": int(out.size),
                "max_abs_diff": float(np.abs(out[both] - ref[both]).max()) if both.any() else 0.0,
                "hit_miss_differ": int((np.isfinite(out) != np.isfinite(ref)).sum())})
    print(f"lidar {spec.scenario:8s} {batch:>7} {row['variant']:11s} {row['rays_per_s']:.3e} rays/s "
          f"{row['vs_first']:5.2f}x  identical {row['identical_readings']}/{row['readings']}", flush=True)
  return rows


def rollout_rows(spec, batch: int, names) -> list[dict]:
  rows = _timed(f"rollout {batch}", names, lambda: _rollout_program(spec, batch))
  ref = rows[0]["out"]
  for row in rows:
    cols = row.pop("out")
    useful = float(cols["duration_s"].sum() / spec.env_config.control_period)
    row.update({"row": "rollout", "backend": "planar", "batch": batch,
                "compile_s": row["first_s"] - row["wall_s"],
                "episode_control_steps_per_s": useful / row["wall_s"],
                "vs_first": rows[0]["wall_s"] / row["wall_s"],
                "outcomes": np.bincount(cols["outcome"], minlength=5).tolist()})
    if row is not rows[0]:
      row.update(mjx_levers._agreement(ref, cols, batch))
    print(f"rollout planar {batch:>7} {row['variant']:11s} {row['episode_control_steps_per_s']:14,.0f} ctrl steps/s "
          f"{row['vs_first']:5.2f}x" + (f"  identical {row['identical_episodes']}/{batch}, same outcome "
                                         f"{row['same_outcome']}/{batch}" if row is not rows[0] else ""), flush=True)
  return rows


def parser():
  ap = experiments.argument_parser("python -m eval.experiments.lidar_levers", __doc__)
  ap.add_argument("--lidar-batch", type=int, default=256, help="worlds of the clutter lidar row (default 256; 0: none)")
  ap.add_argument("--barn-batch", type=int, default=0, help="worlds of the BARN lidar row (default 0: none)")
  ap.add_argument("--batch", type=int, default=64, help="worlds of the planar rollout row (default 64; 0: none)")
  ap.add_argument("--repeats", type=int, default=5, help="timed rounds after the compiles; medians (default 5)")
  ap.add_argument("--variants", default="default,rows",
                  help=f"comma list from {', '.join(VARIANTS)}, the first the reference (default: default,rows)")
  ap.add_argument("--out", default=None, help="JSON file for the rows, with versions and device")
  ap.add_argument("--hlo", default=None, help="directory for each lidar program's optimized HLO text")
  return ap


def main(argv=None) -> int:
  global REPEATS, HLO_DIR
  a = parser().parse_args(argv)
  names = [v for v in a.variants.split(",") if v]
  bad = [v for v in names if v not in VARIANTS]
  if bad or not names or min(a.lidar_batch, a.barn_batch, a.batch) < 0 or a.repeats < 1:
    why = (f"--variants: unknown {bad[0]!r} (expected {', '.join(VARIANTS)})" if bad else
           "--variants: name at least one" if not names else "batches must be >= 0 and --repeats >= 1")
    print(f"error: {why}", file=sys.stderr)
    return 2
  REPEATS, HLO_DIR = a.repeats, a.hlo
  spec = bench.spec_for("clutter-24", "planar")
  rows = []
  if a.lidar_batch:
    rows += lidar_rows(spec, a.lidar_batch, names)
  if a.barn_batch:
    rows += lidar_rows(config_lib.resolve("barn", "state_machine", None, {}), a.barn_batch, names)
  if a.batch:
    rows += rollout_rows(spec, a.batch, names)
  if a.out:
    dev = jax.devices()[0]
    results.write_json(a.out, {"rows": rows, "device": str(dev), "device_kind": getattr(dev, "device_kind", ""),
                               "versions": results.versions()})
  return 0


if __name__ == "__main__":
  sys.exit(main())
