"""stuck_states.png: each stuck state's heightmap, its six closing pushes (magenta, none changed
the scene) and the sampled pushes that did change it (cyan)."""
import json, sys
import numpy as np, matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
from mjxsort import evaluation as ev, plots
run, _, _ = ev.load_run("checkpoints/best")
rows = json.load(open(sys.argv[1]))
maps = np.load(sys.argv[1].replace(".json", "_heightmaps.npz"))
names = list(maps.keys())
fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 4.4), squeeze=False)
for ax, name in zip(axes[0], names):
  mine = [r for r in rows if r["scene"] == name]
  moved = [r for r in mine if r["changed"] and not r["closing"]]
  plots.show_heightmap(ax, run.env, maps[name], None,
                       f"{name}: closing pushes (magenta), {len(moved)} of "
                       f"{sum(not r['closing'] for r in mine)} sampled that change it (cyan)")
  for r in mine:
    if r["closing"]:
      plots.draw_push(ax, run.env, r["action"], "magenta")
  for r in moved:
    plots.draw_push(ax, run.env, r["action"], "cyan")
  ax.title.set_fontsize(7)
  size = run.env.heightmap_size  # arrows past the edge would widen the axes
  ax.set_xlim(-0.5, size - 0.5), ax.set_ylim(-0.5, size - 0.5)
fig.tight_layout()
fig.savefig(sys.argv[2], dpi=100)
