"""MJCF construction: the simulation model (robot + obstacle slots) and the
standalone export of one concrete world.

Simulation model. Every obstacle slot is a mocap body, so per-world positions
live in mjx.Data (and can move during a rollout); per-world sizes are written
into a per-world copy of geom_size. Obstacle proxies are tall prisms (boxes,
and vertical capsules for pillars: MJX has no cheap cylinder pairs, and a
capsule's side is the cylinder's wherever the robot can touch it), so the
contact test is the 2D footprint test, at every height the body covers.
Obstacles have contype 0 / conaffinity 1 and the robot contype 1 /
conaffinity 0: the only collision pairs are robot-vs-obstacle.

Export. Obstacles become static geoms with their true shape and height
(pillars as cylinders), the robot sits at its initial pose: plain MuJoCo
loads it, and mj_multiRay on it reproduces the simulator's lidar.
"""
from __future__ import annotations

import numpy as np
import mujoco

from mjx_env import robots

PROXY_Z = 0.1            # height of the proxies' centre (the footprint sphere's centre) [m]
PROXY_HALF_HEIGHT = 0.5  # obstacle proxies reach 0.5 m above and below it [m]
BOX_PREFIX, PILLAR_PREFIX = "box_", "pillar_"


def add_slot_bodies(spec: mujoco.MjSpec, num_boxes: int, num_pillars: int) -> None:
  spec.add_material(name="obstacle", rgba=[0.6, 0.6, 0.65, 1])
  for i in range(num_boxes):
    b = spec.worldbody.add_body(name=f"{BOX_PREFIX}{i}", mocap=True, pos=[500.0 + 3 * i, 500.0, PROXY_Z])
    b.add_geom(name=f"{BOX_PREFIX}{i}", type=mujoco.mjtGeom.mjGEOM_BOX,
               size=[0.1, 0.1, PROXY_HALF_HEIGHT], contype=0, conaffinity=1, condim=1,
               material="obstacle")
  for i in range(num_pillars):
    b = spec.worldbody.add_body(name=f"{PILLAR_PREFIX}{i}", mocap=True,
                                pos=[500.0 + 3 * (num_boxes + i), 500.0, PROXY_Z])
    b.add_geom(name=f"{PILLAR_PREFIX}{i}", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
               size=[0.1, PROXY_HALF_HEIGHT, 0], contype=0, conaffinity=1, condim=1,
               material="obstacle")


def kinematic_model(robot: robots.RobotSpec, num_boxes: int, num_pillars: int,
                    dt: float, iterations: int = 8) -> mujoco.MjModel:
  """The one model every world of a batch shares."""
  spec = robots.load_asset(robot.asset)
  spec.option.timestep = dt
  spec.option.gravity = [0.0, 0.0, 0.0]   # planar base: no vertical dof
  spec.option.iterations = iterations     # frictionless contacts of one sphere converge in 1-3
  spec.option.ls_iterations = 8
  add_slot_bodies(spec, num_boxes, num_pillars)
  try:
    m = spec.compile()
  except Exception as e:
    raise robots.ConfigError(f"robot asset {robot.asset}: does not compile ({str(e).splitlines()[0]})") from None
  skip_absent_passive(m)
  return m


def skip_absent_passive(m: mujoco.MjModel) -> None:
  """Disables, in place, the passive-force and implicit-damping work of a
  model that has no springs or dampers. C MuJoCo's Euler step checks for
  dof damping and, finding none, takes the solver's qacc as it is; MJX's
  refactors and re-solves the mass matrix every step whatever the damping
  (and computes spring and damper forces of zero), unless the flags say
  otherwise. Setting them here is C MuJoCo's own check made once, at build
  time: the same dynamics, less work per physics step."""
  if m.ntendon or m.dof_damping.any() or m.jnt_stiffness.any():
    return
  if m.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER and not m.nu:
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_EULERDAMP
  m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_SPRING | mujoco.mjtDisableBit.mjDSBL_DAMPER


def slot_geom_ids(m: mujoco.MjModel, num_boxes: int, num_pillars: int):
  box = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{BOX_PREFIX}{i}") for i in range(num_boxes)]
  pil = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{PILLAR_PREFIX}{i}") for i in range(num_pillars)]
  return np.asarray(box, np.int32), np.asarray(pil, np.int32)


def slot_mocap_ids(m: mujoco.MjModel, num_boxes: int, num_pillars: int):
  def mid(name):
    return int(m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)])
  box = [mid(f"{BOX_PREFIX}{i}") for i in range(num_boxes)]
  pil = [mid(f"{PILLAR_PREFIX}{i}") for i in range(num_pillars)]
  return np.asarray(box, np.int32), np.asarray(pil, np.int32)


