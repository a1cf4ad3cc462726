"""The wheeled drive (mjx_env/wheeled_drive.py): twist tracking on a flat
floor, agreement with the kinematic unicycle and with C MuJoCo, wheel
odometry and slip, and contact with obstacles.

One jitted, vmapped 20 s rollout per robot serves every scenario (8 worlds x
commands in one batch); one jitted, vmapped mjx.step per robot serves the
MJX-vs-C comparison. Small slot budget (2 boxes, 1 pillar) keeps compiles short.
"""
import copy

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from mjx_env import robots
from mjx_env import world as world_lib
from mjx_env.drives import limit_twist
from mjx_env.wheeled_drive import WheeledDrive
from mjx_state import state_only

DT = 0.01
NB, NP = 2, 1
T_STEPS = 2000            # 20 s
SEC = int(round(1.0 / DT))

# Constant twists within the limits; they are reached through the
# acceleration-limited profile (limit_twist), as the environment applies them.
TRACK_CMDS = {
    "turtlebot3_burger": [(0.2, 0.0), (0.1, 1.0), (0.0, 2.0), (0.15, -0.8)],
    "rosbot2": [(0.5, 0.0), (0.3, 1.5), (0.0, 2.0), (0.4, -1.0)],
}
# Path deviation from the kinematic unicycle over 10 s [m] (measured: TB3
# <= 2.9 mm, ROSbot <= 21.5 mm: 0.2 % of v, 0.01 % of w and the start lag).
PATH_BOUND = {"turtlebot3_burger": 0.01, "rosbot2": 0.04}
# Wheel odometry vs truth during the gentle drive [m], [rad] (measured: TB3
# 1.0 mm, 0.34 deg; ROSbot 37 mm, 1.25 deg over 5.5 m: a skid-steer robot
# slides sideways in every turn, so its bound is looser).
ODOM_BOUND = {"turtlebot3_burger": (0.005, np.radians(1.0)), "rosbot2": (0.05, np.radians(3.0))}

I_GENTLE, I_AGGR, I_WALL, I_PILLAR = 4, 5, 6, 7
WALL_X = 0.8              # face of the wall the robot drives into [m]
PILLAR_XY, PILLAR_R = (0.8, 0.03), 0.05


def _segments(segs, n):
  out = np.zeros((n, 2), np.float32)
  k = 0
  for v, w, t in segs:
    m = int(round(t / DT))
    out[k:k + m] = (v, w)
    k += m
  return out


def _scenarios(robot):
  """(worlds, commands (B, T, 2), limited (B, T)): the batch every test reads."""
  vm, wm = robot.v_max, robot.w_max
  cmds, lim, worlds = [], [], []
  empty = world_lib.empty(NB, NP)
  for v, w in TRACK_CMDS[robot.name]:
    cmds.append(np.tile(np.float32([v, w]), (T_STEPS, 1)))
    lim.append(True)
    worlds.append(empty)
  # Gentle: half speed, mild arcs, acceleration-limited, then at rest.
  cmds.append(_segments([(0.5 * vm, 0.0, 3), (0.5 * vm, 0.4, 4), (0.5 * vm, -0.4, 4), (0.0, 0.0, 9)], T_STEPS))
  lim.append(True)
  worlds.append(empty)
  # Aggressive: instant (not acceleration-limited) steps to full speed, each
  # followed by an acceleration-limited stop: the torque limit exceeds what
  # friction transmits, so the wheels spin up ahead of the body, always in the
  # same sense, and odometry overestimates the distance.
  seq, flags = [], []
  for _ in range(8):
    seq += [(vm, 0.3 * wm, 0.5), (0.0, 0.0, 1.0)]
    flags += [False] * int(round(0.5 / DT)) + [True] * int(round(1.0 / DT))
  cmds.append(_segments(seq, T_STEPS))
  lim.append(np.array(flags + [True] * (T_STEPS - len(flags))))
  worlds.append(empty)
  # Full speed into a wall (box 0), head on, for 20 s.
  half = jnp.array([0.05, 1.0], jnp.float32)
  wall = empty.replace(box_pos=empty.box_pos.at[0].set(jnp.array([WALL_X + 0.05, 0.0])),
                       box_half=empty.box_half.at[0].set(half),
                       box_valid=empty.box_valid.at[0].set(True),
                       box_pos_to=empty.box_pos_to.at[0].set(jnp.array([WALL_X + 0.05, 0.0])))
  cmds.append(np.tile(np.float32([vm, 0.0]), (T_STEPS, 1)))
  lim.append(True)
  worlds.append(wall)
  # Full speed into a pillar (capsule proxy), 3 cm off the centre line.
  pillar = empty.replace(pillar_pos=empty.pillar_pos.at[0].set(jnp.array(PILLAR_XY)),
                         pillar_radius=empty.pillar_radius.at[0].set(PILLAR_R),
                         pillar_valid=empty.pillar_valid.at[0].set(True))
  cmds.append(np.tile(np.float32([vm, 0.0]), (T_STEPS, 1)))
  lim.append(True)
  worlds.append(pillar)
  worlds = jax.tree.map(lambda *a: jnp.stack(a), *worlds)
  lim = np.stack([np.broadcast_to(np.asarray(f, bool), (T_STEPS,)) for f in lim])
  return worlds, jnp.asarray(np.stack(cmds)), jnp.asarray(lim)


