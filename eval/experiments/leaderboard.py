"""Leaderboard: every controller x every scenario on common worlds, ranked
per scenario with paired intervals, resumable.

Episodes. Per scenario every controller runs the same N episodes: the same
seed and episode indices 0..N-1, so episode i's world is the same for all of
them (common random numbers; checked after the run with
eval.stats.compare.same_worlds). One compiled program per (scenario,
controller) through eval.pipeline.evaluation.run_episodes.

Ranking rule (per scenario, on success). Controller A significantly beats B
when the paired difference of their success indicators over the episodes
valid for both (eval.stats.statistics.paired_difference: Newcombe's hybrid
score interval) has a 95% interval entirely above 0. A controller's rank is
1 + the number of controllers that significantly beat it. A rank shared by
two or more controllers is written with "=" ("1=", "1="); so "1=" means
nothing beats it but it does not beat everything ranked with it either. The
rule needs no transitivity: with A > C only, A and B are "1=" and C is "2".

Sets. `--set KEY=VALUE` applies to every entry; `--set SCENARIO:KEY=VALUE`
to one scenario only (e.g. clutter:scenario.goal_line=false).

Resume. DIR/leaderboard_manifest.json records the seed, episode count,
robot, package versions and every entry's resolved config; each finished
entry is DIR/entries/<scenario>__<policy>/{episodes.parquet, summary.json}
(written atomically, summary last: it marks the entry done). The same
command again skips done entries; with a different seed, episode count,
robot, versions or an entry's config it refuses (a config field added to
batchnav since counts as unchanged at its default). New controllers or
scenarios may be added to an existing directory. `--rerun P,Q` replaces the
entries of the named controllers (a retrained policy, new parameters): their
summaries are removed before the manifest records the new config, so a run
killed in between leaves them to be run again, never stale. At the end
DIR/leaderboard.json and DIR/leaderboard.md are written from the entry files.
"""
from __future__ import annotations

import dataclasses
import os
import re
import sys
import time

import numpy as np

from eval.output import results
from eval.pipeline import spec as config_lib
from eval.stats import statistics
from eval.stats.summary import Summary
from mjx_env.outcomes import NUMERICAL_FAILURE, SUCCESS
from mjx_env.struct import ConfigError

MANIFEST = "leaderboard_manifest.json"
# Per-scenario sets a default run adds before the user's (the map a map run
# uses, stated rather than implied).
SCENARIO_DEFAULT_SETS = {"map": ("scenario.map=turtlebot3_world",)}
RULE = ("rank = 1 + number of controllers whose success beats it significantly: paired difference "
        "of success on the same episodes (Newcombe hybrid score 95% interval) entirely above 0; "
        "'=' marks a rank shared by several controllers")


@dataclasses.dataclass
class Plan:
  scenarios: list[str]
  policies: list[str]
  entries: dict            # (scenario, policy) -> RunSpec, in run order
  skipped: list[dict]      # {scenario, policy, reason} (default controller lists only)
  num_episodes: int
  seed: int
  robot: str | None
  sets: list[str]


def _names(text: str | None, what: str) -> list[str] | None:
  if text is None:
    return None
  items = [t.strip() for t in text.split(",")]
  if not items or any(not t for t in items):
    raise ConfigError(f"--{what}={text}: expected a comma list of names")
  if len(set(items)) != len(items):
    raise ConfigError(f"--{what}={text}: a name is given twice")
  return items


# Open-loop programs drive a fixed path from the start, not to a goal: they
# are validation tools ([000]'s square), not navigation controllers.
OPEN_LOOP = ("primitives", "square_primitives", "waypoints", "square_waypoints")


def default_policies() -> list[str]:
  """Every registered goal-directed controller (wrapped or loaded spellings
  and the open-loop programs left out)."""
  import policies
  return [n for n in policies.names() if "(" not in n and ":" not in n and n not in OPEN_LOOP]


def default_scenarios() -> list[str]:
  from mjx_env import scenarios
  return list(scenarios.SCENARIOS)


def split_sets(sets, scenarios: list[str]) -> tuple[list[str], dict[str, list[str]]]:
  """(sets for every entry, {scenario: its own sets}) from --set items."""
  common, own = [], {s: [] for s in scenarios}
  for it in sets:
    head = it.split("=", 1)[0]
    if ":" in head:
      scen, rest = it.split(":", 1)
      if scen.strip() not in own:
        raise ConfigError(f"--set {it!r}: {scen.strip()!r} is not one of this leaderboard's "
                          f"scenarios ({', '.join(scenarios)})")
      own[scen.strip()].append(rest)
    else:
      common.append(it)
  return common, own


