"""`subsumption(inner)` ([003], [004]): obstacle avoidance (the inner
controller) has priority; goal seeking acts only while avoidance is inactive.

Each step the inner controller runs on its own memory and parameters and
proposes (v_in, w_in). Then:
  inactive = idle(inner_params, inner_memory_after, obs, (v_in, w_in))
  e = wrap(bearing of obs.goal from obs.odom[:2] - obs.odom[2])   [rad]
  command = (v_in, clip(k_heading * e, -w_max, w_max))  if inactive
            (v_in, w_in)                                 otherwise
so goal seeking turns toward the goal bearing (odometry frame) at the inner's
speed, and never touches the inner's memory: the inner behaves as if its own
command had been applied, except for the motion it then perceives.

"Inactive" means the inner controller is issuing its free-space command; per
inner controller (IDLE, or the `idle=` argument):
  state_machine   TurningBehavior in goStraight and VelocityBehavior in
                  fullSpeed (r > r_safe: w = 0, v = v_max)
  reactive        w == 0 and v == v_max (r > r_safe; a head-on obstacle, phi
                  = 0 with r < r_safe, has w = 0 but v < v_max)
  rosbot_ranges   rule 1 was the rule that fired (both front IR >= 0.6 m);
                  its heading hold toward the initial yaw is replaced by the
                  goal bearing
  lidar_regions   navigate()'s free-space branch (v, 0), no backward hold and
                  no orientation turn (that turn is goal seeking of its own)
  anything else   w == 0 and v == the inner's cruise speed, params.v_max or
                  else params.v; without either field, w == 0 and v > 0.

Params are a pytree Params(inner=<inner params>, goal=GoalSeek(...)), so a
sweep can vmap over both. The policy's name is f"subsumption({inner.name})";
`policies.get("subsumption(NAME)")` builds it for any registered NAME.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Callable

import jax
import jax.numpy as jnp

from mjx_env import struct
from mjx_env.geometry import wrap_angle
from policies import lidar_regions, rosbot_ranges
from policies import state_machine as sm
from policies.base import Policy, twist

P = struct.param

IdleFn = Callable[[Any, Any, Any, jax.Array], jax.Array]


@struct.dataclass
class GoalSeek:
  k_heading: float = P(1.5, lo=0.0, hi=100.0, doc="turn rate per radian of goal bearing error [1/s]")
  w_max: float = P(1.5, lo=0.0, hi=20.0, doc="saturation of the goal-seeking turn rate [rad/s]")


@struct.dataclass
class Params:
  inner: Any          # the inner controller's parameters
  goal: GoalSeek


@struct.dataclass
class Memory:
  inner: Any          # the inner controller's memory
  seeking: jax.Array  # () bool: goal seeking set this step's turn rate


def _sm_idle(params, memory, obs, tw):
  del params, obs, tw
  return (memory.turn == sm.GO_STRAIGHT) & (memory.speed == sm.FULL_SPEED)


def cruise_idle(params, memory, obs, tw):
  """Default: the free-space command, w == 0 and v == cruise speed."""
  del memory, obs
  cruise = getattr(params, "v_max", getattr(params, "v", None))
  straight = tw[1] == 0.0
  if cruise is None:
    return straight & (tw[0] > 0.0)
  return straight & (tw[0] == jnp.asarray(cruise, jnp.float32))


IDLE: dict[str, IdleFn] = {
    "state_machine": _sm_idle,
    "reactive": cruise_idle,
    "rosbot_ranges": rosbot_ranges.idle,
    "lidar_regions": lidar_regions.idle,
}


def goal_bearing_error(obs) -> jax.Array:
  """Goal bearing minus heading in the odometry frame, wrapped [rad]."""
  g = obs.goal - obs.odom[:2]
  return wrap_angle(jnp.arctan2(g[1], g[0]) - obs.odom[2])


@dataclasses.dataclass(frozen=True)
class WrapperPolicy(Policy):
  inner: Policy | None = None

  def check(self, params, robot=None, prefix="policy.") -> None:
    self.inner.check(params.inner, robot, prefix + "inner.")
    struct.validate(params.goal, prefix + "goal.")


def subsumption(inner: Policy, idle: IdleFn | None = None) -> Policy:
  """Wraps `inner` (obstacle avoidance, priority) with goal seeking."""
  idle_fn = idle or IDLE.get(inner.name, cruise_idle)

  def default_params(robot) -> Params:
    return Params(inner=inner.default_params(robot), goal=GoalSeek(w_max=min(1.5, robot.w_max)))

  def init(params: Params) -> Memory:
    return Memory(inner=inner.init(params.inner), seeking=jnp.asarray(False))

  def act(params: Params, memory: Memory, obs):
    tw_in, mem_in = inner.act(params.inner, memory.inner, obs)
    free = jnp.asarray(idle_fn(params.inner, mem_in, obs, tw_in), bool)
    g = params.goal
    w_goal = jnp.clip(g.k_heading * goal_bearing_error(obs), -g.w_max, g.w_max)
    tw = twist(tw_in[0], jnp.where(free, w_goal, tw_in[1]))
    return tw, Memory(inner=mem_in, seeking=free)

  return WrapperPolicy(
      name=f"subsumption({inner.name})", params_cls=Params, default_params=default_params,
      init=init, act=act, needs_ranges=inner.needs_ranges, inner=inner,
      description=f"goal seeking subsumed by {inner.name} (avoidance first)")