def _rollout_fn(drive):
  """run(floor, worlds, cmds, limited), floor = _floor(a drive): what the
  floor's friction changes (the model's geom_friction, the settled height and
  tilt, the loaded rolling radius) is an argument, so the slippery floor
  reuses the normal floor's compile."""
  def one(floor, world, cmds, limited):
    drive_f = copy.copy(drive)
    for k, v in floor.items():
      object.__setattr__(drive_f, k, v)
    return _one(drive_f, world, cmds, limited)

  return jax.jit(jax.vmap(one, in_axes=(None, 0, 0, 0)))


FLOOR = ("model", "rest_z", "rest_quat", "rolling_radius")


def _floor(drive):
  return {k: getattr(drive, k) for k in FLOOR}


def _one(drive, world, cmds, limited):
  robot = drive.robot
  d0 = drive.init(world, forward=False)   # as the rollouts (the first step runs the forward)

  def f(carry, x):
    d, twist, odom = carry
    cmd, lim_k, k = x
    tw = jnp.where(lim_k, limit_twist(robot, cmd, twist, DT), cmd)
    d1 = drive.step(world, d, tw, (k + 1).astype(jnp.float32) * DT)
    odom1 = drive.odometry(d, d1, odom)
    q = d1.qpos[3:7]
    cos_tilt = 1.0 - 2.0 * (q[1] ** 2 + q[2] ** 2)
    frc = jnp.max(jnp.abs(d1.actuator_force)) / drive.torque_max
    fin = jnp.all(jnp.isfinite(d1.qpos)) & jnp.all(jnp.isfinite(d1.qvel))
    return (d1, tw, odom1), (drive.pose(d1), drive.twist(d1), tw, odom1, cos_tilt, frc, fin)

  _, out = jax.lax.scan(f, (d0, jnp.zeros(2), jnp.zeros(3)), (cmds, limited, jnp.arange(T_STEPS)))
  return (drive.pose(d0),) + out


NAMES = ("pose0", "pose", "twist", "applied", "odom", "cos_tilt", "force", "finite")
SLIPPERY = 0.1            # floor (and wheel) friction of the slip test


