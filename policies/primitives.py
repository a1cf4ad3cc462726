"""Motion primitives and the square path ([000] tasks 4, 5, 11).

Open loop (`square_primitives`, and the generic program controller): a
program is a fixed-length sequence of segments, each
  forward(distance, v): drive at sign(distance) |v| for t = |distance| / |v|
  turn(angle, w):       turn on the spot at sign(angle) |w| for t = |angle| / |w|
(empty slots, kind 0, take no time). The command is held for one control
period (the env's control_period, given to the controller as the parameter
`control_period`, default 0.1 s), so a segment of t = x periods runs
ceil(x) periods: x is rounded down by up to 1e-4 periods first, so float32
noise on an exact multiple does not add a period. The first floor(x) periods
command the full rate; the final, partial period commands the rate times
the fraction (x - floor(x)), so the commanded integral is exactly distance
(angle). The next segment starts at the next control period. One int32
counter of control periods is the memory; after the last segment the
command is (0, 0).

What the robot then does is the commanded profile through the env's
acceleration limits (slew per physics step; TurtleBot3 2.5 m/s^2, 3.2
rad/s^2): a full-rate segment loses on its ramp up what it gains on its ramp
down, exactly, as long as the rate is reached, but the reduced final period
adds one more ramp: the travelled distance (angle) falls short by about
f (1 - f) rate^2 / accel, f the final fraction (e.g. pi/2 at 0.5 rad/s: 1.1
deg). The ramp down of a turn also overlaps the next forward segment's ramp
up (a short arc). The square defaults therefore use whole-period turns:
w = pi/4 rad/s, a quarter turn in 2.0 s (20 periods); straight sides at the
robot's v_max (2 m at 0.22 m/s: 90 periods plus 0.909 of one) lose ~1.6 mm
each, which cancels around a square (equal sides, exact heading).

square_path(a): the 8 goals of [000] task 11 as poses (x, y, yaw) relative
to the start pose: forward a, turn +90 deg, forward a, turn, ... back to the
start with yaw 2 pi (direction=-1: clockwise, right turns). [000] adds the
map-odom offset (2, 2) to reach map goals; the env's odometry frame is the
start pose, so no offset here.

Closed loop (`square_waypoints`, and the generic waypoint follower): the same
8 goals driven from obs.odom (so odometry error shows up as true closure
error). Per goal, phases (several may complete in one step, up to 3):
  TURN_TO_BEARING  skipped when the goal point is within skip_dist; else turn
                   on the spot to the bearing until |error| < yaw_tol
  DRIVE            v by the along-track distance (negative past the goal:
                   it backs up), steering toward the goal point beyond
                   steer_dist; done when |along-track| < pos_tol
  TURN_TO_HEADING  turn on the spot to the goal yaw until |error| < yaw_tol
  -> next goal; after the last, DONE: (0, 0).
Speed laws: |v| = max(v_min, min(v_max, k_v |d|, sqrt(2 a_brake |d|))), and
the same for |w| with w_min, w_max, k_w, alpha_brake.

closure_error(start_pose, end_pose) -> (distance [m], |wrapped yaw
difference| [rad]).
"""
from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from mjx_env import struct
from mjx_env.geometry import wrap_angle
from policies.base import Policy, twist

EMPTY, FORWARD, TURN = 0, 1, 2
EPS_PERIODS = 1e-4                      # durations within this of a whole period round down
TURN_TO_BEARING, DRIVE, TURN_TO_HEADING, DONE = range(4)
PHASES = ("turn_to_bearing", "drive", "turn_to_heading", "done")

P, S = struct.param, struct.static


def _array(factory, doc):
  """A traced array field (validated by the class's check(), not struct.validate)."""
  md = {"static": False, "lo": None, "hi": None, "choices": None, "doc": doc}
  return dataclasses.field(default_factory=factory, metadata=md)


def _concrete(x) -> bool:
  try:
    np.asarray(x)
  except jax.errors.TracerArrayConversionError:
    return False
  return True


