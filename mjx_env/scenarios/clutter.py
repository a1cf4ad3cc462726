"""`clutter`: a walled arena with random boxes (random yaw) and round pillars.

The robot starts near the left wall facing +x (yaw jitter), the goal is near
the right wall; no obstacle comes within `keep_clear` of either. Obstacles are
placed by rejection sampling with a minimum gap between their bounding discs.
All lengths in metres.

Counts: by default (density < 0) boxes ~ U{boxes_min..boxes_max} and pillars
~ U{pillars_min..pillars_max}. With density >= 0 [obstacles / m^2 of arena,
arena_length * arena_width] the counts are those of a homogeneous Poisson
field instead: boxes ~ Poisson(box_fraction * density * area), pillars ~
Poisson((1 - box_fraction) * density * area), independently (together a
Poisson(density * area) total, each obstacle a box with probability
box_fraction), each capped by its slot budget (check() requires the mean
count of each kind to fit in its budget); the min / max counts are then
ignored. Either way an obstacle with no valid place (rejection sampling) is
left out, so crowded arenas hold fewer than drawn.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from mjx_env import struct
from mjx_env.scenarios import placement
from mjx_env.world import World, park

P, S = struct.param, struct.static


@struct.dataclass
class ClutterConfig:
  max_boxes: int = S(8, lo=0, hi=256, doc="box slot budget (static shape)")
  max_pillars: int = S(6, lo=0, hi=256, doc="pillar slot budget (static shape)")
  boxes_min: int = P(4, lo=0, hi=256, doc="boxes per world ~ U{boxes_min..boxes_max}")
  boxes_max: int = P(8, lo=0, hi=256, doc="")
  pillars_min: int = P(2, lo=0, hi=256, doc="pillars per world ~ U{pillars_min..pillars_max}")
  pillars_max: int = P(6, lo=0, hi=256, doc="")
  arena_length: float = P(6.0, lo=1.0, hi=100.0, doc="arena extent along x [m]")
  arena_width: float = P(4.0, lo=1.0, hi=100.0, doc="arena extent along y [m]")
  box_half_min: float = P(0.1, lo=0.01, hi=5.0, doc="box half side ~ U(min, max) [m]")
  box_half_max: float = P(0.3, lo=0.01, hi=5.0, doc="")
  pillar_radius_min: float = P(0.05, lo=0.01, hi=5.0, doc="pillar radius ~ U(min, max) [m]")
  pillar_radius_max: float = P(0.15, lo=0.01, hi=5.0, doc="")
  obstacle_height: float = P(0.5, lo=0.01, hi=5.0, doc="obstacle height [m]")
  min_gap: float = P(0.0, lo=0.0, hi=5.0, doc="minimum gap between obstacles' bounding discs [m]")
  keep_clear: float = P(0.5, lo=0.0, hi=10.0, doc="obstacle-free radius around start and goal [m]")
  start_margin: float = P(0.5, lo=0.1, hi=10.0, doc="start / goal distance from the end walls [m]")
  yaw_jitter: float = P(0.3, lo=0.0, hi=3.1416, doc="start yaw ~ U(-j, j) around +x [rad]")
  goal_radius: float = P(0.25, lo=0.01, hi=10.0, doc="success radius [m]")
  goal_line: bool = S(True, doc="success on crossing the finish line x = goal x ([003]'s race); "
                      "false: reaching the goal disc")
  density: float = P(-1.0, lo=-1.0, hi=100.0,
                     doc="obstacles per m^2 of arena, Poisson; < 0: use the min / max counts")
  box_fraction: float = P(0.5, lo=0.0, hi=1.0, doc="with density >= 0: probability an obstacle is a box")

  def check(self, prefix="scenario."):
    struct.validate(self, prefix)
    for a, b in (("boxes_min", "boxes_max"), ("pillars_min", "pillars_max"),
                 ("box_half_min", "box_half_max"), ("pillar_radius_min", "pillar_radius_max")):
      struct.require(getattr(self, a) <= getattr(self, b),
                     f"{prefix}{a}={getattr(self, a)} must be <= {prefix}{b}={getattr(self, b)}")
    struct.require(self.boxes_max <= self.max_boxes,
                   f"{prefix}boxes_max={self.boxes_max} exceeds the slot budget {prefix}max_boxes={self.max_boxes}")
    struct.require(self.pillars_max <= self.max_pillars,
                   f"{prefix}pillars_max={self.pillars_max} exceeds the slot budget {prefix}max_pillars={self.max_pillars}")
    struct.require(2 * self.start_margin < self.arena_length,
                   f"{prefix}start_margin={self.start_margin} leaves no room in arena_length={self.arena_length}")
    struct.require(2 * max(self.box_half_max * 1.4143, self.pillar_radius_max) < min(self.arena_length, self.arena_width),
                   f"{prefix}box_half_max / pillar_radius_max: obstacles cannot fit in the arena")
    if self.density >= 0:
      lam = self.density * self.arena_length * self.arena_width
      for n, frac, slots in (("boxes", self.box_fraction, "max_boxes"),
                             ("pillars", 1.0 - self.box_fraction, "max_pillars")):
        struct.require(frac * lam <= getattr(self, slots),
                       f"{prefix}density={self.density}: expects {frac * lam:.1f} {n} per world, more than "
                       f"the slot budget {prefix}{slots}={getattr(self, slots)}")

  @property
  def num_boxes(self) -> int:
    return 4 + self.max_boxes

  @property
  def num_pillars(self) -> int:
    return self.max_pillars


def generate(cfg: ClutterConfig, key: jax.Array, robot_radius: float) -> World:
  k_start, k_goal, k_yaw, k_nb, k_np, k_size, k_yawb, k_place = jax.random.split(key, 8)
  L, W = cfg.arena_length, cfg.arena_width
  f = jnp.float32
  inner = W / 2 - cfg.start_margin
  sy = jax.random.uniform(k_start, (), f, -1.0, 1.0) * jnp.maximum(inner, 0.0)
  gy = jax.random.uniform(k_goal, (), f, -1.0, 1.0) * jnp.maximum(inner, 0.0)
  start = jnp.stack([-L / 2 + cfg.start_margin, sy,
                     jax.random.uniform(k_yaw, (), f, -1.0, 1.0) * cfg.yaw_jitter]).astype(f)
  goal = jnp.stack([L / 2 - cfg.start_margin, gy]).astype(f)

  nb, npil = cfg.max_boxes, cfg.max_pillars
  n_box, n_pil = sample_counts(cfg, k_nb, k_np)
  ks1, ks2 = jax.random.split(k_size)
  half = jax.random.uniform(ks1, (nb, 2), f, cfg.box_half_min, cfg.box_half_max)
  prad = jax.random.uniform(ks2, (npil,), f, cfg.pillar_radius_min, cfg.pillar_radius_max)
  byaw = jax.random.uniform(k_yawb, (nb,), f, -jnp.pi, jnp.pi)

  # Interleave boxes and pillars so neither kind always gets the free space first.
  radii = jnp.concatenate([jnp.linalg.norm(half, axis=-1), prad])
  active = jnp.concatenate([jnp.arange(nb) < n_box, jnp.arange(npil) < n_pil])
  order = jnp.argsort(jax.random.uniform(jax.random.fold_in(k_place, 1), (nb + npil,)))
  keep = jnp.stack([start[:2], goal])
  keep_r = jnp.full((2,), cfg.keep_clear + robot_radius, f)
  lo = jnp.stack([-L / 2, -W / 2]).astype(f)
  hi = jnp.stack([L / 2, W / 2]).astype(f)
  xy, valid = placement.place_discs(k_place, radii[order], active[order], lo, hi, keep, keep_r,
                                    cfg.min_gap)
  inv = jnp.argsort(order)
  xy, valid = xy[inv], valid[inv]

  wpos, whalf, wyaw, wh = placement.arena_walls(L, W, height=cfg.obstacle_height)
  bpos = jnp.concatenate([wpos, xy[:nb]])
  world = World(
      box_pos=bpos, box_half=jnp.concatenate([whalf, half]),
      box_yaw=jnp.concatenate([wyaw, byaw]),
      box_height=jnp.concatenate([wh, jnp.full((nb,), cfg.obstacle_height, f)]),
      box_valid=jnp.concatenate([jnp.ones((4,), bool), valid[:nb]]),
      box_pos_to=bpos, box_move_t0=jnp.full((4 + nb,), jnp.inf, f),
      box_move_time=jnp.ones((4 + nb,), f),
      pillar_pos=xy[nb:], pillar_radius=prad,
      pillar_height=jnp.full((npil,), cfg.obstacle_height, f), pillar_valid=valid[nb:],
      start=start, goal=goal, goal_radius=jnp.asarray(cfg.goal_radius, f),
      goal_is_line=jnp.asarray(cfg.goal_line), goal_normal=jnp.array([1.0, 0.0], f),
      trap=jnp.zeros((4, 2), f), trap_valid=jnp.asarray(False))
  return park(world)


def sample_counts(cfg, k_nb: jax.Array, k_np: jax.Array):
  """Numbers of boxes and pillars of one world, int32 scalars (see the module
  docstring); the uniform draws use k_nb / k_np exactly as before density
  existed, so worlds with density < 0 are unchanged. A density that is a
  plain (untraced) negative number skips tracing the Poisson draws, which
  saves their compile time; a traced density (a sweep) takes both paths."""
  n_box = jax.random.randint(k_nb, (), cfg.boxes_min, cfg.boxes_max + 1)
  n_pil = jax.random.randint(k_np, (), cfg.pillars_min, cfg.pillars_max + 1)
  if isinstance(cfg.density, (int, float)) and cfg.density < 0:
    return n_box, n_pil
  lam = jnp.maximum(jnp.asarray(cfg.density, jnp.float32), 0.0) * cfg.arena_length * cfg.arena_width
  pb = jax.random.poisson(jax.random.fold_in(k_nb, 1), cfg.box_fraction * lam)
  pp = jax.random.poisson(jax.random.fold_in(k_np, 1), (1.0 - cfg.box_fraction) * lam)
  dens = jnp.asarray(cfg.density) >= 0
  n_box = jnp.where(dens, jnp.minimum(pb, cfg.max_boxes), n_box).astype(jnp.int32)
  n_pil = jnp.where(dens, jnp.minimum(pp, cfg.max_pillars), n_pil).astype(jnp.int32)
  return n_box, n_pil
