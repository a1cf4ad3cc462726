"""Results files, written atomically: summary.json and episodes.parquet.

Every write goes to a temporary file in the target directory, is fsynced, and
renamed over the target (then the directory is fsynced), so a reader or a
killed process never sees a partial file.
"""
from __future__ import annotations

import json
import math
import os
import platform
import tempfile
from importlib import metadata

import numpy as np

PACKAGES = ("batchnav", "jax", "jaxlib", "mujoco", "mujoco-mjx", "brax", "numpy", "pyarrow")


def package_versions() -> dict:
  """PACKAGES' installed versions (None where one is not installed), from
  their metadata: nothing is imported."""
  out = {}
  for p in PACKAGES:
    try:
      out[p] = metadata.version(p)
    except metadata.PackageNotFoundError:
      out[p] = None
  return out


def versions() -> dict:
  import jax
  out = package_versions()
  out["python"] = platform.python_version()
  out["platform"] = platform.platform()
  dev = jax.devices()[0]
  out["device"] = f"{dev.platform}:{getattr(dev, 'device_kind', '')}"
  out["jax_prng_impl"] = str(jax.config.jax_default_prng_impl)
  out["jax_enable_x64"] = bool(jax.config.jax_enable_x64)
  out["jax_threefry_partitionable"] = bool(jax.config.jax_threefry_partitionable)
  from mjx_env import cpu_threefry   # how the hash was compiled on CPU (the same bits either way)
  out["cpu_threefry"] = cpu_threefry.installed()
  return out


# The versions a resumed run must share with the run it continues (sweep,
# leaderboard): those that can change a result.
RESUME_VERSION_KEYS = ("batchnav", "jax", "jaxlib", "mujoco", "mujoco-mjx", "brax", "numpy",
                       "jax_prng_impl", "device")


def resume_versions() -> dict:
  """versions() restricted to RESUME_VERSION_KEYS."""
  v = versions()
  return {k: v[k] for k in RESUME_VERSION_KEYS}


def _fsync_dir(d: str) -> None:
  try:
    fd = os.open(d, os.O_RDONLY)
  except OSError:
    return
  try:
    os.fsync(fd)
  finally:
    os.close(fd)


def atomic_write(path: str, write) -> None:
  """Calls write(tmp_path), then fsync + rename onto path."""
  d = os.path.dirname(os.path.abspath(path)) or "."
  fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", suffix=".tmp", dir=d)
  os.close(fd)
  umask = os.umask(0)
  os.umask(umask)
  try:
    os.chmod(tmp, 0o666 & ~umask)
    write(tmp)
    with open(tmp, "rb+") as f:
      os.fsync(f.fileno())
    os.replace(tmp, path)
    _fsync_dir(d)
  except BaseException:
    if os.path.exists(tmp):
      os.unlink(tmp)
    raise


def jsonable(x):
  """x with numpy scalars and arrays as Python values and non-finite floats as None (JSON null)."""
  if isinstance(x, dict):
    return {str(k): jsonable(v) for k, v in x.items()}
  if isinstance(x, (list, tuple)):
    return [jsonable(v) for v in x]
  if isinstance(x, np.ndarray):
    return jsonable(x.tolist())
  if isinstance(x, (np.floating, float)):
    v = float(x)
    return v if math.isfinite(v) else None
  if isinstance(x, (np.integer,)):
    return int(x)
  if isinstance(x, np.bool_):
    return bool(x)
  return x


def write_text(path: str, text: str) -> None:
  def w(tmp):
    with open(tmp, "w") as f:
      f.write(text)
  atomic_write(path, w)


def write_png(path: str, fig, dpi: int = 110) -> str:
  """A matplotlib figure as a PNG, atomically; the figure is closed."""
  import matplotlib.pyplot as plt

  def w(tmp):
    with open(tmp, "wb") as f:
      fig.savefig(f, format="png", dpi=dpi)
  try:
    atomic_write(path, w)
  finally:
    plt.close(fig)
  return path


def write_json(path: str, obj) -> None:
  write_text(path, json.dumps(jsonable(obj), indent=2, sort_keys=False, allow_nan=False) + "\n")


def read_json(path: str):
  """A results JSON file; a missing, empty, truncated or non-JSON file is a
  ConfigError naming it."""
  from mjx_env.struct import ConfigError
  try:
    with open(path) as f:
      return json.load(f)
  except FileNotFoundError:
    raise ConfigError(f"{path}: no such file") from None
  except (json.JSONDecodeError, UnicodeDecodeError) as e:
    raise ConfigError(f"{path}: not a complete JSON file ({e.__class__.__name__}: {e}); "
                      "was it cut short?") from None


