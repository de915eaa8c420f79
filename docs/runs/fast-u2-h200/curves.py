"""curves.png: the `fast` preset with 2 updates per iteration (this run, H200, 2026-12-21) against
`fast` as it is, 4 updates (fast-24sub-h100, H100, 2026-12-15), over training seconds (the chunks'
wall time, compilation left out); protocol.png: protocol completion (test step: plain SGD 3e-4)
against iterations. Run in docs/runs: python fast-u2-h200/curves.py"""
import json

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt

from mjxsort import compare, plots

here = "fast-u2-h200"
# the protocol evaluations of this section's policies (3,000: a snapshot of the 4,900 run,
# evaluated on the 2-core CPU; the others on the H200)
protocol_u2 = {1500: f"{here}/it1500/eval-sgd3e-4", 3000: f"{here}/snapshot3000-eval-sgd3e-4-cpu",
               4900: f"{here}/it4900/eval-sgd3e-4", 8000: f"{here}/it8000/eval-sgd3e-4"}


def complete_pct(d):
  with open(f"{d}/results.json") as f:
    return json.load(f)["complete_pct"]


def save_protocol_figure(path, series, ylabel="protocol complete % (40 scenes, seed 0)"):
  """Protocol completion against iterations, one line per {label: {iteration: evaluation dir}};
  the stages evaluated on the CPU (directories ending in -cpu) marked."""
  fig, ax = plt.subplots(figsize=(6, 4))
  for label, evals in series.items():
    its = sorted(evals)
    ax.plot(its, [complete_pct(evals[it]) for it in its], "-o", label=label)
    for it in its:
      if evals[it].endswith("-cpu"):
        ax.annotate("CPU", (it, complete_pct(evals[it])), textcoords="offset points", xytext=(4, 6), fontsize=8)
  ax.axhline(95, color="gray", ls="--", lw=1, label="thesis (40,000 iterations)")
  ax.set_xlabel("iteration (16 scenes, 2 updates of 32 each)")
  ax.set_ylabel(ylabel)
  ax.set_ylim(0, 100)
  ax.legend(fontsize=8)
  fig.tight_layout()
  fig.savefig(path, dpi=100)


if __name__ == "__main__":
  x = compare.X_AXES["train_s"]
  groups = {"fast, 2 updates per iteration (H200)": compare.load_seeds(f"{here}/it8000", "train_s"),
            "fast, 4 updates per iteration (H100)": compare.load_seeds("fast-24sub-h100", "train_s")}
  plots.save_run_comparison(f"{here}/curves.png", groups,
                            keys=("objects_sorted", "completion_rate", "change_rate", "mean_q"), x=x)
  save_protocol_figure(f"{here}/protocol.png", {"fast, 2 updates per iteration": protocol_u2})
  print(f"wrote {here}/curves.png, {here}/protocol.png")
