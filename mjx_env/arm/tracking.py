"""Trajectory tracking in MJX: position servos follow a quintic reference.

The servos (MJCF position actuators, PD with gravity compensation) stand in for
ROS's joint_trajectory_controller. At physics step k (time t_k = k dt) the
setpoint q_s moves toward the reference at t_{k+1}, q_ref(t_{k+1}), by at most
max_velocity * dt per joint (the UR10's velocity limits, from the MJCF), and is
clipped to the joint limits; its rate qd_s = (q_s - q_s,prev) / dt is fed
forward: ctrl = q_s + kv / kp * qd_s, so the actuator force is
kp (q_s - q) + kv (qd_s - qd) (a PD with velocity feed-forward, as the
trajectory controller's). The state starts at rest at the reference's first
point.

Recorded per world, after each step (joint error e_k = q_k - q_ref(t_{k+1})):
  joint_error_max  max over steps and joints of |e_k| [rad]
  joint_error_rms  sqrt(mean over steps and joints of e_k^2) [rad]
  ee_error_max     max over steps of |p_ee(q_k) - p_ee(q_ref(t_{k+1}))| [m]
  final_joint_error  max_j |q_N - q_goal| at the end [rad]
  final_ee_error     |p_ee(q_N) - p_ee(q_goal)| at the end [m]
  rate_limited     whether any setpoint was clipped by the velocity limit
over num_steps = ceil((max duration + settle) / dt) steps; a world whose
reference ends earlier keeps holding its goal (errors keep counting, so the
settle phase is part of max / RMS). End-effector positions are the pure-JAX FK
of qpos (equal to MuJoCo's ee_link site, tested), computed at the current
state (after mjx.step, d.site_xpos would be one step stale).
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from mjx_env.quiet_mjx import mjx

from mjx_env import struct
from mjx_env.arm import kinematics, model, trajectory

P, S = struct.param, struct.static


@struct.dataclass
class TrackResult:
  """Per world (N,): see the module doc for definitions and units."""
  joint_error_max: jax.Array
  joint_error_rms: jax.Array
  ee_error_max: jax.Array
  final_joint_error: jax.Array
  final_ee_error: jax.Array
  rate_limited: jax.Array


def put_model():
  """The MJX model of assets/ur10.xml."""
  return mjx.put_model(model.load_model())


def num_steps(max_duration: float, settle: float, dt: float) -> int:
  return int(math.ceil((max_duration + settle) / dt - 1e-9))


def track(m: mjx.Model, traj: trajectory.Trajectory, steps: int) -> TrackResult:
  """Runs one world for `steps` physics steps (vmap over traj for a batch)."""
  s = model.spec()
  dt = m.opt.timestep
  vmax_dt = jnp.asarray(s.max_velocity, jnp.float32) * dt
  ff = m.actuator_biasprm[:, 2] / -m.actuator_gainprm[:, 0]     # kv / kp [s]
  lower, upper = jnp.asarray(s.lower), jnp.asarray(s.upper)
  q_start = traj.q[0]
  q_goal = traj.q[-1]
  p_goal = kinematics.fk(q_goal)[:3, 3]
  d = mjx.make_data(m)
  d = d.replace(qpos=q_start, qvel=jnp.zeros_like(q_start), ctrl=q_start)
  t0 = traj.times[0]

  def step(carry, k):
    d, qs, emax, esq, eemax, limited = carry
    t_next = t0 + (k + 1).astype(jnp.float32) * dt
    ref = trajectory.evaluate(traj, t_next)[0]
    delta = ref - qs
    qs_new = jnp.clip(qs + jnp.clip(delta, -vmax_dt, vmax_dt), lower, upper)
    limited = limited | jnp.any(jnp.abs(delta) > vmax_dt * (1.0 + 1e-4) + 1e-7)
    ctrl = qs_new + ff * (qs_new - qs) / dt
    qs = qs_new
    d = mjx.step(m, d.replace(ctrl=ctrl))
    e = d.qpos - ref
    ee = jnp.linalg.norm(kinematics.fk(d.qpos)[:3, 3] - kinematics.fk(ref)[:3, 3])
    return (d, qs, jnp.maximum(emax, jnp.max(jnp.abs(e))), esq + jnp.sum(e * e),
            jnp.maximum(eemax, ee), limited), None

  z = jnp.float32(0.0)
  carry = (d, q_start, z, z, z, jnp.bool_(False))
  (d, _, emax, esq, eemax, limited), _ = jax.lax.scan(step, carry, jnp.arange(steps))
  return TrackResult(
      joint_error_max=emax,
      joint_error_rms=jnp.sqrt(esq / (steps * model.NUM_JOINTS)),
      ee_error_max=eemax,
      final_joint_error=jnp.max(jnp.abs(d.qpos - q_goal)),
      final_ee_error=jnp.linalg.norm(kinematics.fk(d.qpos)[:3, 3] - p_goal),
      rate_limited=limited)


def track_batch(m: mjx.Model, traj: trajectory.Trajectory, steps: int) -> TrackResult:
  """vmap of `track` over a batch of trajectories (leading axis)."""
  return jax.vmap(lambda tr: track(m, tr, steps))(traj)
