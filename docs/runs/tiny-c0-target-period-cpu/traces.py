"""From the 2,000-iteration protocol-2 traces of c = 0 and of plain with the target period 250 (both
seeds): how the failed episodes ended, how many completions were of the 12 one-object scenes, and
the mean predicted Q of the pushes against their discounted true return (counted as in
tiny-targets-2000-cpu/traces.py). Run in docs/runs: python tiny-c0-target-period-cpu/traces.py"""
import runpy

summary = runpy.run_path("tiny-targets-2000-cpu/traces.py", run_name="reuse")["summary"]
for run in ("c0", "plain250"):
  summary(f"{run} iteration 2000", f"tiny-c0-target-period-cpu/{run}_eval_protocol-2_002000/seed*/traces.json")
