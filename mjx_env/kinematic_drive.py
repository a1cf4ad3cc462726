"""Kinematic differential drive in MJX.

The base has three joints (slide x, slide y, hinge yaw). Each physics step a
deadbeat velocity servo applies the generalised force that, absent contact,
makes the next velocity exactly the commanded twist

    qvel' = (v cos(th + w dt / 2), v sin(th + w dt / 2), w),

the midpoint heading making the semi-implicit Euler position update the exact
chord of the unicycle arc x' = v cos th, y' = v sin th, th' = w. The force is
clipped to `force_factor` times what free motion ever needs, so at an obstacle
MJX's contact constraint stops the body against a bounded push, and the robot
slides along walls (contacts are frictionless).

The twist itself is limited first (|v| <= v_max, |w| <= w_max) and then
slewed by at most a_max dt, alpha_max dt per step (drives.limit_twist, which
the environment applies before the drive sees the twist).

`contact_slots` = k > 0 builds the model with k box and k pillar slots and
fills them every physics step with the world's nearest obstacles to the
robot (obstacle_slots.nearest_obstacles): fewer contact pairs for the
collision pipeline and the solver, the same contacts wherever no more than
k boxes or k pillars touch the robot at once.
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from mjx_env.quiet_mjx import mjx

from mjx_env import geometry, mjcf
from mjx_env.robots import RobotSpec
from mjx_env.obstacle_slots import ObstacleSlots, slot_counts
from mjx_env.world import World


@dataclasses.dataclass(frozen=True, eq=False)
class KinematicDrive(ObstacleSlots):
  """Holds the compiled shared model; pure functions of (world, data)."""
  robot: RobotSpec
  num_boxes: int
  num_pillars: int
  dt: float
  force_factor: float = 4.0
  iterations: int = 8      # constraint solver iterations (EnvConfig.solver_iterations)
  contact_slots: int = 0   # 0: every obstacle slot in the model; k: the k nearest of each kind

  def __post_init__(self):
    nb, npil = slot_counts(self.num_boxes, self.num_pillars, self.contact_slots)
    mj = mjcf.kinematic_model(self.robot, nb, npil, self.dt, self.iterations)
    box_g, pil_g = mjcf.slot_geom_ids(mj, nb, npil)
    box_m, pil_m = mjcf.slot_mocap_ids(mj, nb, npil)
    object.__setattr__(self, "mj_model", mj)
    object.__setattr__(self, "model", mjx.put_model(mj))
    object.__setattr__(self, "_ids", (box_g, pil_g, box_m, pil_m))
    r = self.robot
    mass = jnp.array([r.mass, r.mass, r.yaw_inertia], jnp.float32)
    fmax = self.force_factor * mass * jnp.array(
        [r.a_max + r.v_max * r.w_max, r.a_max + r.v_max * r.w_max, r.alpha_max], jnp.float32)
    object.__setattr__(self, "_mass", mass)
    object.__setattr__(self, "_fmax", fmax)

  def init(self, world: World, forward: bool = True) -> mjx.Data:
    _, _, box_m, _ = self._ids
    near = self.contact_world(world, world.start[:2], 0.0)
    d = mjx.make_data(self.model)
    d = d.replace(qpos=world.start.astype(jnp.float32),
                  mocap_pos=self._mocap(near, 0.0, d.mocap_pos),
                  mocap_quat=d.mocap_quat.at[box_m].set(self._box_quats(near)))
    return mjx.forward(self.world_model(near), d) if forward else d

  def pose(self, d: mjx.Data) -> jax.Array:
    """(x, y, yaw) now: read from qpos, which is current after a step."""
    return d.qpos[:3]

  def step(self, world: World, d: mjx.Data, twist: jax.Array, t_next: jax.Array) -> mjx.Data:
    """One physics step under the (already limited) twist (v, w)."""
    v, w = twist[0], twist[1]
    th = d.qpos[2] + 0.5 * w * self.dt
    target = jnp.stack([v * jnp.cos(th), v * jnp.sin(th), w])
    f = jnp.clip(self._mass * (target - d.qvel[:3]) / self.dt, -self._fmax, self._fmax)
    near = self.contact_world(world, d.qpos[:2], t_next)
    d = d.replace(qfrc_applied=d.qfrc_applied.at[:3].set(f), mocap_pos=self._mocap(near, t_next, d.mocap_pos))
    if near is not world:   # the slots hold other boxes than last step: their yaws too (init set the world's)
      _, _, box_m, _ = self._ids
      d = d.replace(mocap_quat=d.mocap_quat.at[box_m].set(self._box_quats(near)))
    return mjx.step(self.world_model(near), d)

  def odometry_increment(self, d_prev: mjx.Data, d: mjx.Data) -> jax.Array:
    """(ds, dth) of the true motion between two states (no wheels to slip)."""
    return geometry.pose_increment(self.pose(d_prev), self.pose(d))
