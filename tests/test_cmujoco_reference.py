"""C MuJoCo twins of the simulator: per-world sizes reach mj_ray and the broad
phase, and the numpy reference episode loop agrees with the MJX one."""
import mujoco
import numpy as np

from eval.cmujoco import episodes as cmujoco_episodes
from eval.pipeline import evaluation
from eval.pipeline import spec as config_lib
from mjx_env import mjcf, robots


def test_set_slot_sizes_updates_bounding_volumes():
  m = mjcf.kinematic_model(robots.get("turtlebot3_burger"), 1, 1, 0.01)
  d = mujoco.MjData(m)
  box_g, _ = mjcf.slot_geom_ids(m, 1, 1)
  box_m, pil_m = mjcf.slot_mocap_ids(m, 1, 1)
  # A 6 m long wall whose centre is 2.5 m to the side of the ray: only its
  # resized extent (not the compiled 0.1 m slot) can meet the ray.
  mjcf.set_slot_sizes(m, np.array([[0.05, 3.0]]), np.array([0.1]))
  d.mocap_pos[box_m[0]] = [1.0, 2.5, mjcf.PROXY_Z]
  d.mocap_pos[pil_m[0]] = [50.0, 50.0, mjcf.PROXY_Z]
  mujoco.mj_forward(m, d)
  gid = np.zeros(1, np.int32)
  dist = mujoco.mj_ray(m, d, np.array([0.0, 0.0, 0.17]), np.array([1.0, 0.0, 0.0]), None, 1,
                       mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "robot"), gid)
  assert gid[0] == box_g[0] and abs(dist - 0.95) < 1e-9
  # The broad phase sees it too: drive the robot into it.
  d.qpos[:] = [0.9, 0.0, 0.0]   # robot radius 0.105 reaches 1.005, face at 0.95
  mujoco.mj_forward(m, d)
  pairs = {frozenset((int(c.geom1), int(c.geom2))) for c in d.contact[:d.ncon]}
  assert any(int(box_g[0]) in p for p in pairs)


def test_reference_episodes_agree_with_mjx():
  spec = config_lib.resolve(sets=["env.drive=wheeled", "time_limit=8"])
  eps = np.arange(3)
  rec, _ = evaluation.run_episodes(spec, eps, 0, batch_size=3, solvable=False)
  ref = cmujoco_episodes.run(spec, 0, eps, processes=1)
  np.testing.assert_array_equal(ref["outcome"], rec["outcome"])
  np.testing.assert_allclose(ref["duration_s"], rec["duration_s"], atol=0.11)


def test_undamped_model_skips_only_work_that_is_absent():
  """skip_absent_passive sets the flags of C MuJoCo's own check (no damping:
  the solver's qacc as it is), so C MuJoCo steps the same either way and
  MJX with the flags follows C MuJoCo through a contact; a damped model
  keeps its implicit damping."""
  import copy
  import jax
  from mujoco import mjx
  dsbl = mujoco.mjtDisableBit
  flags = dsbl.mjDSBL_EULERDAMP | dsbl.mjDSBL_SPRING | dsbl.mjDSBL_DAMPER
  m = mjcf.kinematic_model(robots.get("turtlebot3_burger"), 1, 1, 0.01)
  assert m.opt.disableflags & flags == flags
  damped = copy.deepcopy(m)
  damped.opt.disableflags = 0
  damped.dof_damping[2] = 0.5
  mjcf.skip_absent_passive(damped)
  assert damped.opt.disableflags == 0
  plain = copy.deepcopy(m)
  plain.opt.disableflags = 0
  box_m, pil_m = mjcf.slot_mocap_ids(m, 1, 1)
  mjcf.set_slot_sizes(m, np.array([[0.2, 0.2]]), np.array([0.1]))
  mjcf.set_slot_sizes(plain, np.array([[0.2, 0.2]]), np.array([0.1]))

  def c_steps(model, n=30):
    d = mujoco.MjData(model)
    d.mocap_pos[box_m[0]] = [0.4, 0.05, mjcf.PROXY_Z]   # the robot (r 0.105) is pushed into it
    d.mocap_pos[pil_m[0]] = [50.0, 50.0, mjcf.PROXY_Z]
    d.qfrc_applied[:3] = [20.0, 0.0, 0.5]
    for _ in range(n):
      mujoco.mj_step(model, d)
    return d

  d_flags, d_plain = c_steps(m), c_steps(plain)
  assert d_flags.ncon > 0
  np.testing.assert_array_equal(d_flags.qpos, d_plain.qpos)
  np.testing.assert_array_equal(d_flags.qvel, d_plain.qvel)
  mx = mjx.put_model(m)
  d = mjx.make_data(mx)
  pos = np.array(d.mocap_pos)
  pos[box_m[0]] = [0.4, 0.05, mjcf.PROXY_Z]
  pos[pil_m[0]] = [50.0, 50.0, mjcf.PROXY_Z]
  d = d.replace(mocap_pos=pos, qfrc_applied=np.array([20.0, 0.0, 0.5], np.float32))
  step = jax.jit(mjx.step)
  for _ in range(30):
    d = step(mx, d)
  np.testing.assert_allclose(np.asarray(d.qpos), d_flags.qpos, atol=1e-5)
  np.testing.assert_allclose(np.asarray(d.qvel), d_flags.qvel, atol=1e-4)
