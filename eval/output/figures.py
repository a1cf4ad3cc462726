"""Plots (PNG) of results: trajectories over their worlds, outcome rates with
intervals, sweep heatmaps / lines, and an animated GIF of a few episodes.
Matplotlib with the Agg backend: no display needed."""
from __future__ import annotations

import math
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import patches  # noqa: E402

from eval.stats.summary import Summary  # noqa: E402
from mjx_env.outcomes import OUTCOMES  # noqa: E402

OUTCOME_COLORS = {"numerical_failure": "#7f3c8d", "collision": "#e63946", "success": "#2a9d8f",
                  "stuck": "#f4a261", "timeout": "#6c757d"}


def _as_dict(world) -> dict:
  return world if isinstance(world, dict) else vars(world)


def draw_world(ax, world, i: int | None = None, backdrop: dict | None = None) -> None:
  """Obstacles of world i (a batched World, or a dict of its leaves) on ax.
  With a backdrop ({image, extent}: a scenario's picture of its fixed
  geometry, e.g. a map's occupancy grid) the image replaces the boxes."""
  world = _as_dict(world)
  g = (lambda k: np.asarray(world[k])) if i is None else (lambda k: np.asarray(world[k])[i])
  if backdrop is not None:
    ax.imshow(backdrop["image"], origin="lower", extent=backdrop["extent"], interpolation="nearest",
              zorder=0)
  for pos, half, yaw, ok, h in zip(g("box_pos"), g("box_half"), g("box_yaw"), g("box_valid"),
                                   g("box_height")):
    if not ok or backdrop is not None:
      continue
    c, s = math.cos(yaw), math.sin(yaw)
    corner = pos - np.array([c * half[0] - s * half[1], s * half[0] + c * half[1]])
    low = h < 0.15
    ax.add_patch(patches.Rectangle(corner, 2 * half[0], 2 * half[1], angle=math.degrees(yaw),
                                   facecolor="#b0b0b0" if not low else "#e9c46a",
                                   edgecolor="#555", lw=0.5, hatch="//" if low else None))
  for pos, r, ok, h in zip(g("pillar_pos"), g("pillar_radius"), g("pillar_valid"), g("pillar_height")):
    if ok:
      ax.add_patch(patches.Circle(pos, r, facecolor="#b0b0b0" if h >= 0.15 else "#e9c46a",
                                  edgecolor="#555", lw=0.5))
  goal = g("goal")
  if bool(g("goal_is_line")):
    n = g("goal_normal")
    d = np.array([-n[1], n[0]])
    ax.plot(*np.stack([goal - 50 * d, goal + 50 * d]).T, color="#2a9d8f", lw=1.5, ls="--")
  else:
    ax.add_patch(patches.Circle(goal, float(g("goal_radius")), facecolor="#2a9d8f33",
                                edgecolor="#2a9d8f"))
  if bool(g("trap_valid")):
    ax.add_patch(patches.Polygon(g("trap"), closed=True, fill=False, ec="#9b5de5", ls=":", lw=1))


def _limits(world, i: int, backdrop: dict | None = None):
  """Axis-aligned extent of world i's valid boxes (walls included), or the
  backdrop's view limits."""
  if backdrop is not None:
    return np.asarray(backdrop["lo"]), np.asarray(backdrop["hi"])
  world = _as_dict(world)
  ok = np.asarray(world["box_valid"])[i]
  pos = np.asarray(world["box_pos"])[i][ok]
  half = np.asarray(world["box_half"])[i][ok]
  yaw = np.asarray(world["box_yaw"])[i][ok]
  if not len(pos):
    return np.array([-3.0, -3.0]), np.array([3.0, 3.0])
  c, s = np.abs(np.cos(yaw)), np.abs(np.sin(yaw))
  ext = np.stack([c * half[:, 0] + s * half[:, 1], s * half[:, 0] + c * half[:, 1]], -1)
  return (pos - ext).min(0) - 0.1, (pos + ext).max(0) + 0.1


