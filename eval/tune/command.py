"""`batchnav tune`: its arguments (`add_tune_parser`) and the command
(`cmd_tune`). Bad input is a one-line ConfigError before anything compiles."""
from __future__ import annotations

import sys
from typing import Any

from eval.tune import objective as objective_lib
from eval.tune import search


def add_tune_parser(subparsers) -> Any:
  """`batchnav tune --param KEY=LO:HI ...` on an argparse subparsers object."""
  p = subparsers.add_parser(
      "tune", help="tune a controller's float parameters with CMA-ES on common worlds, then check the "
                   "result against the defaults on held-out worlds (resumable)")
  p.add_argument("--scenario", default="clutter", help="scenario name (default clutter)")
  p.add_argument("--policy", default="state_machine",
                 help="controller: a registered name, subsumption(NAME), FILE.py:NAME or "
                      "package.module:NAME (default state_machine)")
  p.add_argument("--robot", default=None, help="robot preset (default: the scenario's, else turtlebot3_burger)")
  p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                 help="override a scenario./env./policy. field (repeatable); a policy value set here is "
                      "the search's start and the default it is compared with")
  p.add_argument("--param", dest="params", action="append", default=[], metavar="KEY=LO:HI",
                 help="a float controller parameter to tune and its bounds (repeatable), e.g. r_safe=0.2:1.0")
  p.add_argument("--objective", default="success",
                 help=f"what to maximize: {', '.join(objective_lib.OBJECTIVES)} (write "
                      "--objective=-collision; default success)")
  p.add_argument("--constraint", dest="constraints", action="append", default=[], metavar="METRIC<=B",
                 help=f"maximize subject to METRIC<=B or METRIC>=B (repeatable), METRIC one of "
                      f"{', '.join(objective_lib.METRICS)}, e.g. collision<=0.01 (penalized objective, "
                      "docs/tuning.md)")
  p.add_argument("--generations", type=int, default=20, help="CMA-ES generations G (default 20)")
  p.add_argument("--population", type=int, default=16, help="candidates per generation P, >= 2 (default 16)")
  p.add_argument("--episodes-per-candidate", dest="episodes", type=int, default=32,
                 help="training episodes per candidate K, fresh worlds each generation (default 32)")
  p.add_argument("--held-out", type=int, default=1000,
                 help="held-out episodes N for the tuned vs default check (default 1000): episodes "
                      "0..N-1, the worlds of `batchnav eval --seed S --num-episodes N`")
  p.add_argument("--held-out-set", dest="held_out_sets", action="append", default=[],
                 metavar="scenario.KEY=VALUE",
                 help="a scenario field the held-out worlds differ in (repeatable), e.g. "
                      "scenario.worlds=... on barn, whose worlds are selected by episode index")
  p.add_argument("--held-out-every", type=int, default=search.HELD_OUT_EVERY, metavar="E",
                 help="every E generations, the distribution mean on the N held-out episodes, in the "
                      f"progress (default {search.HELD_OUT_EVERY}; 0: only the final check); never seen "
                      "by the search")
  p.add_argument("--held-out-best-seen", action="store_true",
                 help="also check the best candidate seen on the held-out episodes (held_out/best_seen/)")
  p.add_argument("--sigma", type=float, default=search.SIGMA,
                 help=f"initial CMA-ES step size, a fraction of each range (default {search.SIGMA})")
  p.add_argument("--max-worlds", type=int, default=None,
                 help="largest (P + 1) x K one compiled call may take (default 4096 on CPU, 131072 on GPU)")
  p.add_argument("--seed", type=int, default=0,
                 help="the run's seed, 0 .. 2**32-1: training, held-out and CMA-ES keys all derive from it")
  p.add_argument("--out", default="results/tune", help="output directory (resumable)")
  p.add_argument("--no-plots", action="store_true", help="skip tuning.png")
  p.add_argument("--quiet", action="store_true", help="no progress output")
  p.add_argument("--overwrite", action="store_true",
                 help="start over: delete what a run wrote in --out first (default: the same command "
                      "resumes, another is refused)")
  return p


def task_from_args(a) -> search.Task:
  return search.build(a.scenario, a.policy, a.robot, a.sets, a.params, a.objective, a.constraints,
                      a.population, a.generations, a.episodes, a.held_out, a.seed, a.sigma,
                      a.held_out_sets, a.max_worlds, a.held_out_best_seen, a.held_out_every)


def _fmt(e: dict) -> str:
  if e.get("value") is None:
    return "-"
  return f"{e['value']:+.3f} [{e['ci95'][0]:+.3f}, {e['ci95'][1]:+.3f}]"


