"""protocol.png: protocol-2 / validation-2 completion, mean and range over seeds 0-1, of gamma 0.99
(c = 1, the preset) and gamma 0 (c = 0) after 1,000-4,000 iterations.
Run in docs/runs: python tiny-gamma0-4000-cpu/protocol.py"""
import json
import os

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

here = "tiny-gamma0-4000-cpu"
four = "tiny-iterations-4000-cpu"
runs = {  # label -> scene set -> iteration -> evaluation directory (each seed's figures inside)
    "gamma 0.99, c = 1": {
        "protocol-2": {1000: "tiny-lr-cpu/eval_lr1e-3", 2000: "tiny-iterations-cpu/eval_it2000_u2",
                       3000: f"{four}/eval_it3000_u2", 4000: f"{four}/eval_it4000_u2"},
        "validation-2": {it: f"{four}/val_it{it}_u2" for it in (2000, 3000, 4000)}},
    "gamma 0, c = 0": {s: {it: f"{here}/eval_{s}_{it:06d}" for it in (1000, 2000, 3000, 4000)}
                       for s in ("protocol-2", "validation-2")},
}


def seeds(d):
  with open(f"{d}/results.json") as f:
    return [r["complete_pct"] for r in json.load(f)["per_seed"].values()]


def plot(runs, out, figsize=(6, 4.5), xticks=(1000, 2000, 3000, 4000)):
  """Each run's completion per stage on both scene sets (the mean of its seeds; band: the
  protocol-2 range); a scene set with no evaluation yet is left out."""
  fig, ax = plt.subplots(figsize=figsize)
  for i, (label, sets) in enumerate(runs.items()):
    for name, style in (("protocol-2", "-o"), ("validation-2", ":s")):
      its = [it for it, d in sorted(sets.get(name, {}).items()) if os.path.exists(f"{d}/results.json")]
      if not its:
        continue
      values = np.array([seeds(sets[name][it]) for it in its])
      ax.plot(its, values.mean(1), style, color=f"C{i}", label=f"{label}, {name}")
      if name == "protocol-2":
        ax.fill_between(its, values.min(1), values.max(1), color=f"C{i}", alpha=0.2)
  ax.axhline(92.5, color="gray", lw=1, ls="--", label="heuristic, protocol-2")
  ax.set_xlabel("iteration (8 scenes, 2 updates of 15 each)")
  ax.set_ylabel("complete %, mean of seeds 0-1 (band: protocol-2 range)")
  ax.set_xticks(xticks)
  ax.set_ylim(0, 100)
  ax.legend(fontsize=7, loc="lower right")
  fig.tight_layout()
  fig.savefig(out, dpi=100)
  print(f"wrote {out}")


if __name__ == "__main__":
  plot(runs, f"{here}/protocol.png")
