"""How the failed episodes of the gamma-0 protocol-2 evaluations ended: by the no-change rule (the
last 6 pushes without change; "loops" repeating one or two pushes) or at the step limit.
Run in docs/runs: python tiny-gamma0-4000-cpu/failures.py"""
import glob
import json


def count(pattern):
  """(no-change endings, of them loops, step-limit endings) of the failed episodes in the traces."""
  no_change = loops = step_limit = 0
  for path in sorted(glob.glob(pattern)):
    with open(path) as f:
      for r in json.load(f):
        if r["completed"]:
          continue
        if r["pushes"] >= 6 and all(abs(x + 0.5) < 1e-6 for x in r["rewards"][-6:]):
          no_change += 1
          loops += len({tuple(a) for a in r["actions"][-6:]}) <= 2
        else:
          step_limit += 1
  return no_change, loops, step_limit


def report(label, pattern):
  no_change, loops, step_limit = count(pattern)
  print(f"{label}: {no_change} by the no-change rule ({loops} repeating 1-2 pushes), "
        f"{step_limit} at the step limit")


if __name__ == "__main__":
  for stage in ("003000", "004000"):
    report(f"iteration {stage}", f"tiny-gamma0-4000-cpu/eval_protocol-2_{stage}/seed*/traces.json")