# ---- primitives ------------------------------------------------------------
def forward(distance: float, v: float) -> tuple[int, float, float]:
  """[000] task 4: straight for `distance` [m] (negative: backward) at |v| [m/s]."""
  return (FORWARD, float(distance), float(v))


def turn(angle: float, w: float) -> tuple[int, float, float]:
  """[000] task 5: on the spot by `angle` [rad] (positive: counterclockwise) at |w| [rad/s]."""
  return (TURN, float(angle), float(w))


def square_segments(a: float, v: float, w: float, direction: int = 1) -> tuple:
  """[000] task 11 as primitives: 4 x (forward a, turn direction * 90 deg)."""
  return tuple(s for _ in range(4) for s in (forward(a, v), turn(direction * math.pi / 2, w)))


def square_path(a, direction: int = 1) -> jax.Array:
  """The 8 intermediate goals (x, y, yaw) of a square of side a, relative to
  the start pose: 4 after straight segments, 4 after the 90 deg turns.
  Shape (8, 3); yaw unwrapped (k * 90 deg, ending at 2 pi). `a` may be traced."""
  a = jnp.asarray(a, jnp.float32)
  z = jnp.zeros_like(a)
  d = float(direction)
  corners = [(a, z), (a, d * a), (z, d * a), (z, z)]
  rows = []
  for k, (x, y) in enumerate(corners):
    rows.append(jnp.stack([x, y, z + d * (math.pi / 2) * k]))
    rows.append(jnp.stack([x, y, z + d * (math.pi / 2) * (k + 1)]))
  return jnp.stack(rows)


def closure_error(start_pose, end_pose) -> tuple[jax.Array, jax.Array]:
  """(distance [m], |heading difference| [rad], wrapped to [0, pi]) between
  two poses (..., 3) = x, y, yaw."""
  s, e = jnp.asarray(start_pose), jnp.asarray(end_pose)
  dist = jnp.linalg.norm(e[..., :2] - s[..., :2], axis=-1)
  return dist, jnp.abs(wrap_angle(e[..., 2] - s[..., 2]))


# ---- open-loop program -----------------------------------------------------
def _program_arrays(segments, max_segments=None):
  n = len(segments) if max_segments is None else int(max_segments)
  if len(segments) > n:
    raise struct.ConfigError(f"program: {len(segments)} segments exceed max_segments={n}")
  segs = list(segments) + [(EMPTY, 0.0, 1.0)] * (n - len(segments))
  return (np.array([s[0] for s in segs], np.int32), np.array([s[1] for s in segs], np.float32),
          np.array([s[2] for s in segs], np.float32))


def _check_program(kind, target, rate, prefix):
  if not all(_concrete(x) for x in (kind, target, rate)):
    return
  kind, target, rate = np.asarray(kind), np.asarray(target), np.asarray(rate)
  struct.require(kind.ndim == 1 and kind.shape == target.shape == rate.shape,
                 f"{prefix}kind/target/rate: expected three arrays of one length, got shapes "
                 f"{kind.shape}, {target.shape}, {rate.shape}")
  struct.require(np.all(np.isin(kind, (EMPTY, FORWARD, TURN))),
                 f"{prefix}kind: segment kinds must be 0 (empty), 1 (forward) or 2 (turn)")
  used = kind != EMPTY
  struct.require(np.all(np.isfinite(target[used])), f"{prefix}target: must be finite")
  struct.require(np.all(np.abs(rate[used]) > 0) and np.all(np.isfinite(rate[used])),
                 f"{prefix}rate: every used segment needs a finite, nonzero speed")


def _square_default():
  return _program_arrays(square_segments(2.0, 0.22, math.pi / 4))


@struct.dataclass
class ProgramParams:
  kind: jax.Array = _array(lambda: _square_default()[0], "(N,) int32 segment kinds: 0 empty, 1 forward, 2 turn")
  target: jax.Array = _array(lambda: _square_default()[1], "(N,) distance [m] or angle [rad], signed")
  rate: jax.Array = _array(lambda: _square_default()[2], "(N,) |v| [m/s] or |w| [rad/s]")
  control_period: float = P(0.1, lo=1e-3, hi=10.0, doc="the env's control period [s]")

  def check(self, prefix="policy."):
    _check_program(self.kind, self.target, self.rate, prefix)


