"""How the failed episodes of the gamma-0.8 and gamma-schedule protocol-2 evaluations ended, counted
as in tiny-gamma0-4000-cpu/failures.py. Run in docs/runs: python tiny-gamma08-sched-cpu/failures.py"""
import runpy

report = runpy.run_path("tiny-gamma0-4000-cpu/failures.py")["report"]
for run, stage in (("g08", "003000"), ("g08", "004000"), ("sched", "002000")):
  report(f"{run} iteration {stage}", f"tiny-gamma08-sched-cpu/{run}_eval_protocol-2_{stage}/seed*/traces.json")
