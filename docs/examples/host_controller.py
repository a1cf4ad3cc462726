"""A plain numpy controller, evaluated unchanged through `policies.host.host_policy`:

  .venv/bin/batchnav eval --policy docs/examples/host_controller.py:POLICY --scenario clutter

`GoalSeeker` is an ordinary Python class (one object per world, its own
state in attributes); nothing in it knows about JAX. The rule, per step
(robot frame, ray angles from obs["angles"], positive to the left):

  phi_g = bearing of the goal (odometry), d_front = nearest return within
  |phi| < front minus the robot radius r_robot.
  d_front < r_safe: avoid. On entering avoidance pick the turn side once
    (left if the mean clearance over phi in (0, pi/2) is larger than over
    (-pi/2, 0), else right) and keep it until clear (the object's state):
    w = side * w_max, v = v_max * 0.3 * clip(d_front / r_safe, 0, 1).
  otherwise: side = 0, w = clip(k_w phi_g, -w_max, w_max),
    v = v_max * max(0, cos phi_g).

`JAX_TWIN` is the same rule ported to JAX (the side in an int32 memory), for
the cost comparison of docs/your_controller.md:

  .venv/bin/python docs/examples/host_controller.py --worlds 64 --steps 200
  .venv/bin/python docs/examples/host_controller.py --worlds 256 --steps 200 --policy-only
"""
from __future__ import annotations

import argparse
import math
import time

import jax
import jax.numpy as jnp
import numpy as np

from mjx_env import struct
from policies.base import Policy, fixed_sum, twist
from policies.host import host_policy

P = struct.param


@struct.dataclass
class Params:
  r_safe: float = P(0.35, lo=0.0, hi=10.0, doc="avoid below this clearance ahead [m]")
  front: float = P(0.6, lo=0.05, hi=3.1416, doc="half-width of the 'ahead' sector [rad]")
  k_w: float = P(1.5, lo=0.0, hi=100.0, doc="turn rate per radian of goal bearing [1/s]")
  r_robot: float = P(0.105, lo=0.0, hi=2.0, doc="footprint radius [m] (default: robot's)")
  v_max: float = P(0.22, lo=0.0, hi=10.0, doc="cruise speed [m/s] (default: robot limit)")
  w_max: float = P(2.84, lo=0.0, hi=20.0, doc="max turn rate [rad/s] (default: robot limit)")


def default_params(robot) -> Params:
  return Params(r_robot=robot.radius, v_max=robot.v_max, w_max=robot.w_max)


class GoalSeeker:
  """An existing host-side controller: numpy in, (v, w) out, state in self."""

  def __init__(self):
    self.side = 0   # +1 turning left, -1 right, 0 not avoiding

  def __call__(self, obs: dict, p: dict) -> tuple[float, float]:
    phi = np.angle(np.exp(1j * obs["angles"]))            # wrapped to (-pi, pi]
    r = np.minimum(obs["scan"], obs["range_max"])
    x, y, yaw = obs["odom"]
    dx, dy = obs["goal"] - np.array([x, y])
    phi_g = math.atan2(-math.sin(yaw) * dx + math.cos(yaw) * dy, math.cos(yaw) * dx + math.sin(yaw) * dy)
    d_front = np.min(np.where(np.abs(phi) < p["front"], r, np.inf)) - p["r_robot"]
    if d_front < p["r_safe"]:
      if self.side == 0:
        left = np.mean(r[(phi > 0) & (phi < math.pi / 2)])
        right = np.mean(r[(phi < 0) & (phi > -math.pi / 2)])
        self.side = 1 if left > right else -1
      return p["v_max"] * 0.3 * min(max(d_front / p["r_safe"], 0.0), 1.0), self.side * p["w_max"]
    self.side = 0
    return p["v_max"] * max(0.0, math.cos(phi_g)), min(max(p["k_w"] * phi_g, -p["w_max"]), p["w_max"])


def step(obs: dict, controller: GoalSeeker) -> tuple[float, float]:
  return controller(obs, obs["params"])


POLICY = host_policy(step, "host_goal_seeker", init_state=GoalSeeker, params=default_params,
                     description="numpy GoalSeeker through host_policy")


# ---------------------------------------------------------------- the JAX port


def _init(params):
  del params
  return jnp.zeros((), jnp.int32)


