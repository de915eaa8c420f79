"""curves.png: the `fast` preset with 2 updates per iteration and a target refresh every 120
iterations (240 updates; this run, H200, 2026-12-21) against the same with the preset's 60 (120
updates; the sixth run, fast-u2-h200) and `fast` with 4 updates and 60 (240 updates; the fourth run,
fast-24sub-h100, H100), over training seconds (the chunks' wall time, compilation left out);
protocol.png: protocol completion (test step: plain SGD 3e-4) against iterations, this run and
the sixth. Run in docs/runs: python fast-u2-t120-h200/curves.py"""
import runpy

from mjxsort import compare, plots

# the sixth run's script: its evaluations and its protocol figure
sixth_script = runpy.run_path("fast-u2-h200/curves.py")

here = "fast-u2-t120-h200"
sixth = "fast-u2-h200"
# the protocol evaluations (3,000, 5,000 and 6,000: snapshots evaluated on the 2-core CPU; the others on the H200)
protocol = {
    "target every 120 iterations = 240 updates (this run)": {
        2000: f"{here}/it2000/eval-sgd3e-4", 3000: f"{here}/snapshot3000-eval-sgd3e-4-cpu",
        4000: f"{here}/snapshot4000-eval-sgd3e-4", 5000: f"{here}/snapshot5000-eval-sgd3e-4-cpu",
        6000: f"{here}/snapshot6000-eval-sgd3e-4-cpu", 6600: f"{here}/it6600/eval-sgd3e-4"},
    "target every 60 iterations = 120 updates (sixth run)": sixth_script["protocol_u2"],
}


if __name__ == "__main__":
  x = compare.X_AXES["train_s"]
  groups = {"2 updates, target every 240 updates (H200)": compare.load_seeds(f"{here}/it6600", "train_s"),
            "2 updates, target every 120 updates (H200)": compare.load_seeds(f"{sixth}/it8000", "train_s"),
            "4 updates, target every 240 updates (H100)": compare.load_seeds("fast-24sub-h100", "train_s")}
  plots.save_run_comparison(f"{here}/curves.png", groups,
                            keys=("objects_sorted", "completion_rate", "change_rate", "mean_q"), x=x)
  sixth_script["save_protocol_figure"](f"{here}/protocol.png", protocol)
  print(f"wrote {here}/curves.png, {here}/protocol.png")
