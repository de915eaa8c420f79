"""curves.png: `fast` seed 4 with one update per iteration and a target refresh every 240 of them
(this run, H100, 2026-12-25) against the preset's two updates per iteration with the same
240-update period (seed 4 in one command, another H100), over the seconds spent in training
chunks (compilation excluded), that is at equal wall time; updates.png: the same over updates.
Run in docs/runs: python fast-seed4-u1-h100/curves.py"""
from mjxsort import compare, plots

here = "fast-seed4-u1-h100"
KEYS = ("objects_sorted", "completion_rate", "mean_q", "mean_target")

if __name__ == "__main__":
  for name, x in (("curves", "train_s"), ("updates", "updates")):
    groups = {"1 update per iteration, seed 4 (this run)": compare.load_seeds(here, x),
              "2 updates per iteration, seed 4 (the preset)": compare.load_seeds("fast-pointwise-seed4-h100", x)}
    plots.save_run_comparison(f"{here}/{name}.png", groups, keys=KEYS, x=compare.X_AXES[x])
  print(f"wrote {here}/curves.png, {here}/updates.png")
