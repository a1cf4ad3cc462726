"""Lidar and range sensors, cast exactly against the world's obstacles.

Both sensors are evaluated at the pose they are given (the robot's current
qpos), never from MuJoCo's xpos, which after mjx.step still holds the previous
step's kinematics. Rays only meet obstacles, so the robot never sees itself.

On a map, whose box slots are the same in every world, a scan casts only
against the boxes its tile can reach (`cast_near`, mjx_env/maps/lidar_index.py):
the same readings, bit for bit.

Shapes: ranges (..., num_rays) float32, +inf where there is no return or the
reading falls outside [range_min, range_max] (the ROS convention).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from mjx_env import geometry, struct
from mjx_env.maps import lidar_index
from mjx_env.robots import LidarSpec, RangeSpec
from mjx_env.world import World, box_pos_at


@struct.dataclass
class LidarNoise:
  """Per-world lidar imperfections (leaves are scalars, or (N,) batched).

  reading = r + sigma * n, n ~ N(0, 1), sigma = sigma_abs + sigma_rel * r;
  each ray is independently lost (-> +inf) with probability `dropout`; the
  whole scan is rotated by `angle_offset` (a mounting error: rays point at
  nominal angle + offset while the scan still reports the nominal angles).
  """
  sigma_abs: jax.Array = 0.0      # [m]
  sigma_rel: jax.Array = 0.0      # [-]
  dropout: jax.Array = 0.0        # probability in [0, 1]
  angle_offset: jax.Array = 0.0   # [rad]


@struct.dataclass
class LaserScan:
  """sensor_msgs/LaserScan: ranges plus its (static) angular layout."""
  ranges: jax.Array
  angle_min: float = struct.static(0.0)
  angle_increment: float = struct.static(0.0)
  range_min: float = struct.static(0.0)
  range_max: float = struct.static(0.0)

  def angles(self) -> jax.Array:
    n = self.ranges.shape[-1]
    return self.angle_min + self.angle_increment * jnp.arange(n, dtype=jnp.float32)


def cast(world: World, origin: jax.Array, z: float, angles: jax.Array,
         t: jax.Array = 0.0, chunk: int = 0) -> jax.Array:
  """Exact distance from origin (2,) at height z along world-frame angles (R,)
  to the first obstacle that reaches above z. Shape: (R,), +inf on a miss.

  chunk = 0 tests every ray against every obstacle slot at once (R x slots
  intermediates), except on CPU, where slot sets larger than CPU_CHUNK are
  scanned CPU_CHUNK at a time; chunk = c > 0 scans over the slots c at a
  time keeping the running minimum, so no intermediate is larger than R x c.
  Both are exact and give the same bits (a minimum over the same values)."""
  if chunk > 0:
    return _by_platform(lambda rays_minor: _cast_scan(world, origin, z, angles, t, chunk, rays_minor))

  def dense_or_scan(rays_minor: bool):
    if rays_minor and max(world.num_boxes, world.num_pillars) > CPU_CHUNK:
      return _cast_scan(world, origin, z, angles, t, CPU_CHUNK, rays_minor)
    return _cast_dense(world, origin, z, angles, box_pos_at(world, t), world.box_half, world.box_yaw,
                       world.box_valid & (world.box_height > z), rays_minor)
  return _by_platform(dense_or_scan)


# Where the rays are the tests' minor axis (geometry's rays_minor), by
# platform: XLA:CPU vectorises the minimum over obstacles across the rays
# (2.7x the clutter scan's rate on 2 cores), XLA:GPU runs the minimum over a
# minor axis of obstacles at twice the rate in the planar rollout (one H200;
# BENCHMARKS.md, "The lidar's tests by platform").
RAYS_MINOR = {"cpu": True, "default": False}


# With the (obstacles x rays) layout, slot sets larger than this are scanned
# in chunks of it when cast is given no chunk: XLA:CPU writes a dense test's
# (obstacles x rays) array whole before its minimum, 1 MB a world on BARN
# (365 x 720); in chunks it stays in cache. BARN's scan on 2 CPU cores:
# 7.3e6 rays/s against 1.3e6 dense (BENCHMARKS.md, "The lidar's tests by
# platform").
CPU_CHUNK = 128


def _by_platform(build):
  """build(rays_minor) -> readings, lowered with the platform's layout
  (RAYS_MINOR) where the program is compiled."""
  default = RAYS_MINOR.get("default", False)
  by = {p: (lambda v=v: build(v)) for p, v in RAYS_MINOR.items() if p != "default" and v != default}
  return jax.lax.platform_dependent(default=lambda: build(default), **by) if by else build(default)


def _cast_dense(world: World, origin, z, angles, pos, half, yaw, live, rays_minor: bool = False) -> jax.Array:
  """Every ray against the boxes (pos, half, yaw, live: (K, ...)) and every
  pillar at once: cast's expression, which cast_near shares for its bits,
  in either layout (cast and cast_near pick the platform's: RAYS_MINOR)."""
  pillars = world.pillar_valid & (world.pillar_height > z)
  dirs = _directions(angles, barrier=rays_minor)
  tb = geometry.ray_boxes(origin, dirs, pos, half, yaw, rays_minor)
  tp = geometry.ray_circles(origin, dirs, world.pillar_pos, world.pillar_radius, rays_minor)
  nearest = _nearest_of(rays_minor)
  return jnp.minimum(nearest(tb, live), nearest(tp, pillars))


def _nearest_of(rays_minor: bool):
  """The minimum over obstacles of a test's readings where the obstacle is
  live (K,), in the test's layout: per ray, +inf where none is."""
  if rays_minor:
    return lambda t, live: jnp.min(jnp.where(live[:, None], t, jnp.inf), 0, initial=jnp.inf)
  return lambda t, live: jnp.min(jnp.where(live, t, jnp.inf), -1, initial=jnp.inf)


def _directions(angles: jax.Array, barrier: bool = False) -> jax.Array:
  """Unit ray directions (R, 2). With `barrier`, computed once, apart (an
  optimization barrier): XLA:CPU fused them into the (obstacles x rays)
  test, each pair taking its own cosine and sine of the ray's angle (0.25x
  the scan's rate on 2 cores). On one H200 it cost the (rays x obstacles)
  scan 6%, so only the CPU's layout has it."""
  dirs = jnp.stack([jnp.cos(angles), jnp.sin(angles)], -1)
  return jax.lax.optimization_barrier(dirs) if barrier else dirs


def cast_near(world: World, index, origin: jax.Array, z: float, angles: jax.Array,
              t: jax.Array = 0.0) -> jax.Array:
  """`cast` against the boxes of origin's tile in `index` (a
  mjx_env.maps.lidar_index.BoxIndex of the world's box slots) and every
  pillar: each ray's value is cast's, bit for bit, wherever cast's is within
  index.reach, and beyond index.reach wherever cast's is. Shape: (R,)."""
  ids, ok = lidar_index.rows(index, origin)
  live = (world.box_valid & (world.box_height > z))[ids] & ok
  # The tile's boxes gathered once, apart (an optimization barrier): fused
  # into the (rays x boxes) test, every pair would gather again.
  pos, half, yaw, live = jax.lax.optimization_barrier(
      (box_pos_at(world, t)[ids], world.box_half[ids], world.box_yaw[ids], live))
  # (and the readings apart from their readers: the rollouts of docs/maps.md's
  # table were timed with both barriers)
  return jax.lax.optimization_barrier(
      _by_platform(lambda rays_minor: _cast_dense(world, origin, z, angles, pos, half, yaw, live, rays_minor)))


# jax.random.normal's float32 draws lie within [-5.42, 5.23] (sqrt(2) erfinv of
# its extreme uniforms); tests/test_lidar_index.py checks this bound.
NORMAL_BOUND = 6.0


def needed_reach(range_max: float, sigma_abs, sigma_rel):
  """The distance beyond which no obstacle can read within range_max under
  reading = r + (sigma_abs + sigma_rel r) n, |n| <= NORMAL_BOUND; +inf where
  the noise could bring any distance in. A float, or an array where the
  sigmas are traced."""
  lib = jnp if isinstance(sigma_abs, jax.Array) or isinstance(sigma_rel, jax.Array) else np
  shrink = 1.0 - NORMAL_BOUND * lib.asarray(sigma_rel, lib.float32)
  top = float(range_max) * (1.0 + 1e-4) + 1e-4 + NORMAL_BOUND * lib.asarray(sigma_abs, lib.float32)
  return lib.where(shrink > 1e-3, top / lib.maximum(shrink, 1e-3), lib.inf)


def _chunks(x: jax.Array, chunk: int, fill) -> jax.Array:
  """(K, ...) -> (ceil(K / chunk), chunk, ...), padded with `fill`."""
  k = x.shape[0]
  n = -(-k // chunk)
  pad = jnp.full((n * chunk - k,) + x.shape[1:], fill, x.dtype)
  return jnp.concatenate([x, pad]).reshape((n, chunk) + x.shape[1:])


def _cast_scan(world: World, origin, z, angles, t, chunk: int, rays_minor: bool = False) -> jax.Array:
  dirs = _directions(angles, barrier=rays_minor)
  nearest = _nearest_of(rays_minor)
  best = jnp.full(angles.shape, jnp.inf, jnp.float32)
  if world.num_boxes:
    live = world.box_valid & (world.box_height > z)
    boxes = (_chunks(box_pos_at(world, t), chunk, 0.0), _chunks(world.box_half, chunk, 1.0),
             _chunks(world.box_yaw, chunk, 0.0), _chunks(live, chunk, False))

    def box_step(b, c):
      pos, half, yaw, ok = c
      return jnp.minimum(b, nearest(geometry.ray_boxes(origin, dirs, pos, half, yaw, rays_minor), ok)), None

    best, _ = jax.lax.scan(box_step, best, boxes)
  if world.num_pillars:
    live = world.pillar_valid & (world.pillar_height > z)
    pils = (_chunks(world.pillar_pos, chunk, 0.0), _chunks(world.pillar_radius, chunk, 1.0),
            _chunks(live, chunk, False))

    def pillar_step(b, c):
      pos, rad, ok = c
      return jnp.minimum(b, nearest(geometry.ray_circles(origin, dirs, pos, rad, rays_minor), ok)), None

    best, _ = jax.lax.scan(pillar_step, best, pils)
  return best


def mount_pose(pose: jax.Array, mount_xy, mount_yaw=0.0):
  """World-frame origin (2,) and heading () of a sensor mounted on the robot."""
  c, s = jnp.cos(pose[2]), jnp.sin(pose[2])
  mx, my = mount_xy
  return pose[:2] + jnp.stack([c * mx - s * my, s * mx + c * my]), pose[2] + mount_yaw


def lidar_geometry(spec: LidarSpec, pose: jax.Array, angle_offset=0.0):
  """Origin (2,) and world-frame ray angles (R,) of the lidar at `pose`."""
  origin, heading = mount_pose(pose, spec.mount[:2])
  return origin, heading + angle_offset + jnp.asarray(spec.angles())


def lidar(world: World, spec: LidarSpec, pose: jax.Array, t: jax.Array,
          noise: LidarNoise, key: jax.Array, chunk: int = 0, index=None,
          use_index=False) -> LaserScan:
  """One scan at robot pose (x, y, yaw) and time t, with noise drawn from key
  (`chunk`: see cast). With `index` (a lidar_index.BoxIndex of the world's
  box slots), the scan casts against the pose's tile of boxes (cast_near)
  where `use_index`, else against every box: the same readings whenever
  needed_reach(spec.range_max, noise sigmas) <= index.reach, which is what
  the caller's `use_index` says. A bool, or a traced bool the whole batch
  shares (unbatched: one branch runs, not both under a select)."""
  origin, ang = lidar_geometry(spec, pose, noise.angle_offset)
  z = spec.mount[2]
  near = lambda: cast_near(world, index, origin, z, ang, t)
  full = lambda: cast(world, origin, z, ang, t, chunk)
  if index is None or use_index is False:
    r = full()
  elif use_index is True:
    r = near()
  else:
    r = jax.lax.cond(use_index, near, full)
  k_n, k_d = jax.random.split(key)
  sigma = noise.sigma_abs + noise.sigma_rel * jnp.where(jnp.isfinite(r), r, 0.0)
  r = r + sigma * jax.random.normal(k_n, r.shape)
  r = jnp.where(jax.random.uniform(k_d, r.shape) < noise.dropout, jnp.inf, r)
  r = jnp.where((r >= spec.range_min) & (r <= spec.range_max), r, jnp.inf)
  return LaserScan(ranges=r, angle_min=spec.angle_min, angle_increment=spec.angle_increment,
                   range_min=spec.range_min, range_max=spec.range_max)


def range_sensors(world: World, spec: RangeSpec, pose: jax.Array,
                  t: jax.Array) -> jax.Array:
  """Readings of the narrow-cone range sensors, in spec.names order. Shape:
  (S,), +inf where nothing lies within [range_min, range_max]."""
  fan = jnp.linspace(-spec.fov / 2, spec.fov / 2, spec.rays)
  out = []
  for x, y, z, yaw in spec.mounts:   # static unroll over 4 sensors
    origin, heading = mount_pose(pose, (x, y), yaw)
    r = jnp.min(cast(world, origin, z, heading + fan, t))
    out.append(jnp.where((r >= spec.range_min) & (r <= spec.range_max), r, jnp.inf))
  return jnp.stack(out)
