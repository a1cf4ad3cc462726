"""Scenario registry: name -> (config class, generator).

A generator is `generate(cfg, key, robot_radius) -> World`: pure JAX, fixed
shapes from the config's static fields, reproducible from the key alone.
Every config has `check(prefix)` (raises ConfigError naming the field) and
`num_boxes` / `num_pillars` (slot counts, the 4 arena walls included).
"""
from __future__ import annotations

from mjx_env.scenarios import (clutter, corner, door, low_obstacle, open_arena, sudden,
                                two_obstacles, u_trap)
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
}


def get(name: str):
  if name not in SCENARIOS:
    raise ConfigError(f"scenario={name!r}: unknown scenario, one of {', '.join(SCENARIOS)}")
  return SCENARIOS[name]
