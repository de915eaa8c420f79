"""`python -m mjxsort.compare OUT.png LABEL=RUN_DIR [LABEL=RUN_DIR ...]`: the learning curves of
several training runs in one figure, each run's seeds as their mean and range (a run directory of
train.py: its metrics.jsonl, or each seed directory's for --n-seeds). `--x updates` or `--x pushes`
puts runs with different scenes or updates per iteration on a common axis; a label given twice pools
the seeds of its runs."""

from __future__ import annotations

import argparse
import json
import os

from mjxsort import checkpoint, plots


# the x axes and the row field each reads: the iteration, or a running total load_seeds adds to each row
X_AXES = {"iteration": "iteration", "updates": "updates so far", "pushes": "pushes so far",
          "train_s": "seconds in chunks so far (compilation excluded)"}


def _n_envs(seed_dir: str) -> int:
  path = os.path.join(seed_dir, "config.json")
  try:
    with open(path) as f:
      n = json.load(f)["train"]["n_envs"]
  except (OSError, ValueError, KeyError, TypeError) as e:
    raise ValueError(f"{seed_dir}: pushes need the run's scenes per iteration, train.n_envs of its "
                     f"config.json ({type(e).__name__}: {e})") from None
  if not isinstance(n, int) or n <= 0:
    raise ValueError(f"{path}: train.n_envs must be a positive integer, got {n!r}")
  return n


def _add_totals(rows: list[dict], n_envs: int | None) -> None:
  """Running totals of updates, pushes and chunk seconds, each row's as of its iteration."""
  updates = seconds = 0.0
  for r in rows:
    updates += r.get("updates") or 0
    seconds += r.get("wall_s") or 0.0
    r["updates so far"], r["seconds in chunks so far (compilation excluded)"] = updates, seconds
    if n_envs is not None:
      r["pushes so far"] = r["iteration"] * n_envs


def load_seeds(run_dir: str, x: str = "iteration") -> list[list[dict]]:
  """The metrics rows of each seed of a run directory, with the running totals of X_AXES."""
  if x not in X_AXES:
    raise ValueError(f"unknown x axis {x!r}; choose one of {sorted(X_AXES)}")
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
    _add_totals(rows, _n_envs(os.path.dirname(p)) if x == "pushes" else None)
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
  p.add_argument("--x", default="iteration", choices=sorted(X_AXES),
                 help="the x axis: iteration, or running totals of updates, pushes (from each run's "
                      "config.json) or seconds spent in chunks; a run's seeds are drawn at their "
                      "common iterations, at the mean of their totals there")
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
      # a label given again pools that run's seeds with the earlier ones (seeds trained apart)
      groups[label] = groups.get(label, []) + load_seeds(run_dir, args.x)
    except ValueError as e:
      p.error(str(e))
  plots.save_run_comparison(args.out, groups, tuple(k for k in args.keys.split(",") if k), x=X_AXES[args.x])
  print(f"wrote {args.out}")


if __name__ == "__main__":
  main()
