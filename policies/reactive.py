"""`reactive` ([000] eqs. 5-7): the same perception and laws with no memory,
w = -sgn(phi) |w|(r). It turns back and forth in corners as phi flips sign."""
from __future__ import annotations

import jax.numpy as jnp

from policies import state_machine as sm
from policies.base import Policy, twist
from policies.perception import nearest_obstacle, speed_law, turn_law

Params = sm.Params


def init(params):
  del params
  return jnp.zeros((), jnp.int32)   # no memory; a placeholder keeps the interface uniform


def step_rphi(params, memory, r, phi):
  v = speed_law(r, params.r_stop, params.r_safe, params.v_max)
  w = -jnp.sign(phi) * turn_law(r, params.r_turn, params.r_safe, params.w_max)
  return twist(v, w), memory


def act(params, memory, obs):
  r, phi = nearest_obstacle(obs.scan, params.r_robot, params.beta)
  return step_rphi(params, memory, r, phi)


POLICY = Policy(name="reactive", params_cls=Params, default_params=sm.default_params,
                init=init, act=act, description="[000] memoryless reactive avoidance")
