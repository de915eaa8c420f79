"""protocol.png: protocol-2 / validation-2 completion per seed after 1,000-4,000 iterations.
Run in docs/runs: python tiny-iterations-4000-cpu/protocol.py"""
import json

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt

here = "tiny-iterations-4000-cpu"
protocol = {1000: ["tiny-lr-cpu/eval_lr1e-3", "tiny-lr-cpu/eval_lr1e-3_s23"],
            2000: ["tiny-iterations-cpu/eval_it2000_u2", "tiny-iterations-cpu/eval_it2000_u2_s23"],
            3000: [f"{here}/eval_it3000_u2", f"{here}/eval_it3000_u2_s23"],
            4000: [f"{here}/eval_it4000_u2", f"{here}/eval_it4000_u2_s23"]}
validation = {it: [f"{here}/val_it{it}_u2", f"{here}/val_it{it}_u2_s23"] for it in (2000, 3000, 4000)}


def per_seed(dirs):
  out = {}
  for d in dirs:
    with open(f"{d}/results.json") as f:
      out.update({s: r["complete_pct"] for s, r in json.load(f)["per_seed"].items()})
  return out


fig, ax = plt.subplots(figsize=(6, 5))
for sets, style, name in ((protocol, "-o", "protocol-2"), (validation, ":s", "validation-2")):
  its = sorted(sets)
  rows = {it: per_seed(sets[it]) for it in its}
  for i, seed in enumerate(sorted(rows[its[0]])):
    ax.plot(its, [rows[it][seed] for it in its], style, color=f"C{i}", alpha=0.8,
            label=f"{seed}, {name}")
ax.axhline(92.5, color="gray", lw=1, ls="--", label="heuristic, protocol-2")
ax.set_xlabel("iteration (8 scenes, 2 updates of 15 each)")
ax.set_ylabel("complete %")
ax.set_xticks(sorted(protocol))
ax.legend(fontsize=7, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.15))
fig.tight_layout()
fig.savefig(f"{here}/protocol.png", dpi=100)
print(f"wrote {here}/protocol.png")