def trajectories(path: str, traj: dict, record: dict, world: dict, radius: float,
                 max_panels: int = 12, title: str = "", backdrop: dict | None = None) -> str:
  """One panel per episode: world (over the backdrop, see draw_world), path
  coloured by outcome, start and end."""
  n = min(max_panels, traj["pose"].shape[0])
  cols = min(4, n)
  rows = -(-n // cols)
  fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3.2 * rows), squeeze=False)
  for k in range(rows * cols):
    ax = axes[k // cols][k % cols]
    if k >= n:
      ax.axis("off")
      continue
    draw_world(ax, world, k, backdrop)
    pose = traj["pose"][k]
    done = traj["done"][k]
    last = int(np.argmax(done)) if done.any() else len(done) - 1
    name = OUTCOMES[int(record["outcome"][k])]
    col = OUTCOME_COLORS[name]
    ax.plot(pose[: last + 1, 0], pose[: last + 1, 1], color=col, lw=1.2)
    ax.add_patch(patches.Circle(pose[0, :2], radius, fill=False, ec="k", lw=0.8))
    ax.add_patch(patches.Circle(pose[last, :2], radius, facecolor=col + "66", ec=col, lw=0.8))
    ax.annotate("", xy=pose[0, :2] + 0.3 * np.array([math.cos(pose[0, 2]), math.sin(pose[0, 2])]),
                xytext=pose[0, :2], arrowprops=dict(arrowstyle="->", lw=0.8))
    lo, hi = _limits(world, k, backdrop)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(f"ep {int(record.get('episode', np.arange(n))[k])}: {name} "
                 f"({float(record['duration_s'][k]):.1f} s)", fontsize=8, color=col)
  if title:
    fig.suptitle(title, fontsize=10)
  fig.tight_layout()
  return _save(fig, path)


def outcome_bars(path: str, summaries: list[dict], labels: list[str] | None = None,
                 title: str = "") -> str:
  """Grouped bars of outcome rates with 95% Wilson intervals, one group per run."""
  labels = labels or [f"{s['policy']} / {s['scenario']}" for s in summaries]
  names = list(OUTCOMES)
  x = np.arange(len(names))
  wdt = 0.8 / max(1, len(summaries))
  fig, ax = plt.subplots(figsize=(max(6, 1.5 * len(names) + 0.6 * len(summaries)), 3.6))
  for j, summary in enumerate(summaries):
    s = Summary.from_json(summary)
    rate = np.array([s.outcomes[o].rate or 0.0 for o in names])
    lo = np.array([s.outcomes[o].ci95[0] for o in names])
    hi = np.array([s.outcomes[o].ci95[1] for o in names])
    ax.bar(x + (j - (len(summaries) - 1) / 2) * wdt, rate, wdt, label=labels[j],
           yerr=np.stack([rate - lo, hi - rate]), capsize=3)
  ax.set_xticks(x, names)
  ax.set_ylim(0, 1)
  ax.set_ylabel("rate (95% Wilson interval)")
  n = summaries[0]["num_episodes"] if summaries else 0
  ax.set_title(title or f"outcomes (N = {n} per run)")
  ax.legend(fontsize=8)
  fig.tight_layout()
  return _save(fig, path)


def sweep_heatmap(path: str, xs, ys, values, lo, hi, xlabel: str, ylabel: str, title: str) -> str:
  """values (len(ys), len(xs)) with the interval printed in each cell."""
  fig, ax = plt.subplots(figsize=(1.3 * len(xs) + 2.5, 1.0 * len(ys) + 1.8))
  im = ax.imshow(values, origin="lower", vmin=0, vmax=1, cmap="viridis", aspect="auto")
  for a in range(len(ys)):
    for b in range(len(xs)):
      ax.text(b, a, f"{values[a][b]:.2f}\n[{lo[a][b]:.2f}, {hi[a][b]:.2f}]", ha="center",
              va="center", fontsize=7, color="w" if values[a][b] < 0.6 else "k")
  ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs])
  ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys])
  ax.set_xlabel(xlabel)
  ax.set_ylabel(ylabel)
  ax.set_title(title, fontsize=9)
  fig.colorbar(im, ax=ax)
  fig.tight_layout()
  return _save(fig, path)


