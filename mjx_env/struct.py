"""Frozen pytree dataclasses with static fields, and validated config fields.

`dataclass` registers a frozen dataclass as a JAX pytree: fields are leaves
(traced, vmappable) unless declared with `static(...)`, which makes them part of
the tree structure (hashable, shape-determining, e.g. slot counts).

`param(default, lo=, hi=, doc=)` declares a float/int field with an allowed
range; `validate(obj, prefix)` checks every such field and raises ConfigError
with one line naming the field. Nothing here touches JAX tracing: validation
runs on Python values before anything compiles.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax


class ConfigError(ValueError):
  """Bad user input; the message is one line naming the field."""


def dataclass(cls=None, /):
  def wrap(c):
    c = dataclasses.dataclass(frozen=True)(c)
    fields = dataclasses.fields(c)
    data = [f.name for f in fields if not f.metadata.get("static", False)]
    meta = [f.name for f in fields if f.metadata.get("static", False)]
    jax.tree_util.register_dataclass(c, data_fields=data, meta_fields=meta)

    def replace(self, **kw):
      return dataclasses.replace(self, **kw)

    c.replace = replace
    return c

  return wrap if cls is None else wrap(cls)


def static(default=dataclasses.MISSING, *, lo=None, hi=None, choices=None, doc=""):
  """A static (tree-structure) field: shapes, counts, enums, schedules."""
  md = {"static": True, "lo": lo, "hi": hi, "choices": choices, "doc": doc}
  return dataclasses.field(default=default, metadata=md)


def param(default=dataclasses.MISSING, *, lo=None, hi=None, doc=""):
  """A traced float field (a leaf a sweep can vmap over)."""
  md = {"static": False, "lo": lo, "hi": hi, "choices": None, "doc": doc}
  return dataclasses.field(default=default, metadata=md)


def field_names(obj_or_cls) -> list[str]:
  return [f.name for f in dataclasses.fields(obj_or_cls)]


def field_doc(cls) -> dict[str, str]:
  return {f.name: f.metadata.get("doc", "") for f in dataclasses.fields(cls)}


def _describe(f) -> str:
  md = f.metadata
  if md.get("choices"):
    return "one of " + ", ".join(map(str, md["choices"]))
  lo, hi = md.get("lo"), md.get("hi")
  if lo is not None and hi is not None:
    return f"in [{lo}, {hi}]"
  if lo is not None:
    return f">= {lo}"
  if hi is not None:
    return f"<= {hi}"
  return "any value"


def coerce(cls, name: str, text: str, prefix: str = ""):
  """Parses `text` into the type of field `name` of `cls` (CLI --set values)."""
  f = {f.name: f for f in dataclasses.fields(cls)}[name]
  kind = _kind(f, cls)
  try:
    if kind is bool:
      low = text.strip().lower()
      if low in ("1", "true", "yes", "on"):
        return True
      if low in ("0", "false", "no", "off"):
        return False
      raise ValueError
    if kind is int:
      v = float(text)
      if not v.is_integer():
        raise ValueError
      return int(v)
    if kind is float:
      return float(text)
    return text
  except ValueError:
    raise ConfigError(
        f"{prefix}{name}: expected {kind.__name__}, got {text!r}") from None


def _kind(f, obj_or_cls):
  t = f.type
  if isinstance(t, str):
    t = {"float": float, "int": int, "bool": bool, "str": str}.get(t.split("|")[0].strip(), None)
  if t in (float, int, bool, str):
    return t
  d = f.default
  if d is not dataclasses.MISSING and type(d) in (float, int, bool, str):
    return type(d)
  return float


def validate(obj, prefix: str = "") -> None:
  """Checks type and range of every field; raises ConfigError naming the first bad one."""
  for f in dataclasses.fields(obj):
    v = getattr(obj, f.name)
    if isinstance(v, jax.Array) or hasattr(v, "shape"):
      continue  # traced / array values are checked by their producer
    md = f.metadata
    name = f"{prefix}{f.name}"
    kind = _kind(f, obj)
    if kind is bool:
      if not isinstance(v, bool):
        raise ConfigError(f"{name}: expected true/false, got {v!r}")
      continue
    if kind in (int, float):
      if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"{name}: expected a number, got {v!r}")
      if kind is int and not float(v).is_integer():
        raise ConfigError(f"{name}: expected an integer, got {v!r}")
      if not math.isfinite(v):
        raise ConfigError(f"{name}={v}: must be finite, {_describe(f)}")
    if md.get("choices") and v not in md["choices"]:
      raise ConfigError(f"{name}={v!r}: must be {_describe(f)}")
    lo, hi = md.get("lo"), md.get("hi")
    if (lo is not None and v < lo) or (hi is not None and v > hi):
      raise ConfigError(f"{name}={v}: must be {_describe(f)}")


def require(cond: bool, msg: str) -> None:
  if not cond:
    raise ConfigError(msg)


def to_dict(obj) -> dict[str, Any]:
  out = {}
  for f in dataclasses.fields(obj):
    v = getattr(obj, f.name)
    out[f.name] = to_dict(v) if dataclasses.is_dataclass(v) else v
  return out
