"""`python -m mjxsort.compare OUT.png LABEL=RUN_DIR [LABEL=RUN_DIR ...]`: the learning curves of
several training runs in one figure, each run's seeds as their mean and range (a run directory of
train.py: its metrics.jsonl, or each seed directory's for --n-seeds)."""

from __future__ import annotations

import argparse
import json
import os

from mjxsort import checkpoint, plots


def load_seeds(run_dir: str) -> list[list[dict]]:
  """The metrics rows of each seed of a run directory."""
  dirs = checkpoint.side_by_side_seed_dirs(run_dir) or [run_dir]
  paths = [os.path.join(d, "metrics.jsonl") for d in dirs]
  missing = [os.path.dirname(p) for p in paths if not os.path.isfile(p)]
  if missing:
    raise ValueError(f"{run_dir}: no metrics.jsonl in {', '.join(missing)}; is it a train.py run directory?")
  runs = []
  for p in paths:
    with open(p) as f:
      rows = [json.loads(line) for line in f if line.strip()]
    if not rows:
      raise ValueError(f"{p}: no metrics rows yet")
    runs.append(rows)
  return runs


def _split_label(item: str) -> tuple[str, str, str]:
  """LABEL=RUN_DIR where either side may hold "=" ("gamma=0.99=runs/a", "a=runs/lr=0.1"): the first
  split whose right side is an existing directory, else the first "=" (the error then names it)."""
  for i, ch in enumerate(item):
    if ch == "=" and os.path.isdir(item[i + 1:]):
      return item[:i], "=", item[i + 1:]
  return item.partition("=")


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("out", help="PNG file to write (not overwritten unless --force)")
  p.add_argument("runs", nargs="+", metavar="LABEL=RUN_DIR")
  p.add_argument("--keys", default="completion_rate,objects_sorted,change_rate,mean_q,mean_target",
                 help="metrics to plot, one panel each")
  p.add_argument("--force", action="store_true", help="replace an existing OUT")
  args = p.parse_args(argv)
  if os.path.exists(args.out) and not args.force:
    p.error(f"{args.out} exists; pass --force to replace it")
  groups = {}
  for item in args.runs:
    label, sep, run_dir = _split_label(item)
    if not sep or not label or not run_dir:
      p.error(f"expected LABEL=RUN_DIR, got {item!r}")
    try:
      groups[label] = load_seeds(run_dir)
    except ValueError as e:
      p.error(str(e))
  plots.save_run_comparison(args.out, groups, tuple(k for k in args.keys.split(",") if k))
  print(f"wrote {args.out}")


if __name__ == "__main__":
  main()
