"""[000]'s reference test of the state machine: r from 0.6 down to 0.1 and back
up by 0.025 (42 steps), phi alternating in sign. States and outputs asserted
step by step, jitted and not jitted."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import policies
from policies import reactive
from policies import state_machine as sm

GS, TL, TR, CL, CR = sm.GO_STRAIGHT, sm.TURN_LEFT, sm.TURN_RIGHT, sm.COMPLETE_LEFT, sm.COMPLETE_RIGHT
FS, SD, ST = sm.FULL_SPEED, sm.SLOW_DOWN, sm.STOP

R = np.concatenate([np.round(0.6 - 0.025 * np.arange(21), 6), np.round(0.1 + 0.025 * np.arange(21), 6)])
SIGN = np.where(np.arange(42) % 2 == 0, 1.0, -1.0)   # MATLAB phi(1:2:end) = +, phi(2:2:end) = -

# Expected TurningBehavior state and w / w_max at each of the 42 steps (hand-derived
# from [000]'s transition rules with r_safe 0.5, r_turn 0.25, r_stop 0.15).
EXPECTED_TURN = (
    [GS] * 5                                     # r 0.6 .. 0.5: r >= r_safe
    + [TL, TR, TL, TR, TL, TR, TL, TR, TL]       # r 0.475 .. 0.275: follows the sign of -phi
    + [TR]                                       # r = 0.25 = r_turn: still a sign flip
    + [CR] * 6                                   # r 0.225 .. 0.1: r < r_turn wins, sign kept
    + [CR] * 7                                   # back up 0.1 .. 0.25: until r > r_turn
    + [TR, TL, TR, TL, TR, TL, TR, TL, TR]       # r 0.275 .. 0.475
    + [TL]                                       # r = 0.5 = r_safe (phi < 0): not yet straight
    + [GS] * 4)                                  # r 0.525 .. 0.6
EXPECTED_W = (
    [0.0] * 5
    + [0.1, -0.2, 0.3, -0.4, 0.5, -0.6, 0.7, -0.8, 0.9]
    + [-1.0] + [-1.0] * 6 + [-1.0] * 7
    + [-0.9, 0.8, -0.7, 0.6, -0.5, 0.4, -0.3, 0.2, -0.1]
    + [0.0] + [0.0] * 4)


def _speed_expected(r):
  vmax = 0.22
  v = np.where(r < 0.15, 0.0, np.where(r > 0.5, vmax, vmax * (r - 0.15) / 0.35))
  s = np.where(r < 0.15, ST, np.where(r > 0.5, FS, SD))
  return v, s


def _run(step, params, phi_mag):
  mem = sm.init(params)
  out = []
  for r, sg in zip(R, SIGN):
    tw, mem = step(params, mem, jnp.float32(r), jnp.float32(sg * phi_mag))
    out.append((int(mem.turn), int(mem.speed), float(tw[0]), float(tw[1])))
  return np.array(out)


@pytest.fixture(scope="module")
def params():
  return sm.Params(v_max=0.22, w_max=2.84, r_robot=0.105)


@pytest.fixture(scope="module")
def jitted_step():
  return jax.jit(sm.step_rphi)


@pytest.mark.parametrize("phi_mag", [0.1, 0.2])
@pytest.mark.parametrize("jit", [True, False])
def test_reference_sequence(params, jitted_step, phi_mag, jit):
  assert len(R) == 42 and len(EXPECTED_TURN) == 42 and len(EXPECTED_W) == 42
  if jit:
    out = _run(jitted_step, params, phi_mag)
  else:
    with jax.disable_jit():
      out = _run(sm.step_rphi, params, phi_mag)
  turn, speed, v, w = out[:, 0], out[:, 1], out[:, 2], out[:, 3]
  for k in range(42):
    assert turn[k] == EXPECTED_TURN[k], (
        f"step {k} r={R[k]} phi={SIGN[k] * phi_mag}: state {sm.TURN_STATES[int(turn[k])]}, "
        f"expected {sm.TURN_STATES[EXPECTED_TURN[k]]}")
  np.testing.assert_allclose(w, np.array(EXPECTED_W) * 2.84, rtol=1e-5, atol=1e-5)
  v_exp, s_exp = _speed_expected(R)
  np.testing.assert_allclose(v, v_exp, rtol=1e-5, atol=1e-6)
  np.testing.assert_array_equal(speed, s_exp)
  assert np.all(v[R < 0.15] == 0.0) and np.all(v[R > 0.5] == np.float32(0.22))


def test_reactive_flips_where_state_machine_holds(params):
  out_sm = _run(jax.jit(sm.step_rphi), params, 0.1)
  mem = reactive.init(params)
  w_re = []
  for r, sg in zip(R, SIGN):
    tw, mem = reactive.step_rphi(params, mem, jnp.float32(r), jnp.float32(sg * 0.1))
    w_re.append(float(tw[1]))
  w_re = np.array(w_re)
  below = R < 0.25
  # Below r_turn the reactive controller's w follows -sgn(phi): it alternates ...
  np.testing.assert_allclose(w_re[below], -SIGN[below] * 2.84, rtol=1e-6)
  assert np.all(np.diff(np.sign(w_re[below])) != 0)
  # ... while the state machine keeps the turn it entered with.
  assert np.all(out_sm[below, 3] == np.float32(-2.84))
  # Between r_turn and r_safe both follow eqs. (6)-(7).
  mid = (R > 0.25) & (R < 0.5)
  np.testing.assert_allclose(w_re[mid], out_sm[mid, 3], rtol=1e-5)


def test_perception_scaled_nearest(robot):
  """[000] eqs. 1, 3, 4 on a hand-made scan."""
  from mjx_env.sensors import LaserScan
  from policies.perception import nearest_obstacle
  n = 360
  ranges = np.full(n, np.inf, np.float32)
  ranges[90] = 0.6 + 0.105    # left, 0.6 m from the footprint
  ranges[10] = 0.8 + 0.105    # nearly ahead, farther but scaled down by beta
  scan = LaserScan(ranges=jnp.asarray(ranges), angle_min=0.0, angle_increment=2 * np.pi / n,
                   range_min=0.12, range_max=3.5)
  r, phi = nearest_obstacle(scan, 0.105, 0.0)
  np.testing.assert_allclose([r, phi], [0.6, np.pi / 2], rtol=1e-5)
  r, phi = nearest_obstacle(scan, 0.105, 0.4)
  c = np.cos(np.radians(10))
  np.testing.assert_allclose([r, phi], [0.8 * (1 - 0.4 * c), np.radians(10)], rtol=1e-5)
  ranges[350] = 0.3 + 0.105   # right side: phi wraps to -10 deg
  r, phi = nearest_obstacle(scan.replace(ranges=jnp.asarray(ranges)), 0.105, 0.4)
  np.testing.assert_allclose(phi, -np.radians(10), rtol=1e-4)
  r, phi = nearest_obstacle(scan.replace(ranges=jnp.full(n, jnp.inf)), 0.105, 0.4)
  assert np.isinf(r) and phi == 0.0


def test_registry_and_param_checks(robot):
  pol = policies.get("state_machine")
  p = pol.default_params(robot)
  assert p.v_max == robot.v_max and p.w_max == robot.w_max and p.r_robot == robot.radius
  from mjx_env.struct import ConfigError
  with pytest.raises(ConfigError, match="r_stop"):
    pol.check(p.replace(r_stop=0.6), robot)
  with pytest.raises(ConfigError, match="beta"):
    pol.check(p.replace(beta=1.5), robot)
  with pytest.raises(ConfigError, match="unknown policy"):
    policies.get("nope")