@pytest.fixture(scope="module", params=["turtlebot3_burger", "rosbot2"])
def sim(request):
  robot = robots.get(request.param)
  drive = WheeledDrive(robot, NB, NP, DT)
  worlds, cmds, lim = _scenarios(robot)
  run = _rollout_fn(drive)
  out = dict(zip(NAMES, jax.device_get(run(_floor(drive), worlds, cmds, lim))))
  # The gentle and the aggressive drive again on a slippery floor, padded to
  # the same batch (the same compiled program).
  slippery = WheeledDrive(robot, NB, NP, DT, floor_friction=SLIPPERY)
  for k in ("track", "track_factor", "wheelbase", "wheel_radius", "kv", "torque_max", "wheel_speed_max"):
    assert getattr(slippery, k) == getattr(drive, k), k   # not in FLOOR: must not differ
  sel = np.array([I_GENTLE, I_AGGR] + [I_GENTLE] * (len(cmds) - 2))
  sub = jax.tree.map(lambda a: a[sel], (worlds, cmds, lim))
  out_slip = dict(zip(NAMES, jax.device_get(run(_floor(slippery), *sub))))
  out_slip = {k: v[:2] for k, v in out_slip.items()}
  return drive, worlds, out, out_slip


def _unicycle(applied, start):
  """x' = v cos th, y' = v sin th, th' = w, integrated with the midpoint
  heading over the applied (limited) twist. Shape: (T, 3)."""
  p = np.array(start, np.float64)
  out = []
  for v, w in applied.astype(np.float64):
    th = p[2] + 0.5 * w * DT
    p = p + np.array([v * DT * np.cos(th), v * DT * np.sin(th), w * DT])
    out.append(p.copy())
  return np.array(out)


def test_geometry_and_interface(sim):
  drive, _, out, _ = sim
  r = drive.robot
  assert drive.wheel_radius == pytest.approx(r.wheel_radius)
  assert drive.track == pytest.approx(r.wheel_separation)
  fp = mujoco.mj_name2id(drive.mj_model, mujoco.mjtObj.mjOBJ_GEOM, "footprint")
  assert drive.mj_model.geom_size[fp][0] == pytest.approx(r.radius)
  # Starts at world.start (the origin), resting on the floor, level.
  np.testing.assert_allclose(out["pose0"], 0.0, atol=1e-6)
  assert -2e-3 < drive.rest_z < 0.0
  # The spec's mapping wl = (v - w L/2) / r, wr = (v + w L/2) / r, with r the
  # loaded rolling radius (within 1 % of the nominal one).
  rr = drive.rolling_radius
  assert 0.99 * drive.wheel_radius < rr < drive.wheel_radius
  v, w = 0.1, 0.5
  ws = np.asarray(drive.wheel_speeds(jnp.array([v, w])))
  L = drive.track_eff
  np.testing.assert_allclose(ws[drive.wheel_left], (v - w * L / 2) / rr, rtol=1e-6)
  np.testing.assert_allclose(ws[~drive.wheel_left], (v + w * L / 2) / rr, rtol=1e-6)
  # Saturation keeps the curvature.
  big = np.asarray(drive.wheel_speeds(jnp.array([r.v_max, r.w_max])))
  assert np.abs(big).max() == pytest.approx(drive.wheel_speed_max, rel=1e-6)
  wl, wr = big[drive.wheel_left][0], big[~drive.wheel_left][0]
  v_s, w_s = 0.5 * (wl + wr) * rr, (wr - wl) * rr / L
  assert w_s / v_s == pytest.approx(r.w_max / r.v_max, rel=1e-5)


def test_tracking_flat_floor(sim):
  """Steady-state measured twist (body-frame, last second of 10 s) within 5 %
  of the command; |error| < 5 mm/s or 0.02 rad/s where the command is 0."""
  drive, _, out, _ = sim
  for i, (v, w) in enumerate(TRACK_CMDS[drive.robot.name]):
    meas = out["twist"][i, 9 * SEC:10 * SEC].mean(0)
    for got, want, zero_tol in ((meas[0], v, 5e-3), (meas[1], w, 0.02)):
      if want == 0.0:
        assert abs(got) < zero_tol, (i, v, w, meas)
      else:
        assert abs(got - want) < 0.05 * abs(want), (i, v, w, meas)


