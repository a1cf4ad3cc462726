"""Resolving a run from names and `--set key=value` overrides.

Keys live in three namespaces: `scenario.` (the scenario config), `env.`
(robot, drive, timing, noise), `policy.` (controller parameters). A bare key
is looked up in all three and must name exactly one field. Everything is
checked here, on Python values, before anything compiles; a bad input raises
ConfigError with one line naming the field and what is allowed.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Iterable

import policies
from mjx_env import robots, scenarios, struct
from mjx_env.env import EnvConfig
from mjx_env.struct import ConfigError

NAMESPACES = ("scenario", "env", "policy")


@dataclasses.dataclass(frozen=True)
class RunSpec:
  scenario: str
  policy: str
  robot: str
  scenario_config: Any
  env_config: EnvConfig
  params: Any

  def to_dict(self) -> dict:
    return {"scenario": struct.to_dict(self.scenario_config), "env": struct.to_dict(self.env_config),
            "policy": struct.to_dict(self.params)}


def parse_sets(items: Iterable[str]) -> list[tuple[str, str]]:
  out = []
  for it in items:
    if "=" not in it:
      raise ConfigError(f"--set {it!r}: expected key=value")
    k, v = it.split("=", 1)
    k, v = k.strip(), v.strip()
    if not k:
      raise ConfigError(f"--set {it!r}: empty key")
    out.append((k, v))
  return out


def _lookup(key: str, objs: dict[str, Any]) -> tuple[str, str]:
  """(namespace, field) for a dotted or bare key."""
  if "." in key:
    ns, name = key.split(".", 1)
    if ns not in objs:
      raise ConfigError(f"--set {key}: unknown namespace {ns!r}, one of {', '.join(NAMESPACES)}")
    if name not in struct.field_names(objs[ns]):
      raise ConfigError(f"--set {key}: unknown {ns} field {name!r}; "
                        f"{ns} fields: {', '.join(struct.field_names(objs[ns]))}")
    return ns, name
  hits = [ns for ns, o in objs.items() if key in struct.field_names(o)]
  if not hits:
    allowed = "; ".join(f"{ns}: {', '.join(struct.field_names(o))}" for ns, o in objs.items())
    raise ConfigError(f"--set {key}: unknown key; known keys are {allowed}")
  if len(hits) > 1:
    raise ConfigError(f"--set {key}: ambiguous, write one of {', '.join(h + '.' + key for h in hits)}")
  return hits[0], key


def resolve(scenario: str = "clutter", policy: str = "state_machine", robot: str | None = None,
            sets: Iterable[str] | dict = ()) -> RunSpec:
  cfg_cls, _ = scenarios.get(scenario)
  pol = policies.get(policy)
  pairs = list(sets.items()) if isinstance(sets, dict) else parse_sets(sets)
  pairs = [(k, str(v) if not isinstance(v, str) else v) for k, v in pairs]
  # The robot decides the defaults of the others, so settle it first.
  for k, v in pairs:
    if k in ("robot", "env.robot"):
      robot = v
  robot = robot or EnvConfig().robot
  asset = next((v for k, v in pairs if k in ("robot_asset", "env.robot_asset")), "")
  spec = robots.get(robot, asset)
  objs = {"scenario": cfg_cls(), "env": EnvConfig(robot=robot), "policy": pol.default_params(spec)}
  for k, v in pairs:
    if k in ("robot", "env.robot"):
      continue
    ns, name = _lookup(k, objs)
    val = struct.coerce(type(objs[ns]), name, v, prefix=f"{ns}.")
    objs[ns] = objs[ns].replace(**{name: val})
  check(objs["scenario"], objs["env"], pol, objs["policy"])
  return RunSpec(scenario=scenario, policy=policy, robot=robot, scenario_config=objs["scenario"],
                 env_config=objs["env"], params=objs["policy"])


def check(scenario_config, env_config, pol, params) -> None:
  scenario_config.check("scenario.")
  env_config.check("env.")
  pol.check(params, robots.get(env_config.robot, env_config.robot_asset), "policy.")
