"""protocol.png: protocol-2 completion, mean and range over seeds 0-1, of Double DQN (the preset),
`--target plain`, `--target none` and the MSE loss at gamma 0.99 after 1,000 and 2,000 iterations
(Double DQN's evaluations and the plot are those of tiny-gamma0-4000-cpu/protocol.py).
Run in docs/runs: python tiny-targets-2000-cpu/protocol.py"""
import runpy

here = "tiny-targets-2000-cpu"
gamma0_section = runpy.run_path("tiny-gamma0-4000-cpu/protocol.py")
double = gamma0_section["runs"]["gamma 0.99, c = 1"]["protocol-2"]
runs = {"double (Double DQN, Huber; the default)": {"protocol-2": {it: double[it] for it in (1000, 2000)}}}
for label, run in (("plain (DQN with a target net)", "plain"), ("none (VPG's stored labels)", "none"),
                   ("double, MSE loss", "mse")):
  runs[label] = {"protocol-2": {it: f"{here}/{run}_eval_protocol-2_{it:06d}" for it in (1000, 2000)}}
# no validation-2 sets: no setting is chosen from these rows
gamma0_section["plot"](runs, f"{here}/protocol.png", figsize=(6, 4.5), xticks=(1000, 2000))
