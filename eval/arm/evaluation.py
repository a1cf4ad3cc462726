"""UR10 lab evaluation [002]: IK over random reachable targets, quintic tracking.

Targets are generated as in [002]: target i is H_t = fk(q_gen,i) with
q_gen,i ~ U(lower, upper) per joint (key fold_in(fold_in(seed_key, 0), i)), so
every target is reachable. IK (mjx_env.arm.ik) starts from random
configurations (per-target key fold_in(fold_in(seed_key, 1), i)). Per target:
converged, iterations, position error [m], orientation error [rad], and the
joint-space error to the generating configuration, raw (as [002] computes it,
q_gen - q_sol) and wrapped to (-pi, pi] per joint. A converged solution is on
another branch when its wrapped joint error exceeds `branch_threshold` [rad]
(same pose, different posture: elbow up/down, wrist flip, shoulder left/right);
it is a full-turn twin when only the raw error does (a joint 2 pi away).

Tracking: motion m (m < num_motions) runs from q_start,m = clip(q_gen,m + u,
lower, upper), u ~ U(-motion_range, motion_range) per joint (key
fold_in(fold_in(seed_key, 2), m)), to q_gen,m along the point-to-point quintic
of each duration, simulated in MJX (mjx_env.arm.tracking).

Aggregates: rates with 95% Wilson intervals, means with seeded 95% bootstrap
intervals (eval statistics). Writes summary.json, episodes.parquet (one row per
target) and tracking.parquet (one row per motion and duration), atomically.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import numpy as np

from mjx_env import struct
from mjx_env.struct import ConfigError

P, S = struct.param, struct.static


def _statistics():
  try:
    from eval.stats import statistics
  except ImportError:
    from eval import statistics
  return statistics


def _results():
  try:
    from eval.output import results
  except ImportError:
    from eval import results
  return results


@struct.dataclass
class ArmEvalConfig:
  num_targets: int = S(10000, lo=1, hi=10_000_000, doc="random reachable targets")
  batch_size: int = S(2048, lo=1, hi=1_000_000, doc="targets per compiled IK call")
  branch_threshold: float = P(0.01, lo=1e-6, hi=3.2, doc="wrapped joint error above which a converged solution is "
                                                          "another branch [rad]")
  num_motions: int = S(64, lo=0, hi=100_000, doc="tracked motions per duration (0: no tracking)")
  motion_range: float = P(1.0, lo=0.0, hi=6.3, doc="start = goal + U(-r, r) per joint [rad]")
  settle: float = P(0.5, lo=0.0, hi=60.0, doc="simulated time after the longest duration [s]")

  def check(self, prefix=""):
    struct.validate(self, prefix)


DEFAULT_DURATIONS = (0.5, 1.0, 2.0, 4.0)


def parse_durations(text) -> tuple[float, ...]:
  if text is None:
    return DEFAULT_DURATIONS
  if isinstance(text, str):
    parts = [t for t in text.split(",") if t.strip()]
    if not parts:
      raise ConfigError("--durations: expected a comma list of seconds, e.g. 1,2,4")
    try:
      vals = tuple(float(t) for t in parts)
    except ValueError:
      raise ConfigError(f"--durations={text!r}: expected a comma list of seconds, e.g. 1,2,4") from None
  else:
    vals = tuple(float(t) for t in text)
  for v in vals:
    if not (math.isfinite(v) and v > 0):
      raise ConfigError(f"--durations: {v} must be a finite duration > 0 s")
    if v > 600:
      raise ConfigError(f"--durations: {v} s is beyond the 600 s limit")
  return vals


def parse_sets(sets):
  """--set KEY=VALUE list -> (IKParams, ArmEvalConfig overrides dict, init dict).

  Keys: IKParams fields (damping, restarts, max_iters, tol_position, ...), the
  evaluation's own (branch_threshold, num_motions, motion_range, settle,
  batch_size), and init.<joint name>=<rad> (the first IK start, for every target;
  joints not named start at 0)."""
  from mjx_env.arm import ik, model
  ikf = set(struct.field_names(ik.IKParams))
  evf = set(struct.field_names(ArmEvalConfig)) - {"num_targets"}
  ik_kw, ev_kw, init = {}, {}, {}
  for item in sets or ():
    if "=" not in item:
      raise ConfigError(f"--set {item!r}: expected KEY=VALUE")
    k, v = item.split("=", 1)
    k = k.strip()
    if k.startswith("ik."):
      k = k[3:]
    if k in ikf:
      ik_kw[k] = struct.coerce(ik.IKParams, k, v, "ik.")
    elif k in evf:
      ev_kw[k] = struct.coerce(ArmEvalConfig, k, v)
    elif k.startswith("init."):
      try:
        init[k[5:]] = float(v)
      except ValueError:
        raise ConfigError(f"{k}: expected a number [rad], got {v!r}") from None
    else:
      raise ConfigError(f"--set {k}: unknown key (IK: {', '.join(sorted(ikf))}; eval: "
                        f"{', '.join(sorted(evf))}; init.<joint>)")
  p = ik.IKParams(**ik_kw)
  p.check("ik.")
  ArmEvalConfig(**ev_kw).check()
  q_init = model.joint_vector(init, prefix="init.") if init else None
  return p, ev_kw, q_init


def _wrap(x):
  return (x + np.pi) % (2 * np.pi) - np.pi


def _generating_configs(key, start, count, lower, upper):
  import jax
  import jax.numpy as jnp
  ks = jax.vmap(lambda i: jax.random.fold_in(key, i))(jnp.arange(start, start + count))
  u = jax.vmap(lambda k: jax.random.uniform(k, (6,)))(ks)
  return lower + u * (upper - lower)


_JIT = {}


def _ik_fn():
  import jax
  from mjx_env.arm import ik, kinematics
  if "ik" not in _JIT:
    def run(p, qg, keys, q_init):
      return kinematics.fk(qg), ik.solve(p, kinematics.fk(qg), keys, q_init=q_init)
    _JIT["ik"] = jax.jit(run)
  return _JIT["ik"]


def run_ik(p, cfg: ArmEvalConfig, seed: int, q_init=None, progress=False) -> dict:
  """Per-target columns (numpy) for cfg.num_targets targets."""
  import jax
  import jax.numpy as jnp
  from mjx_env.arm import ik, model
  s = model.spec()
  lower, upper = jnp.asarray(s.lower), jnp.asarray(s.upper)
  root = jax.random.PRNGKey(seed)
  k_tgt, k_ik = jax.random.fold_in(root, 0), jax.random.fold_in(root, 1)
  n, b = cfg.num_targets, min(cfg.batch_size, cfg.num_targets)
  qi = None if q_init is None else jnp.asarray(q_init, jnp.float32)
  cols = {k: [] for k in ("q_gen", "q_sol", "converged", "iterations", "restart", "pos_error", "rot_error")}
  f = _ik_fn()
  for start in range(0, n, b):
    qg = _generating_configs(k_tgt, start, b, lower, upper)          # padded to b: one compile
    keys = ik.target_keys(k_ik, start, b)
    H, r = f(p, qg, keys, qi)
    m = min(b, n - start)
    ik.check_targets(np.asarray(H[:m]), name="generated targets")
    cols["q_gen"].append(np.asarray(qg[:m]))
    cols["q_sol"].append(np.asarray(r.q[:m]))
    for k in ("converged", "iterations", "restart", "pos_error", "rot_error"):
      cols[k].append(np.asarray(getattr(r, k))[:m])
    if progress:
      print(f"  ik: {start + m}/{n} targets", file=sys.stderr)
  out = {k: np.concatenate(v) for k, v in cols.items()}
  dq = out["q_sol"] - out["q_gen"]
  out["joint_error_max"] = np.abs(dq).max(axis=1)
  out["joint_error_wrapped_max"] = np.abs(_wrap(dq)).max(axis=1)
  conv = out["converged"].astype(bool)
  out["other_branch"] = conv & (out["joint_error_wrapped_max"] > cfg.branch_threshold)
  out["full_turn_twin"] = conv & ~out["other_branch"] & (out["joint_error_max"] > cfg.branch_threshold)
  return out


def run_tracking(cfg: ArmEvalConfig, durations, seed: int, q_goal: np.ndarray) -> dict:
  """Per (motion, duration) columns; q_goal (>= num_motions, 6)."""
  import jax
  import jax.numpy as jnp
  from mjx_env.arm import model, tracking, trajectory
  s = model.spec()
  M = min(cfg.num_motions, q_goal.shape[0])
  if M == 0:
    return {}
  k_mot = jax.random.fold_in(jax.random.PRNGKey(seed), 2)
  ks = jax.vmap(lambda i: jax.random.fold_in(k_mot, i))(jnp.arange(M))
  u = jax.vmap(lambda k: jax.random.uniform(k, (6,), minval=-1.0, maxval=1.0))(ks) * cfg.motion_range
  goal = jnp.asarray(q_goal[:M])
  start = jnp.clip(goal + u, s.lower, s.upper)
  D = len(durations)
  dur = jnp.repeat(jnp.asarray(durations, jnp.float32), M)
  tr = trajectory.point_to_point(jnp.tile(start, (D, 1)), jnp.tile(goal, (D, 1)), dur)
  steps = tracking.num_steps(max(durations), cfg.settle, s.dt)
  m = tracking.put_model()
  key = ("track", steps, M * D)
  if key not in _JIT:
    _JIT[key] = jax.jit(lambda tr: tracking.track_batch(m, tr, steps))
  r = _JIT[key](tr)
  out = {k: np.asarray(getattr(r, k)) for k in ("joint_error_max", "joint_error_rms", "ee_error_max",
                                                "final_joint_error", "final_ee_error", "rate_limited")}
  out["duration"] = np.asarray(dur)
  out["motion"] = np.tile(np.arange(M), D)
  out["peak_speed_ratio"] = np.asarray(
      (15.0 / 8.0) * jnp.max(jnp.abs(jnp.tile(goal - start, (D, 1))) / dur[:, None] / s.max_velocity, axis=1))
  return out


def _mean(x, seed):
  return _statistics().bootstrap_mean_ci(np.asarray(x, np.float64), seed=seed)


def summarize_ik(cols: dict, seed: int) -> dict:
  st = _statistics()
  n = len(cols["converged"])
  conv = cols["converged"].astype(bool)
  nc = int(conv.sum())
  nan_unless = lambda x: np.where(conv, x, np.nan)
  return {
      "num_targets": n,
      "success": st.rate_summary(nc, n),
      "iterations": _mean(cols["iterations"], seed),
      "iterations_converged": _mean(nan_unless(cols["iterations"]), seed),
      "pos_error_m": _mean(nan_unless(cols["pos_error"]), seed),
      "rot_error_rad": _mean(nan_unless(cols["rot_error"]), seed),
      "pos_error_max_m": float(cols["pos_error"][conv].max()) if nc else None,
      "rot_error_max_rad": float(cols["rot_error"][conv].max()) if nc else None,
      "failed_pos_error_m": _mean(np.where(conv, np.nan, cols["pos_error"]), seed),
      "other_branch": st.rate_summary(int(cols["other_branch"].sum()), nc),
      "full_turn_twin": st.rate_summary(int(cols["full_turn_twin"].sum()), nc),
      "all_finite": bool(all(np.all(np.isfinite(cols[k])) for k in ("q_sol", "pos_error", "rot_error"))),
  }


def summarize_tracking(cols: dict, durations, seed: int) -> list:
  st = _statistics()
  rows = []
  for d in durations:
    sel = np.isclose(cols["duration"], d)
    n = int(sel.sum())
    rows.append({
        "duration_s": float(d), "motions": n,
        "joint_error_max_rad": _mean(cols["joint_error_max"][sel], seed),
        "joint_error_rms_rad": _mean(cols["joint_error_rms"][sel], seed),
        "ee_error_max_m": _mean(cols["ee_error_max"][sel], seed),
        "final_ee_error_m": _mean(cols["final_ee_error"][sel], seed),
        "rate_limited": st.rate_summary(int(cols["rate_limited"][sel].sum()), n),
    })
  return rows


def evaluate(p, cfg: ArmEvalConfig, durations, seed: int, q_init=None, progress=False) -> tuple[dict, dict, dict]:
  """Runs IK and tracking; returns (summary, per-target columns, tracking columns)."""
  from mjx_env.arm import model
  t0 = time.perf_counter()
  cols = run_ik(p, cfg, seed, q_init, progress)
  t_ik = time.perf_counter() - t0
  t1 = time.perf_counter()
  trk = run_tracking(cfg, durations, seed, cols["q_gen"]) if cfg.num_motions > 0 else {}
  t_tr = time.perf_counter() - t1
  summary = {
      "kind": "arm", "robot": "ur10", "asset": model.ASSET, "seed": int(seed),
      "config": {"ik": struct.to_dict(p), "eval": struct.to_dict(cfg), "durations_s": list(durations),
                 "q_init": None if q_init is None else [float(x) for x in q_init]},
      "ik": summarize_ik(cols, seed),
      "tracking": summarize_tracking(trk, durations, seed) if trk else [],
      "timing": {"ik_wall_s": t_ik, "tracking_wall_s": t_tr},
      "versions": _results().versions(),
  }
  return summary, cols, trk


def episode_columns(cols: dict) -> dict:
  out = {"target": np.arange(len(cols["converged"]))}
  from mjx_env.arm import model
  for j, name in enumerate(model.JOINT_NAMES):
    out[f"q_gen_{name}"] = cols["q_gen"][:, j]
  for j, name in enumerate(model.JOINT_NAMES):
    out[f"q_sol_{name}"] = cols["q_sol"][:, j]
  for k in ("converged", "iterations", "restart", "pos_error", "rot_error", "joint_error_max",
            "joint_error_wrapped_max", "other_branch", "full_turn_twin"):
    out[k] = cols[k]
  return out


def sweep(dampings, restarts, cfg: ArmEvalConfig, seed: int, base=None, q_init=None) -> list[dict]:
  """IK summaries over damping x restarts on the same targets (no tracking).

  Each cell replaces `damping` and `restarts` of `base` (default IKParams());
  one compile per restart count."""
  from mjx_env.arm import ik
  base = base or ik.IKParams()
  rows = []
  for r in restarts:
    for dmp in dampings:
      p = base.replace(damping=float(dmp), restarts=int(r))
      p.check("ik.")
      t0 = time.perf_counter()
      cols = run_ik(p, cfg, seed, q_init)
      rows.append({"damping": float(dmp), "restarts": int(r), "wall_s": time.perf_counter() - t0,
                   **summarize_ik(cols, seed)})
  return rows


def _fmt_ci(m, scale=1.0, prec=3):
  if m is None or m.get("mean") is None:
    return "-"
  lo, hi = m["ci95"]
  return f"{m['mean'] * scale:.{prec}g} [{lo * scale:.{prec}g}, {hi * scale:.{prec}g}]"


def _fmt_rate(r):
  if r["rate"] is None:
    return "-"
  return f"{100 * r['rate']:.2f}% [{100 * r['ci95'][0]:.2f}, {100 * r['ci95'][1]:.2f}] ({r['count']})"


def format_ik(s: dict) -> str:
  lines = [f"targets {s['num_targets']}",
           f"success            {_fmt_rate(s['success'])}",
           f"iterations (all)   {_fmt_ci(s['iterations'])}",
           f"iterations (conv.) {_fmt_ci(s['iterations_converged'])}",
           f"pos error [mm]     {_fmt_ci(s['pos_error_m'], 1e3)}  max {1e3 * (s['pos_error_max_m'] or float('nan')):.3g}",
           f"rot error [mrad]   {_fmt_ci(s['rot_error_rad'], 1e3)}  max {1e3 * (s['rot_error_max_rad'] or float('nan')):.3g}",
           f"other branch       {_fmt_rate(s['other_branch'])} of converged",
           f"full-turn twin     {_fmt_rate(s['full_turn_twin'])} of converged"]
  return "\n".join(lines)


def format_tracking(rows) -> str:
  out = ["duration [s] | joint err max [mrad] | joint err RMS [mrad] | ee err max [mm] | final ee err [mm] | rate-limited"]
  for r in rows:
    out.append(f"{r['duration_s']:g} | {_fmt_ci(r['joint_error_max_rad'], 1e3)} | {_fmt_ci(r['joint_error_rms_rad'], 1e3)} | "
               f"{_fmt_ci(r['ee_error_max_m'], 1e3)} | {_fmt_ci(r['final_ee_error_m'], 1e3)} | {_fmt_rate(r['rate_limited'])}")
  return "\n".join(out)


def format_sweep(rows) -> str:
  out = ["restarts | damping | success [95% CI] | iterations | pos err [mm] | rot err [mrad] | other branch | wall [s]"]
  for r in rows:
    out.append(f"{r['restarts']} | {r['damping']:g} | {_fmt_rate(r['success'])} | {_fmt_ci(r['iterations'])} | "
               f"{_fmt_ci(r['pos_error_m'], 1e3)} | {_fmt_ci(r['rot_error_rad'], 1e3)} | "
               f"{_fmt_rate(r['other_branch'])} | {r['wall_s']:.1f}")
  return "\n".join(out)


def _floats(text, name):
  try:
    vals = [float(t) for t in text.split(",") if t.strip()]
  except ValueError:
    raise ConfigError(f"{name}={text!r}: expected a comma list of numbers") from None
  if not vals:
    raise ConfigError(f"{name}: empty list")
  return vals


def _add_arguments(p):
  p.add_argument("--num-targets", type=int, default=10000, help="random reachable targets (default 10000)")
  p.add_argument("--seed", type=int, default=0, help="random seed of the targets (default 0)")
  p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                 help="IK parameter (damping, restarts, max_iters, tol_position, ...), eval setting "
                      "(branch_threshold, num_motions, motion_range, settle, batch_size) or init.<joint> (repeatable)")
  p.add_argument("--durations", default=None, help="comma list of quintic durations [s] (default 0.5,1,2,4)")
  p.add_argument("--sweep-damping", default=None, help="comma list: also sweep damping (x --sweep-restarts)")
  p.add_argument("--sweep-restarts", default=None, help="comma list of restart counts for the sweep")
  p.add_argument("--sweep-targets", type=int, default=None, help="targets per sweep cell (default --num-targets; "
                 "the first ones of the same target sequence)")
  p.add_argument("--out", default="results/arm", help="results directory")
  p.add_argument("--quiet", action="store_true", help="no progress output")


def add_arm_parser(subparsers):
  """Adds the `arm` subcommand to an argparse subparsers object; returns it."""
  p = subparsers.add_parser("arm", help="UR10 lab [002]: batched IK on random reachable targets, quintic tracking")
  _add_arguments(p)
  return p


def cmd_arm(a) -> int:
  """Runs the `arm` subcommand (parsed args `a`); bad input raises ConfigError first."""
  p, ev_kw, q_init = parse_sets(a.sets)
  if a.num_targets < 1:
    raise ConfigError(f"--num-targets={a.num_targets}: must be >= 1")
  cfg = ArmEvalConfig(num_targets=a.num_targets, **ev_kw)
  cfg.check()
  durations = parse_durations(a.durations)
  sweep_d = sweep_r = None
  if a.sweep_damping is not None or a.sweep_restarts is not None:
    sweep_d = _floats(a.sweep_damping, "--sweep-damping") if a.sweep_damping else [p.damping]
    sweep_r = [int(x) for x in _floats(a.sweep_restarts, "--sweep-restarts")] if a.sweep_restarts else [p.restarts]
    for dv in sweep_d:
      p.replace(damping=dv).check("--sweep-damping: ik.")
    for rv in sweep_r:
      p.replace(restarts=rv).check("--sweep-restarts: ik.")
  sweep_n = cfg.num_targets if a.sweep_targets is None else a.sweep_targets
  if sweep_n < 1:
    raise ConfigError(f"--sweep-targets={sweep_n}: must be >= 1")
  res = _results()
  out = res.prepare_out_dir(a.out)
  if not a.quiet:
    print(f"batchnav arm: UR10, {cfg.num_targets} targets, seed {a.seed}, durations {list(durations)}",
          file=sys.stderr)
  summary, cols, trk = evaluate(p, cfg, durations, a.seed, q_init, progress=not a.quiet)
  if sweep_d is not None:
    summary["sweep"] = sweep(sweep_d, sweep_r, cfg.replace(num_targets=sweep_n), a.seed, base=p, q_init=q_init)
    summary["sweep_targets"] = sweep_n
  res.write_parquet(os.path.join(out, "episodes.parquet"), episode_columns(cols))
  if trk:
    res.write_parquet(os.path.join(out, "tracking.parquet"), trk)
  res.write_json(os.path.join(out, "summary.json"), summary)
  print(f"UR10 IK, N = {cfg.num_targets}, seed {a.seed}, damping {p.damping:g}, restarts {p.restarts}, "
        f"max_iters {p.max_iters}, {'LM' if p.adaptive else 'DLS'}")
  print(format_ik(summary["ik"]))
  if summary["tracking"]:
    print(f"\nquintic tracking in MJX, {cfg.num_motions} motions per duration")
    print(format_tracking(summary["tracking"]))
  if "sweep" in summary:
    print(f"\nsweep (the first {summary['sweep_targets']} targets)")
    print(format_sweep(summary["sweep"]))
  t = summary["timing"]
  print(f"\nIK {t['ik_wall_s']:.1f} s, tracking {t['tracking_wall_s']:.1f} s (incl. compile) on "
        f"{summary['versions']['device']}; results: {out}/summary.json, {out}/episodes.parquet")
  return 0


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(prog="python -m eval.arm.evaluation", description=__doc__.splitlines()[0])
  _add_arguments(ap)
  a = ap.parse_args(argv)
  try:
    return cmd_arm(a)
  except ConfigError as e:
    sys.stderr.write(f"batchnav arm: error: {e}\n")
    return 2


if __name__ == "__main__":
  raise SystemExit(main())