def _act(p: Params, side, obs):
  phi = jnp.angle(jnp.exp(1j * obs.scan.angles()))
  r = jnp.minimum(obs.scan.ranges, obs.scan.range_max)
  x, y, yaw = obs.odom
  dx, dy = obs.goal[0] - x, obs.goal[1] - y
  phi_g = jnp.arctan2(-jnp.sin(yaw) * dx + jnp.cos(yaw) * dy, jnp.cos(yaw) * dx + jnp.sin(yaw) * dy)
  d_front = jnp.min(jnp.where(jnp.abs(phi) < p.front, r, jnp.inf)) - p.r_robot
  lm, rm = (phi > 0) & (phi < math.pi / 2), (phi < 0) & (phi > -math.pi / 2)
  left = fixed_sum(jnp.where(lm, r, 0.0)) / jnp.sum(lm)   # fixed_sum: the same bits at every batch size
  right = fixed_sum(jnp.where(rm, r, 0.0)) / jnp.sum(rm)
  avoid = d_front < p.r_safe
  pick = jnp.where(left > right, 1, -1)
  side_n = jnp.where(avoid, jnp.where(side == 0, pick, side), 0).astype(jnp.int32)
  v = jnp.where(avoid, p.v_max * 0.3 * jnp.clip(d_front / p.r_safe, 0.0, 1.0),
                p.v_max * jnp.maximum(0.0, jnp.cos(phi_g)))
  w = jnp.where(avoid, side_n * p.w_max, jnp.clip(p.k_w * phi_g, -p.w_max, p.w_max))
  return twist(v, w), side_n


JAX_TWIN = Policy(name="goal_seeker_jax", params_cls=Params, default_params=default_params, init=_init,
                  act=_act, description="GoalSeeker ported to JAX")


def bench(worlds: int, steps: int, backend: str = "planar", policy_only: bool = False) -> dict:
  """Control steps/s (worlds x steps / wall, after compile) of POLICY and JAX_TWIN
  on the same clutter worlds, `steps` control steps each: the whole loop
  (physics, lidar, controller), or with policy_only the controller alone on
  the worlds' first observations."""
  from eval.pipeline import rollout
  from mjx_env.env import EnvConfig, NavEnv
  from mjx_env import robots
  cfg = EnvConfig(backend=backend, time_limit=steps * 0.1)
  env = NavEnv("clutter", None, cfg)
  params = default_params(robots.get(cfg.robot))
  keys = rollout.episode_keys(0, np.arange(worlds))
  obs0 = jax.jit(jax.vmap(lambda k: env.reset(k).pipeline_state.observation))(keys)
  out = {}
  for pol in (POLICY, JAX_TWIN):
    init, one = rollout.episode_fn(env, pol)

    @jax.jit
    def run(keys, pol=pol, init=init, one=one):
      if policy_only:
        mem = jax.vmap(lambda _: pol.init(params))(keys)
        act = jax.vmap(pol.act, in_axes=(None, 0, 0))
        def body(m, _):
          tw, m = act(params, m, obs0)
          return m, tw[:, 0]
        return jax.lax.scan(body, mem, None, length=steps)[1]
      state, mem = jax.vmap(init, in_axes=(None, 0))(params, keys)
      body = lambda c, _: (jax.vmap(one, in_axes=(None, 0, 0))(params, *c), None)
      (state, _), _ = jax.lax.scan(body, (state, mem), None, length=steps)
      return state.pipeline_state.episode.outcome

    jax.block_until_ready(run(keys))                  # compile
    t0 = time.perf_counter()
    jax.block_until_ready(run(keys))
    dt = time.perf_counter() - t0
    out[pol.name] = dict(wall_s=dt, control_steps_per_s=worlds * steps / dt)
  return out


def parser() -> argparse.ArgumentParser:
  ap = argparse.ArgumentParser(description="host controller vs its JAX twin: control steps/s")
  ap.add_argument("--worlds", type=int, default=64, help="worlds stepped together (default 64)")
  ap.add_argument("--steps", type=int, default=200, help="control steps per world, timed after a first compiled run (default 200)")
  ap.add_argument("--backend", default="planar", choices=("planar", "mjx"), help="physics backend (default planar)")
  ap.add_argument("--policy-only", action="store_true", help="time the controllers alone (no physics)")
  return ap


if __name__ == "__main__":
  a = parser().parse_args()
  res = bench(a.worlds, a.steps, a.backend, a.policy_only)
  what = "controller only" if a.policy_only else f"{a.backend} backend"
  print(f"{a.worlds} worlds x {a.steps} control steps, {what}, {jax.devices()[0]}")
  for k, v in res.items():
    print(f"{k:20s} {v['control_steps_per_s']:10.0f} control steps/s  ({v['wall_s']:.2f} s)")
  h, j = res[POLICY.name], res[JAX_TWIN.name]
  print(f"JAX twin / host: {j['control_steps_per_s'] / h['control_steps_per_s']:.1f}x")
