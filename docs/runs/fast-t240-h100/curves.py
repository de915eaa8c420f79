"""curves.png: `fast` with a target refresh every 240 iterations (480 updates; this run, seed 0,
H100, 2026-12-25) against the preset's 120 (240 updates): the seventh run (seed 0, H200) and the
one-command seeds 0-3 (H100s), over iterations; protocol.png: protocol completion (the scenes as
given, test step plain SGD 3e-4) against iterations, this run and the seventh.
Run in docs/runs: python fast-t240-h100/curves.py"""
import runpy

from mjxsort import compare, plots

seventh_script = runpy.run_path("fast-u2-t120-h200/curves.py")

here = "fast-t240-h100"
protocol = {
    "target every 480 updates (this run, H100)": {
        4000: f"{here}/eval-it4000", 6000: f"{here}/snapshot6000-eval-sgd3e-4-cpu",
        6300: f"{here}/eval-it6300"},
    "target every 240 updates (seventh run, H200; the preset)":
        seventh_script["protocol"]["target every 120 iterations = 240 updates (this run)"],
}

if __name__ == "__main__":
  one_command = [rows for k in range(4) for rows in compare.load_seeds(f"fast-seed{k}-onecmd-h100")]
  groups = {"target every 480 updates, seed 0 (this run, H100)": compare.load_seeds(here),
            "target every 240 updates, seed 0 (seventh run, H200)": compare.load_seeds("fast-u2-t120-h200/it6600"),
            "target every 240 updates, one-command seeds 0-3 (H100s)": one_command}
  plots.save_run_comparison(f"{here}/curves.png", groups,
                            keys=("objects_sorted", "completion_rate", "mean_q", "mean_target"))
  seventh_script["sixth_script"]["save_protocol_figure"](f"{here}/protocol.png", protocol)
  print(f"wrote {here}/curves.png, {here}/protocol.png")