def plan(policies_arg: str | None = None, scenarios_arg: str | None = None, robot: str | None = None,
         num_episodes: int = 50, seed: int = 0, sets=(), skip_incompatible: bool = False) -> Plan:
  """Resolves every entry before anything compiles. With the default
  controller list, a controller whose check fails for a scenario's robot or
  config (rosbot_ranges without range sensors) is skipped and listed; a
  named one that fails is a ConfigError unless `skip_incompatible` (then it
  is skipped and listed too, e.g. a PPO policy trained for the TurtleBot3 on
  barn's Jackal)."""
  import policies
  from mjx_env import scenarios as scenario_lib
  if num_episodes < 1:
    raise ConfigError(f"--num-episodes={num_episodes}: must be >= 1")
  scen = _names(scenarios_arg, "scenarios") or default_scenarios()
  for s in scen:
    scenario_lib.get(s)
  named = _names(policies_arg, "policies")
  pols = named or default_policies()
  for p in pols:
    policies.get(p)
  common, own = split_sets(list(sets), scen)
  entries, skipped = {}, []
  for s in scen:
    extra = list(SCENARIO_DEFAULT_SETS.get(s, ()))   # the user's sets come after
    for p in pols:
      try:
        entries[(s, p)] = config_lib.resolve(s, p, robot, extra + common + own[s])
      except ConfigError as e:
        if named and not skip_incompatible:
          raise ConfigError(f"leaderboard {p} on {s}: {e}") from None
        skipped.append({"scenario": s, "policy": p, "reason": str(e)})
  if not entries:
    raise ConfigError("leaderboard: no controller can run on these scenarios")
  return Plan(scenarios=scen, policies=pols, entries=entries, skipped=skipped,
              num_episodes=num_episodes, seed=seed, robot=robot, sets=list(sets))


def rerun_policies(arg: str | None, pl: Plan) -> tuple[str, ...]:
  """--rerun's controllers, each one of the plan's."""
  names = tuple(_names(arg, "rerun") or ())
  for p in names:
    if p not in pl.policies:
      raise ConfigError(f"--rerun {p}: not one of this leaderboard's --policies ({', '.join(pl.policies)})")
  return names


def entry_name(scenario: str, policy: str) -> str:
  """One directory name per entry; a loaded controller's path and module
  separators (docs/your_controller.md, ppo:DIR) become '_'."""
  return scenario + "__" + re.sub(r"[/:\\\s]+", "_", policy)


def entry_dir(out: str, scenario: str, policy: str) -> str:
  return os.path.join(out, "entries", entry_name(scenario, policy))


def entry_done(out: str, scenario: str, policy: str) -> bool:
  return os.path.isfile(os.path.join(entry_dir(out, scenario, policy), "summary.json"))


def manifest(pl: Plan) -> dict:
  return {"num_episodes": pl.num_episodes, "seed": pl.seed, "robot": pl.robot,
          "versions": results.resume_versions(),
          "entries": {entry_name(s, p): {"scenario": s, "policy": p, "robot": sp.robot,
                                         "config": sp.to_dict()}
                      for (s, p), sp in pl.entries.items()}}


def check_resume(out: str, pl: Plan, rerun=()) -> None:
  """Writes the plan's manifest, or checks it against the one there: seed,
  episode count, robot and versions must agree, and so must the config of
  every entry both name (spec.same_config: a field the manifest predates
  matches its default); entries new to the directory are added. The
  entries of the controllers in `rerun` are not compared: their summaries
  are removed (the entries are then not done) before the manifest takes
  their new config."""
  path = os.path.join(out, MANIFEST)
  new = results.jsonable(manifest(pl))
  specs = {entry_name(s, p): sp for (s, p), sp in pl.entries.items()}
  again = [k for k in pl.entries if k[1] in rerun]
  again_names = {entry_name(*k) for k in again}
  if os.path.exists(path):
    old = results.read_json(path)
    for k in ("seed", "num_episodes", "robot", "versions"):
      if old.get(k) != new.get(k):
        raise ConfigError(f"leaderboard {out}: cannot resume, its {k} differs from this command's "
                          f"(use a new --out, or delete {path} to start over)")
    for name, e in new["entries"].items():
      if name in old["entries"] and name not in again_names and old["entries"][name] != e and not config_lib.same_config(
          old["entries"][name], e, {"config": results.jsonable(config_lib.default_dict(specs[name]))}):
        raise ConfigError(f"leaderboard {out}: cannot resume, the config of {name} differs from "
                          f"this command's (--rerun {new['entries'][name]['policy']} replaces its "
                          f"entries; or use a new --out)")
    new = dict(new, entries={**old["entries"], **new["entries"]})
  for k in again:
    if entry_done(out, *k):
      os.unlink(os.path.join(entry_dir(out, *k), "summary.json"))
  results.write_json(path, new)


