"""`state_machine` ([000]): VelocityBehavior and TurningBehavior in parallel,
the turning behaviour with memory so it escapes corners.

TurningBehavior states and the transition checked from each (one per step,
Stateflow-style; the output is that of the state after the transition):
  GO_STRAIGHT     r < r_safe -> TURN_RIGHT if phi > 0 else TURN_LEFT
  TURN_LEFT       r > r_safe -> GO_STRAIGHT; elif r < r_turn -> COMPLETE_LEFT;
                  elif phi > 0 -> TURN_RIGHT
  TURN_RIGHT      r > r_safe -> GO_STRAIGHT; elif r < r_turn -> COMPLETE_RIGHT;
                  elif phi < 0 -> TURN_LEFT
  COMPLETE_LEFT   r > r_turn -> TURN_LEFT      (never to COMPLETE_RIGHT)
  COMPLETE_RIGHT  r > r_turn -> TURN_RIGHT
Outputs: GO_STRAIGHT w = 0; TURN_LEFT w = +|w|(r), TURN_RIGHT w = -|w|(r)
(eqs. 6-7: the state is the sign of -phi); COMPLETE_LEFT w = +w_max,
COMPLETE_RIGHT w = -w_max whatever phi. phi == 0 counts as no sign change
(and from GO_STRAIGHT as the left-turn side). The r < r_turn check wins over a
sign flip of phi in the same step.
VelocityBehavior: FULL_SPEED r > r_safe, SLOW_DOWN r_stop <= r <= r_safe,
STOP r < r_stop, with v from eq. 5.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from mjx_env import struct
from policies.base import Policy, twist
from policies.perception import nearest_obstacle, speed_law, turn_law

GO_STRAIGHT, TURN_LEFT, TURN_RIGHT, COMPLETE_LEFT, COMPLETE_RIGHT = range(5)
TURN_STATES = ("goStraight", "turnLeft", "turnRight", "completeLeftTurn", "completeRightTurn")
FULL_SPEED, SLOW_DOWN, STOP = range(3)
SPEED_STATES = ("fullSpeed", "slowDown", "stop")

P = struct.param


@struct.dataclass
class Params:
  r_safe: float = P(0.5, lo=0.0, hi=10.0, doc="safe distance [m]")
  r_turn: float = P(0.25, lo=0.0, hi=10.0, doc="full-turn distance [m]")
  r_stop: float = P(0.15, lo=0.0, hi=10.0, doc="stopping distance [m]")
  beta: float = P(0.4, lo=0.0, hi=1.0, doc="forward scaling of distances [-]")
  v_max: float = P(0.22, lo=0.0, hi=10.0, doc="cruise speed [m/s] (default: robot limit)")
  w_max: float = P(2.84, lo=0.0, hi=20.0, doc="max turn rate [rad/s] (default: robot limit)")
  r_robot: float = P(0.105, lo=0.0, hi=2.0, doc="footprint radius [m] (default: robot's)")

  def check(self, prefix="policy."):
    struct.require(self.r_stop < self.r_safe,
                   f"{prefix}r_stop={self.r_stop} must be < {prefix}r_safe={self.r_safe}")
    struct.require(self.r_turn < self.r_safe,
                   f"{prefix}r_turn={self.r_turn} must be < {prefix}r_safe={self.r_safe}")


@struct.dataclass
class Memory:
  turn: jax.Array   # int32 TurningBehavior state
  speed: jax.Array  # int32 VelocityBehavior state


def default_params(robot) -> Params:
  return Params(v_max=robot.v_max, w_max=robot.w_max, r_robot=robot.radius)


def init(params: Params) -> Memory:
  del params
  return Memory(turn=jnp.asarray(GO_STRAIGHT, jnp.int32), speed=jnp.asarray(FULL_SPEED, jnp.int32))


def transition(params: Params, mode: jax.Array, r: jax.Array, phi: jax.Array) -> jax.Array:
  """TurningBehavior transition (one per step)."""
  p = params
  far, near = r > p.r_safe, r < p.r_turn
  left_side = phi > 0  # obstacle on the left: turn right
  from_straight = jnp.where(r < p.r_safe, jnp.where(left_side, TURN_RIGHT, TURN_LEFT), GO_STRAIGHT)
  from_left = jnp.where(far, GO_STRAIGHT, jnp.where(near, COMPLETE_LEFT,
                                                    jnp.where(phi > 0, TURN_RIGHT, TURN_LEFT)))
  from_right = jnp.where(far, GO_STRAIGHT, jnp.where(near, COMPLETE_RIGHT,
                                                     jnp.where(phi < 0, TURN_LEFT, TURN_RIGHT)))
  from_cl = jnp.where(r > p.r_turn, TURN_LEFT, COMPLETE_LEFT)
  from_cr = jnp.where(r > p.r_turn, TURN_RIGHT, COMPLETE_RIGHT)
  nxt = jnp.stack([from_straight, from_left, from_right, from_cl, from_cr])
  return nxt[mode].astype(jnp.int32)


def outputs(params: Params, mode: jax.Array, r: jax.Array) -> tuple[jax.Array, jax.Array]:
  p = params
  w_abs = turn_law(r, p.r_turn, p.r_safe, p.w_max)
  w = jnp.stack([0.0 * w_abs, w_abs, -w_abs, p.w_max + 0.0 * w_abs, -p.w_max + 0.0 * w_abs])[mode]
  v = speed_law(r, p.r_stop, p.r_safe, p.v_max)
  return v, w


def speed_state(params: Params, r: jax.Array) -> jax.Array:
  return jnp.where(r < params.r_stop, STOP,
                   jnp.where(r > params.r_safe, FULL_SPEED, SLOW_DOWN)).astype(jnp.int32)


def step_rphi(params: Params, memory: Memory, r, phi):
  """The state machine on its own inputs (r, phi): the [000] reference test."""
  mode = transition(params, memory.turn, r, phi)
  v, w = outputs(params, mode, r)
  return twist(v, w), Memory(turn=mode, speed=speed_state(params, r))


def act(params: Params, memory: Memory, obs):
  r, phi = nearest_obstacle(obs.scan, params.r_robot, params.beta)
  return step_rphi(params, memory, r, phi)


POLICY = Policy(name="state_machine", params_cls=Params, default_params=default_params,
                init=init, act=act,
                description="[000] behaviour-based state machine with turn memory")