def format_summary(s: dict) -> str:
  from eval.stats import compare
  h = s["held_out"]
  lines = [f"tune {s['policy']} on {s['scenario']} ({s['robot']}): {s['objective']['statement']}"]
  if s["objective"]["rule"]:
    lines.append(f"constraint rule: {s['objective']['rule']}")
  se = s["search"]
  lines.append(f"CMA-ES P = {se['population']}, G = {se['generations']}, K = {se['episodes_per_candidate']}; "
               f"result: {s['selection']['used']}")
  lines.append(f"{'parameter':<22} {'bounds':>16} {'default':>10} {'tuned':>10} {'best seen':>10}")
  for p in s["params"]:
    bs = "-" if p["best_seen"] is None else f"{p['best_seen']:.4g}"
    lines.append(f"{p['key']:<22} {'[' + format(p['lo'], 'g') + ', ' + format(p['hi'], 'g') + ']':>16} "
                 f"{p['default']:>10.4g} {p['tuned']:>10.4g} {bs:>10}")
  ob = h["objective"]
  lines.append(f"held-out ({h['num_episodes']} episodes, seed {h['seed']}, {ob['tuned']['interval']}):")
  lines.append(f"  {s['objective']['name']}: tuned {_fmt(ob['tuned'])}   default {_fmt(ob['default'])}")
  d = ob["difference"]
  if d["difference"] is not None:
    extra = f", McNemar p {d['mcnemar_p']:.3g}" if "mcnemar_p" in d else ""
    lines.append(f"  tuned - default {d['difference']:+.3f} [{d['ci95'][0]:+.3f}, {d['ci95'][1]:+.3f}] "
                 f"({d['interval']}{extra})")
  if "best_seen_minus_default" in ob:
    b = ob["best_seen_minus_default"]
    lines.append(f"  best seen {_fmt(ob['best_seen'])}; best seen - default {b['difference']:+.3f} "
                 f"[{b['ci95'][0]:+.3f}, {b['ci95'][1]:+.3f}]")
  tr = s["training"]
  if tr["final_centre"] is not None:
    lines.append(f"  training (distribution mean, last generation's K worlds): {tr['final_centre']:+.3f}")
  if tr.get("training_minus_held_out") is not None:
    lines.append(f"  training - held-out (distribution mean, {len(tr['held_out_checks'])} checks every "
                 f"{se['held_out_every']} generations): {tr['training_minus_held_out']:+.3f}")
  for c in h["constraints"]:
    t, dft = c["tuned"], c["default"]
    lines.append(f"  {c['constraint']}: tuned {t['value']:.3f} [{t['ci95'][0]:.3f}, {t['ci95'][1]:.3f}] "
                 f"{'met' if t['met'] else 'NOT met'}; default {dft['value']:.3f} "
                 f"[{dft['ci95'][0]:.3f}, {dft['ci95'][1]:.3f}] {'met' if dft['met'] else 'NOT met'}")
  lines.append("")
  lines.append(compare.format_table(h["compare"]))
  t = s["timing"]
  lines.append("")
  lines.append(f"search {t['search_wall_s']:.1f} s ({t['generations_run']} generations run"
               + (f", resumed after {t['resumed_from']}" if t["resumed_from"] else "")
               + f"), held-out {t['held_out_wall_s']:.1f} s, on {s['versions']['device']}")
  return "\n".join(lines)


def cmd_tune(a) -> int:
  task = task_from_args(a)
  log = None if a.quiet else (lambda m: print(m, file=sys.stderr))
  if log is not None:
    done = search.done_generations(a.out) if not a.overwrite else 0
    log(f"batchnav tune: {task.base.policy} on {task.base.scenario} ({task.base.robot}), "
        f"{', '.join(p.key for p in task.space.params)}; CMA-ES P = {task.population} x K = {task.episodes} "
        f"episodes x G = {task.generations} generations, held-out N = {task.held_out}, seed {task.seed}"
        + (f"; resuming after generation {done}" if done else ""))
  s = search.run(task, a.out, overwrite=a.overwrite, progress=not a.quiet and sys.stderr.isatty(), log=log,
                 plots=not a.no_plots)
  for w in s["warnings"]:
    print(f"batchnav: warning: {w}", file=sys.stderr)
  print(format_summary(s))
  print(f"results: {a.out}/tune.json, {a.out}/progress.csv, {a.out}/held_out/"
        + ("" if a.no_plots else f", {a.out}/tuning.png"))
  return 0


__all__ = ["add_tune_parser", "cmd_tune", "format_summary", "task_from_args"]
