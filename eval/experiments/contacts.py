"""Where controllers touch obstacles: for every collision episode of the
learned baseline and of vfh on clutter (point goals, planar backend), the
bearing of the first contact in the robot frame, the twist at contact, and
what the lidar could have seen of the contact point on the control step
before (the TurtleBot3's LDS-01 sits 3.2 cm behind the robot's centre and
reads nothing nearer than 0.12 m, so the sides and back of the body are
partly inside its blind zone).

  python -m eval.experiments contacts --num-episodes 1000 --seed 2 --out docs/results

The episodes are re-simulated with their trajectories (rollout.trajectories,
the same worlds and paths as the evaluation); the contact is placed at the
first control step at or after the recorded first collision time, on the
nearest obstacle surface of the disc footprint there.
"""
from __future__ import annotations

import math
import sys

import jax
import jax.numpy as jnp
import numpy as np

import policies
from eval.experiments import table_writer
from eval.output import results
from eval.pipeline import envs, evaluation, rollout
from eval.pipeline import spec as config_lib
from mjx_env import geometry, sensors
from mjx_env import world as world_lib
from mjx_env.outcomes import COLLISION

POLICIES = ("ppo:assets/policies/ppo_clutter", "vfh")
SETS = {"scenario.goal_line": "false", "env.backend": "planar"}
SECTORS = (("front", 0.0, 45.0), ("side", 45.0, 135.0), ("rear", 135.0, 180.1))   # |bearing| [deg]


def _bearing(point, origin, heading) -> tuple[float, float]:
  """Distance [m] and bearing [rad] of a world point in the frame at origin, heading."""
  x, y = np.asarray(geometry.to_local(jnp.asarray(point, jnp.float32), jnp.asarray(origin, jnp.float32),
                                      jnp.float32(heading)))[0]
  return math.hypot(x, y), math.atan2(y, x)


def contact(world, pose, t: float) -> tuple[np.ndarray, float]:
  """The nearest obstacle surface point to a robot at pose (x, y, yaw) at
  time t, and its bearing from the robot's centre in the robot frame [deg]
  (0 ahead, 90 left)."""
  xy = jnp.asarray(pose[:2], jnp.float32)
  dist, g = jax.value_and_grad(lambda p: world_lib.clearance(world, p, 0.0, jnp.float32(t)))(xy)
  cp = np.asarray(xy - g / jnp.maximum(jnp.linalg.norm(g), 1e-9) * dist)
  return cp, math.degrees(_bearing(cp, pose[:2], pose[2])[1])


def lidar_view(pose, point, mount) -> tuple[float, float]:
  """Distance [m] and bearing [rad, lidar frame] of a world point from a
  lidar mounted at `mount` (x, y in the robot frame) on a robot at pose."""
  origin, heading = sensors.mount_pose(jnp.asarray(pose, jnp.float32), mount[:2])
  return _bearing(point, origin, heading)


def analyse(policy: str, n: int, seed: int, batch_size: int | None) -> tuple[dict, object]:
  """The collision episodes of `policy` and the robot they ran."""
  spec = config_lib.resolve("clutter", policy, None, SETS)
  env = envs.env_for(spec)
  recs, _ = evaluation.run_episodes(spec, np.arange(n), seed, batch_size, solvable=False)
  eps = np.flatnonzero(recs["outcome"] == COLLISION)
  out = {"policy": policy, "num_episodes": n, "collisions": int(len(eps)), "episodes": []}
  if len(eps) == 0:
    return out, env.robot
  tr = rollout.trajectories(env, policies.get(policy), spec.params, rollout.episode_keys(seed, eps), eps)
  robot, dt = env.robot, env.config.control_period
  lid = robot.lidar
  angles = lid.angles()
  pose, twist, ranges = (np.asarray(tr["traj"][k]) for k in ("pose", "twist", "ranges"))
  T = pose.shape[1] - 1
  for j, e in enumerate(eps):
    fc = float(recs["first_collision_s"][e])
    k = min(max(int(math.ceil(fc / dt - 1e-6)), 1), T)
    w = jax.tree.map(lambda x: x[j], tr["world"])
    cp, bearing = contact(w, pose[j, k], k * dt)
    # What the lidar saw of that point on the step before contact.
    lid_dist, lid_bearing = lidar_view(pose[j, k - 1], cp, lid.mount)
    near = np.abs(np.asarray(geometry.wrap_angle(angles - lid_bearing))) <= math.radians(10.0)
    seen = ranges[j, k - 1][near]
    seen = float(np.min(seen)) if np.isfinite(seen).any() else float("inf")
    out["episodes"].append({
        "episode": int(e), "first_collision_s": fc, "bearing_deg": bearing,
        "v": float(twist[j, k, 0]), "w": float(twist[j, k, 1]),
        "v_before": float(twist[j, k - 1, 0]), "w_before": float(twist[j, k - 1, 1]),
        "lidar_distance_m": lid_dist, "blind": bool(lid_dist < lid.range_min),
        "nearest_return_within_10deg_m": seen})
  return out, robot


def _summary(r: dict, robot) -> list:
  rows, eps = [], r["episodes"]
  n = max(len(eps), 1)
  for name, lo, hi in SECTORS:
    sel = [e for e in eps if lo <= abs(e["bearing_deg"]) < hi]
    if not sel:
      rows.append((r["policy"], name, 0, "0.00", "", "", "", ""))
      continue
    v = np.mean([e["v"] for e in sel]) / robot.v_max
    w = np.mean([abs(e["w"]) for e in sel]) / robot.w_max
    blind = np.mean([e["blind"] for e in sel])
    seen = np.median([e["nearest_return_within_10deg_m"] for e in sel])
    rows.append((r["policy"], name, len(sel), f"{len(sel) / n:.2f}", f"{v:.2f}", f"{w:.2f}",
                 f"{blind:.2f}", f"{seen:.3f}"))
  return rows


def contacts(n: int, seed: int, out: str, batch_size: int | None) -> str:
  report = {"num_episodes": n, "seed": seed, "sets": SETS, "policies": {}, "versions": results.versions()}
  lines = [table_writer.command("contacts", n, seed),
           *table_writer.header("controller", "first contact", "collisions", "share",
                                "v at contact / v_max", "|w| at contact / w_max",
                                "contact point inside range_min", "median nearest return near it [m]")]
  for pol in POLICIES:
    r, robot = analyse(pol, n, seed, batch_size)
    report["policies"][pol] = r
    for row in _summary(r, robot):
      lines.append(table_writer.row(*row))
    print(f"{pol}: {r['collisions']} collisions", file=sys.stderr, flush=True)
  lines += ["", "Bearing: of the contact point from the robot's centre, 0 ahead, 90 left "
            "(front |b| < 45, side 45-135, rear > 135 deg). The lidar columns use the scan and pose "
            "of the control step before contact; a return of inf means no reading within 10 deg of "
            "the contact point's direction."]
  return table_writer.write(out, "contacts", report, lines)
