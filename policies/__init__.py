"""Controllers: `policies.get(name)` -> Policy (see policies/base.py)."""
from __future__ import annotations

from mjx_env.struct import ConfigError
from policies import reactive, state_machine
from policies.base import Policy

_REGISTRY: dict[str, Policy] = {
    p.name: p for p in (state_machine.POLICY, reactive.POLICY)
}


def names() -> tuple[str, ...]:
  return tuple(_REGISTRY)


def register(policy: Policy) -> None:
  _REGISTRY[policy.name] = policy


def get(name: str) -> Policy:
  if name not in _REGISTRY:
    raise ConfigError(f"policy={name!r}: unknown policy, one of {', '.join(_REGISTRY)}")
  return _REGISTRY[name]


__all__ = ["Policy", "get", "names", "register"]
