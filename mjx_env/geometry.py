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
    rays_minor), +inf on a miss. From
    inside a box the exit distance is returned (as MuJoCo's mj_ray does).

  Each slab's entry and exit are kept as fractions n / a over a = |d| >= 0,
  compared by cross-multiplying, and only the distance returned is divided
  out: one division per ray and box where the slab quotients took four. The
  distance is the quotient the slabs give for the face the comparisons pick
  (a near tie between two faces' quotients, a ray through a corner, can pick
  the other: the same distance to rounding). Compiled, the two forms agree
  within one float32 ulp and hit the same boxes (tests/test_geometry.py):
  XLA contracts each program's multiply-adds its own way.
  """
  # Each axis as its own (R, K) expression, no (R, K, 2) stack reduced over
  # its last axis: nothing but the caller's minimum over K reads an
  # intermediate back, so the whole test fuses into that minimum.
  # The boxes' frames computed once, apart (an optimization barrier): fused
  # into the (R, K) test, each pair would take its own cosine and sine.
  o, c, s = jax.lax.optimization_barrier((to_local(origin, center, yaw), jnp.cos(yaw), jnp.sin(yaw)))
  ray, box = _axes(rays_minor)
  c, s, o, half = box(c), box(s), box(o), box(half)
  dx = ray(dirs[:, 0]) * c + ray(dirs[:, 1]) * s          # (R, K) or (K, R)
  dy = -ray(dirs[:, 0]) * s + ray(dirs[:, 1]) * c
  ax, lx, hx, out_x = _slab(dx, o[..., 0], half[..., 0])
  ay, ly, hy, out_y = _slab(dy, o[..., 1], half[..., 1])
  # entry = the later of lx/ax, ly/ay; exit = the earlier of hx/ax, hy/ay
  x_enters = lx * ay > ly * ax
  ln, la = jnp.where(x_enters, lx, ly), jnp.where(x_enters, ax, ay)
  x_exits = hx * ay < hy * ax
  hn, ha = jnp.where(x_exits, hx, hy), jnp.where(x_exits, ax, ay)
  # exit >= entry and exit >= 0; from inside (entry < 0) the exit
  hit = (hn * la >= ln * ha) & (hn >= 0.0) & ~(out_x | out_y)
  ahead = ln >= 0.0
  t = jnp.where(ahead, ln, hn) / jnp.where(ahead, la, ha)
  return jnp.where(hit, t, INF)


def _axes(rays_minor: bool):
  """Broadcasts of a per-ray (R, ...) and a per-obstacle (K, ...) array to
  the test's (R, K, ...) or, rays_minor, (K, R, ...)."""
  if rays_minor:
    return (lambda x: x[None]), (lambda x: x[:, None])
  return (lambda x: x[:, None]), (lambda x: x[None])


def _slab(d: jax.Array, o: jax.Array, half: jax.Array):
  """The slab |x| <= half seen from local coordinate o along local
  direction component d (the test's shape, o and half broadcast to it):
  (a, entry, exit, outside) with the entry
  and exit distances entry / a and exit / a, a = |d| >= 0. A ray parallel
  to the slab (a = 0) is inside it everywhere (entry -1, exit 1: -inf and
  +inf) or nowhere (outside)."""
  small = jnp.abs(d) < _EPS
  inside = jnp.abs(o) <= half
  so = jnp.where(d < 0.0, -o, o)        # o along d's sign: exact
  a = jnp.where(small, 0.0, jnp.abs(d))
  lo = jnp.where(small, -1.0, -half - so)
  hi = jnp.where(small, 1.0, half - so)
  return a, lo, hi, small & ~inside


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
