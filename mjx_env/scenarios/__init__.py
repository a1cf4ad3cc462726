"""Scenario registry: name -> (config class, generator).

A generator is `generate(cfg, key, robot_radius) -> World`: pure JAX, fixed
shapes from the config's static fields, reproducible from the key alone.
Every config has `check(prefix)` (raises ConfigError naming the field) and
`num_boxes` / `num_pillars` (slot counts, the 4 arena walls included).
"""
from __future__ import annotations

import dataclasses
import sys
from typing import Callable

from mjx_env.scenarios import (barn, clutter, corner, door, low_obstacle, occupancy_map,
                                open_arena, sudden, two_obstacles, u_trap)
from mjx_env.struct import ConfigError

SCENARIOS = {
    "open": (open_arena.OpenConfig, open_arena.generate),
    "clutter": (clutter.ClutterConfig, clutter.generate),
    "u_trap": (u_trap.UTrapConfig, u_trap.generate),
    "corner": (corner.CornerConfig, corner.generate),
    "door": (door.DoorConfig, door.generate),
    "two_obstacles": (two_obstacles.TwoObstaclesConfig, two_obstacles.generate),
    "low_obstacle": (low_obstacle.LowObstacleConfig, low_obstacle.generate),
    "sudden": (sudden.SuddenConfig, sudden.generate),
    "map": (occupancy_map.MapConfig, occupancy_map.generate),
    "barn": (barn.BarnConfig, barn.generate),   # generate(cfg, key, radius, episode_index)
}


@dataclasses.dataclass(frozen=True)
class ScenarioInfo:
  """What a scenario module declares beyond its config and generator (each
  optional, read from module attributes of the same name):
  episode_indexed  generate(cfg, key, radius, episode_index): the episode
                   index selects the world (barn), not only the key
  robot_default    the robot a run gets unless one is named (barn: jackal)
  env_defaults     EnvConfig fields set before the user's --set (a protocol's
                   time limit, collision rule)
  shortest_path    (cfg, world, radius) -> (solvable, length [m]) on the
                   scenario's own grid, for worlds without a centred arena
  global_path      (cfg, world, radius, num_points, episode_index) -> (K, 2)
                   world-frame plan for controllers that follow one
  annotate         (cfg, columns) -> extra per-episode columns (barn_score)
  backdrop         cfg -> {image, extent, lo, hi} or None: a picture drawn
                   under the worlds in plots instead of their boxes (map:
                   the occupancy grid), with the view limits
  box_index        (cfg, range_max) -> mjx_env.maps.lidar_index.BoxIndex or
                   None: which box slots a lidar can see from each tile, for
                   scenarios whose box slots are the same in every world (map)
  world_id         (cfg, episode indices) -> (N,) int64 or None: episodes with
                   equal ids run the same world, start and goal bit for bit
                   (barn without start jitter: the world index), so their
                   solvability and shortest path are computed once
  """
  episode_indexed: bool = False
  robot_default: str | None = None
  env_defaults: dict = dataclasses.field(default_factory=dict)
  shortest_path: Callable | None = None
  global_path: Callable | None = None
  annotate: Callable | None = None
  backdrop: Callable | None = None
  box_index: Callable | None = None
  world_id: Callable | None = None


def info(name: str) -> ScenarioInfo:
  """The scenario's declarations (see ScenarioInfo)."""
  mod = sys.modules[get(name)[1].__module__]
  return ScenarioInfo(
      episode_indexed=bool(getattr(mod, "EPISODE_INDEXED", False)),
      robot_default=getattr(mod, "ROBOT_DEFAULT", None),
      env_defaults=dict(getattr(mod, "ENV_DEFAULTS", {})),
      shortest_path=getattr(mod, "shortest_path", None),
      global_path=getattr(mod, "global_path", None),
      annotate=getattr(mod, "annotate", None),
      backdrop=getattr(mod, "backdrop", None),
      box_index=getattr(mod, "box_index", None),
      world_id=getattr(mod, "world_id", None))


def get(name: str):
  if name not in SCENARIOS:
    raise ConfigError(f"scenario={name!r}: unknown scenario, one of {', '.join(SCENARIOS)}")
  return SCENARIOS[name]
