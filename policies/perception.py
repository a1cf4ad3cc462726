"""Nearest relevant obstacle from a laser scan ([000] eqs. 1, 3, 4).

  r_hat_i = (r_i - r_robot) (1 - beta cos(phi_i)),   j = argmin_i r_hat_i,
  r_min = r_j - r_robot,  phi_min = phi_j,  r = r_min (1 - beta cos(phi_min)).

phi_i is the ray angle wrapped to (-pi, pi] (positive to the left). Rays with
no return (+inf) never win; with no return at all, r = +inf and phi = 0.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from mjx_env.geometry import wrap_angle
from mjx_env.sensors import LaserScan


def nearest_obstacle(scan: LaserScan, r_robot, beta) -> tuple[jax.Array, jax.Array]:
  """Returns (r, phi): the scaled distance r_hat_min and its bearing."""
  phi = wrap_angle(scan.angles())
  scale = 1.0 - beta * jnp.cos(phi)
  r_hat = (scan.ranges - r_robot) * scale
  j = jnp.argmin(r_hat)
  r = r_hat[j]
  none = ~jnp.isfinite(r)
  return jnp.where(none, jnp.inf, r), jnp.where(none, 0.0, phi[j])


def speed_law(r, r_stop, r_safe, v_max):
  """[000] eq. 5: 0 below r_stop, linear up to v_max at r_safe."""
  v = v_max * (r - r_stop) / (r_safe - r_stop)
  return jnp.where(r < r_stop, 0.0, jnp.where(r > r_safe, v_max, v))


def turn_law(r, r_turn, r_safe, w_max):
  """[000] eq. 6: |w| = w_max below r_turn, linear down to 0 at r_safe."""
  w = w_max * (r_safe - r) / (r_safe - r_turn)
  return jnp.where(r < r_turn, w_max, jnp.where(r > r_safe, 0.0, w))