def write_parquet(path: str, columns: dict, metadata: dict | None = None) -> None:
  """Columns as a parquet table; `metadata` (JSON-able) goes into the schema's
  key-value metadata under b"batchnav", so a file read on its own (or
  concatenated with others) still says which run it holds."""
  import pyarrow as pa
  import pyarrow.parquet as pq
  table = pa.table({k: np.asarray(v) for k, v in columns.items()})
  if metadata is not None:
    table = table.replace_schema_metadata({b"batchnav": json.dumps(jsonable(metadata), sort_keys=True)})
  atomic_write(path, lambda tmp: pq.write_table(table, tmp))


def read_parquet(path: str) -> dict:
  """{column: numpy array}; a missing, empty or truncated file is a
  ConfigError naming it."""
  import pyarrow as pa
  import pyarrow.parquet as pq
  from mjx_env.struct import ConfigError
  if not os.path.isfile(path):
    raise ConfigError(f"{path}: no such file")
  try:
    t = pq.read_table(path)
  except (pa.ArrowException, OSError) as e:
    raise ConfigError(f"{path}: not a complete parquet file ({str(e).splitlines()[0]}); "
                      "was it cut short?") from None
  return {k: t.column(k).to_numpy(zero_copy_only=False) for k in t.column_names}


def parquet_metadata(path: str) -> dict | None:
  """The run identity write_parquet stored in a file, or None."""
  import pyarrow.parquet as pq
  meta = pq.read_schema(path).metadata or {}
  return json.loads(meta[b"batchnav"]) if b"batchnav" in meta else None


# What a run writes into its results directory (and --overwrite clears).
RUN_FILES = ("run.json", "summary.json", "episodes.parquet", "trajectories.npz", "outcomes.png",
             "trajectories.png", "episodes.gif", "sweep.json", "sweep.parquet", "sweep_manifest.json",
             "report.html", "leaderboard.json", "leaderboard.md", "leaderboard_manifest.json",
             "tune.json", "tune_manifest.json", "es_state.npz", "progress.csv", "progress.json",
             "tuning.png")
RUN_DIRS = ("cells", "entries", "held_out")
RUN_GLOBS = ("sweep_*.png",)


def run_identity(kind: str, **fields) -> dict:
  """What makes two runs the same run: the verb and everything that decides
  its results (names, seed, counts, the full configs)."""
  return jsonable({"kind": kind, **fields})


def _run_files(path: str) -> list[str]:
  import glob
  found = [f for f in RUN_FILES + RUN_DIRS if os.path.exists(os.path.join(path, f))]
  for g in RUN_GLOBS:
    found += [os.path.basename(f) for f in glob.glob(os.path.join(path, g))]
  return found


def prepare_out_dir(path: str, identity: dict | None = None, overwrite: bool = False) -> str:
  """Creates the output directory; a path that exists as a file is a ConfigError.

  With `identity` (run_identity), the directory never mixes runs: if it holds
  the files of another run (its run.json differs, or it has results but no
  run.json) that is a ConfigError, unless `overwrite`, which first deletes
  what a run writes (RUN_FILES, RUN_DIRS) and nothing else. The same run
  again (an identical command) may write over its own files. run.json is
  written before anything else."""
  import shutil
  from mjx_env.struct import ConfigError
  if os.path.exists(path) and not os.path.isdir(path):
    raise ConfigError(f"--out {path}: exists and is not a directory")
  try:
    os.makedirs(path, exist_ok=True)
  except OSError as e:
    raise ConfigError(f"--out {path}: cannot create directory ({e.strerror})") from None
  if not os.access(path, os.W_OK):
    raise ConfigError(f"--out {path}: directory is not writable")
  if identity is None:
    return path
  old_path = os.path.join(path, "run.json")
  found = _run_files(path)
  if found:
    try:
      old = read_json(old_path) if os.path.isfile(old_path) else None
    except ConfigError:
      old = None
    same = old == jsonable(identity)
    if not same and not overwrite:
      what = (f"another run ({old.get('kind')} of {old.get('policy')} on {old.get('scenario')})"
              if isinstance(old, dict) else f"results of an unknown run ({', '.join(sorted(found)[:3])})")
      raise ConfigError(f"--out {path}: holds {what}; use a new --out, or --overwrite to replace it")
    if not same:
      for f in found:
        full = os.path.join(path, f)
        shutil.rmtree(full) if os.path.isdir(full) else os.unlink(full)
  write_json(old_path, identity)
  return path
