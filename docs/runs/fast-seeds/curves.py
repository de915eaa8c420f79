"""curves.png: the `fast` preset's seeds each trained in one 9-minute command (seeds 0 and 2 on an
H100, seed 1 on an H200 and again on another H100, 2026-12-22; seed 3 on a third H100 with the
flat optimiser, the same steps, 2026-12-24; seeds 4 on an H100 and 5 on an H200 with the 1x1
convolutions as products, the same sums, 2026-12-25) against seed 0's seventh run (two
commands, H200, 2026-12-21), over iterations; protocol.png: their protocol completion (test step: plain SGD 3e-4)
against iterations. Run in docs/runs: python fast-seeds/curves.py"""
import runpy

from mjxsort import compare, plots

sixth_script = runpy.run_path("fast-u2-h200/curves.py")  # its protocol figure
seventh = "fast-u2-t120-h200"
seventh_protocol = runpy.run_path(f"{seventh}/curves.py")["protocol"]  # its evaluations by iteration
protocol = {
    "seed 0, seventh run (two commands, H200)":
        seventh_protocol["target every 120 iterations = 240 updates (this run)"],
    "seed 0, one command (H100)": {2000: "fast-seed0-onecmd-h100/snapshot2000-eval-sgd3e-4",
                                   4200: "fast-seed0-onecmd-h100/eval-sgd3e-4"},
    "seed 2, one command (H100)": {2000: "fast-seed2-onecmd-h100/snapshot2000-eval-sgd3e-4-cpu",
                                   3600: "fast-seed2-onecmd-h100/eval-sgd3e-4"},
    "seed 1, one command (H100)": {2000: "fast-seed1-onecmd-h100/snapshot2000-eval-sgd3e-4-cpu",
                                   2700: "fast-seed1-onecmd-h100/eval-sgd3e-4"},
    "seed 3, one command (H100)": {2000: "fast-seed3-onecmd-h100/snapshot2000-eval-sgd3e-4-cpu",
                                   3800: "fast-seed3-onecmd-h100/eval-sgd3e-4-cpu"},
    "seed 4, one command, products (H100)": {4300: "fast-pointwise-seed4-h100/eval-sgd3e-4-cpu"},
    "seed 5, one command, products (H200)": {3800: "fast-seed5-h200/eval-sgd3e-4-cpu"},
}


if __name__ == "__main__":
  one_command = [*compare.load_seeds("fast-seed0-onecmd-h100"), *compare.load_seeds("fast-seed1-h200"),
                 *compare.load_seeds("fast-seed2-onecmd-h100"), *compare.load_seeds("fast-seed3-onecmd-h100")]
  # seed 1's H100 run apart: a group's curve ends with its shortest run (2,700 iterations)
  groups = {"seeds 0, 1 (H200), 2, 3: one 9-minute command each": one_command,
            "seed 1, one command on another H100": compare.load_seeds("fast-seed1-onecmd-h100"),
            "seeds 4 (H100), 5 (H200): one command each, products":
                [*compare.load_seeds("fast-pointwise-seed4-h100"), *compare.load_seeds("fast-seed5-h200")],
            "seed 0, seventh run (two commands)": compare.load_seeds(f"{seventh}/it6600")}
  plots.save_run_comparison("fast-seeds/curves.png", groups,
                            keys=("objects_sorted", "completion_rate", "change_rate", "mean_q"),
                            x=compare.X_AXES["iteration"])
  sixth_script["save_protocol_figure"]("fast-seeds/protocol.png", protocol,
                                       ylabel="protocol complete % (40 scenes)")
  print("wrote fast-seeds/curves.png, fast-seeds/protocol.png")
