"""`rosbot_ranges` ([003], action_controller.cpp, distFL_callback): the four
ROSbot IR range sensors FL FR RL RR plus IMU yaw, five rules.

The C++ evaluates five `if` blocks in order, each assigning the global
`set_vel`; a later block that matches overwrites an earlier one, and when no
block matches `set_vel` keeps the command of the previous callback. Here the
rules are exactly that sequence of `jnp.where` overrides, starting from the
previous command kept in memory (thresholds and outputs are parameters, the
report's values the defaults; v m/s, w rad/s, distances m):

  start: (v, w) = previous command (memory.cmd; (0, 0) before the first step,
         as main() zeroes set_vel)
  1. FL >= d_far and FR >= d_far:
       dyaw > +70 deg -> (0.25, -1.5)  "reorientating 1"
       dyaw < -70 deg -> (0.25, +1.5)  "reorientating 2"
       else           -> (0.35, 0)     straight
  2. FL <= d_near or FR <= d_near:
       FL <= d_near and FR <= d_near:
         RL <= d_near or RR <= d_near -> (0, 0)     "stop going back" (blocked)
         else                         -> (-0.2, 0)  "Go back"
       elif FL < FR -> (0.05, -1.5)
       elif FL > FR -> (0.05, +1.5)
       (else: nothing; unreachable, FL == FR <= d_near is the "both" case)
  3. d_near < FL <= d_far and d_near < FR <= d_far:
       FR > FL and FR - FL >= d_diff -> (0.3, -1.0)  "big right"
       FL > FR and FL - FR >= d_diff -> (0.3, +1.0)  "big left"
       else                          -> (0.01, +1.5) "Skid left"
  4. d_near < FL <= d_far and FR > d_clear -> (0.3, -1.0)
  5. d_near < FR <= d_far and FL > d_clear -> (0.3, +1.0)
  no rule: the previous command is kept (memory.cmd unchanged)

Defaults d_near 0.2, d_far 0.6, d_clear 0.8, d_diff 0.2. A reading of +inf
(no return) compares as far: it satisfies ">= d_far" and "> d_clear".

Which overrides can happen: only at the boundary value d_far, which is both
">= d_far" (rule 1) and "<= d_far" (rules 3-5): FL = FR = 0.6 -> rule 3's
skid (0.01, +1.5) overrides rule 1; FL = 0.6, FR > 0.8 -> rule 4 overrides
rule 1; FR = 0.6, FL > 0.8 -> rule 5 overrides rule 1. Every other pair of
rules is mutually exclusive (e.g. rule 5 needs FR > d_near and FL > d_clear,
rule 2 needs one of them <= d_near). Comparisons here are float32 against
float32 thresholds, so the reading 0.6f does hit both; in the C++ a float
reading is compared with the double literal 0.6 and 0.6f > 0.6, so there the
overlap is empty. Gaps where no rule fires (command kept): one front reading
in (d_near, d_far), the other in (d_far, d_clear], e.g. FL 0.4, FR 0.7.

Heading ("rpy" z in degrees): init_dir is the yaw at the first IMU message;
here memory.init_yaw is obs.imu_yaw at the first act call (radians, converted
to degrees for the +-70 deg test). With heading_wrap (default) the test uses
the wrapped difference dyaw = wrap(yaw - init) in (-180, 180] deg. The C++
compares raw degrees, `direction > init_dir + 70`, which misfires across
+-180 (init 170, yaw -170 is 20 deg to the left but reads as < 100 and turns
left further); heading_wrap=False reproduces that raw comparison on the
wrapped IMU yaw.

Memory: the previous command (what the global set_vel holds), the initial
yaw, whether it was captured, and the branch that fired this step (NONE when
the command was kept), for tests and for `subsumption`'s idle test (rule 1
fired: no obstacle within d_far of either front sensor).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from mjx_env import struct
from mjx_env.geometry import wrap_angle
from policies.base import Policy, twist

(NONE, STRAIGHT, REORIENT_RIGHT, REORIENT_LEFT, BLOCKED, BACK, SHARP_RIGHT, SHARP_LEFT,
 BIG_RIGHT, BIG_LEFT, SKID_LEFT, VEER_RIGHT, VEER_LEFT) = range(13)
BRANCHES = ("none", "straight", "reorient_right", "reorient_left", "blocked", "back",
            "sharp_right", "sharp_left", "big_right", "big_left", "skid_left", "veer_right",
            "veer_left")
RULE_OF_BRANCH = (0, 1, 1, 1, 2, 2, 2, 2, 3, 3, 3, 4, 5)   # the report's rule number
FL, FR, RL, RR = range(4)                                  # RobotSpec.ranges.names order

P, S = struct.param, struct.static


@struct.dataclass
class Params:
  d_near: float = P(0.2, lo=0.0, hi=10.0, doc="'very close' range: rule 2, lower bound of 3-5 [m]")
  d_far: float = P(0.6, lo=0.0, hi=10.0, doc="free range (rule 1 >=), upper bound of 3-5 (<=) [m]")
  d_clear: float = P(0.8, lo=0.0, hi=10.0, doc="other sensor clear in rules 4-5 (>) [m]")
  d_diff: float = P(0.2, lo=0.0, hi=10.0, doc="rule 3 side-choice threshold on |FL - FR| [m]")
  heading_limit_deg: float = P(70.0, lo=0.0, hi=180.0, doc="rule 1 reorientation beyond +-this [deg]")
  heading_wrap: bool = S(True, doc="compare the wrapped yaw difference (false: the C++'s raw degrees)")
  v_straight: float = P(0.35, lo=-10.0, hi=10.0, doc="rule 1 straight v [m/s]")
  v_reorient: float = P(0.25, lo=-10.0, hi=10.0, doc="rule 1 reorientation v [m/s]")
  w_reorient: float = P(1.5, lo=0.0, hi=20.0, doc="rule 1 reorientation |w| [rad/s]")
  v_back: float = P(0.2, lo=0.0, hi=10.0, doc="rule 2 backward speed, commanded as -v_back [m/s]")
  v_sharp: float = P(0.05, lo=-10.0, hi=10.0, doc="rule 2 one-side-close v [m/s]")
  w_sharp: float = P(1.5, lo=0.0, hi=20.0, doc="rule 2 one-side-close |w| [rad/s]")
  v_big: float = P(0.3, lo=-10.0, hi=10.0, doc="rule 3 big turn v [m/s]")
  w_big: float = P(1.0, lo=0.0, hi=20.0, doc="rule 3 big turn |w| [rad/s]")
  v_skid: float = P(0.01, lo=-10.0, hi=10.0, doc="rule 3 skid-left v [m/s]")
  w_skid: float = P(1.5, lo=0.0, hi=20.0, doc="rule 3 skid-left w [rad/s]")
  v_veer: float = P(0.3, lo=-10.0, hi=10.0, doc="rules 4-5 v [m/s]")
  w_veer: float = P(1.0, lo=0.0, hi=20.0, doc="rules 4-5 |w| [rad/s]")

  def check(self, prefix="policy."):
    struct.require(self.d_near < self.d_far,
                   f"{prefix}d_near={self.d_near} must be < {prefix}d_far={self.d_far}")
    struct.require(self.d_far <= self.d_clear,
                   f"{prefix}d_far={self.d_far} must be <= {prefix}d_clear={self.d_clear}")


@struct.dataclass
class Memory:
  cmd: jax.Array        # (2,) last command (v m/s, w rad/s): the C++ global set_vel
  init_yaw: jax.Array   # () IMU yaw at the first act call [rad]
  started: jax.Array    # () bool: init_yaw captured
  branch: jax.Array     # () int32 branch that fired this step (NONE: command kept)


def default_params(robot) -> Params:
  del robot   # the report's values are ROSbot's; the thresholds are its IR ranges
  return Params()


def init(params: Params) -> Memory:
  del params
  f = jnp.float32
  return Memory(cmd=jnp.zeros((2,), f), init_yaw=jnp.zeros((), f), started=jnp.asarray(False),
                branch=jnp.asarray(NONE, jnp.int32))


def rules(params: Params, fl, fr, rl, rr, dyaw_deg, prev_cmd):
  """The five rules as sequential overrides. Returns (v, w, branch)."""
  p = params
  v, w, br = prev_cmd[0], prev_cmd[1], jnp.asarray(NONE, jnp.int32)

  def put(cond, vv, ww, b):
    return (jnp.where(cond, vv, v), jnp.where(cond, ww, w), jnp.where(cond, b, br))

  # Rule 1: both front sensors free -> hold the initial heading.
  c1 = (fl >= p.d_far) & (fr >= p.d_far)
  left_of = dyaw_deg > p.heading_limit_deg
  right_of = dyaw_deg < -p.heading_limit_deg
  v, w, br = put(c1 & left_of, p.v_reorient, -p.w_reorient, REORIENT_RIGHT)
  v, w, br = put(c1 & ~left_of & right_of, p.v_reorient, p.w_reorient, REORIENT_LEFT)
  v, w, br = put(c1 & ~left_of & ~right_of, p.v_straight, 0.0, STRAIGHT)
  # Rule 2: a front sensor very close.
  c2 = (fl <= p.d_near) | (fr <= p.d_near)
  both = (fl <= p.d_near) & (fr <= p.d_near)
  rear = (rl <= p.d_near) | (rr <= p.d_near)
  v, w, br = put(c2 & both & rear, 0.0, 0.0, BLOCKED)
  v, w, br = put(c2 & both & ~rear, -p.v_back, 0.0, BACK)
  v, w, br = put(c2 & ~both & (fl < fr), p.v_sharp, -p.w_sharp, SHARP_RIGHT)
  v, w, br = put(c2 & ~both & ~(fl < fr) & (fl > fr), p.v_sharp, p.w_sharp, SHARP_LEFT)
  # Rule 3: both front sensors in (d_near, d_far].
  fl_mid = (fl <= p.d_far) & (fl > p.d_near)
  fr_mid = (fr <= p.d_far) & (fr > p.d_near)
  c3 = fl_mid & fr_mid
  big_r = (fr > fl) & (fr - fl >= p.d_diff)
  big_l = (fl > fr) & (fl - fr >= p.d_diff)
  v, w, br = put(c3 & big_r, p.v_big, -p.w_big, BIG_RIGHT)
  v, w, br = put(c3 & ~big_r & big_l, p.v_big, p.w_big, BIG_LEFT)
  v, w, br = put(c3 & ~big_r & ~big_l, p.v_skid, p.w_skid, SKID_LEFT)
  # Rules 4 and 5: one front sensor in (d_near, d_far], the other clear.
  v, w, br = put(fl_mid & (fr > p.d_clear), p.v_veer, -p.w_veer, VEER_RIGHT)
  v, w, br = put(fr_mid & (fl > p.d_clear), p.v_veer, p.w_veer, VEER_LEFT)
  return v, w, br.astype(jnp.int32)


def act(params: Params, memory: Memory, obs):
  r = obs.ranges
  yaw = obs.imu_yaw
  init_yaw = jnp.where(memory.started, memory.init_yaw, yaw)
  if params.heading_wrap:
    dyaw = jnp.degrees(wrap_angle(yaw - init_yaw))
  else:   # the C++: direction > init_dir + 70, raw degrees (IMU yaw as reported, wrapped)
    dyaw = jnp.degrees(wrap_angle(yaw)) - jnp.degrees(wrap_angle(init_yaw))
  v, w, br = rules(params, r[FL], r[FR], r[RL], r[RR], dyaw, memory.cmd)
  tw = twist(v, w)
  return tw, Memory(cmd=tw, init_yaw=init_yaw, started=jnp.ones((), bool), branch=br)


def idle(params: Params, memory: Memory, obs, tw) -> jax.Array:
  """Avoidance inactive: rule 1 was the rule that fired (both front sensors
  >= d_far and no later rule), i.e. only the heading hold is running."""
  del params, obs, tw
  return jnp.asarray(RULE_OF_BRANCH)[memory.branch] == 1


POLICY = Policy(name="rosbot_ranges", params_cls=Params, default_params=default_params,
                init=init, act=act, needs_ranges=True,
                description="[003] ROSbot IR range rules with IMU heading hold")