@struct.dataclass
class ProgramMemory:
  counter: jax.Array   # () int32 control periods since the start
  segment: jax.Array   # () int32 segment of the last command (N: program finished)


def program(segments, max_segments=None, control_period: float = 0.1) -> ProgramParams:
  """Params for a tuple of forward(...) / turn(...) segments, padded to max_segments."""
  k, t, r = _program_arrays(segments, max_segments)
  return ProgramParams(kind=k, target=t, rate=r, control_period=control_period)


def program_step(kind, target, rate, control_period, counter):
  """Command for control period `counter` of the program. Returns (v, w, segment)."""
  kind = jnp.asarray(kind, jnp.int32)
  target = jnp.asarray(target, jnp.float32)
  rate = jnp.abs(jnp.asarray(rate, jnp.float32))
  n_seg = kind.shape[-1]
  used = (kind != EMPTY) & (rate > 0)
  x = jnp.where(used, jnp.abs(target) / jnp.where(used, rate, 1.0) / control_period, 0.0)
  periods = jnp.maximum(jnp.ceil(x - EPS_PERIODS), 0.0).astype(jnp.int32)
  end = jnp.cumsum(periods)
  seg = jnp.searchsorted(end, counter, side="right").astype(jnp.int32)
  i = jnp.minimum(seg, n_seg - 1)
  k = counter - (end[i] - periods[i])
  frac = jnp.clip(x[i] - k.astype(jnp.float32), 0.0, 1.0)
  mag = jnp.sign(target[i]) * rate[i] * frac
  running = seg < n_seg
  v = jnp.where(running & (kind[i] == FORWARD), mag, 0.0)
  w = jnp.where(running & (kind[i] == TURN), mag, 0.0)
  return v, w, seg


def program_init(params) -> ProgramMemory:
  del params
  return ProgramMemory(counter=jnp.zeros((), jnp.int32), segment=jnp.zeros((), jnp.int32))


def program_act(params: ProgramParams, memory: ProgramMemory, obs):
  del obs
  return _run_program(params.kind, params.target, params.rate, params.control_period, memory)


def _run_program(kind, target, rate, control_period, memory: ProgramMemory):
  """One control step of a (kind, target, rate) program: the twist and the
  advanced memory."""
  v, w, seg = program_step(kind, target, rate, control_period, memory.counter)
  return twist(v, w), ProgramMemory(counter=memory.counter + 1, segment=seg)


def _program_defaults(robot) -> ProgramParams:
  return program(square_segments(2.0, robot.v_max, math.pi / 4))


PROGRAM_POLICY = Policy(name="primitives", params_cls=ProgramParams,
                        default_params=_program_defaults, init=program_init, act=program_act,
                        description="[000] open-loop forward/turn program")


@struct.dataclass
class SquareParams:
  side: float = P(2.0, lo=0.0, hi=100.0, doc="side length a [m]")
  v: float = P(0.22, lo=1e-3, hi=10.0, doc="forward speed [m/s] (default: robot's v_max)")
  w: float = P(math.pi / 4, lo=1e-3, hi=20.0, doc="turn rate [rad/s] (default: 90 deg in 2 s)")
  direction: int = S(1, choices=(1, -1), doc="1: counterclockwise (left turns), -1: clockwise")
  control_period: float = P(0.1, lo=1e-3, hi=10.0, doc="the env's control period [s]")


def square_program(params: SquareParams):
  """(kind, target, rate) arrays of the square; side/v/w may be traced."""
  f = jnp.float32
  side = jnp.asarray(params.side, f)
  quarter = jnp.asarray(params.direction * math.pi / 2, f)
  kind = jnp.array([FORWARD, TURN] * 4, jnp.int32)
  target = jnp.tile(jnp.stack([side, quarter]), 4)
  rate = jnp.tile(jnp.stack([jnp.asarray(params.v, f), jnp.asarray(params.w, f)]), 4)
  return kind, target, rate


