"""From the 2,000-iteration protocol-2 traces of plain, none and MSE (both seeds): how the failed
episodes ended (counted as in tiny-gamma0-4000-cpu/failures.py), how many completions were of the
12 one-object scenes, and the mean predicted Q of the pushes against their discounted true return.
Run in docs/runs: python tiny-targets-2000-cpu/traces.py"""
import glob
import json
import runpy

report = runpy.run_path("tiny-gamma0-4000-cpu/failures.py")["report"]


def summary(label, pattern):
  """The failure count, the one-object completions and the test-time Q of the traces matching pattern."""
  report(label, pattern)
  episodes = [r for path in sorted(glob.glob(pattern)) for r in json.load(open(path))]
  done = [r for r in episodes if r["completed"]]
  q = [x for r in episodes for x in r["predicted_q"]]
  true = [x for r in episodes for x in r["true_return"]]
  print(f"  {len(done)} completed, {sum(r['sorted'] == 1 for r in done)} of them one-object scenes; "
        f"{len(q)} pushes: predicted Q {sum(q) / len(q):.1f}, discounted true return {sum(true) / len(true):.1f}")


if __name__ == "__main__":  # tiny-c0-target-period-cpu/traces.py reuses summary()
  for run in ("plain", "none", "mse"):
    summary(f"{run} iteration 2000", f"tiny-targets-2000-cpu/{run}_eval_protocol-2_002000/seed*/traces.json")
