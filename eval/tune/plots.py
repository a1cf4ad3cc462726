"""tuning.png: the objective over generations (best candidate, candidates'
mean, the distribution mean on the training worlds and, every few
generations, on the held-out ones; at the end the held-out tuned, default
and, where checked, best-seen values with their 95% intervals) and the
parameters' path (the distribution mean and each generation's best
candidate, as a fraction of each range). Matplotlib with the Agg backend,
written atomically."""
from __future__ import annotations


import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from eval.output import results  # noqa: E402


def _col(rows, key):
  return np.asarray([np.nan if r.get(key) is None else r[key] for r in rows], float)


def plot_tuning(path: str, summary: dict, rows: list) -> str:
  g = _col(rows, "generation") + 1
  fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4.6))
  a1.plot(g, _col(rows, "best"), "o-", ms=3, label="best candidate")
  a1.plot(g, _col(rows, "mean"), "s-", ms=3, label="candidates' mean")
  a1.plot(g, _col(rows, "centre"), "^-", ms=3, label="distribution mean")
  checked = np.isfinite(_col(rows, "held_out"))
  if checked.any():
    a1.plot(g[checked], _col(rows, "held_out")[checked], "D--", ms=4, color="#2a9d8f", mfc="none",
            label=f"distribution mean, held-out (N = {summary['held_out']['num_episodes']})")
  held = summary.get("held_out", {}).get("objective", {})
  x_end = (g[-1] if len(g) else 0) + 0.6
  for j, (name, color) in enumerate((("tuned", "#2a9d8f"), ("default", "#6c757d"), ("best_seen", "#e76f51"))):
    e = held.get(name)
    if e and e.get("value") is not None:
      v, (lo, hi) = e["value"], e["ci95"]
      a1.errorbar([x_end + 0.3 * j], [v], yerr=[[v - lo], [hi - v]], fmt="D", color=color, capsize=3,
                  label=f"held-out {name.replace('_', ' ')} (N = {summary['held_out']['num_episodes']})")
  ob = summary["objective"]
  a1.set_xlabel("generation")
  a1.set_ylabel(f"{ob['name']}" + (" (penalized)" if ob.get("constraints") else ""))
  a1.set_title(f"{ob['statement']}\ntraining: K = {summary['search']['episodes_per_candidate']} "
               f"fresh worlds per generation", fontsize=8)
  a1.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, frameon=False)
  for p in summary["params"]:
    name = p["key"].split(".", 1)[1]
    span = p["hi"] - p["lo"]
    line, = a2.plot(g, (_col(rows, f"centre.{name}") - p["lo"]) / span, "-",
                    label=f"{name} [{p['lo']:g}, {p['hi']:g}]")
    a2.plot(g, (_col(rows, f"best.{name}") - p["lo"]) / span, ".", color=line.get_color(), alpha=0.5)
    a2.axhline((p["default"] - p["lo"]) / span, color=line.get_color(), ls=":", lw=0.8)
  a2.set_ylim(-0.05, 1.05)
  last = max(1.0, g[-1]) if len(g) else 1.0
  ticks = [t for t in MaxNLocator(integer=True).tick_values(1, last) if 1 <= t <= last]
  for ax in (a1, a2):
    ax.set_xticks(ticks)
  a2.set_xlabel("generation")
  a2.set_ylabel("fraction of the range")
  a2.set_title("distribution mean (lines), best candidate (dots), default (dotted)", fontsize=8)
  a2.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, frameon=False)
  fig.suptitle(f"batchnav tune: {summary['policy']} on {summary['scenario']} ({summary['robot']}), "
               f"CMA-ES P = {summary['search']['population']}", fontsize=9)
  fig.tight_layout()
  return results.write_png(path, fig)
