"""Controllers: `policies.get(name)` -> Policy (see policies/base.py).

Registered: state_machine, reactive ([000]), rosbot_ranges ([003]),
lidar_regions ([004]), primitives and waypoints (open-loop segment programs and
waypoint following, [000]), square_primitives, square_waypoints ([000] task 11),
vfh (VFH+), potential_field (Khatib), bug2 (Lumelsky & Stepanov; docs/baselines.md),
dwa (dynamic window approach, base_local_planner with BARN defaults; docs/barn.md),
and for any registered NAME, "subsumption(NAME)": goal seeking subsumed by
NAME's obstacle avoidance (policies/subsumption.py), built on first use;
"ppo:DIR": a saved brax PPO policy (policies/learned.py, docs/learned.md);
"FILE.py:NAME" / "package.module:NAME": your own (policies/loading.py,
docs/your_controller.md), registered under that spelling on first use.
"""
from __future__ import annotations

import re

from mjx_env.struct import ConfigError
from policies import lidar_regions, primitives, reactive, rosbot_ranges, state_machine, subsumption
from policies import bug2, dwa, potential_field, vfh
from policies import checks, loading
from policies.base import Policy, fixed_sum

_REGISTRY: dict[str, Policy] = {
    p.name: p for p in (state_machine.POLICY, reactive.POLICY, rosbot_ranges.POLICY,
                        lidar_regions.POLICY, primitives.PROGRAM_POLICY, primitives.SQUARE_PRIMITIVES,
                        primitives.WAYPOINTS, primitives.SQUARE_WAYPOINTS, vfh.POLICY,
                        potential_field.POLICY, bug2.POLICY, dwa.POLICY)
}

_WRAPPED = re.compile(r"subsumption\((.+)\)")


def names() -> tuple[str, ...]:
  return tuple(_REGISTRY)


def register(policy: Policy) -> None:
  _REGISTRY[policy.name] = policy


def get(name: str) -> Policy:
  if isinstance(name, str) and name.startswith("ppo:"):   # a saved PPO policy directory
    from policies import learned
    return learned.load_ppo(name[len("ppo:"):], name=name)
  if name not in _REGISTRY:
    m = _WRAPPED.fullmatch(name.strip()) if isinstance(name, str) else None
    if m is None and loading.is_loadable(name):   # FILE.py:NAME or package.module:NAME
      _REGISTRY[name] = loading.load(name)
      return _REGISTRY[name]
    if m is None:
      raise ConfigError(f"policy={name!r}: unknown policy, one of {', '.join(_REGISTRY)}, "
                        f"subsumption(NAME) of one of them, ppo:DIR (a saved policy), "
                        f"or FILE.py:NAME / package.module:NAME (your own, docs/your_controller.md)")
    inner = get(m.group(1).strip())
    wrapped = subsumption.subsumption(inner)
    register(wrapped)
    _REGISTRY.setdefault(name, wrapped)   # also under the spelling asked for
    return wrapped
  return _REGISTRY[name]


__all__ = ["Policy", "fixed_sum", "get", "names", "register"]
