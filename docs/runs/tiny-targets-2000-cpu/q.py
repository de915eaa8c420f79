"""q.png: predicted Q of the greedy pushes (mean_q) and the episodes' mean return of Double DQN,
`--target plain`, `--target none` and Double DQN with the MSE loss at gamma 0.99 over the first
2,000 iterations (seeds 0-1: mean and range), on a symmetric-log axis, since plain's values pass
900 while Double DQN's stay under 14; below, the objects sorted per episode. Run in docs/runs: python tiny-targets-2000-cpu/q.py"""
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt

from mjxsort.compare import load_seeds
from mjxsort.plots import seed_series

here = "tiny-targets-2000-cpu"
runs = {"double (Double DQN, the default)": "tiny-iterations-4000-cpu/it4000_u2",
        "plain (DQN with a target net)": f"{here}/plain_it2000",
        "none (VPG's stored labels)": f"{here}/none_it2000",
        "double, MSE loss": f"{here}/mse_it2000"}


def series(run_dir, key, last=2000):
  """(iterations, seeds x values) at the iterations every seed logged, up to `last`."""
  return seed_series([[r for r in rows if r["iteration"] <= last] for rows in load_seeds(run_dir)], key)


def draw(runs, panels):
  """Each run's mean and range over its seeds, for each (axes, metric, line style, label suffix)."""
  for i, (label, run_dir) in enumerate(runs.items()):
    for ax, key, style, text in panels:
      its, values = series(run_dir, key)
      ax.plot(its, values.mean(0), style, color=f"C{i}", label=f"{label}: {text}" if text else label)
      ax.fill_between(its, values.min(0), values.max(0), color=f"C{i}", alpha=0.15)


def q_figure(runs, panels, out, top_label, x_label, bottom_legend=True):
  """Predicted-Q panel on a symmetric-log axis above an objects-sorted panel; `panels(top, bottom)`
  gives draw()'s panels."""
  fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 6.5), sharex=True, height_ratios=(2, 1))
  draw(runs, panels(top, bottom))
  top.axhline(14, color="gray", lw=1, ls="--", label="highest return any episode can have (14)")
  top.set_yscale("symlog", linthresh=10)
  top.set_ylabel(top_label)
  top.legend(fontsize=7, loc="upper left")
  bottom.set_ylabel("objects sorted per episode (of 2)")
  bottom.set_xlabel(x_label)
  if bottom_legend:
    bottom.legend(fontsize=7, loc="upper left")
  fig.tight_layout()
  fig.savefig(out, dpi=100)
  print(f"wrote {out}")


if __name__ == "__main__":  # tiny-c0-target-period-cpu/q.py reuses q_figure()
  q_figure(runs, lambda top, bottom: ((top, "mean_q", "-", "predicted Q"), (top, "episode_return", ":", "episode return"),
                                      (bottom, "objects_sorted", "-", None)),
           f"{here}/q.png", "value (symmetric log above 10)", "iteration (8 scenes, 2 updates of 15 each; gamma 0.99)")
