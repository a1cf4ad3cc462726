"""Wheeled differential drive in MJX: chassis on a free joint, driven wheels,
floor friction.

Same interface as KinematicDrive (`WheeledDrive(robot, num_boxes,
num_pillars, dt)`, `world_model`, `init`, `pose`, `step`), plus the measured
twist, wheel angles and wheel odometry. The robot is the preset's wheeled
asset (assets/<preset>_wheeled.xml: body "robot" on a free joint, hinge
wheels "wheel_*" each driven by one velocity actuator, floor "ground"); the
obstacle slots are mjcf.py's (mocap bodies box_i / pillar_i, contype 0 /
conaffinity 1, proxies centred at PROXY_Z), added by mjcf.add_slot_bodies.

Command -> wheels. The (already velocity/acceleration limited) twist (v, w)
gives the side speeds

    wl = (v - w L/2) / r,   wr = (v + w L/2) / r

with r the loaded rolling radius (the axle's height over the contact point
at rest, 0.5 % under the nominal radius for the TurtleBot3) and
L = track_factor * track. TurtleBot3 (one wheel per side): track_factor 1.
ROSbot 2 (skid steer, both wheels of a side at the side's speed): the asset's
custom numeric "track_factor", 1.321: the skid-steer factor
1 + (wheelbase / track)^2 = 1.305 (a body whose four equally loaded wheels
slide sideways with isotropic friction turns at w_c b^2 / (a^2 + b^2), a, b
half wheelbase and half track) times the 1.2 % shortfall measured on the
model; without the numeric the geometric factor is used. If a side speed
exceeds the wheel speed limit, both sides are scaled by the same factor (the
path's curvature is kept, the speed drops).

Torque limit. Each wheel's velocity servo gives kv (ctrl - qdot), clamped by
the actuator's forcerange (the stall torque). Under implicitfast, C MuJoCo
drops a clamped actuator's kv from the implicit damping and MJX 3.17 keeps
it, so a clamped wheel accelerates about half as fast in MJX as in C (one
step from random states: 5 rad/s apart). The drive never lets the clamp act:
it limits ctrl to qdot +- 0.99 tau_max / kv, the same torque limit applied at
the start of the step, and the two engines agree.

Solver (dt = 0.01 s; docs/wheeled.md has the reasons and the numbers):
  integrator  implicitfast: the servos are stiff against a wheel off the
              floor (ROSbot: kv dt / I_wheel = 2.8)
  solver      Newton, iterations 6, ls_iterations 8 (wheel-floor and obstacle
              contacts converge in 1-6 Newton iterations in C MuJoCo)
  cone        from the asset: TurtleBot3 pyramidal (frictionless condim-1
              footprint and caster; the cheap choice); ROSbot elliptic with
              impratio 0.02 (skid steer chatters otherwise; MJX's elliptic
              cone needs condim >= 3 on every contact)
  friction    wheel-floor condim 3, friction 1.0; caster frictionless;
              footprint-obstacle frictionless (TurtleBot3) / 0.5 (ROSbot)
  gravity     -9.81 m/s^2; contacts solref 0.02 / solimp defaults
The builder enforces integrator, solver, iterations, gravity and timestep;
cone and impratio come from the asset.

Pose and velocity. qpos[0:3] is the body origin (on the floor under the
wheels' centre) and qpos[3:7] its orientation quaternion; `pose` reads x, y
and the yaw from them; `twist` is the forward speed of that origin along the
heading and the world yaw rate, from the free joint's qvel (qvel[0:3]
world-frame linear velocity, qvel[3:6] body-frame angular velocity). Both
are current after mjx.step (unlike xpos).

Wheel odometry: the standard differential-drive update from wheel angle
increments (side means), with the r and L of the command mapping, so wheel
slip shows as odometry error.
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mjx_env.quiet_mjx import mjx

from mjx_env import mjcf, robots
from mjx_env.robots import RobotSpec
from mjx_env.obstacle_slots import ObstacleSlots
from mjx_env.world import World

GRAVITY = -9.81
ITERATIONS = 6
LS_ITERATIONS = 8
TORQUE_MARGIN = 0.99     # ctrl window keeps |kv (ctrl - qdot)| below this fraction of forcerange
SETTLE_STEPS = 200       # C MuJoCo steps that find the resting height and tilt

ASSETS = {
    "turtlebot3_burger": "turtlebot3_burger_wheeled.xml",
    "rosbot2": "rosbot2_wheeled.xml",
}


def wheeled_asset(robot: RobotSpec) -> str:
  """The wheeled MJCF of a preset."""
  if robot.name not in ASSETS:
    raise robots.ConfigError(f"robot={robot.name!r}: no wheeled asset (one of {', '.join(ASSETS)})")
  return ASSETS[robot.name]


def wheeled_model(asset: str, num_boxes: int, num_pillars: int, dt: float,
                  floor_friction: float | None = None) -> mujoco.MjModel:
  """The wheeled robot + floor + obstacle slots (same slots as mjcf.py)."""
  spec = robots.load_asset(asset)
  spec.option.timestep = dt
  spec.option.gravity = [0.0, 0.0, GRAVITY]
  spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
  spec.option.solver = mujoco.mjtSolver.mjSOL_NEWTON
  spec.option.iterations = ITERATIONS
  spec.option.ls_iterations = LS_ITERATIONS
  mjcf.add_slot_bodies(spec, num_boxes, num_pillars)
  try:
    m = spec.compile()
  except Exception as e:
    raise robots.ConfigError(f"robot asset {asset}: does not compile ({str(e).splitlines()[0]})") from None
  if floor_friction is not None:
    # Contact friction is the max over the pair: set the floor and every wheel
    # (not the caster, whose priority makes its own friction the pair's).
    for g in range(m.ngeom):
      touches_floor = m.geom_conaffinity[g] & 2 or m.geom_contype[g] & 2
      if touches_floor and m.geom_priority[g] == 0:
        m.geom_friction[g, 0] = floor_friction
  return m


def _yaw_of_quat(q: jax.Array) -> jax.Array:
  w, x, y, z = q[0], q[1], q[2], q[3]
  return jnp.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _quat_mul(a, b):
  aw, ax, ay, az = a[0], a[1], a[2], a[3]
  bw, bx, by, bz = b[0], b[1], b[2], b[3]
  return jnp.stack([aw * bw - ax * bx - ay * by - az * bz,
                    aw * bx + ax * bw + ay * bz - az * by,
                    aw * by - ax * bz + ay * bw + az * bx,
                    aw * bz + ax * by - ay * bx + az * bw])


@dataclasses.dataclass(frozen=True, eq=False)
class WheeledDrive(ObstacleSlots):
  """Holds the compiled shared model; pure functions of (world, data).

  Attributes set at construction:
    mj_model (MjModel), model (mjx.Model), asset (file name)
    wheel_joint_ids, wheel_actuator_ids, wheel_qpos_adr, wheel_dof_adr:
      np.int32 arrays, one entry per wheel, in actuator order
      (TurtleBot3: left, right; ROSbot: fl, rl, fr, rr)
    wheel_left: bool per wheel
    wheel_radius (nominal), rolling_radius (loaded; used by the mapping and
      odometry), track, wheelbase, track_factor, track_factor_geometric,
      track_eff = track_factor * track [m]
    wheel_speed_max [rad/s], torque_max [N m], kv [N m s/rad]
    rest_z [m], rest_quat (4,): settled height of the body origin and tilt
  The free joint is the model's first joint: qpos[0:7], qvel[0:6].
  """
  robot: RobotSpec
  num_boxes: int
  num_pillars: int
  dt: float
  asset: str = ""                      # default: the preset's wheeled asset
  floor_friction: float | None = None  # default: the asset's (1.0)

  def __post_init__(self):
    asset = self.asset or wheeled_asset(self.robot)
    object.__setattr__(self, "asset", asset)
    mj = wheeled_model(asset, self.num_boxes, self.num_pillars, self.dt, self.floor_friction)
    box_g, pil_g = mjcf.slot_geom_ids(mj, self.num_boxes, self.num_pillars)
    box_m, pil_m = mjcf.slot_mocap_ids(mj, self.num_boxes, self.num_pillars)
    object.__setattr__(self, "mj_model", mj)
    object.__setattr__(self, "model", mjx.put_model(mj))
    object.__setattr__(self, "_ids", (box_g, pil_g, box_m, pil_m))

    body = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_BODY, "robot")
    free = [j for j in range(mj.njnt) if mj.jnt_bodyid[j] == body and mj.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
    if len(free) != 1 or mj.jnt_qposadr[free[0]] != 0 or mj.jnt_dofadr[free[0]] != 0:
      raise robots.ConfigError(f"robot asset {asset}: body 'robot' needs the model's first joint, a free joint")
    # Wheels: hinge joints named wheel_*, each driven by one actuator.
    wj, wa = [], []
    for a in range(mj.nu):
      j = int(mj.actuator_trnid[a, 0])
      name = mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_JOINT, j) or ""
      if mj.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT and name.startswith("wheel_"):
        wj.append(j)
        wa.append(a)
    if not wj:
      raise robots.ConfigError(f"robot asset {asset}: no wheel_* joints with actuators")
    wj, wa = np.asarray(wj, np.int32), np.asarray(wa, np.int32)
    wbody = mj.jnt_bodyid[wj]
    pos = mj.body_pos[wbody]                       # wheel centres in the robot frame
    left = pos[:, 1] > 0
    if not left.any() or left.all():
      raise robots.ConfigError(f"robot asset {asset}: wheels on both sides needed")
    wgeom = [int(np.flatnonzero((mj.geom_bodyid == b) & (mj.geom_conaffinity & 2 > 0))[0]) for b in wbody]
    radius = float(np.mean(mj.geom_size[wgeom, 0]))
    track = float(pos[left, 1].mean() - pos[~left, 1].mean())
    wheelbase = float(pos[:, 0].max() - pos[:, 0].min())
    per_side = max(int(left.sum()), int((~left).sum()))
    geometric = 1.0 + (wheelbase / track) ** 2 if per_side > 1 else 1.0
    nid = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_NUMERIC, "track_factor")
    factor = float(mj.numeric_data[mj.numeric_adr[nid]]) if nid >= 0 else geometric
    object.__setattr__(self, "track_factor_geometric", geometric)
    kv = mj.actuator_gainprm[wa, 0]
    tmax = np.minimum(-mj.actuator_forcerange[wa, 0], mj.actuator_forcerange[wa, 1])
    tmax = np.where(mj.actuator_forcelimited[wa] > 0, tmax, np.inf)
    smax = np.where(mj.actuator_ctrllimited[wa] > 0, mj.actuator_ctrlrange[wa, 1], np.inf)
    for k, v in dict(wheel_joint_ids=wj, wheel_actuator_ids=wa,
                     wheel_qpos_adr=mj.jnt_qposadr[wj].astype(np.int32),
                     wheel_dof_adr=mj.jnt_dofadr[wj].astype(np.int32),
                     wheel_left=left, wheel_radius=radius, track=track, wheelbase=wheelbase,
                     track_factor=factor, track_eff=factor * track,
                     wheel_speed_max=float(smax.min()), torque_max=float(tmax.min()),
                     kv=float(kv.min())).items():
      object.__setattr__(self, k, v)
    object.__setattr__(self, "_kv", jnp.asarray(kv, jnp.float32))
    object.__setattr__(self, "_tmax", jnp.asarray(TORQUE_MARGIN * tmax, jnp.float32))

    # Resting height and tilt: settle once in C MuJoCo (obstacles parked).
    d = mujoco.MjData(mj)
    for _ in range(SETTLE_STEPS):
      mujoco.mj_step(mj, d)
    wset = set(wgeom)
    pen = [-d.contact.dist[i] for i in range(d.ncon)
           if d.contact.geom1[i] in wset or d.contact.geom2[i] in wset]
    if len(pen) != len(wgeom):
      raise robots.ConfigError(f"robot asset {asset}: the wheels do not rest on the floor")
    # Rolling radius: the axle's height over the contact point, which MuJoCo
    # puts in the middle of the (soft) penetration.
    object.__setattr__(self, "rolling_radius", radius - 0.5 * float(np.mean(pen)))
    q = d.qpos[3:7].copy()
    yaw = float(np.arctan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2)))
    unyaw = np.array([np.cos(-yaw / 2), 0, 0, np.sin(-yaw / 2)])
    qr = np.zeros(4)
    mujoco.mju_mulQuat(qr, unyaw, q)
    object.__setattr__(self, "rest_z", float(d.qpos[2]))
    object.__setattr__(self, "rest_quat", qr / np.linalg.norm(qr))

  def init(self, world: World, forward: bool = True) -> mjx.Data:
    """At rest on the floor at world.start (x, y, yaw), wheels at angle 0."""
    _, _, box_m, _ = self._ids
    d = mjx.make_data(self.model)
    start = world.start.astype(jnp.float32)
    half = start[2] / 2
    qyaw = jnp.stack([jnp.cos(half), jnp.zeros_like(half), jnp.zeros_like(half), jnp.sin(half)])
    quat = _quat_mul(qyaw, jnp.asarray(self.rest_quat, jnp.float32))
    qpos = d.qpos.at[0:2].set(start[:2]).at[2].set(self.rest_z).at[3:7].set(quat)
    d = d.replace(qpos=qpos, mocap_pos=self._mocap(world, 0.0, d.mocap_pos),
                  mocap_quat=d.mocap_quat.at[box_m].set(self._box_quats(world)))
    return mjx.forward(self.world_model(world), d) if forward else d

  def pose(self, d: mjx.Data) -> jax.Array:
    """(x, y, yaw) now, from the free joint's qpos (current after a step)."""
    return jnp.stack([d.qpos[0], d.qpos[1], _yaw_of_quat(d.qpos[3:7])])

  def wheel_speeds(self, twist: jax.Array) -> jax.Array:
    """Wheel speed targets [rad/s], one per wheel, for the twist (v, w)."""
    v, w = twist[0], twist[1]
    half = 0.5 * self.track_eff * w
    wl, wr = (v - half) / self.rolling_radius, (v + half) / self.rolling_radius
    scale = jnp.minimum(1.0, self.wheel_speed_max / jnp.maximum(jnp.maximum(jnp.abs(wl), jnp.abs(wr)), 1e-9))
    return scale * jnp.where(jnp.asarray(self.wheel_left), wl, wr)

  def step(self, world: World, d: mjx.Data, twist: jax.Array, t_next: jax.Array) -> mjx.Data:
    """One physics step under the (already limited) twist (v, w)."""
    target = self.wheel_speeds(twist)
    qd = d.qvel[self.wheel_dof_adr]
    span = self._tmax / self._kv
    ctrl_w = jnp.clip(target, qd - span, qd + span)
    ctrl = d.ctrl.at[self.wheel_actuator_ids].set(ctrl_w)
    d = d.replace(ctrl=ctrl, mocap_pos=self._mocap(world, t_next, d.mocap_pos))
    return mjx.step(self.world_model(world), d)

  # ---- wheeled extras -------------------------------------------------------
  def twist(self, d: mjx.Data) -> jax.Array:
    """Measured (v, w): forward speed of the body origin along the body's
    heading, and the world-frame yaw rate. Shape: (2,)."""
    yaw = _yaw_of_quat(d.qpos[3:7])
    v = jnp.cos(yaw) * d.qvel[0] + jnp.sin(yaw) * d.qvel[1]
    q = d.qpos[3:7]
    # world z component of the body-frame angular velocity: third row of R
    r20 = 2.0 * (q[1] * q[3] - q[0] * q[2])
    r21 = 2.0 * (q[2] * q[3] + q[0] * q[1])
    r22 = 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2])
    w = r20 * d.qvel[3] + r21 * d.qvel[4] + r22 * d.qvel[5]
    return jnp.stack([v, w])

  def wheel_angles(self, d: mjx.Data) -> jax.Array:
    """Wheel hinge angles [rad] (unwrapped, encoder-like), asset order."""
    return d.qpos[self.wheel_qpos_adr]

  def odometry_increment(self, d_prev: mjx.Data, d: mjx.Data) -> jax.Array:
    """(ds, dth): travelled distance and heading change by the wheel encoders
    between two states. Shape: (2,)."""
    dq = (self.wheel_angles(d) - self.wheel_angles(d_prev)) * self.rolling_radius
    left = jnp.asarray(self.wheel_left)
    dl = jnp.sum(jnp.where(left, dq, 0.0)) / int(self.wheel_left.sum())
    dr = jnp.sum(jnp.where(left, 0.0, dq)) / int((~self.wheel_left).sum())
    return jnp.stack([0.5 * (dl + dr), (dr - dl) / self.track_eff])

  def odometry(self, d_prev: mjx.Data, d: mjx.Data, odom_prev: jax.Array) -> jax.Array:
    """Odometry pose (x, y, yaw) after d, from odom_prev at d_prev: the
    midpoint-heading update with the wheel increments. Shape: (3,)."""
    ds, dth = self.odometry_increment(d_prev, d)
    th = odom_prev[2] + 0.5 * dth
    return odom_prev + jnp.stack([ds * jnp.cos(th), ds * jnp.sin(th), dth])