def square_act(params: SquareParams, memory: ProgramMemory, obs):
  del obs
  return _run_program(*square_program(params), params.control_period, memory)


def _square_defaults(robot) -> SquareParams:
  return SquareParams(v=robot.v_max)


SQUARE_PRIMITIVES = Policy(name="square_primitives", params_cls=SquareParams,
                           default_params=_square_defaults, init=program_init, act=square_act,
                           description="[000] open-loop square: 4 x (forward a, turn 90 deg)")


# ---- closed-loop waypoints -------------------------------------------------
@struct.dataclass
class WaypointGains:
  v_max: float = P(0.22, lo=0.0, hi=10.0, doc="cruise speed [m/s] (default: robot's v_max)")
  v_min: float = P(0.02, lo=0.0, hi=10.0, doc="minimum |v| until within pos_tol [m/s]")
  k_v: float = P(1.0, lo=0.0, hi=100.0, doc="speed per metre to go [1/s]")
  a_brake: float = P(1.25, lo=1e-3, hi=100.0, doc="planned braking [m/s^2] (default: a_max / 2)")
  w_max: float = P(1.5, lo=0.0, hi=20.0, doc="turn rate on the spot [rad/s]")
  w_min: float = P(0.03, lo=0.0, hi=20.0, doc="minimum |w| until within yaw_tol [rad/s]")
  k_w: float = P(2.0, lo=0.0, hi=100.0, doc="turn rate per radian to go [1/s]")
  alpha_brake: float = P(1.6, lo=1e-3, hi=100.0, doc="planned angular braking [rad/s^2] (default: alpha_max / 2)")
  k_steer: float = P(2.0, lo=0.0, hi=100.0, doc="steering toward the goal point while driving [1/s]")
  w_steer: float = P(0.5, lo=0.0, hi=20.0, doc="max |w| while driving [rad/s]")
  steer_dist: float = P(0.1, lo=0.0, hi=100.0, doc="no steering closer than this to the goal [m]")
  pos_tol: float = P(0.005, lo=1e-5, hi=10.0, doc="along-track tolerance [m]")
  yaw_tol: float = P(0.005, lo=1e-5, hi=3.1416, doc="heading tolerance [rad]")
  skip_dist: float = P(0.05, lo=0.0, hi=100.0, doc="no turn to the bearing when the goal is this close [m]")

  def check(self, prefix="policy."):
    struct.require(self.v_min <= self.v_max,
                   f"{prefix}v_min={self.v_min} must be <= {prefix}v_max={self.v_max}")
    struct.require(self.w_min <= self.w_max,
                   f"{prefix}w_min={self.w_min} must be <= {prefix}w_max={self.w_max}")
    struct.require(self.pos_tol < self.skip_dist,
                   f"{prefix}pos_tol={self.pos_tol} must be < {prefix}skip_dist={self.skip_dist}")


@struct.dataclass
class WaypointParams(WaypointGains):
  goals: jax.Array = _array(lambda: np.asarray(square_path(2.0)), "(N, 3) goal poses x, y, yaw in the odometry frame")

  def check(self, prefix="policy."):
    WaypointGains.check(self, prefix)
    if _concrete(self.goals):
      g = np.asarray(self.goals)
      struct.require(g.ndim == 2 and g.shape[1] == 3 and g.shape[0] >= 1,
                     f"{prefix}goals: expected shape (N, 3), got {g.shape}")
      struct.require(bool(np.all(np.isfinite(g))), f"{prefix}goals: must be finite")


@struct.dataclass
class SquareWaypointParams(WaypointGains):
  side: float = P(2.0, lo=0.0, hi=100.0, doc="side length a [m]")
  direction: int = S(1, choices=(1, -1), doc="1: counterclockwise (left turns), -1: clockwise")


@struct.dataclass
class WaypointMemory:
  goal: jax.Array    # () int32 index of the current goal (N when finished)
  phase: jax.Array   # () int32 TURN_TO_BEARING / DRIVE / TURN_TO_HEADING / DONE


