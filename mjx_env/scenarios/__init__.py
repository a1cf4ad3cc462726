"""Scenario registry: name -> (config class, generator).

A generator is `generate(cfg, key, robot_radius) -> World`: pure JAX, fixed
shapes from the config's static fields, reproducible from the key alone.
"""
from __future__ import annotations

from mjx_env.scenarios import clutter
from mjx_env.struct import ConfigError

SCENARIOS = {
    "clutter": (clutter.ClutterConfig, clutter.generate),
}


def get(name: str):
  if name not in SCENARIOS:
    raise ConfigError(f"scenario={name!r}: unknown scenario, one of {', '.join(SCENARIOS)}")
  return SCENARIOS[name]