def sweep_lines(path: str, xs, series: dict, xlabel: str, title: str) -> str:
  """series: name -> (rate, lo, hi) arrays over xs."""
  fig, ax = plt.subplots(figsize=(6, 3.6))
  for name, (rate, lo, hi) in series.items():
    ax.plot(xs, rate, marker="o", label=name, color=OUTCOME_COLORS.get(name))
    ax.fill_between(xs, lo, hi, alpha=0.2, color=OUTCOME_COLORS.get(name))
  ax.set_ylim(0, 1)
  ax.set_xlabel(xlabel)
  ax.set_ylabel("rate (95% Wilson interval)")
  ax.set_title(title, fontsize=9)
  ax.legend(fontsize=8)
  fig.tight_layout()
  return _save(fig, path)


def animation(path: str, traj: dict, record: dict, world: dict, radius: float, lidar_angles,
              lidar_mount, episodes=(0, 1, 2), every: int = 10, max_frames: int = 60,
              backdrop: dict | None = None) -> str:
  """Animated GIF: footprints, lidar rays and trails of a few episodes.

  The worlds (obstacles, backdrop, axes) are drawn once; each frame restores
  that picture and draws only what moves (trail, rays, body, title), then
  Pillow writes the frames: a full redraw per frame cost most of an
  evaluation's drawing time."""
  from PIL import Image
  eps = [e for e in episodes if e < traj["pose"].shape[0]]
  fig, axes = plt.subplots(1, len(eps), figsize=(3.2 * len(eps), 2.4), squeeze=False, dpi=60)
  axes = axes[0]
  T = traj["pose"].shape[1]
  ends = [int(np.argmax(traj["done"][e])) if traj["done"][e].any() else T - 1 for e in eps]
  frames = list(range(0, max(ends) + 1, every))[:max_frames]
  arts = []
  for ax, e in zip(axes, eps):
    draw_world(ax, world, e, backdrop)
    lo, hi = _limits(world, e, backdrop)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    trail, = ax.plot([], [], color="#264653", lw=1, animated=True)
    rays = ax.plot([], [], color="#e76f51", lw=0.3, alpha=0.6, animated=True)[0]
    body = patches.Circle((0, 0), radius, facecolor="#264653aa", animated=True)
    ax.add_patch(body)
    title = ax.set_title("", fontsize=8)
    title.set_animated(True)
    arts.append((ax, trail, rays, body, title))

  def update(f):
    for (ax, trail, rays, body, title), e, end in zip(arts, eps, ends):
      k = min(f, end)
      p = traj["pose"][e, k]
      trail.set_data(traj["pose"][e, : k + 1, 0], traj["pose"][e, : k + 1, 1])
      body.center = (p[0], p[1])
      c, s = math.cos(p[2]), math.sin(p[2])
      o = p[:2] + np.array([c * lidar_mount[0] - s * lidar_mount[1], s * lidar_mount[0] + c * lidar_mount[1]])
      r = traj["ranges"][e, k]
      step = max(1, len(r) // 90)
      xs, ys = [], []
      for a, d in zip(lidar_angles[::step], r[::step]):
        if np.isfinite(d):
          xs += [o[0], o[0] + d * math.cos(p[2] + a), None]
          ys += [o[1], o[1] + d * math.sin(p[2] + a), None]
      rays.set_data(xs, ys)
      name = OUTCOMES[int(record["outcome"][e])] if k == end and traj["done"][e].any() else "running"
      title.set_text(f"episode {e}, step {k}: {name}")
      for a in (trail, rays, body, title):
        ax.draw_artist(a)

  canvas = fig.canvas
  canvas.draw()                                   # everything but the animated artists
  still = canvas.copy_from_bbox(fig.bbox)
  images = []
  for f in frames:
    canvas.restore_region(still)
    update(f)
    rgb = Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3].copy())
    images.append(rgb.quantize(colors=255, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE))
  plt.close(fig)
  tmp = path + ".tmp.gif"
  images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=125, loop=0)
  os.replace(tmp, path)
  return path


def _save(fig, path: str) -> str:
  from eval.output.results import write_png
  return write_png(path, fig)
