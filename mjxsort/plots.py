"""Pictures: heightmaps with pushes, Q-value curves, action heatmaps, learning curves."""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def draw_push(ax, config, action, color="magenta"):
  r, row, col = (int(v) for v in action)
  angle = r * 2 * math.pi / config.n_rotations
  length_px = config.push_length / config.pixel_size
  ax.arrow(col, row, length_px * math.cos(angle), length_px * math.sin(angle), color=color,
           width=max(0.4, config.heightmap_size / 200), length_includes_head=True)
  ax.plot([col], [row], "o", color=color, ms=3)


def show_heightmap(ax, config, heights, action=None, title=None):
  # origin="lower": row index grows with y, so the picture is the table seen from above.
  ax.imshow(heights * 100, origin="lower", cmap="viridis", vmin=0, vmax=8)
  if action is not None:
    draw_push(ax, config, action)
  if title:
    ax.set_title(title, fontsize=8)
  ax.set_xticks([]), ax.set_yticks([])


def save_heightmap(path, config, heights, action=None, title=None):
  fig, ax = plt.subplots(figsize=(4, 4))
  show_heightmap(ax, config, heights, action, title)
  fig.tight_layout()
  fig.savefig(path, dpi=100)
  plt.close(fig)


def save_strip(path, config, heightmaps, actions, titles=None, max_frames=12):
  n = min(len(heightmaps), max_frames)
  fig, axes = plt.subplots(1, n, figsize=(2.2 * n, 2.4), squeeze=False)
  for i in range(n):
    show_heightmap(axes[0, i], config, heightmaps[i], actions[i] if i < len(actions) else None,
                   titles[i] if titles else f"step {i}")
  fig.tight_layout()
  fig.savefig(path, dpi=80)
  plt.close(fig)


def save_q_curve(path, predicted, true_return, title=""):
  fig, ax = plt.subplots(figsize=(5, 3))
  ax.plot(predicted, label="predicted Q of chosen push")
  ax.plot(true_return, label="true discounted return", linestyle="--")
  ax.set_xlabel("push"), ax.set_ylabel("value"), ax.set_title(title, fontsize=9)
  ax.legend(fontsize=8)
  fig.tight_layout()
  fig.savefig(path, dpi=100)
  plt.close(fig)


def save_action_heatmap(path, counts, title="action occurrence"):
  fig, ax = plt.subplots(figsize=(4, 4))
  im = ax.imshow(counts, origin="lower", cmap="magma")
  fig.colorbar(im, ax=ax, fraction=0.046)
  ax.set_title(title, fontsize=9)
  fig.tight_layout()
  fig.savefig(path, dpi=100)
  plt.close(fig)


def save_orientation_histogram(path, counts, n_rotations):
  fig, ax = plt.subplots(figsize=(5, 3))
  labels = [f"{r * 360 // n_rotations}°" for r in range(n_rotations)]
  total = max(1, int(np.sum(counts)))
  ax.bar(labels, np.asarray(counts) / total * 100)
  ax.set_ylabel("% of pushes"), ax.set_xlabel("push direction (0° = +x, towards the right goal)")
  fig.tight_layout()
  fig.savefig(path, dpi=100)
  plt.close(fig)


def save_learning_curves(path, records, keys=("completion_rate", "objects_sorted", "cubes_left",
                                              "cuboids_left", "change_rate", "mean_q", "mean_target",
                                              "loss", "epsilon")):
  """records: the metrics rows of one run, or {label: rows} for several runs in one figure."""
  runs = records if isinstance(records, dict) else {"": records}
  keys = [k for k in keys if any(k in r for rows in runs.values() for r in rows)]
  fig, axes = plt.subplots(len(keys), 1, figsize=(6, 2.2 * len(keys)), squeeze=False, sharex=True)
  for ax, k in zip(axes[:, 0], keys):
    for label, rows in runs.items():
      xs = [r["iteration"] for r in rows if k in r and r[k] is not None]
      ys = [r[k] for r in rows if k in r and r[k] is not None]
      ax.plot(xs, ys, label=label or None)
    ax.set_ylabel(k, fontsize=8)
  if len(runs) > 1:
    axes[0, 0].legend(fontsize=7)
  axes[-1, 0].set_xlabel("iteration")
  fig.tight_layout()
  fig.savefig(path, dpi=100)
  plt.close(fig)


def seed_series(runs, key, x="iteration"):
  """runs: [rows of seed 0, rows of seed 1, ...]. At the iterations every seed logged `key` at:
  (xs, seeds x values), xs the iterations or, for another x field, the seeds' mean of it there."""
  series = [{r["iteration"]: (r[x], r[key]) for r in rows if r.get(key) is not None} for rows in runs]
  its = sorted(set.intersection(*(set(s) for s in series))) if series else []
  xs = [float(np.mean([s[i][0] for s in series])) for i in its] if x != "iteration" else its
  return xs, np.array([[s[i][1] for i in its] for s in series])


def save_run_comparison(path, groups, keys=("completion_rate", "objects_sorted", "change_rate", "mean_q",
                                            "mean_target"), x="iteration"):
  """groups: {label: [rows of seed 0, rows of seed 1, ...]}: per label the mean over its seeds as a
  line, and the range from the lowest to the highest seed shaded, for configurations side by side.
  x: the row field on the x axis, drawn at the iterations every seed logged, at the seeds' mean
  there (seeds run apart differ in time, not in updates or pushes).
  Returns what it drew: {key: {label: (xs, mean, lowest, highest)}}."""
  keys = [k for k in keys if any(k in r for runs in groups.values() for rows in runs for r in rows)]
  drawn = {k: {} for k in keys}
  fig, axes = plt.subplots(len(keys), 1, figsize=(6, 2.2 * len(keys)), squeeze=False, sharex=True)
  for ax, k in zip(axes[:, 0], keys):
    for label, runs in groups.items():
      xs, ys = seed_series(runs, k, x)
      if not xs:
        continue
      drawn[k][label] = (xs, ys.mean(axis=0), ys.min(axis=0), ys.max(axis=0))
      line, = ax.plot(xs, ys.mean(axis=0), label=f"{label} ({len(runs)} seed{'s' if len(runs) > 1 else ''})")
      if len(runs) > 1:
        ax.fill_between(xs, ys.min(axis=0), ys.max(axis=0), color=line.get_color(), alpha=0.2)
    ax.set_ylabel(k, fontsize=8)
  axes[0, 0].legend(fontsize=7)
  axes[-1, 0].set_xlabel(x)
  fig.tight_layout()
  fig.savefig(path, dpi=100)
  plt.close(fig)
  return drawn
