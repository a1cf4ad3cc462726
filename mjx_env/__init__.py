"""batchnav environments: worlds, robots, sensors and MJX stepping."""
from mjx_env import cpu_threefry as _cpu_threefry

try:   # every random bit as jax draws it, compiled faster on CPU (cpu_threefry.py)
  _cpu_threefry.install()
except ValueError as _bad:   # a bad BATCHNAV_CPU_THREEFRY: jax's own lowering, the same bits
  import warnings as _warnings
  _warnings.warn(f"{_bad}; keeping jax's own lowering", stacklevel=2)

from mjx_env.env import EnvConfig, NavEnv, RewardWeights, SimState, make, world_key  # noqa: E402
from mjx_env.episode import Episode  # noqa: E402
from mjx_env.observation import Observation  # noqa: E402
from mjx_env.outcomes import (  # noqa: E402
    COLLISION, NUMERICAL_FAILURE, OUTCOMES, RUNNING, STUCK, SUCCESS, TIMEOUT)
from mjx_env.struct import ConfigError  # noqa: E402
from mjx_env.world import World  # noqa: E402

__all__ = ["make", "NavEnv", "EnvConfig", "RewardWeights", "Observation", "Episode", "SimState", "World",
           "world_key", "OUTCOMES", "ConfigError", "NUMERICAL_FAILURE", "COLLISION", "SUCCESS",
           "STUCK", "TIMEOUT", "RUNNING"]
