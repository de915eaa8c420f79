"""protocol.png: protocol-2 / validation-2 completion, mean and range over seeds 0-1, of gamma 0.99
(c = 1, the preset), gamma 0.8 (c = 1), the gamma schedule (0 -> 0.99 over 500 iterations, c = 0)
and gamma 0 (c = 0) after 1,000-4,000 iterations (the schedule: 1,000-2,000); the gamma-0.99 and
gamma-0 evaluations and the plot are those of tiny-gamma0-4000-cpu/protocol.py.
Run in docs/runs: python tiny-gamma08-sched-cpu/protocol.py"""
import runpy

here = "tiny-gamma08-sched-cpu"
gamma0_section = runpy.run_path("tiny-gamma0-4000-cpu/protocol.py")
earlier = gamma0_section["runs"]
runs = {
    "gamma 0.99, c = 1": earlier["gamma 0.99, c = 1"],
    "gamma 0.8, c = 1": {s: {it: f"{here}/g08_eval_{s}_{it:06d}" for it in (1000, 2000, 3000, 4000)}
                         for s in ("protocol-2", "validation-2")},
    "gamma schedule, c = 0": {s: {it: f"{here}/sched_eval_{s}_{it:06d}" for it in (1000, 2000)}
                              for s in ("protocol-2", "validation-2")},
    "gamma 0, c = 0": earlier["gamma 0, c = 0"],
}
gamma0_section["plot"](runs, f"{here}/protocol.png", figsize=(7, 5))
