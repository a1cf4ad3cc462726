"""The `batchnav` command line: evaluate, sweep, compare, tune and benchmark navigation controllers.

Subcommands: eval, sweep, bench, compare, export, keys, plot, train, arm,
leaderboard, report, tune.

Bad input (unknown names or keys, values out of range, unusable paths) is
reported as one line naming the field, with exit status 2, before anything
compiles.
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys

from eval import launch

# Nothing of batchnav's beyond eval/launch.py is imported here at module level: `batchnav` (entry)
# starts the device before the heavy imports (MuJoCo, MJX, brax), which the commands make.

EXIT_USAGE = 2
EXIT_INTERRUPTED = 130      # 128 + SIGINT, as a shell reports a Ctrl-C
RESUMABLE = ("sweep", "leaderboard", "tune")   # written cell by cell / generation by generation


class _Parser(argparse.ArgumentParser):
  def error(self, message):  # one line, exit 2
    sys.stderr.write(f"batchnav: error: {message}\n")
    raise SystemExit(EXIT_USAGE)


SEED_HELP = ("the run's random seed, 0 .. 2**32-1: episode i's world, noise and outcome come from "
             "fold_in(PRNGKey(seed), i) alone (default 0)")


def _config_error(message: str) -> Exception:
  from mjx_env.struct import ConfigError
  return ConfigError(message)


def _names():
  import policies
  from mjx_env import robots, scenarios
  return ", ".join(scenarios.SCENARIOS), ", ".join(policies.names()), ", ".join(robots.ROBOTS)


def _common(p, scenario=True, policy=True, overwrite=True):
  sc, pol, rob = _names()
  if scenario:
    p.add_argument("--scenario", default="clutter", help=f"scenario: {sc} (default clutter)")
  if policy:
    p.add_argument("--policy", default="state_machine",
                   help=f"controller: {pol}; subsumption(NAME); ppo:DIR; FILE.py:NAME or "
                        "package.module:NAME (default state_machine)")
  p.add_argument("--robot", default=None, help=f"robot preset: {rob} (default: the scenario's, else "
                                               "turtlebot3_burger)")
  p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                 help="override a scenario./env./policy. field (repeatable); list them with "
                      "`batchnav keys --scenario S --policy P`")
  p.add_argument("--seed", type=int, default=0, help=SEED_HELP)
  p.add_argument("--quiet", action="store_true", help="no progress output")
  if overwrite:
    p.add_argument("--overwrite", action="store_true",
                   help="replace the results of another run in --out (default: refuse)")


def _distributed(p):
  """--coordinator, --num-processes, --process-id, --distributed, ...: one
  command over several processes (eval/pipeline/distributed.py)."""
  from eval.pipeline import distributed
  distributed.add_arguments(p)


class _Version(argparse.Action):
  """--version: batchnav's version and the pinned packages its results depend on
  (read from the installed metadata: nothing imports JAX)."""

  def __init__(self, option_strings, dest, **kw):
    super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kw)

  def __call__(self, parser, namespace, values, option_string=None):
    import platform
    from eval.output.results import package_versions
    v = {p: x or "not installed" for p, x in package_versions().items()}
    deps = ", ".join(f"{p} {x}" for p, x in v.items() if p != "batchnav")
    print(f"batchnav {v['batchnav']} ({deps}; Python {platform.python_version()})")
    parser.exit()


def _parser() -> argparse.ArgumentParser:
  ap = _Parser(prog="batchnav", description=__doc__.split("\n\n")[0].replace("\n", " "))
  ap.add_argument("--version", action=_Version, help="print batchnav's version and its pinned packages' and exit")
  sub = ap.add_subparsers(dest="cmd", required=True, parser_class=_Parser)

  p = sub.add_parser("eval", help="evaluate one controller on one scenario")
  _common(p)
  p.add_argument("--num-episodes", type=int, default=200, help="episodes to run (default 200)")
  p.add_argument("--batch-size", type=int, default=None,
                 help="worlds per compiled batch (default: all episodes, up to 4096 on CPU; on a GPU as "
                      "many as half its memory holds, measured on the compiled program)")
  p.add_argument("--out", default="results/eval", help="results directory")
  p.add_argument("--no-plots", action="store_true", help="skip trajectory plots and the GIF")
  p.add_argument("--save-trajectories", action="store_true",
                 help="also write trajectories.npz: every episode's pose, command and done flag at the "
                      "control rate")
  _distributed(p)

  p = sub.add_parser("sweep", help="a parameter grid on common worlds, one compiled program, resumable")
  _common(p)
  p.add_argument("--grid", action="append", default=[], metavar="KEY=LO:HI:N|KEY=V1,V2",
                 help="a grid axis (repeatable)")
  p.add_argument("--num-episodes", type=int, default=100,
                 help="episodes per grid cell, the same worlds in every cell (default 100)")
  p.add_argument("--out", default="results/sweep",
                 help="results directory; the same command run again resumes a stopped sweep from the cells it wrote")
  p.add_argument("--max-worlds", type=int, default=None,
                 help="worlds per compiled call (default 4096 on CPU, 131072 on GPU)")
  p.add_argument("--no-plots", action="store_true", help="skip the sweep's plots")
  _distributed(p)

  p = sub.add_parser("bench", help="throughput by batch size and backend, with a C MuJoCo baseline")
  p.add_argument("--workload", default="clutter-24", choices=("clutter-24",),
                 help="the timed worlds: clutter with 24 obstacle slots (default)")
  p.add_argument("--backends", default="mjx,planar", help="comma list of backends to time (default mjx,planar)")
  p.add_argument("--batch-sizes", default=None, help="comma list, or none for no rollout rows "
                 "(default: 64,256 on CPU; 1024..131072 on GPU)")
  p.add_argument("--lidar-batches", default=None, help="comma list of lidar-only batch sizes, or none")
  p.add_argument("--baseline-episodes", type=int, default=None, help="C MuJoCo episodes (0: skip)")
  p.add_argument("--baseline-steps", type=int, default=100, help="control steps per baseline episode")
  p.add_argument("--time-limit", type=float, default=None, help="episode limit [s] (default 60)")
  p.add_argument("--devices", default=None,
                 help="comma list of device counts for a scaling run (e.g. 1,2,4,8); batch sizes are "
                      "then per device")
  p.add_argument("--drive", default="kinematic", choices=("kinematic", "wheeled"),
                 help="wheeled: MJX backend only; the baseline is C MuJoCo on the wheeled model")
  p.add_argument("--lidar-chunks", default="0", help="comma list of lidar chunk sizes (0: dense)")
  p.add_argument("--barn-lidar", action="store_true", help="also time the lidar on barn worlds (Jackal)")
  p.add_argument("--e2e-episodes", type=int, default=0,
                 help="also time `batchnav eval --num-episodes N` end to end, cold and warm cache (0: skip)")
  p.add_argument("--baseline-runs", type=int, default=1, help="C MuJoCo timings; the median is reported")
  p.add_argument("--baseline-min-seconds", type=float, default=0.0,
                 help="scale the C MuJoCo episodes up until one timing lasts this long")
  p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                 help="override a field of the workload's rollout and end-to-end rows (repeatable), "
                      "e.g. env.physics_dt=0.05")
  p.add_argument("--out", default="results/bench/bench.json", help="the JSON file to write (a file, not a directory)")
  p.add_argument("--quiet", action="store_true", help="no progress output")

  p = sub.add_parser("compare", help="paired comparison of two results directories (same worlds)")
  p.add_argument("dir_a", help="a results directory (batchnav eval --out): the first of the pair")
  p.add_argument("dir_b", help="a results directory of the same worlds: the second of the pair")
  p.add_argument("--out", default=None, help="also write the comparison as JSON here")
  p.add_argument("--allow-different", action="store_true",
                 help="compare runs whose outcome-changing settings differ (they are listed)")
  p.add_argument("--quiet", action="store_true", help="no table on the terminal")

  p = sub.add_parser("export", help="write one episode's world as MJCF, with its initial scan")
  _common(p, policy=False)
  p.add_argument("--episode", type=int, default=0, help="the episode index whose world to write, "
                                                        "0 .. 2**32-1 (default 0)")
  p.add_argument("--out", default="results/export", help="directory for world.xml and scan.json")

  p = sub.add_parser("keys", help="list the --set keys of a scenario, the environment and a controller")
  _common(p, overwrite=False)

  p = sub.add_parser("plot", help="(re)draw the plots of a results or sweep directory")
  p.add_argument("dir", help="a results or sweep directory")
  p.add_argument("--episodes", type=int, default=12, help="trajectories to draw")
  p.add_argument("--quiet", action="store_true", help="no list of the files written")
  from eval.train import ppo as train_ppo
  train_ppo.add_train_parser(sub)
  from eval.arm import evaluation as arm_evaluation
  arm_evaluation.add_arm_parser(sub)
  from eval.experiments.leaderboard import add_leaderboard_parser
  from eval.output.report import add_report_parser
  add_leaderboard_parser(sub)
  add_report_parser(sub)
  from eval.tune.command import add_tune_parser
  add_tune_parser(sub)
  return ap


def _cmd_leaderboard(a) -> int:
  from eval.experiments import leaderboard
  return leaderboard.cmd_leaderboard(a)


def _cmd_tune(a) -> int:
  from eval.tune.command import cmd_tune
  return cmd_tune(a)


def _cmd_report(a) -> int:
  from eval.output import report
  return report.cmd_report(a)


def _cmd_arm(a) -> int:
  from eval.arm import evaluation as arm_evaluation
  return arm_evaluation.cmd_arm(a)


def _cmd_train(a) -> int:
  from eval.train import ppo as train_ppo
  return train_ppo.cmd_train(a)


def _import_quietly(*names: str) -> None:
  """importlib.import_module of each name ahead of its use, in a background
  thread; an error is left for the import where it is used to raise."""
  for name in names:
    try:
      importlib.import_module(name)
    except Exception:   # noqa: BLE001
      pass


def _cmd_eval(a) -> int:
  from eval.output import results
  from eval.pipeline import evaluation
  from eval.pipeline import spec as config_lib
  from eval.stats import metrics
  spec = config_lib.resolve(a.scenario, a.policy, a.robot, a.sets)
  config_lib.check_run_size(a.num_episodes, a.batch_size, flags=True)
  config_lib.check_seed(a.seed)
  config_lib.check_episodes(0, a.num_episodes)
  out = a.out
  from eval.pipeline import distributed
  distributed.coordinator_first(lambda: results.prepare_out_dir(
      out, evaluation.run_identity(spec, a.seed, a.num_episodes), a.overwrite))
  lead = distributed.is_coordinator()   # process 0 writes and prints; the others only compute
  if not a.quiet and lead:
    print(f"batchnav eval: {spec.policy} on {spec.scenario} ({spec.robot}), "
          f"{a.num_episodes} episodes, seed {a.seed}", file=sys.stderr)
  if lead:   # matplotlib and pyarrow (0.6 s and 0.2 s on 2 CPU cores) import while the rollout runs
    import threading
    threading.Thread(target=_import_quietly, args=("eval.output.result_plots", "pyarrow.parquet"),
                     name="batchnav-import-plots", daemon=True).start()
  r = evaluation.evaluate(spec=spec, num_episodes=a.num_episodes, seed=a.seed,
                          batch_size=a.batch_size, progress=_progress(a),
                          figures=0 if a.no_plots or not lead else evaluation.FIGURE_EPISODES)
  launch.marks.mark("evaluated_at_s")
  if not lead:
    return 0
  from eval.output import result_plots as plotting
  import concurrent.futures
  with concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="batchnav-write") as pool:
    saved = pool.submit(r.save, out, overwrite=a.overwrite)   # written while the table prints and the figures draw
    for w in r.summary["warnings"]:
      print(f"batchnav: warning: {w}", file=sys.stderr)
    t = r.summary["timing"]
    print(f"{spec.policy} on {spec.scenario} ({spec.robot}), N = {a.num_episodes}, seed {a.seed}")
    print(metrics.format_table(r.summary))
    print(f"\n{a.num_episodes} episodes in {t['wall_s']:.1f} s (first batch incl. compile "
          f"{t['first_batch_s']:.1f} s): {t['episodes_per_s']:.2f} episodes/s, "
          f"{t['control_steps_per_s']:.0f} control steps/s on {r.summary['versions']['device']}")
    paths = plotting.plot_results(out, r.summary, r.episodes, trajectories=not a.no_plots,
                                  figures=r.figures)
    saved.result()
  launch.marks.mark("written_at_s")
  if a.save_trajectories:
    from eval.output import trajectories
    print(f"wrote {trajectories.save(out, r)}", file=sys.stderr)
  print(f"results: {out}/summary.json, {out}/episodes.parquet" +
        "".join(f", {os.path.relpath(p, out)}" for p in paths))
  return 0


def _cmd_export(a) -> int:
  from eval.pipeline import spec as config_lib
  from eval.output import export
  from eval.output import results
  spec = config_lib.resolve(a.scenario, "state_machine", a.robot, a.sets)
  config_lib.check_seed(a.seed)
  config_lib.check_episodes(a.episode, 1, flag="--episode")
  ident = results.run_identity("export", scenario=spec.scenario, robot=spec.robot, seed=a.seed,
                               episode=a.episode, config=spec.to_dict())
  out = results.prepare_out_dir(a.out, ident, a.overwrite)
  w, s = export.export(spec, a.seed, a.episode, out)
  if not a.quiet:
    print(f"wrote {w} and {s}")
  return 0


def _cmd_keys(a) -> int:
  from eval.pipeline import spec as config_lib
  spec = config_lib.resolve(a.scenario, a.policy, a.robot, a.sets)
  print(config_lib.describe_keys(spec))
  return 0


def _progress(a) -> bool:
  """Progress bars only where a person watches (stderr is a terminal)."""
  return not a.quiet and sys.stderr.isatty()


def _cmd_plot(a) -> int:
  from eval.output import result_plots as plotting
  from eval.output import results
  if a.episodes < 1:
    raise _config_error(f"--episodes={a.episodes}: must be >= 1")
  if not os.path.isdir(a.dir):
    raise _config_error(f"plot {a.dir}: no such directory")
  if os.path.isfile(os.path.join(a.dir, "sweep.json")):
    for p in plotting.plot_sweep(a.dir, results.read_json(os.path.join(a.dir, "sweep.json"))):
      print(f"wrote {p}")
    return 0
  path = os.path.join(a.dir, "summary.json")
  if not os.path.isfile(path):
    raise _config_error(f"plot {a.dir}: no summary.json there")
  summary = results.read_json(path)
  episodes = results.read_parquet(os.path.join(a.dir, "episodes.parquet"))
  for p in plotting.plot_results(a.dir, summary, episodes, trajectories=True, num=a.episodes):
    print(f"wrote {p}")
  return 0


def _cmd_sweep(a) -> int:
  from eval.output import results
  from eval.pipeline import sweep
  from eval.pipeline import spec as config_lib
  sw = sweep.build(a.scenario, a.policy, a.robot, a.sets, a.grid)
  config_lib.check_run_size(a.num_episodes, flags=True)
  config_lib.check_seed(a.seed)
  config_lib.check_episodes(0, a.num_episodes)
  if a.max_worlds is not None and a.max_worlds < 1:
    raise _config_error(f"--max-worlds={a.max_worlds}: must be >= 1")
  man = sweep.manifest(sw, a.num_episodes, a.seed)
  from eval.pipeline import distributed
  distributed.coordinator_first(lambda: results.prepare_out_dir(
      a.out, results.run_identity("sweep", **{k: v for k, v in man.items() if k != "versions"}),
      a.overwrite))
  lead = distributed.is_coordinator()   # process 0 writes and prints; the others only compute
  done = sum(sweep.cell_done(a.out, i) for i in range(len(sw.cells))) if lead else 0
  if not a.quiet and lead:
    print(f"batchnav sweep: {sw.base.policy} on {sw.base.scenario} ({sw.base.robot}), "
          f"{len(sw.cells)} cells x {a.num_episodes} episodes, seed {a.seed}"
          + (f"; resuming, {done} of {len(sw.cells)} cells already done" if done else ""), file=sys.stderr)
  s = sweep.run(sw, a.num_episodes, a.seed, a.out, a.max_worlds, progress=_progress(a))
  if not lead:
    return 0
  print(sweep.format_table(s))
  if not a.no_plots:
    from eval.output import result_plots as plotting
    for p in plotting.plot_sweep(a.out, s):
      print(f"wrote {p}")
  print(f"results: {a.out}/sweep.json, {a.out}/sweep.parquet, {a.out}/cells/")
  return 0


def _ints(text, name, none_ok=False):
  if none_ok and text.strip().lower() == "none":   # no rows of this kind (an end-to-end-only run)
    return []
  try:
    vals = [int(v) for v in text.split(",") if v.strip()]
  except ValueError:
    raise _config_error(f"--{name}={text}: expected a comma list of integers") from None
  if not vals or min(vals) < 1:
    raise _config_error(f"--{name}={text}: expected positive integers")
  return vals


def _cmd_bench(a) -> int:
  import jax
  from eval.experiments import bench
  from eval.pipeline import spec as config_lib
  backends = [b.strip() for b in a.backends.split(",") if b.strip()]
  for b in backends:
    if b not in ("mjx", "planar"):
      raise _config_error(f"--backends: unknown backend {b!r}, one of mjx, planar")
  gpu = jax.default_backend() != "cpu"
  sizes = _ints(a.batch_sizes, "batch-sizes", none_ok=True) if a.batch_sizes else (
      [1024, 4096, 16384, 32768, 65536, 131072] if gpu else [64, 256])
  lidar = _ints(a.lidar_batches, "lidar-batches", none_ok=True) if a.lidar_batches else (
      [4096, 65536, 262144] if gpu else [256])
  base_eps = a.baseline_episodes if a.baseline_episodes is not None else (64 if gpu else 4)
  extra = {} if a.time_limit is None else {"env.time_limit": a.time_limit}
  extra.update(config_lib.parse_sets(a.sets))
  if a.drive == "wheeled":
    if backends != ["mjx"]:
      raise _config_error("--backends: the wheeled drive runs on the mjx backend only (--backends mjx)")
    extra["env.drive"] = "wheeled"
  for be in backends:      # a wrong --set fails here, in one line, before any compile
    bench.spec_for(a.workload, be, extra)
  devices = None
  if a.devices:
    devices = _ints(a.devices, "devices")
    have = jax.local_device_count()
    if max(devices) > have:
      raise _config_error(f"--devices: {max(devices)} requested, this host has {have} local device(s)")
  rep = bench.run(a.workload, backends, sizes, lidar, base_eps, a.baseline_steps, a.out, extra,
                  log=(lambda *x: None) if a.quiet else (lambda m: print(m, file=sys.stderr)),
                  devices=devices, lidar_chunks=[int(c) for c in a.lidar_chunks.split(",") if c.strip()],
                  barn_lidar=a.barn_lidar, e2e_episodes=a.e2e_episodes, baseline_runs=a.baseline_runs,
                  baseline_min_s=a.baseline_min_seconds,
                  e2e_args=[x for kv in a.sets for x in ("--set", kv)])
  print(bench.format_table(rep))
  print(f"wrote {a.out}")
  return 0


def _cmd_compare(a) -> int:
  from eval.stats import compare
  from eval.output import results
  c = compare.compare(a.dir_a, a.dir_b, allow_different=a.allow_different)
  print(compare.format_table(c))
  if a.out:
    results.write_json(a.out, c)
  return 0


COMMANDS = {"eval": _cmd_eval, "sweep": _cmd_sweep, "compare": _cmd_compare, "bench": _cmd_bench,
            "export": _cmd_export, "plot": _cmd_plot, "keys": _cmd_keys, "train": _cmd_train,
            "arm": _cmd_arm, "leaderboard": _cmd_leaderboard, "report": _cmd_report,
            "tune": _cmd_tune}


def main(argv=None) -> int:
  from mjx_env.struct import ConfigError
  try:
    a = _parser().parse_args(argv)
  except SystemExit as e:   # argparse: usage errors (exit 2), --help (exit 0)
    return int(e.code or 0)
  multi = False
  try:
    if a.cmd not in ("compare", "report", "keys"):
      from eval.pipeline import caches
      caches.enable_compile_cache()
    if hasattr(a, "coordinator"):   # eval, sweep, leaderboard: before anything touches JAX
      from eval.pipeline import distributed
      distributed.initialize(distributed.setup_from_args(a))
      multi = distributed.is_multiprocess()
    return COMMANDS[a.cmd](a)
  except ConfigError as e:
    sys.stderr.write(f"batchnav: error: {e}\n")
    return EXIT_USAGE
  except KeyboardInterrupt:   # Ctrl-C: one line, not a traceback through jax
    again = " (the same command resumes it)" if a.cmd in RESUMABLE else ""
    sys.stderr.write(f"batchnav: interrupted{again}\n")
    if multi:   # no shutdown wait for peers that are stopping too
      sys.stderr.flush()
      os._exit(EXIT_INTERRUPTED)
    return EXIT_INTERRUPTED
  except Exception as e:
    if multi:   # a peer died or a collective broke: fail now, one line, no shutdown wait
      distributed.abort(e)
    raise


def entry() -> None:
  """The `batchnav` console script and `python -m eval.cli`: main in the
  process eval/launch.py sets up (the device started beside the imports, a
  prompt exit)."""
  argv = sys.argv[1:]
  launch.start(argv)
  launch.marks.mark("main_at_s")
  launch.finish(main(argv))


if __name__ == "__main__":
  entry()