def _law(err, hi, lo, k, brake):
  m = jnp.abs(err)
  s = jnp.minimum(jnp.minimum(hi, k * m), jnp.sqrt(2.0 * brake * m))
  return jnp.sign(err) * jnp.maximum(s, lo)


def _errors(goals, i, odom):
  g = goals[jnp.minimum(i, goals.shape[0] - 1)]
  dx, dy = g[0] - odom[0], g[1] - odom[1]
  th = odom[2]
  dist = jnp.sqrt(dx * dx + dy * dy)
  e_b = wrap_angle(jnp.arctan2(dy, dx) - th)
  e_h = wrap_angle(g[2] - th)
  along = dx * jnp.cos(th) + dy * jnp.sin(th)
  return dist, e_b, e_h, along


def follow(gains: WaypointGains, goals: jax.Array, memory: WaypointMemory, obs):
  """One step of the waypoint follower on goals (N, 3) in the odometry frame."""
  p = gains
  goals = jnp.asarray(goals, jnp.float32)
  n = goals.shape[0]
  odom = obs.odom
  i, ph = memory.goal, memory.phase
  for _ in range(3):   # at most TURN_TO_BEARING -> DRIVE -> TURN_TO_HEADING -> next goal
    dist, e_b, e_h, along = _errors(goals, i, odom)
    to_drive = (ph == TURN_TO_BEARING) & ((dist <= p.skip_dist) | (jnp.abs(e_b) < p.yaw_tol))
    to_head = (ph == DRIVE) & (jnp.abs(along) < p.pos_tol)
    to_next = (ph == TURN_TO_HEADING) & (jnp.abs(e_h) < p.yaw_tol)
    i = jnp.where(to_next, i + 1, i)
    ph = jnp.where(to_drive, DRIVE, jnp.where(to_head, TURN_TO_HEADING,
                                              jnp.where(to_next, TURN_TO_BEARING, ph)))
    ph = jnp.where(i >= n, DONE, ph)
  dist, e_b, e_h, along = _errors(goals, i, odom)
  w_b = _law(e_b, p.w_max, p.w_min, p.k_w, p.alpha_brake)
  w_h = _law(e_h, p.w_max, p.w_min, p.k_w, p.alpha_brake)
  v_d = _law(along, p.v_max, p.v_min, p.k_v, p.a_brake)
  w_d = jnp.where(along > p.steer_dist, jnp.clip(p.k_steer * e_b, -p.w_steer, p.w_steer), 0.0)
  v = jnp.where(ph == DRIVE, v_d, 0.0)
  w = jnp.select([ph == TURN_TO_BEARING, ph == DRIVE, ph == TURN_TO_HEADING], [w_b, w_d, w_h], 0.0)
  return twist(v, w), WaypointMemory(goal=i.astype(jnp.int32), phase=ph.astype(jnp.int32))


def waypoint_init(params) -> WaypointMemory:
  del params
  return WaypointMemory(goal=jnp.zeros((), jnp.int32), phase=jnp.asarray(TURN_TO_BEARING, jnp.int32))


def waypoint_act(params: WaypointParams, memory: WaypointMemory, obs):
  return follow(params, params.goals, memory, obs)


def square_waypoint_act(params: SquareWaypointParams, memory: WaypointMemory, obs):
  return follow(params, square_path(params.side, params.direction), memory, obs)


def _gains(robot) -> dict:
  return dict(v_max=robot.v_max, a_brake=robot.a_max / 2, w_max=min(1.5, robot.w_max),
              alpha_brake=robot.alpha_max / 2)


WAYPOINTS = Policy(name="waypoints", params_cls=WaypointParams,
                   default_params=lambda robot: WaypointParams(**_gains(robot)),
                   init=waypoint_init, act=waypoint_act,
                   description="closed-loop pose sequence from odometry")

SQUARE_WAYPOINTS = Policy(name="square_waypoints", params_cls=SquareWaypointParams,
                          default_params=lambda robot: SquareWaypointParams(**_gains(robot)),
                          init=waypoint_init, act=square_waypoint_act,
                          description="[000] task 11 square as 8 odometry goals, closed loop")