def set_slot_sizes(m: mujoco.MjModel, box_half, pillar_radius) -> None:
  """Writes one world's obstacle sizes into a C MuJoCo model, bounding
  volumes included: mj_step's broad phase and mj_ray cull by geom_rbound,
  geom_aabb and the bodies' BVH (bvh_aabb), all computed at compile time,
  so stale ones silently drop contacts and ray hits."""
  nb, npil = len(box_half), len(pillar_radius)
  box_g, pil_g = slot_geom_ids(m, nb, npil)
  hx, hy = np.asarray(box_half)[:, 0], np.asarray(box_half)[:, 1]
  hz = PROXY_HALF_HEIGHT
  m.geom_size[box_g, 0], m.geom_size[box_g, 1] = hx, hy
  m.geom_rbound[box_g] = np.sqrt(hx ** 2 + hy ** 2 + hz ** 2)
  m.geom_aabb[box_g] = np.stack([0 * hx, 0 * hx, 0 * hx, hx, hy, hz + 0 * hx], -1)
  r = np.asarray(pillar_radius)
  m.geom_size[pil_g, 0] = r
  m.geom_rbound[pil_g] = r + hz
  m.geom_aabb[pil_g] = np.stack([0 * r, 0 * r, 0 * r, r, r, hz + r], -1)
  for g in np.concatenate([box_g, pil_g]):   # one geom per slot body, at its origin
    b = m.geom_bodyid[g]
    assert m.body_bvhnum[b] == 1
    m.bvh_aabb[m.body_bvhadr[b]] = m.geom_aabb[g]


def load_world(m: mujoco.MjModel, d: mujoco.MjData, w: dict) -> None:
  """Resets `d` and puts one world (numpy leaves, unbatched) into a C MuJoCo
  simulation model: sizes and bounding volumes into `m`, obstacle poses into
  the mocap bodies. The robot's pose is the caller's."""
  box_m, pil_m = slot_mocap_ids(m, len(w["box_half"]), len(w["pillar_radius"]))
  set_slot_sizes(m, w["box_half"], w["pillar_radius"])
  mujoco.mj_resetData(m, d)
  yaw = np.asarray(w["box_yaw"])
  d.mocap_pos[box_m, :2] = w["box_pos"]
  d.mocap_pos[box_m, 2] = PROXY_Z
  d.mocap_quat[box_m] = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], -1)
  d.mocap_pos[pil_m, :2] = w["pillar_pos"]
  d.mocap_pos[pil_m, 2] = PROXY_Z


def export_world(world, robot: robots.RobotSpec, t: float = 0.0) -> str:
  """Standalone MJCF (a string) of one world (numpy leaves, unbatched) with the
  robot at its start pose. Obstacles are static geoms of their true shape."""
  from mjx_env.world import box_pos_at  # local: keeps this module numpy-only at import
  w = {k: np.asarray(v) for k, v in vars(world).items()}
  spec = robots.load_asset(robot.asset)
  spec.modelname = f"batchnav_world_{robot.name}"
  spec.add_material(name="obstacle", rgba=[0.6, 0.6, 0.65, 1])
  spec.add_material(name="floor", rgba=[0.9, 0.9, 0.9, 1])
  spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05],
                          contype=0, conaffinity=0, material="floor")
  root = spec.body("robot")
  root.pos = [float(w["start"][0]), float(w["start"][1]), 0.0]
  root.quat = [float(np.cos(w["start"][2] / 2)), 0.0, 0.0, float(np.sin(w["start"][2] / 2))]
  bpos = np.asarray(box_pos_at(world, t))
  for i in np.flatnonzero(w["box_valid"]):
    h = float(w["box_height"][i])
    spec.worldbody.add_geom(
        name=f"{BOX_PREFIX}{i}", type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[float(w["box_half"][i][0]), float(w["box_half"][i][1]), h / 2],
        pos=[float(bpos[i][0]), float(bpos[i][1]), h / 2],
        quat=[float(np.cos(w["box_yaw"][i] / 2)), 0, 0, float(np.sin(w["box_yaw"][i] / 2))],
        contype=0, conaffinity=1, material="obstacle")
  for i in np.flatnonzero(w["pillar_valid"]):
    h = float(w["pillar_height"][i])
    spec.worldbody.add_geom(
        name=f"{PILLAR_PREFIX}{i}", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[float(w["pillar_radius"][i]), h / 2, 0],
        pos=[float(w["pillar_pos"][i][0]), float(w["pillar_pos"][i][1]), h / 2],
        contype=0, conaffinity=1, material="obstacle")
  if not bool(w["goal_is_line"]):
    spec.worldbody.add_site(name="goal", pos=[float(w["goal"][0]), float(w["goal"][1]), 0.005],
                            size=[float(w["goal_radius"]), 0.005, 0],
                            type=mujoco.mjtGeom.mjGEOM_CYLINDER, rgba=[0.1, 0.8, 0.1, 0.4])
  else:
    spec.worldbody.add_site(name="goal", pos=[float(w["goal"][0]), float(w["goal"][1]), 0.005],
                            rgba=[0.1, 0.8, 0.1, 0.4])
  return spec.to_xml()
