"""potential_field (Khatib 1986) on hand-made scans: attraction (quadratic
and conic), the FIRAS repulsion of single returns inside and outside the
influence distance, the force-to-twist map; each case jitted and under
jax.disable_jit; a params-vmapped batch; bad parameters; a closed-loop run
in the open arena and its known local minimum measured in u_trap."""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import eval
import policies
from mjx_env.env import Observation
from mjx_env.robots import get as get_robot
from mjx_env.sensors import LaserScan
from mjx_env.struct import ConfigError
from policies import potential_field as pf

N = 360


def obs_of(ranges=None, goal=(5.0, 0.0), odom=(0.0, 0.0, 0.0)):
  f = jnp.float32
  if ranges is None:
    ranges = np.full(N, np.inf, np.float32)
  return Observation(
      scan=LaserScan(ranges=jnp.asarray(ranges, f), angle_min=0.0, angle_increment=2 * math.pi / N,
                     range_min=0.12, range_max=3.5),
      ranges=jnp.zeros((0,), f), imu_yaw=jnp.asarray(odom[2], f), odom=jnp.asarray(odom, f),
      odom_distance=jnp.zeros((), f), goal=jnp.asarray(goal, f), twist=jnp.zeros((2,), f),
      time=jnp.zeros((), f))


def one_return(deg, r):
  ranges = np.full(N, np.inf, np.float32)
  ranges[deg % N] = r
  return ranges


@pytest.fixture(scope="module")
def params():
  return pf.default_params(get_robot("turtlebot3_burger"))


@pytest.fixture(scope="module", params=["jit", "nojit"])
def mode(request):
  return request.param


@pytest.fixture(scope="module")
def jitted():
  return {"act": jax.jit(pf.act), "forces": jax.jit(pf.forces)}


def call(jitted, mode, name, *args):
  fn = {"act": pf.act, "forces": pf.forces}[name]
  if mode == "jit":
    return jitted[name](*args)
  with jax.disable_jit():
    return fn(*args)


def test_far_goal_ahead_full_speed(params, jitted, mode):
  tw, mem = call(jitted, mode, "act", params, pf.init(params), obs_of())
  np.testing.assert_allclose(np.asarray(tw), [0.22, 0.0], atol=1e-6)
  assert int(mem.steps) == 1
  f_att, f_rep = call(jitted, mode, "forces", params, obs_of())
  np.testing.assert_allclose(np.asarray(f_att), [1.0, 0.0], atol=1e-6)   # conic: k_att d_conic
  np.testing.assert_allclose(np.asarray(f_rep), [0.0, 0.0], atol=1e-9)


def test_near_goal_quadratic_attraction_slows(params, jitted, mode):
  f_att, _ = call(jitted, mode, "forces", params, obs_of(goal=(0.1, 0.0)))
  np.testing.assert_allclose(np.asarray(f_att), [0.1, 0.0], atol=1e-6)
  tw, _ = call(jitted, mode, "act", params, pf.init(params), obs_of(goal=(0.1, 0.0)))
  assert float(tw[0]) == pytest.approx(0.22 * 0.1 / params.f_full, rel=1e-5)


def test_goal_in_robot_frame(params, jitted, mode):
  # Robot at (1, 1) facing +y; goal at (1, 3): straight ahead in the robot frame.
  ob = obs_of(goal=(1.0, 3.0), odom=(1.0, 1.0, math.pi / 2))
  tw, _ = call(jitted, mode, "act", params, pf.init(params), ob)
  np.testing.assert_allclose(np.asarray(tw), [0.22, 0.0], atol=1e-5)


@pytest.mark.parametrize("gy, sign", [(5.0, 1.0), (-5.0, -1.0)])
def test_goal_to_the_side_turns_in_place(params, jitted, mode, gy, sign):
  tw, _ = call(jitted, mode, "act", params, pf.init(params), obs_of(goal=(0.0, gy)))
  # e = +-pi/2: w = clip(2 e) = +-w_max, v = v_max (1 - |e| / e_stop) = 0.
  assert float(tw[1]) == pytest.approx(sign * 2.84, rel=1e-6)
  assert float(tw[0]) == pytest.approx(0.0, abs=1e-4)


@pytest.mark.parametrize("deg, sign", [(45, -1.0), (-45, 1.0)])
def test_single_return_repulsion_exact(params, jitted, mode, deg, sign):
  r = 0.105 + 0.2                                   # rho = 0.2 m from the footprint
  ob = obs_of(one_return(deg, r))
  _, f_rep = call(jitted, mode, "forces", params, ob)
  mag = params.eta * (1 / 0.2 - 1 / params.rho_0) / 0.2 ** 2
  a = math.radians(deg)
  np.testing.assert_allclose(np.asarray(f_rep), [-mag * math.cos(a), -mag * math.sin(a)], rtol=1e-4)
  tw, _ = call(jitted, mode, "act", params, pf.init(params), ob)
  assert np.sign(float(tw[1])) == sign               # turned away from the return


