"""Exact 2D / 2.5D primitives in plain JAX: rays against oriented boxes and
circles, signed distances from a point to boxes and circles.

Obstacles are floor-standing prisms: an oriented box or a vertical cylinder
(a "pillar") from z = 0 up to its height. A horizontal ray at height z sees an
obstacle iff z < height. Everything is vectorised over rays (R) and obstacles
(K) as dense arrays: (R, K), or with rays_minor=True (K, R). The caller's
minimum over the obstacles is then a reduction over the minor axis or over
the major one, elementwise across rays. Which is faster is the compiler's:
XLA:CPU vectorises the second over the rays (over a minor axis of a handful
of obstacles it ran the circle test's square roots 2.5x slower); on one
H200 the planar rollout ran at twice the rate with the first
(mjx_env/sensors.py picks per platform).

Misses are +inf, never NaN: rays exactly along a box face or tangent to a
circle are handled by explicit branches (see tests/test_geometry.py).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

INF = jnp.inf
_EPS = 1e-12


def rot2(yaw: jax.Array) -> jax.Array:
  """Rotation matrices. Shape: (..., 2, 2)."""
  c, s = jnp.cos(yaw), jnp.sin(yaw)
  return jnp.stack([jnp.stack([c, -s], -1), jnp.stack([s, c], -1)], -2)


def to_local(p: jax.Array, center: jax.Array, yaw: jax.Array) -> jax.Array:
  """Points p (..., 2) into the frames of K boxes: (..., K, 2)."""
  d = p[..., None, :] - center
  c, s = jnp.cos(yaw), jnp.sin(yaw)
  return jnp.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)


def ray_boxes(origin: jax.Array, dirs: jax.Array, center: jax.Array,
              half: jax.Array, yaw: jax.Array, rays_minor: bool = False) -> jax.Array:
  """Distance along unit rays to oriented boxes (slab method).

  Args:
    origin: ray origin (2,).
    dirs: unit directions (R, 2).
    center, half, yaw: boxes, (K, 2), (K, 2), (K,).
  Returns:
    (R, K) distance >= 0 to the first surface crossing ((K, R) with
    rays_minor), +inf on a miss. From inside a box the exit distance is
    returned (as MuJoCo's mj_ray does).
  """
  return boxes_in_frames(dirs, to_local(origin, center, yaw), jnp.cos(yaw), jnp.sin(yaw), half, rays_minor)


def boxes_in_frames(dirs: jax.Array, o: jax.Array, c: jax.Array, s: jax.Array,
                    half: jax.Array, rays_minor: bool = False) -> jax.Array:
  """ray_boxes from the boxes' frames: the ray origin in each box's frame o
  (K, 2) and the cosine and sine of each box's yaw (K,)."""
  # Each axis's slab as its own (R, K) expression, no (R, K, 2) stack reduced
  # over its last axis: nothing but the caller's minimum over K reads an
  # intermediate back, so the whole test can fuse into that minimum.
  ray, box = _axes(rays_minor)
  o, c, s, half = box(o), box(c), box(s), box(half)       # (1, K, ...) or (K, 1, ...)
  dx = ray(dirs[:, 0]) * c + ray(dirs[:, 1]) * s          # (R, K) or (K, R)
  dy = -ray(dirs[:, 0]) * s + ray(dirs[:, 1]) * c
  lo_x, hi_x = _slab(dx, o[..., 0], half[..., 0])
  lo_y, hi_y = _slab(dy, o[..., 1], half[..., 1])
  tmin = jnp.maximum(lo_x, lo_y)
  tmax = jnp.minimum(hi_x, hi_y)
  hit = (tmax >= tmin) & (tmax >= 0.0)
  t = jnp.where(tmin >= 0.0, tmin, tmax)
  return jnp.where(hit, t, INF)


def _axes(rays_minor: bool):
  """Broadcasts of a per-ray (R, ...) and a per-obstacle (K, ...) array to
  the test's (R, K, ...) or, rays_minor, (K, R, ...)."""
  if rays_minor:
    return (lambda x: x[None]), (lambda x: x[:, None])
  return (lambda x: x[:, None]), (lambda x: x[None])


def _slab(d: jax.Array, o: jax.Array, half: jax.Array):
  """Entry and exit distances of rays of local direction component d
  through the slab |x| <= half from local coordinate o (o and half
  broadcast to d's shape); a ray parallel to the slab is inside it
  everywhere or nowhere."""
  small = jnp.abs(d) < _EPS
  inside = jnp.abs(o) <= half
  safe = jnp.where(small, 1.0, d)
  t1 = (-half - o) / safe
  t2 = (half - o) / safe
  lo = jnp.where(small, jnp.where(inside, -INF, INF), jnp.minimum(t1, t2))
  hi = jnp.where(small, jnp.where(inside, INF, -INF), jnp.maximum(t1, t2))
  return lo, hi


def ray_circles(origin: jax.Array, dirs: jax.Array, center: jax.Array,
                radius: jax.Array, rays_minor: bool = False) -> jax.Array:
  """Distance along unit rays (R, 2) from origin (2,) to circles (K, 2), (K,).

  Uses the perpendicular offset |cross(oc, d)| rather than b^2 - c, which in
  float32 loses millimetres to cancellation at a few metres' range.
  Returns (R, K) ((K, R) with rays_minor), +inf on a miss; from inside a
  circle, the exit distance.
  """
  ray, circle = _axes(rays_minor)
  oc = circle(origin - center)                            # (1, K, 2) or (K, 1, 2)
  dx, dy = ray(dirs[:, 0]), ray(dirs[:, 1])
  b = dx * oc[..., 0] + dy * oc[..., 1]                   # d . oc, no dot to fuse around
  cr = dx * oc[..., 1] - dy * oc[..., 0]
  disc = circle(radius)**2 - cr**2
  sq = jnp.sqrt(jnp.maximum(disc, 0.0))
  t_near = -b - sq
  t_far = -b + sq
  t = jnp.where(t_near >= 0.0, t_near, t_far)
  return jnp.where((disc >= 0.0) & (t >= 0.0), t, INF)


def dist_boxes(p: jax.Array, center: jax.Array, half: jax.Array,
               yaw: jax.Array) -> jax.Array:
  """Signed distance from p (2,) to K oriented boxes: (K,), < 0 inside."""
  q = jnp.abs(to_local(p, center, yaw)) - half
  outside = jnp.linalg.norm(jnp.maximum(q, 0.0), axis=-1)
  inside = jnp.minimum(jnp.max(q, -1), 0.0)
  return outside + inside


def dist_circles(p: jax.Array, center: jax.Array, radius: jax.Array) -> jax.Array:
  """Signed distance from p (2,) to K circles: (K,), < 0 inside."""
  return jnp.linalg.norm(p - center, axis=-1) - radius


def wrap_angle(a: jax.Array) -> jax.Array:
  """Angle to (-pi, pi]."""
  return jnp.pi - jnp.mod(jnp.pi - a, 2 * jnp.pi)


def pose_increment(pose0: jax.Array, pose1: jax.Array) -> jax.Array:
  """(ds, dth) between two poses: the forward displacement along pose0's
  heading and the wrapped heading change. What ideal encoders of a drive
  without wheels report. Shape: (2,)."""
  dxy = pose1[:2] - pose0[:2]
  ds = jnp.cos(pose0[2]) * dxy[0] + jnp.sin(pose0[2]) * dxy[1]
  return jnp.stack([ds, wrap_angle(pose1[2] - pose0[2])])
