"""`potential_field`: artificial potential field (O. Khatib, "Real-Time
Obstacle Avoidance for Manipulators and Mobile Robots", IJRR 1986), the
goal attracting and every lidar return inside the influence distance
repelling, the resulting force mapped to a unicycle command.

Each control step, in the robot frame (goal g = R(-yaw) (obs.goal - odom[:2]),
lidar return j at range d_j and ray angle phi_j from scan.angles(), so a
partial field of view is handled):

  attraction  F_att = k_att g                       if |g| <= d_conic
              F_att = k_att d_conic g / |g|         otherwise
              (quadratic potential near the goal, conic far from it, as in
              Choset et al., "Principles of Robot Motion" 2005, sec. 4.2,
              so a far goal does not swamp the repulsion)
  repulsion   rho_j = max(d_j - r_robot, rho_min), the distance from the
              footprint to the return;
              F_rep = sum_j w eta (1/rho_j - 1/rho_0) / rho_j^2 u_j over the
              returns with rho_j < rho_0 (Khatib's FIRAS force), u_j =
              -(cos phi_j, sin phi_j) pointing from the return to the robot,
              w = angle_increment / (2 pi / 360) (returns per degree of
              scan, so eta means the same for a 360-ray and a 720-ray scan);
              the sum is policies.fixed_sum, one order at every batch size
  F = F_att + F_rep, heading error e = atan2(F_y, F_x) (0 when F = 0)
  command     w = clip(k_w e, -w_max, w_max),
              v = v_max max(0, 1 - |e| / e_stop) min(1, |F| / f_full)
              (full speed straight along the force, slower as the force
              turns away from the heading, zero beyond e_stop; v also
              drops where the forces cancel).

Known failure, measured (docs/baselines.md, tests/test_potential_field.py):
the potential has local minima where attraction and repulsion cancel, e.g.
inside a U whose closed end faces the goal (scenario u_trap): the robot
drives into the U and stays there, ending stuck or at the time limit. No
escape rule is added: this is the method as published.
Memory: none beyond a step counter (int32), kept for the interface.
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from mjx_env import struct
from policies.base import Policy, fixed_sum, twist

P = struct.param


@struct.dataclass
class Params:
  k_att: float = P(1.0, lo=0.0, hi=1e3, doc="attraction gain [1/s-ish force per m]")
  d_conic: float = P(1.0, lo=1e-3, hi=100.0, doc="quadratic inside, conic outside this goal distance [m]")
  eta: float = P(0.0006, lo=0.0, hi=1e3, doc="repulsion gain per degree of scan [m^3 force]")
  rho_0: float = P(0.5, lo=1e-3, hi=100.0, doc="influence distance from the footprint [m]")
  rho_min: float = P(0.02, lo=1e-4, hi=10.0, doc="floor on the return distance (no division by 0) [m]")
  r_robot: float = P(0.105, lo=0.0, hi=2.0, doc="footprint radius [m] (default: robot's)")
  k_w: float = P(2.0, lo=0.0, hi=100.0, doc="turn rate per radian of force direction error [1/s]")
  e_stop: float = P(1.5708, lo=1e-3, hi=3.1416, doc="heading error at which v reaches 0 [rad]")
  f_full: float = P(0.3, lo=1e-6, hi=1e3, doc="force magnitude for full speed [-]")
  v_max: float = P(0.22, lo=0.0, hi=10.0, doc="cruise speed [m/s] (default: robot limit)")
  w_max: float = P(2.84, lo=0.0, hi=20.0, doc="max turn rate [rad/s] (default: robot limit)")

  def check(self, prefix="policy."):
    struct.require(self.rho_min < self.rho_0,
                   f"{prefix}rho_min={self.rho_min} must be < {prefix}rho_0={self.rho_0}")


@struct.dataclass
class Memory:
  steps: jax.Array   # () int32 control steps taken


def default_params(robot) -> Params:
  return Params(r_robot=robot.radius, v_max=robot.v_max, w_max=robot.w_max)


def init(params: Params) -> Memory:
  del params
  return Memory(steps=jnp.zeros((), jnp.int32))


def forces(params: Params, obs) -> tuple[jax.Array, jax.Array]:
  """(F_att, F_rep), each (2,) in the robot frame."""
  p = params
  yaw = obs.odom[2]
  c, s = jnp.cos(yaw), jnp.sin(yaw)
  dg = obs.goal - obs.odom[:2]
  g = jnp.stack([c * dg[0] + s * dg[1], -s * dg[0] + c * dg[1]])
  dist = jnp.linalg.norm(g)
  f_att = p.k_att * jnp.where(dist <= p.d_conic, g, p.d_conic * g / jnp.maximum(dist, 1e-9))
  d = obs.scan.ranges
  ang = obs.scan.angles()
  rho = jnp.maximum(jnp.where(jnp.isfinite(d), d, jnp.inf) - p.r_robot, p.rho_min)
  inside = jnp.isfinite(d) & (rho < p.rho_0)
  rho = jnp.where(inside, rho, p.rho_0)
  weight = obs.scan.angle_increment / (2.0 * math.pi / 360.0)
  mag = jnp.where(inside, weight * p.eta * (1.0 / rho - 1.0 / p.rho_0) / rho ** 2, 0.0)
  # fixed_sum, not jnp.sum: the same rounding at every batch size (policies.base.fixed_sum)
  f_rep = -jnp.stack([fixed_sum(mag * jnp.cos(ang)), fixed_sum(mag * jnp.sin(ang))])
  return f_att, f_rep


def act(params: Params, memory: Memory, obs):
  p = params
  f_att, f_rep = forces(p, obs)
  f = f_att + f_rep
  norm = jnp.linalg.norm(f)
  e = jnp.where(norm > 0.0, jnp.arctan2(f[1], f[0]), 0.0)
  w = jnp.clip(p.k_w * e, -p.w_max, p.w_max)
  v = p.v_max * jnp.maximum(0.0, 1.0 - jnp.abs(e) / p.e_stop) * jnp.minimum(1.0, norm / p.f_full)
  return twist(v, w), Memory(steps=memory.steps + 1)


POLICY = Policy(name="potential_field", params_cls=Params, default_params=default_params,
                init=init, act=act,
                description="Khatib potential field: goal attraction, lidar repulsion (has local minima)")