def run(pl: Plan, out: str, batch_size: int | None = None, log=None, rerun=()) -> dict | None:
  """Runs the entries not done yet, then writes leaderboard.json / .md.

  In a multi-process run (eval/pipeline/distributed.py) every process calls
  this with the same plan: process 0 checks the directory and decides which
  entries are left (broadcast to the others), each entry's batches are split
  over the global mesh, and process 0 alone writes; the others return None."""
  from eval.pipeline import distributed
  from eval.pipeline.evaluation import AHEAD_WORKERS, build_summary, prepare, run_episodes
  keys = list(pl.entries)

  def done_entries():
    results.prepare_out_dir(out)
    check_resume(out, pl, rerun)
    return [entry_done(out, *k) for k in keys]

  done = distributed.coordinator_first(done_entries, len(keys))
  todo = [k for k, d in zip(keys, done) if not d]
  lead = distributed.is_coordinator()
  t0 = time.perf_counter()
  prepared = []
  try:
    for i, (s, p) in enumerate(todo):
      spec = pl.entries[(s, p)]
      te = time.perf_counter()
      # the next AHEAD_WORKERS entries' programs compile in background threads while this one runs
      window = todo[1:1 + AHEAD_WORKERS] if i == 0 else todo[i + AHEAD_WORKERS:i + AHEAD_WORKERS + 1]
      for ahead in window:
        prepared += prepare(pl.entries[ahead], pl.num_episodes, pl.seed, batch_size) or []
      rec, timing = run_episodes(spec, np.arange(pl.num_episodes), pl.seed, batch_size)
      if not lead:
        continue
      summary = build_summary(spec, rec, pl.seed, timing)
      d = entry_dir(out, s, p)
      os.makedirs(d, exist_ok=True)
      results.write_parquet(os.path.join(d, "episodes.parquet"), rec)
      results.write_json(os.path.join(d, "summary.json"), summary)
      if log is not None:
        sr = summary["outcomes"]["success"]["rate"]
        log(f"[{i + 1}/{len(todo)}] {p} on {s}: success {sr:.3f} "
            f"({time.perf_counter() - te:.1f} s)")
  finally:   # an interrupted board does not wait for compiles not yet started
    for f in prepared:
      f.cancel()
  if not lead:
    return None
  board = finalize(pl, out, time.perf_counter() - t0, len(todo))
  return board


def rank(success: dict[str, np.ndarray], valid: dict[str, np.ndarray] | None = None) -> dict:
  """The ranking rule on per-episode success indicators of the same
  episodes: {policy: {rank, rank_text, beaten_by, beats}}, plus the pairwise
  paired differences under "pairs" (a, b, diff, ci95, mcnemar_p)."""
  names = list(success)
  n = {len(np.asarray(v)) for v in success.values()}
  if len(n) > 1:
    raise ValueError(f"rank: controllers have different episode counts {sorted(n)}")
  beats = {a: [] for a in names}
  pairs = []
  for i, a in enumerate(names):
    for b in names[i + 1:]:
      ok = np.ones(len(np.asarray(success[a])), bool)
      if valid is not None:
        ok = np.asarray(valid[a], bool) & np.asarray(valid[b], bool)
      d = statistics.paired_difference(np.asarray(success[a])[ok], np.asarray(success[b])[ok])
      pairs.append({"a": a, "b": b, "n": d["n"], "diff": d["diff"], "ci95": d["ci95"],
                    "mcnemar_p": d["mcnemar_p"]})
      if d["ci95"] is not None and d["ci95"][0] > 0:
        beats[a].append(b)
      elif d["ci95"] is not None and d["ci95"][1] < 0:
        beats[b].append(a)
  beaten_by = {a: [b for b in names if a in beats[b]] for a in names}
  ranks = {a: 1 + len(beaten_by[a]) for a in names}
  counts = {r: list(ranks.values()).count(r) for r in ranks.values()}
  out = {a: {"rank": ranks[a], "rank_text": f"{ranks[a]}" + ("=" if counts[ranks[a]] > 1 else ""),
             "beaten_by": beaten_by[a], "beats": beats[a]} for a in names}
  return {"ranks": out, "pairs": pairs}


