"""What a controller sees each control step, and the fixed-size vector a
learned policy sees.

Sensors are read at the robot's current pose (never MuJoCo's one-step-stale
xpos); noise is drawn from the episode's run key, so it does not depend on
the batch.
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from mjx_env import geometry, struct
from mjx_env.robots import RobotSpec
from mjx_env.sensors import LaserScan, LidarNoise, lidar, range_sensors
from mjx_env.world import World


def _no_path():
  return np.zeros((0, 2), np.float32)


def _point_goal():
  return np.asarray(False)


@struct.dataclass
class Observation:
  """What a controller sees each control step (robot frame unless noted)."""
  scan: LaserScan            # lidar, ranges (num_rays,)
  ranges: jax.Array          # (S,) range sensors in RobotSpec.ranges.names order; (0,) if none
  imu_yaw: jax.Array         # () heading [rad] in the world frame, wrapped
  odom: jax.Array            # (3,) x, y, yaw in the odometry frame (start pose = origin)
  odom_distance: jax.Array   # () travelled distance by odometry [m]
  goal: jax.Array            # (2,) goal in the odometry frame [m]
  twist: jax.Array           # (2,) current v [m/s], w [rad/s]
  time: jax.Array            # () [s]
  # (K, 2) global plan in the odometry frame, start -> goal, padded with its
  # last point; K = env.path_points (0: no plan).
  path: jax.Array = dataclasses.field(default_factory=_no_path)
  # () bool: the goal is a finish line through `goal` (else a disc).
  goal_is_line: jax.Array = dataclasses.field(default_factory=_point_goal)


def observe(robot: RobotSpec, world: World, pose: jax.Array, t: jax.Array, key: jax.Array,
            noise: LidarNoise, imu_bias_rate: jax.Array, imu_sigma_yaw, odom: jax.Array,
            odom_distance: jax.Array, twist: jax.Array, path: jax.Array,
            lidar_chunk: int = 0, box_index=None, use_index=False) -> Observation:
  """The observation at `pose` (3,) and time t; `key` is the episode's run key;
  `path` the episode's plan in the odometry frame (fixed for the episode);
  `box_index`, `use_index`: see sensors.lidar."""
  k_scan, k_imu = jax.random.split(jax.random.fold_in(key, 7))
  scan = lidar(world, robot.lidar, pose, t, noise, k_scan, lidar_chunk, box_index, use_index)
  if robot.ranges is not None:
    rng = range_sensors(world, robot.ranges, pose, t)
  else:
    rng = jnp.zeros((0,), jnp.float32)
  yaw = pose[2] + imu_bias_rate * t + imu_sigma_yaw * jax.random.normal(k_imu)
  start = world.start
  c0, s0 = jnp.cos(start[2]), jnp.sin(start[2])
  d = world.goal - start[:2]
  goal = jnp.stack([c0 * d[0] + s0 * d[1], -s0 * d[0] + c0 * d[1]])
  return Observation(scan=scan, ranges=rng, imu_yaw=geometry.wrap_angle(yaw), odom=odom,
                     odom_distance=odom_distance, goal=goal, twist=twist, time=t, path=path,
                     goal_is_line=world.goal_is_line)


def lidar_range(robot: RobotSpec, lidar_max: float = 0.0) -> float:
  """The range [m] the learning observation's lidar bins are clipped to and
  divided by: `lidar_max` where positive (at most the lidar's range_max),
  else range_max."""
  top = float(robot.lidar.range_max)
  return min(float(lidar_max), top) if lidar_max and lidar_max > 0 else top


LIDAR_SCALES = ("linear", "log")


def flat(obs: Observation, robot: RobotSpec, bins: int, lidar_max: float = 0.0,
         lidar_scale: str = "linear") -> jax.Array:
  """Fixed-size vector for learning: min-pooled lidar bins scaled to [0, 1]
  (each ray clipped to `lidar_max` metres, 0: the lidar's range_max, and
  divided by it; with lidar_scale "log", log(r / range_min) / log(lidar_max /
  range_min) instead, r clipped to [range_min, lidar_max], which resolves
  the near field finely and still reads to lidar_max), goal distance / bearing in the
  robot's odometry frame, twist, ranges. Shape: (bins + 5 + num_ranges,)
  float32."""
  top = lidar_range(robot, lidar_max)
  if lidar_scale == "log":
    lo = float(robot.lidar.range_min)
    r = jnp.log(jnp.clip(obs.scan.ranges, lo, top) / lo) / np.float32(np.log(top / lo))
  else:
    r = jnp.minimum(obs.scan.ranges, top) / top
  pooled = r.reshape(bins, -1).min(-1)
  g = obs.goal - obs.odom[:2]
  c, s = jnp.cos(obs.odom[2]), jnp.sin(obs.odom[2])
  gx, gy = c * g[0] + s * g[1], -s * g[0] + c * g[1]
  dist = jnp.sqrt(gx**2 + gy**2)
  bearing = jnp.arctan2(gy, gx)
  rng = jnp.minimum(obs.ranges, 1.0) if robot.ranges is not None else obs.ranges
  vec = jnp.concatenate([pooled, jnp.stack([jnp.tanh(dist / 3.0), jnp.cos(bearing), jnp.sin(bearing),
                                            obs.twist[0] / robot.v_max,
                                            obs.twist[1] / robot.w_max]), rng])
  return vec.astype(jnp.float32)


def to_odometry_frame(world: World, xy: jax.Array) -> jax.Array:
  """World-frame points (..., 2) in the odometry frame (the start pose is the
  origin, its heading the x axis)."""
  start = world.start
  c0, s0 = jnp.cos(start[2]), jnp.sin(start[2])
  d = xy - start[:2]
  return jnp.stack([c0 * d[..., 0] + s0 * d[..., 1], -s0 * d[..., 0] + c0 * d[..., 1]], -1)
