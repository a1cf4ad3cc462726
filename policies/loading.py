"""Your own controller: `--policy path/to/file.py:NAME` or `--policy package.module:NAME`.

`load(spec)` imports the file (by path, relative to the working directory)
or the module (from sys.path) and takes its attribute NAME, which must be

  * a `policies.base.Policy` instance, or
  * a zero-argument function (or other callable) returning one.

The policy is returned under the exact spelling given (its `name`, as
results report it, is that spelling) and `policies.get` registers it under
that spelling, so the second lookup does not import again (a changed file
is not re-read within one process).

Its parameters are settable with `--set policy.X=...` and sweepable with
`--grid policy.X=...` when `default_params(robot)` returns an instance of an
`mjx_env.struct.dataclass` whose fields are `struct.param(...)` numbers (a
`struct.static(...)` field is settable but not sweepable, as for the
built-ins). A plain `dataclasses.dataclass` is not a JAX pytree, so it is
refused with a one-line error saying to use `mjx_env.struct.dataclass`.

Checks, each raising `ConfigError` with one line before any rollout:
  at load: the file exists, it imports (first line of the exception), NAME
  exists, NAME is (or returns) a Policy; at `default_params`: it runs and
  returns a struct dataclass whose leaves are numbers (bool/int/float or
  numeric arrays); at `Policy.check` (run spec resolution, every sweep
  cell): the same leaf check after --set, then `check_traceable`, an
  abstract trace (`jax.eval_shape`, no compile, no FLOPs) of init and act
  on an abstract Observation of the run's robot: the twist must be shape
  (2,) float32 and the memory act returns must have init's tree structure,
  shapes and dtypes. Built-in policies skip the trace (`Policy.trace_check`
  is set only here). The checks themselves are in policies/checks.py.

`provenance(name)` -> {"source": "file", "path", "attribute", "sha256"} or
{"source": "module", "module", "path", "attribute", "sha256"} (sha256 of the
source file; None for a module without one) for a loaded policy, None for a
built-in.
"""
from __future__ import annotations

import dataclasses
import hashlib
import importlib
import importlib.util
import os
import re
import sys

from mjx_env.struct import ConfigError
from policies.base import Policy
from policies.checks import _first_line, check_params

_PROVENANCE: dict[str, dict] = {}
_MODULE_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*")
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def is_loadable(name) -> bool:
  """Whether `name` has the form SOURCE:NAME this module resolves."""
  if not isinstance(name, str) or ":" not in name or name.startswith("ppo:"):
    return False
  src, _, attr = name.rpartition(":")
  return bool(src.strip()) and bool(attr.strip())


def _sha256(path: str | None) -> str | None:
  if not path or not os.path.isfile(path):
    return None
  with open(path, "rb") as f:
    return hashlib.sha256(f.read()).hexdigest()


def _is_file_spec(src: str) -> bool:
  return src.endswith(".py") or "/" in src or os.sep in src


def _import_file(spelling: str, src: str):
  path = os.path.abspath(os.path.expanduser(src))
  if not os.path.isfile(path):
    raise ConfigError(f"policy={spelling}: no such file {src}")
  digest = _sha256(path)
  modname = "batchnav_user_policy_" + hashlib.sha256(f"{path}\0{digest}".encode()).hexdigest()[:20]
  if modname in sys.modules:
    return sys.modules[modname], path, digest
  spec = importlib.util.spec_from_file_location(modname, path)
  if spec is None or spec.loader is None:
    raise ConfigError(f"policy={spelling}: cannot import {src} (not a Python file)")
  mod = importlib.util.module_from_spec(spec)
  sys.modules[modname] = mod     # dataclasses and pickling look modules up here
  try:
    spec.loader.exec_module(mod)
  except Exception as e:
    del sys.modules[modname]
    raise ConfigError(f"policy={spelling}: cannot import {src} ({_first_line(e)})") from None
  return mod, path, digest


def _import_module(spelling: str, src: str):
  if not _MODULE_NAME.fullmatch(src):
    raise ConfigError(f"policy={spelling}: {src!r} is neither a .py file path nor a module name")
  try:
    mod = importlib.import_module(src)
  except ModuleNotFoundError as e:
    if e.name and src.startswith(e.name) and (src == e.name or src[len(e.name)] == "."):
      raise ConfigError(f"policy={spelling}: no module named {e.name!r} (on sys.path)") from None
    raise ConfigError(f"policy={spelling}: cannot import {src} ({_first_line(e)})") from None
  except Exception as e:
    raise ConfigError(f"policy={spelling}: cannot import {src} ({_first_line(e)})") from None
  path = getattr(mod, "__file__", None)
  return mod, (os.path.abspath(path) if path else None), _sha256(path)


def load(spelling: str) -> Policy:
  """The user's Policy named by `spelling` ("file.py:NAME" or "pkg.mod:NAME"),
  renamed to `spelling` and marked for the abstract trace check."""
  src, _, attr = spelling.rpartition(":")
  src, attr = src.strip(), attr.strip()
  if not _IDENT.fullmatch(attr):
    raise ConfigError(f"policy={spelling}: {attr!r} is not a Python name (expected SOURCE:NAME)")
  if _is_file_spec(src):
    mod, path, digest = _import_file(spelling, src)
    prov = {"source": "file", "path": path, "attribute": attr, "sha256": digest}
  else:
    mod, path, digest = _import_module(spelling, src)
    prov = {"source": "module", "module": src, "path": path, "attribute": attr, "sha256": digest}
  if not hasattr(mod, attr):
    found = [k for k, v in vars(mod).items() if isinstance(v, Policy)]
    hint = f"; Policy objects there: {', '.join(found)}" if found else ""
    raise ConfigError(f"policy={spelling}: {src} has no attribute {attr!r}{hint}")
  obj = getattr(mod, attr)
  if not isinstance(obj, Policy) and callable(obj) and not isinstance(obj, type):
    try:
      obj = obj()
    except Exception as e:
      raise ConfigError(f"policy={spelling}: {attr}() raised ({_first_line(e)})") from None
    if not isinstance(obj, Policy):
      raise ConfigError(f"policy={spelling}: {attr}() returned {type(obj).__name__}, not a "
                        "policies.base.Policy")
  if not isinstance(obj, Policy):
    raise ConfigError(f"policy={spelling}: {attr} is a {type(obj).__name__}, not a policies.base.Policy "
                      "(or a zero-argument function returning one)")
  user_defaults = obj.default_params

  def default_params(robot):
    try:
      p = user_defaults(robot)
    except ConfigError:
      raise
    except Exception as e:
      raise ConfigError(f"policy={spelling}: default_params(robot) raised ({_first_line(e)})") from None
    check_params(p, spelling)
    return p

  pol = dataclasses.replace(obj, name=spelling, default_params=default_params, trace_check=True,
                            source=path)
  _PROVENANCE[spelling] = prov
  return pol


def provenance(name: str) -> dict | None:
  """Where a loaded policy came from (see the module docstring); None for a
  built-in. For a wrapper such as subsumption(x.py:P), the inner policy's."""
  if name in _PROVENANCE:
    return dict(_PROVENANCE[name])
  m = re.fullmatch(r"subsumption\((.+)\)", name.strip()) if isinstance(name, str) else None
  return provenance(m.group(1).strip()) if m else None