def _rate(r) -> dict:
  return {"rate": r.rate, "ci95": list(r.ci95) if r.ci95 else None, "count": r.count,
          "denominator": r.denominator}


def _mean(m) -> dict | None:
  if m is None:
    return None
  return {"mean": m.mean, "ci95": list(m.ci95) if m.ci95 else None, "n": m.n, "over": m.over}


def finalize(pl: Plan, out: str, wall: float = 0.0, ran: int = 0) -> dict:
  from eval.stats.compare import same_worlds
  board = {"ranking_rule": RULE, "num_episodes": pl.num_episodes, "seed": pl.seed,
           "robot": pl.robot, "sets": pl.sets, "scenarios": {}, "skipped": pl.skipped,
           "versions": results.versions(), "timing": {"wall_s": wall, "entries_run": ran}}
  for s in pl.scenarios:
    pols = [p for (s2, p) in pl.entries if s2 == s]
    if not pols:
      continue
    sums, eps = {}, {}
    for p in pols:
      d = entry_dir(out, s, p)
      sums[p] = results.read_json(os.path.join(d, "summary.json"))
      eps[p] = results.read_parquet(os.path.join(d, "episodes.parquet"))
    ref = pols[0]
    for p in pols[1:]:
      why = same_worlds(sums[ref], sums[p], eps[ref], eps[p])
      if why is not None:
        raise ConfigError(f"leaderboard {s}: {p} and {ref} did not run identical worlds ({why})")
    oc = {p: np.asarray(eps[p]["outcome"]) for p in pols}
    r = rank({p: oc[p] == SUCCESS for p in pols}, {p: oc[p] != NUMERICAL_FAILURE for p in pols})
    rows = []
    for p in pols:
      sm = Summary.from_json(sums[p])
      row = {"policy": p, **r["ranks"][p],
             **{o: _rate(sm.outcomes[o]) for o in ("success", "collision", "stuck", "timeout")},
             "time_to_goal_s": _mean(sm.metrics.get("time_to_goal_s")),
             "spl": _mean(sm.metrics.get("spl")), "barn_score": _mean(sm.metrics.get("barn_score")),
             "dir": os.path.relpath(entry_dir(out, s, p), out)}
      rows.append(row)
    rows.sort(key=lambda x: (x["rank"], -(x["success"]["rate"] or 0.0), x["policy"]))
    board["scenarios"][s] = {"robot": sums[ref]["robot"], "config": sums[ref]["config"]["scenario"],
                             "num_episodes": sums[ref]["num_episodes"], "entries": rows,
                             "pairs": r["pairs"]}
  results.write_json(os.path.join(out, "leaderboard.json"), board)
  results.write_text(os.path.join(out, "leaderboard.md"), format_markdown(board))
  return board


def _ci(x: dict | None, digits: int) -> str:
  if x is None:
    return "-"
  v = x.get("rate", x.get("mean"))
  if v is None or x.get("ci95") is None:
    return "-"
  lo, hi = x["ci95"]
  return f"{v:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def columns(scenario: dict) -> list[tuple[str, str, int]]:
  """(header, row key, digits) of a scenario's table; SPL and the BARN score
  only where some entry has them."""
  cols = [("success", "success", 2), ("collision", "collision", 2), ("stuck", "stuck", 2),
          ("timeout", "timeout", 2), ("time to goal [s]", "time_to_goal_s", 1)]
  for head, key in (("SPL", "spl"), ("BARN score", "barn_score")):
    if any(e.get(key) and e[key].get("mean") is not None for e in scenario["entries"]):
      cols.append((head, key, 2))
  return cols


def cell(entry: dict, key: str, digits: int) -> str:
  return _ci(entry.get(key), digits)


