"""protocol.png: protocol-2 completion, mean and range over seeds 0-1, of Double DQN (the preset:
c = 1, target period 25 iterations), `--target plain` with the preset's period and with 250,
Double DQN with the period 250 (1,000 only) and Double DQN with c = 0, after 1,000 and 2,000
iterations (the preset's and plain-25's evaluations are those of the sections before; the plot is
tiny-gamma0-4000-cpu/protocol.py's). Run in docs/runs: python tiny-c0-target-period-cpu/protocol.py"""
import runpy

here = "tiny-c0-target-period-cpu"
gamma0_section = runpy.run_path("tiny-gamma0-4000-cpu/protocol.py")
double = gamma0_section["runs"]["gamma 0.99, c = 1"]["protocol-2"]
stages = (1000, 2000)
runs = {
    "double, period 25, c = 1 (the preset)": {"protocol-2": {it: double[it] for it in stages}},
    "plain, period 25": {"protocol-2": {it: f"tiny-targets-2000-cpu/plain_eval_protocol-2_{it:06d}" for it in stages}},
    "plain, period 250": {"protocol-2": {it: f"{here}/plain250_eval_protocol-2_{it:06d}" for it in stages}},
    "double, period 250": {"protocol-2": {1000: f"{here}/double250_eval_protocol-2_001000"}},
    "double, period 25, c = 0": {"protocol-2": {it: f"{here}/c0_eval_protocol-2_{it:06d}" for it in stages}},
}
gamma0_section["plot"](runs, f"{here}/protocol.png", figsize=(6, 4.5), xticks=stages)