def test_return_outside_influence_ignored(params, jitted, mode):
  ob = obs_of(one_return(10, 0.105 + params.rho_0 + 0.01))
  _, f_rep = call(jitted, mode, "forces", params, ob)
  np.testing.assert_allclose(np.asarray(f_rep), [0.0, 0.0], atol=1e-9)


def test_wall_ahead_repels_and_stops(params, jitted, mode):
  """A broadside wall 0.15 m ahead of the footprint: the repulsion exceeds the
  attraction, the force points backward, v = 0."""
  a = np.arange(N) * 2 * np.pi / N
  c = np.cos(a)
  with np.errstate(divide="ignore"):
    wall = np.where(c > 1e-3, 0.255 / c, np.inf).astype(np.float32)
  f_att, f_rep = call(jitted, mode, "forces", params, obs_of(wall))
  assert float(f_rep[0]) < -float(f_att[0]) < 0
  tw, _ = call(jitted, mode, "act", params, pf.init(params), obs_of(wall))
  assert float(tw[0]) == 0.0


def test_vmap_over_params(params, jitted):
  ps = [params, params.replace(eta=0.0), params.replace(v_max=0.11)]
  batch = jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *ps)
  ob = obs_of(one_return(20, 0.3))
  tw, mem = jax.jit(jax.vmap(pf.act, in_axes=(0, 0, None)))(batch, jax.vmap(pf.init)(batch), ob)
  assert tw.shape == (3, 2)
  for i, p in enumerate(ps):
    np.testing.assert_allclose(np.asarray(tw[i]), np.asarray(jitted["act"](p, pf.init(p), ob)[0]), rtol=1e-5,
                               atol=1e-6)
  assert float(tw[0, 1]) < 0 and float(tw[1, 1]) == 0.0    # no repulsion, no turn


@pytest.mark.parametrize("sets, field", [
    ({"policy.rho_min": "0.6"}, "policy.rho_min"),
    ({"policy.rho_0": "0"}, "policy.rho_0"),
])
def test_bad_params_one_line(sets, field):
  with pytest.raises(ConfigError) as e:
    eval.evaluate(scenario="open", policy="potential_field", num_episodes=1,
                  sets={"env.backend": "planar", **sets})
  assert field in str(e.value) and "\n" not in str(e.value)


def test_fixed_sum_is_the_sum_in_one_order_for_any_length_and_axis():
  """policies.fixed_sum, the repulsion's sum: exact on integers for lengths
  that are and are not powers of two (and 0 and 1), along any axis, and in
  its documented order, halving: x[i] + x[i + h] first (a fixed order is
  what keeps a batch of 8 and of 64 bitwise alike, test_guarantees)."""
  for n in (0, 1, 2, 3, 7, 8, 9, 360, 1081):
    x = jnp.arange(n, dtype=jnp.float32)
    assert float(policies.fixed_sum(x)) == n * (n - 1) / 2
  m = jnp.arange(24, dtype=jnp.float32).reshape(2, 3, 4)
  for axis in (0, 1, 2, -1):
    np.testing.assert_array_equal(np.asarray(policies.fixed_sum(m, axis)), np.asarray(m).sum(axis))
  big = 2.0 ** 24
  # (0 + big) + (1 - big) = 1, where left to right ((0 + 1) + big) - big = 0
  x = jnp.array([0.0, 1.0, big, -big], jnp.float32)
  assert float(policies.fixed_sum(x)) == 1.0
  assert float(((x[0] + x[1]) + x[2]) + x[3]) == 0.0


def test_registered():
  assert policies.get("potential_field") is pf.POLICY


def test_closed_loop_open_arena_reaches_goal():
  r = eval.evaluate(scenario="open", policy="potential_field", num_episodes=4, seed=0,
                    sets={"env.backend": "planar", "env.time_limit": 40})
  out = r.summary["outcomes"]
  assert out["success"]["count"] == 4 and out["collision"]["count"] == 0


def test_local_minimum_in_u_trap_measured():
  """The known failure: inside the U (closed end toward the goal) attraction and
  repulsion balance; the episodes end stuck or at the time limit."""
  r = eval.evaluate(scenario="u_trap", policy="potential_field", num_episodes=4, seed=0,
                    sets={"env.backend": "planar", "env.time_limit": 25})
  out = r.summary["outcomes"]
  assert out["success"]["count"] <= 1
  assert out["stuck"]["count"] + out["timeout"]["count"] >= 3
  assert out["collision"]["count"] == 0