def test_path_follows_unicycle(sim):
  """10 s of a constant (acceleration-limited) twist: the path stays within
  PATH_BOUND of the kinematic unicycle driven by the same twist profile."""
  drive, _, out, _ = sim
  for i, _cmd in enumerate(TRACK_CMDS[drive.robot.name]):
    ref = _unicycle(out["applied"][i, :10 * SEC], out["pose0"][i])
    err = np.linalg.norm(out["pose"][i, :10 * SEC, :2] - ref[:, :2], axis=-1)
    assert err.max() < PATH_BOUND[drive.robot.name], (i, err.max())


def _odom_err(out, i):
  d = out["odom"][i] - out["pose"][i]
  return np.linalg.norm(d[:, :2], axis=-1), np.abs(np.angle(np.exp(1j * d[:, 2])))


def test_wheel_odometry_and_slip(sim):
  """Gentle drive (half speed, arcs, acceleration-limited): odometry within
  ODOM_BOUND of the true pose all along. Slip shows: the aggressive drive
  (instant steps to full speed) on a floor of friction 0.1 leaves odometry
  several times (and > 10 cm) further off than the gentle drive on the
  normal floor (friction 1.0)."""
  drive, _, out, out_slip = sim
  pos_b, yaw_b = ODOM_BOUND[drive.robot.name]
  e_g, y_g = _odom_err(out, I_GENTLE)
  assert e_g.max() < pos_b and y_g.max() < yaw_b, (e_g.max(), y_g.max())
  e_sa, _ = _odom_err(out_slip, 1)
  assert e_sa[-1] > 3 * max(e_g[-1], 5e-3), (e_sa[-1], e_g[-1])
  # and the slipping wheels turn further than the body travels
  assert e_sa[-1] > 0.1, e_sa[-1]


def test_wall_contact_is_finite_and_stops(sim):
  """20 s at full speed into a wall (head on) and into a pillar: no NaN, the
  robot stays upright (< 10 deg tilt), stops at the obstacle (< 1 cm of soft
  penetration) and, at the wall, stays there (pose jitter < 1 cm over the
  last second, measured 1.7 / 4.1 mm: the wheels spin on and the chassis
  rocks; at the round pillar it may slide around it),
  and the wheel torque clamp is never reached (the drive's ctrl window keeps
  MJX and C MuJoCo in agreement)."""
  drive, _, out, _ = sim
  r = drive.robot.radius
  for i in (I_WALL, I_PILLAR):
    assert out["finite"][i].all()
    assert np.isfinite(out["pose"][i]).all()
    assert out["cos_tilt"][i].min() > np.cos(np.radians(10.0)), np.degrees(np.arccos(out["cos_tilt"][i].min()))
    assert out["force"][i].max() < 1.0
  assert out["pose"][I_WALL, -SEC:, :2].std(0).max() < 1e-2
  x = out["pose"][I_WALL, :, 0]
  assert x.max() < WALL_X - r + 0.01
  assert x[-1] > WALL_X - r - 0.03
  gap = np.linalg.norm(out["pose"][I_PILLAR, :, :2] - np.array(PILLAR_XY), axis=-1) - (r + PILLAR_R)
  assert -0.01 < gap.min() < 0.005   # reached it, never more than 1 cm inside


