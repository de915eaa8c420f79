"""q.png: predicted Q of the greedy pushes (mean_q) of Double DQN (the preset: target period 25
iterations) and with the default's (250, 1,000 iterations), of `--target plain` with both periods,
and of Double DQN with c = 0 (UCB off), over the first 2,000 iterations (seeds 0-1: mean and range), on
a symmetric-log axis; below, the objects sorted per episode. The period-25 runs with c = 1 are
those of the sections before; the figure is tiny-targets-2000-cpu/q.py's.
Run in docs/runs: python tiny-c0-target-period-cpu/q.py"""
import runpy

here = "tiny-c0-target-period-cpu"
q_figure = runpy.run_path("tiny-targets-2000-cpu/q.py", run_name="reuse")["q_figure"]
runs = {"double, period 25 (the preset)": "tiny-iterations-4000-cpu/it4000_u2",
        "plain, period 25": "tiny-targets-2000-cpu/plain_it2000",
        "plain, period 250": f"{here}/plain250_it2000",
        "double, period 250": f"{here}/double250_it1000",
        "double, period 25, c = 0": f"{here}/c0_it2000"}

q_figure(runs, lambda top, bottom: ((top, "mean_q", "-", None), (bottom, "objects_sorted", "-", None)),
         f"{here}/q.png", "predicted Q (symmetric log above 10)",
         "iteration (8 scenes, 2 updates of 15 each; gamma 0.99; target period in iterations)", bottom_legend=False)