def format_markdown(board: dict) -> str:
  lines = [f"# Leaderboard: N = {board['num_episodes']} episodes per entry, seed {board['seed']}", "",
           f"Ranking: {board['ranking_rule']}. Rates with Wilson 95% intervals, means with "
           "bootstrap 95% intervals; time to goal over successes.", ""]
  if board["sets"]:
    lines += ["Sets: " + ", ".join(f"`{x}`" for x in board["sets"]), ""]
  for s, sc in board["scenarios"].items():
    cols = columns(sc)
    lines += [f"## {s} ({sc['robot']}, N = {sc['num_episodes']})", "",
              "| rank | controller | " + " | ".join(c[0] for c in cols) + " |",
              "|---|---|" + "---|" * len(cols)]
    for e in sc["entries"]:
      lines.append(f"| {e['rank_text']} | {e['policy']} | " +
                   " | ".join(cell(e, k, d) for _, k, d in cols) + " |")
    lines.append("")
  if board["skipped"]:
    lines += ["Skipped (the controller's check fails there):", ""]
    lines += [f"- {x['policy']} on {x['scenario']}: {x['reason']}" for x in board["skipped"]]
    lines.append("")
  return "\n".join(lines)


def format_table(board: dict) -> str:
  """Plain-text tables for the terminal."""
  out = []
  for s, sc in board["scenarios"].items():
    cols = columns(sc)
    out.append(f"{s} ({sc['robot']}, N = {sc['num_episodes']})")
    w = max(len(e["policy"]) for e in sc["entries"])
    out.append(f"{'rank':<5} {'controller':<{w}} " + " ".join(f"{c[0]:<22}" for c in cols))
    for e in sc["entries"]:
      out.append(f"{e['rank_text']:<5} {e['policy']:<{w}} " +
                 " ".join(f"{cell(e, k, d):<22}" for _, k, d in cols))
    out.append("")
  return "\n".join(out)


def add_leaderboard_parser(sub) -> None:
  p = sub.add_parser("leaderboard", help="every controller x scenario on common worlds, ranked "
                     "with paired intervals, resumable")
  p.add_argument("--policies", default=None,
                 help="comma list (default: every registered controller that passes its checks)")
  p.add_argument("--scenarios", default=None, help="comma list (default: every registered scenario)")
  p.add_argument("--robot", default=None, help="robot preset (default: each scenario's own)")
  p.add_argument("--num-episodes", type=int, default=50,
                 help="episodes per cell, the same worlds for every controller of a scenario (default 50)")
  p.add_argument("--batch-size", type=int, default=None, help="worlds per compiled batch")
  p.add_argument("--seed", type=int, default=0, help="the run's random seed, 0 .. 2**32-1 (default 0)")
  p.add_argument("--set", dest="sets", action="append", default=[], metavar="[SCENARIO:]KEY=VALUE",
                 help="override a field for every entry, or for one scenario (repeatable)")
  p.add_argument("--skip-incompatible", action="store_true",
                 help="skip (and list) a named controller on the scenarios whose checks it fails, "
                      "instead of refusing the command")
  p.add_argument("--rerun", default=None, metavar="P,Q",
                 help="comma list of --policies whose entries in --out are replaced (a retrained "
                      "policy, changed parameters) instead of refused as changed")
  p.add_argument("--out", default="results/leaderboard",
                 help="results directory; the same command run again resumes a stopped leaderboard")
  p.add_argument("--quiet", action="store_true", help="no progress output")
  from eval.pipeline import distributed
  distributed.add_arguments(p)


def cmd_leaderboard(a) -> int:
  from eval.pipeline import distributed
  pl = plan(a.policies, a.scenarios, a.robot, a.num_episodes, a.seed, a.sets, a.skip_incompatible)
  rerun = rerun_policies(a.rerun, pl)
  config_lib.check_run_size(a.num_episodes, a.batch_size, flags=True)
  lead = distributed.is_coordinator()   # process 0 writes and prints; the others only compute
  log = None if a.quiet or not lead else (lambda m: print(m, file=sys.stderr))
  if log is not None:
    log(f"batchnav leaderboard: {len(pl.entries)} entries ({len(pl.scenarios)} scenarios), "
        f"{a.num_episodes} episodes each, seed {a.seed}" +
        (f"; skipped {len(pl.skipped)}" if pl.skipped else ""))
  board = run(pl, a.out, a.batch_size, log, rerun)
  if not lead:
    return 0
  print(format_table(board))
  print(f"results: {a.out}/leaderboard.json, {a.out}/leaderboard.md, {a.out}/entries/")
  return 0