# ---- one MJX step vs mujoco.mj_step ----------------------------------------
def _random_states(drive, n, contact, rng):
  m = drive.mj_model
  r = drive.robot
  box_g, _, box_m, _ = drive._ids
  states = []
  for _ in range(n):
    d = mujoco.MjData(m)
    x, y = rng.uniform(-1, 1, 2)
    yaw = rng.uniform(-np.pi, np.pi)
    q = np.zeros(4)
    mujoco.mju_euler2Quat(q, np.array([*rng.uniform(-0.01, 0.01, 2), yaw]), "xyz")
    d.qpos[:3] = [x, y, drive.rest_z + rng.uniform(-1e-3, 1e-4)]   # wheels in contact
    d.qpos[3:7] = q
    nw = len(drive.wheel_qpos_adr)
    d.qpos[drive.wheel_qpos_adr] = rng.uniform(-np.pi, np.pi, nw)
    d.qvel[:2] = rng.uniform(-0.3, 0.3, 2)
    d.qvel[2] = rng.uniform(-0.02, 0.02)
    d.qvel[3:5] = rng.uniform(-0.2, 0.2, 2)
    d.qvel[5] = rng.uniform(-2, 2)
    qd = rng.uniform(-drive.wheel_speed_max, drive.wheel_speed_max, nw)
    d.qvel[drive.wheel_dof_adr] = qd
    # ctrl as the drive sets it: a speed target inside the torque window
    span = 0.99 * drive.torque_max / drive.kv
    d.ctrl[drive.wheel_actuator_ids] = np.clip(
        rng.uniform(-drive.wheel_speed_max, drive.wheel_speed_max, nw), qd - span, qd + span)
    d.mocap_pos[:] = [[500.0 + 3 * i, 500.0, 0.1] for i in range(m.nmocap)]
    if contact:  # box 0's face 1-5 mm inside the footprint, robot moving into it
      ang = rng.uniform(-np.pi, np.pi)
      pen = rng.uniform(0.001, 0.005)
      c = np.array([x, y]) + (r.radius - pen + m.geom_size[box_g[0], 0]) * np.array([np.cos(ang), np.sin(ang)])
      d.mocap_pos[box_m[0]] = [c[0], c[1], 0.1]
      d.mocap_quat[box_m[0]] = [np.cos(ang / 2), 0, 0, np.sin(ang / 2)]
      d.qvel[:2] += 0.2 * np.array([np.cos(ang), np.sin(ang)])
    states.append(d)
  return states


def test_mjx_step_matches_c(sim):
  """From random states (wheels on the floor, random qvel and ctrl), with and
  without an obstacle in contact with the footprint, one MJX step matches
  mj_step on the same MjModel within MJX's own step-test tolerances
  (forward_test.test_step: qpos 1e-4, qvel 5e-3, atol and rtol; float32).
  Measured on 64 states each: TB3 (pyramidal) qpos 2e-7, qvel 1.4e-5;
  ROSbot (elliptic) qpos 8e-6, qvel 1.6e-3. Without the drive's ctrl window
  (clamped actuators) they differ by up to 5 rad/s."""
  drive, _, _, _ = sim
  m = drive.mj_model
  step = jax.jit(jax.vmap(mjx.step, in_axes=(None, 0)))
  rng = np.random.default_rng(1)
  for contact in (False, True):
    ds = _random_states(drive, 16, contact, rng)
    dx = jax.tree.map(lambda *a: jnp.stack(a), *[mjx.put_data(m, d) for d in ds])
    out_x = step(drive.model, dx)
    out = jax.device_get(out_x)
    ncon = 0
    for i, d in enumerate(ds):
      mujoco.mj_step(m, d)
      ncon += d.ncon
      np.testing.assert_allclose(out.qpos[i], d.qpos, atol=1e-4, rtol=1e-4, err_msg=f"qpos {i} {contact}")
      np.testing.assert_allclose(out.qvel[i], d.qvel, atol=5e-3, rtol=5e-3, err_msg=f"qvel {i} {contact}")
      assert np.abs(d.actuator_force).max() < drive.torque_max   # no clamp: same dynamics
    assert ncon >= 1.5 * len(ds)   # wheels (and obstacles) really in contact
  # The step reads the state alone (mj_getState's integration state), not what
  # the last forward left in the data: on from `out` (in contact) and from its
  # state in fresh data, the same compiled step gives the same bits. The
  # rollouts rely on it (their reset skips the forward: Drive.init).
  mx = drive.model
  fresh = jax.vmap(lambda d: state_only(mx, d))(out_x)
  assert not np.array_equal(fresh.qfrc_constraint, out.qfrc_constraint)
  compiled = step._cache_size()
  jax.tree.map(np.testing.assert_array_equal, jax.device_get(step(mx, fresh)), jax.device_get(step(mx, out_x)))
  assert step._cache_size() == compiled
