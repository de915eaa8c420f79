"""`python evaluate.py`: evaluate a policy on the thesis test protocol (or any scene file).

  python evaluate.py --policy RUN_DIR|heuristic|random [--scenes NAME|FILE] [--out DIR]
    (NAME: protocol, protocol-2, validation, validation-2; the validation sets are held out
    from the protocol, for choosing settings such as --adapt-lr)
  python evaluate.py --policy RUN_DIR_A RUN_DIR_B ... --out DIR   (separate runs of several seeds)
  (several seeds, of one --n-seeds run or separate runs: each seed, then mean +- std over them)
  python evaluate.py --policy RUN_DIR --adapt-lr-sweep 1e-4 3e-4 1e-3   (one evaluation per test
    step, <out>/adapt-lr-<step>/, then one table; the steps share one compiled program)
  python evaluate.py --policy RUN_DIR --mask-threshold-sweep 0.14 0.3 0.5   (the same per test-time
    mask threshold, <out>/mask-threshold-<T>/)
  python evaluate.py --policy RUN/snapshots/iteration-* --select-on validation --out DIR   (each
    on the held-out scenes, then only the best on --scenes: <out>/chosen/, <out>/selection.json)
  python evaluate.py --compare EVAL_A EVAL_B ...
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys

import numpy as np

# MuJoCo picks its OpenGL backend when it is first imported: headless machines need EGL.
if "--video" in sys.argv and "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
  os.environ["MUJOCO_GL"] = "egl"

from mjxsort import checkpoint, cli, machine, scenes as sc  # noqa: E402
from mjxsort.env.config import EnvConfig  # noqa: E402
from mjxsort.evaluation import EvalConfig  # noqa: E402


def build_parser():
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--policy", nargs="+", metavar="POLICY",
                 help="training run directory (config.json + policy.npz), heuristic or random; "
                      "several run directories (seeds of one configuration): each, then mean +- std")
  p.add_argument("--scenes", default="protocol",
                 help="'protocol' (the shipped 40 scenes), 'protocol-2' (the same with 1 cube and 1 cuboid), "
                      "'validation' / 'validation-2' (40 held-out scenes of each size, for choosing settings "
                      "such as --adapt-lr) or a scene file")
  p.add_argument("--out", default=None, help="output directory (default: <run>/eval or eval-<policy>)")
  p.add_argument("--force", action="store_true", help="overwrite an existing output directory")
  p.add_argument("--plot-episodes", type=int, default=4, help="episodes with Q-value curves and strips")
  p.add_argument("--video", action="store_true", help="render episode videos (needs an OpenGL backend)")
  p.add_argument("--compare", nargs="+", metavar="EVAL_DIR", help="one table of several evaluations")
  p.add_argument("--adapt-lr-sweep", nargs="+", type=float, metavar="LR",
                 help="evaluate once per test-time step size (checkpoints with adaptation only), each "
                      "in <out>/adapt-lr-<step>, then one table of the steps; instead of --adapt-lr")
  p.add_argument("--mask-threshold-sweep", nargs="+", type=float, metavar="T",
                 help="evaluate once per test-time mask threshold (checkpoints only), each in "
                      "<out>/mask-threshold-<T>, then one table; instead of --mask-threshold")
  p.add_argument("--select-on", metavar="SCENES",
                 help="choose among several --policy run directories (or a run's seeds) on these "
                      "held-out scenes (e.g. validation), then evaluate only the chosen one on --scenes: "
                      "highest Complete %%, then G_max, then lowest N_A (means over the replays with "
                      "--replays), then the order given. The candidates in <out>/select-on-<SCENES>/, "
                      "the chosen one in <out>/chosen/, the choice in <out>/selection.json")
  cli.add_dataclass_flags(p, EvalConfig, aliases={"adapt_learning_rate": ("--adapt-lr",)})
  cli.add_dataclass_flags(p, EnvConfig, prefix="env_", skip=("n_cubes", "n_cuboids"),
                          title="environment (heuristic and random policies only)")
  return p


def compare(dirs) -> str:
  from mjxsort.evaluation import results_table
  rows = []
  for d in dirs:
    path = _evaluation_file(d, "results.json") if os.path.isdir(d) else d
    if path is None or not os.path.exists(path):
      raise ValueError(f"--compare: no results.json in {d}")
    with open(path) as f:
      rows.append((os.path.basename(os.path.normpath(d)), json.load(f)))
  agent = lambda m, k: (m.get("config", {}).get("agent") or {}).get(k, "-")
  cols = [("gamma", lambda m: agent(m, "gamma")), ("schedule", lambda m: agent(m, "gamma_schedule")),
          ("loss", lambda m: agent(m, "loss")), ("target", lambda m: agent(m, "target")),
          ("UCB c", lambda m: (m.get("config", {}).get("explore") or {}).get("ucb_c", "-"))]
  table = results_table(rows, cols)
  per_scene = scene_differences(dirs)
  return table if per_scene is None else f"{table}\n\n{per_scene}"


def _evaluation_file(d: str, name: str) -> str | None:
  """d/name, or d/eval/name for a run directory evaluated into its default place; None if neither."""
  for path in (os.path.join(d, name), os.path.join(d, "eval", name)):
    if os.path.isfile(path):
      return path
  return None


def scene_differences(dirs) -> str | None:
  """Scene by scene, where evaluations of the same scene set part: how many scenes every one
  completed, none did, and a table of the others (sorted objects and pushes in each). None when
  an evaluation has no traces.json or the scene sets differ (nothing to pair)."""
  paths = [_evaluation_file(d, "traces.json") if os.path.isdir(d) else None for d in dirs]
  if len(paths) < 2 or None in paths:
    return None
  runs = []
  for path in paths:
    with open(path) as f:
      runs.append({t["scene"]: t for t in json.load(f)})
  if any(r.keys() != runs[0].keys() for r in runs):
    return None
  done = {s: [r[s]["completed"] for r in runs] for s in runs[0]}
  parted = [s for s, d in done.items() if len(set(d)) > 1]
  names = [os.path.basename(os.path.normpath(d)) for d in dirs]
  lines = [f"Per scene: {sum(all(d) for d in done.values())} of {len(done)} completed in every "
           f"evaluation, {sum(not any(d) for d in done.values())} in none, {len(parted)} in some "
           "(cells: sorted objects / pushes, * completed):"]
  if parted:
    lines += ["", "| scene | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    cell = lambda t: f"{'*' if t['completed'] else ''}{t['sorted']} / {t['pushes']}"
    lines += [f"| {s} | " + " | ".join(cell(r[s]) for r in runs) + " |" for s in parted]
  return "\n".join(lines)


def main(argv=None):
  args = build_parser().parse_args(argv)
  error = cli.prepare_compiler()
  if error:
    print(f"error: {error}", file=sys.stderr)
    return 2
  if args.compare:
    try:
      print(compare(args.compare))
    except ValueError as e:
      print(f"error: {e}", file=sys.stderr)
      return 2
    return 0
  if not args.policy:
    print("error: give --policy (a run directory, heuristic or random) or --compare", file=sys.stderr)
    return 2
  try:
    eval_config = EvalConfig(**cli.overrides_from_args(args, EvalConfig))
    scene_list = sc.load_scenes(args.scenes)
    policy = " ".join(args.policy)
    seed_runs = (checkpoint.side_by_side_seed_dirs(args.policy[0]) if len(args.policy) == 1
                 else _separate_runs(args))
    out = args.out or (f"eval-{policy}" if policy in ("heuristic", "random") else os.path.join(policy, "eval"))
    _check_sweep(args, eval_config)
    select_list = _check_selection(args, seed_runs)
    if eval_config.mask_threshold is not None and any(p in ("heuristic", "random") for p in args.policy):
      raise ValueError("--mask-threshold: the heuristic and random policies have no mask net; give run directories")
    env_flags = cli.overrides_from_args(args, EnvConfig, "env_")
    if env_flags and any(p not in ("heuristic", "random") for p in args.policy):
      # a checkpoint's environment is its run's: a flag here would be ignored, not applied
      flags = ", ".join("--env-" + k.replace("_", "-") for k in env_flags)
      raise ValueError(f"{flags}: the --env-* flags set the heuristic's and random policy's environment; "
                       "a run directory is evaluated in its own (its config.json)")
    if os.path.exists(out) and os.listdir(out) and not args.force:
      raise ValueError(f"output directory {out} exists and is not empty; pass --force to overwrite")
  except (ValueError, checkpoint.CheckpointError) as e:
    print(f"error: {e}", file=sys.stderr)
    return 2
  if select_list is not None:
    return _select_then_evaluate(args, seed_runs, eval_config, select_list, scene_list, out)
  sweep = _sweep_of(args)
  if sweep is None:
    return _evaluate_policies(args, policy, seed_runs, eval_config, scene_list, out)
  # a sweep: one evaluation per value in one process, so one compiled program
  field, values = sweep
  rows = []
  for value in values:
    step_out = os.path.join(out, f"{SWEEPS[field][1]}-{value:g}")
    code = _evaluate_policies(args, policy, seed_runs, dataclasses.replace(eval_config, **{field: value}),
                              scene_list, step_out)
    if code:
      return code
    with open(os.path.join(step_out, "results.json")) as f:
      rows.append((value, step_out, json.load(f)))
  table = _sweep_table(SWEEPS[field][2], rows)
  with open(os.path.join(out, "results.json"), "w") as f:
    json.dump(dict(sweep=[{field: v, "dir": os.path.basename(d), **_sweep_fields(r)} for v, d, r in rows],
                   swept=field, policy=policy, scenes=args.scenes, adapt_optimizer=eval_config.adapt_optimizer),
              f, indent=1)
  with open(os.path.join(out, "results.md"), "w") as f:
    f.write(f"# {SWEEPS[field][2].capitalize()} sweep of {policy} on {args.scenes} "
            f"(--adapt-optimizer {eval_config.adapt_optimizer})\n\n{table}\n")
  print(f"\n{table}\n\nwrote {out}/results.md and results.json (each value in its own directory)")
  return 0


def _evaluate_policies(args, policy: str, seed_runs, eval_config, scene_list, out: str) -> int:
  """One policy, or each seed then mean +- std over them, into out."""
  if not seed_runs:
    return _evaluate(args, policy, eval_config, scene_list, out)
  # several seeds trained side by side: each evaluated on its own, then mean +- std over seeds
  code, results = _evaluate_each(args, seed_runs, eval_config, scene_list, out)
  if code:
    return code
  summary = _over_seeds(results)
  # several directories are seeds where their runs differ in the seed alone; otherwise (a run's
  # snapshots, other settings) the mean +- std is over policies, and says so
  what = "seeds" if runs_are_seeds([r["config"] for r in results.values()]) else "policies"
  extra, table = {}, _seeds_table(results, summary, what)
  if eval_config.replays > 1:
    # each seed's figure as the mean of its replays: the seeds' spread without most of the rounding's
    replay_means = {k: {m: v["replays"]["over_replays"][m]["mean"] for m in METRICS} for k, v in results.items()}
    extra["over_seeds_of_replay_means"] = means = _over_seeds(replay_means)
    fmt = lambda k, spec: _mean_std(means, k, spec)
    table += (f"\nOver {len(results)} {what} of each one's mean over its {eval_config.replays} replays: complete "
              f"{fmt('complete_pct', '.1f')} %, G_max {fmt('gmax_mean', '.2f')}, change "
              f"{fmt('change_pct', '.1f')} %, N_A {fmt('na_mean', '.1f')}")
  with open(os.path.join(out, "results.json"), "w") as f:
    json.dump(dict(over_seeds=summary, per_seed={k: _metric_fields(v) for k, v in results.items()},
                   runs_are=what, policy=policy, scenes=args.scenes, **extra), f, indent=1)
  with open(os.path.join(out, "results.md"), "w") as f:
    f.write(f"# Evaluation of {policy} ({len(results)} {what}) on {args.scenes}\n\n{table}\n")
  print(table)
  print(f"\nwrote {out}/results.md and results.json (each in its own directory)")
  return 0


def _evaluate_each(args, runs, eval_config, scene_list, out: str):
  """Each run directory into out/<its output name>: (exit code, {name: its results.json})."""
  results = {}
  for d, name in zip(runs, output_names(runs)):
    code = _evaluate(args, d, eval_config, scene_list, os.path.join(out, name))
    if code:
      return code, results
    with open(os.path.join(out, name, "results.json")) as f:
      results[name] = json.load(f)
  return 0, results


def _check_selection(args, runs):
  """The --select-on scenes, after its refusals; None without it."""
  if args.select_on is None:
    return None
  if len(runs) < 2:
    raise ValueError("--select-on chooses among several --policy run directories (or a run's seeds); "
                     "give two or more")
  if _sweep_of(args) is not None:
    raise ValueError("--select-on chooses a policy at fixed settings: choose the setting first "
                     "(a sweep on held-out scenes), then the policy, not both in one command")
  if args.select_on == args.scenes or os.path.abspath(args.select_on) == os.path.abspath(args.scenes):
    raise ValueError(f"--select-on {args.select_on} names the scenes of --scenes: choosing on the scenes "
                     "that are reported is what it avoids; give held-out ones (validation)")
  try:
    return sc.load_scenes(args.select_on)
  except sc.SceneFileError as e:
    raise ValueError(f"--select-on: {e}") from None


def selection_score(result: dict) -> tuple:
  """What --select-on ranks a candidate's results.json by: (Complete %, G_max, N_A), the means over
  its replays where it has them."""
  figures = result["replays"]["over_replays"] if "replays" in result else None
  value = lambda k: figures[k]["mean"] if figures else result[k]  # noqa: E731
  return tuple(value(k) for k in ("complete_pct", "gmax_mean", "na_mean"))


def choose(scores) -> int:
  """Index of the best of several selection_score tuples: highest Complete %, then highest G_max,
  then lowest N_A (none where no scene completed: last), then the first given."""
  def key(i):
    complete, gmax, na = scores[i]
    return -complete, -gmax, float("inf") if na is None else na, i
  return min(range(len(scores)), key=key)


def _select_then_evaluate(args, runs, eval_config, select_list, scene_list, out: str) -> int:
  """Each run on the held-out scenes, then only the chosen one on --scenes, into out/chosen."""
  held_out = argparse.Namespace(**{**vars(args), "scenes": args.select_on})
  label = os.path.splitext(os.path.basename(os.path.normpath(args.select_on)))[0]
  code, results = _evaluate_each(held_out, runs, eval_config, select_list, os.path.join(out, f"select-on-{label}"))
  if code:
    return code
  names = list(results)
  scores = [selection_score(r) for r in results.values()]
  best = choose(scores)
  print(f"\nchose {runs[best]} on {args.select_on}; evaluating it on {args.scenes}", file=sys.stderr)
  code = _evaluate(args, runs[best], eval_config, scene_list, os.path.join(out, "chosen"))
  if code:
    return code
  over = " (means over the replays)" if eval_config.replays > 1 else ""
  rule = "highest Complete %, then G_max, then lowest N_A, then the order given"
  fmt = lambda v, spec: "-" if v is None else format(v, spec)  # noqa: E731
  rows = [f"| {'**' * (i == best)}{name}{'**' * (i == best)} | {fmt(c, '.1f')} | {fmt(g, '.3f')} | {fmt(n, '.1f')} |"
          for i, (name, (c, g, n)) in enumerate(zip(names, scores))]
  table = "\n".join([f"| policy | Complete %{over} | G_max | N_A |", "|---|---|---|---|", *rows])
  with open(os.path.join(out, "selection.json"), "w") as f:
    json.dump(dict(select_on=args.select_on, scenes=args.scenes, rule=rule, chosen=runs[best],
                   chosen_name=names[best], candidates=[
                       dict(policy=d, name=n, complete_pct=c, gmax_mean=g, na_mean=a, dir=f"select-on-{label}/{n}")
                       for d, n, (c, g, a) in zip(runs, names, scores)]), f, indent=1)
  with open(os.path.join(out, "chosen", "results.md")) as f:
    chosen_md = f.read()
  with open(os.path.join(out, "results.md"), "w") as f:
    f.write(f"# {names[best]} chosen among {len(runs)} policies on {args.select_on}, then on {args.scenes}\n\n"
            f"Chosen by: {rule}{over}.\n\n{table}\n\n{chosen_md}")
  print(f"\n{table}\n\nchosen: {runs[best]}\nwrote {out}/results.md and selection.json "
        f"(the candidates in select-on-{label}/, the chosen one on {args.scenes} in chosen/)")
  return 0


METRICS = ("complete_pct", "gmax_mean", "change_pct", "na_mean")


# the swept EvalConfig fields: (sweep flag, output directory prefix, table column, single-value flag)
SWEEPS = {"adapt_learning_rate": ("--adapt-lr-sweep", "adapt-lr", "test step", "--adapt-lr"),
          "mask_threshold": ("--mask-threshold-sweep", "mask-threshold", "mask threshold", "--mask-threshold")}


def _sweep_of(args):
  """(EvalConfig field, values) of the sweep asked for, or None."""
  if args.adapt_lr_sweep:
    return "adapt_learning_rate", args.adapt_lr_sweep
  if args.mask_threshold_sweep:
    return "mask_threshold", args.mask_threshold_sweep
  return None


def _check_sweep(args, eval_config):
  if args.adapt_lr_sweep and args.mask_threshold_sweep:
    raise ValueError("give one sweep at a time: --adapt-lr-sweep or --mask-threshold-sweep")
  sweep = _sweep_of(args)
  if sweep is None:
    return
  field, values = sweep
  flag, single = SWEEPS[field][0], SWEEPS[field][3]
  if getattr(args, field) is not None:
    raise ValueError(f"give either {single} or {flag}, not both")
  if any(p in ("heuristic", "random") for p in args.policy):
    what = "do not adapt" if field == "adapt_learning_rate" else "have no mask net"
    raise ValueError(f"{flag}: the heuristic and random policies {what}; give run directories")
  if field == "adapt_learning_rate":
    if not eval_config.adapt:
      raise ValueError("--adapt-lr-sweep sweeps the test-time adaptation step; it cannot go with --no-adapt")
    for lr in values:
      if not lr > 0:
        raise ValueError(f"--adapt-lr-sweep: every step must be positive, got {lr:g}")
  else:
    for t in values:
      if not 0 <= t < 1:
        raise ValueError(f"--mask-threshold-sweep: every threshold must be in [0, 1), got {t:g}")
  if len(set(values)) < len(values):
    raise ValueError(f"{flag}: values repeat: {values}")


def _sweep_fields(result: dict) -> dict:
  """The metrics of one value: a single policy's (with its replays' mean and std), or the mean over
  seeds ("over_seeds")."""
  if "over_seeds" in result:
    return {k: result[k] for k in ("over_seeds", "over_seeds_of_replay_means") if k in result}
  fields = _metric_fields(result)
  if "replays" in result:
    fields["over_replays"] = result["replays"]["over_replays"]
  return fields


def _sweep_table(column: str, rows) -> str:
  """One row per swept value: Complete %, G_max, Change %, N_A; mean +- std over the seeds for
  several, else over the replays where there are replays, else the scenes as given."""
  lines = [f"| {column} | Complete % | G_max | Change % | N_A |", "|---|---|---|---|---|"]
  for value, _, r in rows:
    spread = (r.get("over_seeds_of_replay_means") or r.get("over_seeds")
              or (r.get("replays") or {}).get("over_replays"))
    cells = []
    for k, spec in (("complete_pct", ".1f"), ("gmax_mean", ".2f"), ("change_pct", ".1f"), ("na_mean", ".1f")):
      if spread is not None:
        cells.append(_mean_std(spread, k, spec))
      else:
        cells.append("-" if r[k] is None else format(r[k], spec))
    lines.append(f"| {value:g} | " + " | ".join(cells) + " |")
  return "\n".join(lines)


def _separate_runs(args) -> list[str]:
  """Several --policy run directories: each a single run, with distinct names for the outputs."""
  runs = args.policy
  if not args.out:
    raise ValueError("several --policy run directories need --out")
  for d in runs:
    if d in ("heuristic", "random") or not os.path.isfile(os.path.join(d, "config.json")):
      raise ValueError(f"--policy {d}: several policies must all be run directories (config.json)")
    if checkpoint.side_by_side_seed_dirs(d):
      raise ValueError(f"--policy {d} holds several seeds itself; give its seed directories instead")
  output_names(runs)  # refuses the same directory twice
  return list(runs)


def output_names(dirs) -> list[str]:
  """One output name per run directory: the shortest ending of the paths that tells them apart,
  its parts joined by '-' (run/seed0/snapshots/iteration-001000 and run/seed1/... become
  seed0-snapshots-iteration-001000 and seed1-...), so seeds' snapshots of one stage do not clash."""
  parts = [os.path.abspath(d).strip(os.sep).split(os.sep) for d in dirs]
  if len({tuple(p) for p in parts}) < len(parts):
    raise ValueError(f"--policy names a directory more than once: {list(dirs)}")
  for k in range(1, max(len(p) for p in parts) + 1):
    names = ["-".join(p[-k:]) for p in parts]
    if len(set(names)) == len(names):
      return names
  return [f"{i}-{n}" for i, n in enumerate(names)]  # paths that join alike ("a-b/c", "a/b-c")


def _metric_fields(result: dict) -> dict:
  return {k: v for k, v in result.items()
          if k in ("n_scenes", "complete_ci95", "gmax_std", "na_std", "ended_by", *METRICS)}


def _mean_std(summary: dict, k: str, spec: str) -> str:
  """'mean +- std' of metric k in an _over_seeds summary, '-' where no value was there."""
  m = summary[k]
  return "-" if m["mean"] is None else f"{m['mean']:{spec}} +- {m['std']:{spec}}"


def _over_seeds(results: dict) -> dict:
  """mean and std (ddof 0) over seeds of each metric; N_A over the seeds that completed a scene."""
  out = {}
  for k in METRICS:
    values = [r[k] for r in results.values() if r[k] is not None]
    out[k] = dict(mean=float(np.mean(values)) if values else None,
                  std=float(np.std(values)) if values else None, n=len(values))
  return out


def runs_are_seeds(configs: list[dict]) -> bool:
  """Whether run configs (config.json's) are seeds of one configuration: each a different
  train.seed, and nothing else different."""
  def rest(config):
    train = {k: v for k, v in config.get("train", {}).items() if k not in ("seed", "n_seeds")}
    return {**config, "train": train}
  seeds = [c.get("train", {}).get("seed") for c in configs]
  return len(set(seeds)) == len(seeds) and all(rest(c) == rest(configs[0]) for c in configs)


def _seeds_table(results: dict, summary: dict, what: str) -> str:
  from mjxsort.evaluation import results_table
  table = results_table(list(results.items()))
  fmt = lambda k, spec: _mean_std(summary, k, spec)
  return (f"{table}\n\nOver {len(results)} {what} (mean +- std of their figures): complete "
          f"{fmt('complete_pct', '.1f')} %, G_max {fmt('gmax_mean', '.2f')}, change "
          f"{fmt('change_pct', '.1f')} %, N_A {fmt('na_mean', '.1f')}")


def _announce(policy, scenes, kind, eval_config, env_config, scene_list):
  """What is about to run, on stderr: the batch is one program, silent between its compile and its end."""
  import jax
  from mjxsort.evaluation import max_episode_steps, scene_batch
  adapt = ""
  if kind == "checkpoint":
    adapt = (f", test step: {eval_config.adapt_optimizer} {eval_config.adapt_learning_rate:g}"
             if eval_config.adapt else ", no adaptation")
    if eval_config.mask_threshold is not None:
      adapt += f", mask threshold {eval_config.mask_threshold:g}"
  backend = jax.default_backend()
  most = max_episode_steps(env_config, max(len(s.objects) for s in scene_list))
  n_dev, per_device = scene_batch(eval_config, kind, len(scene_list) * eval_config.replays)
  at_once = n_dev * per_device
  batches = (f", {at_once} scene{'s' * (at_once > 1)} at a time"
             if at_once < len(scene_list) * eval_config.replays else "")
  replays = f" x {eval_config.replays} replays" if eval_config.replays > 1 else ""
  print(f"evaluating {policy} on {scenes}: {len(scene_list)} scenes{replays}, at most {most} pushes each, "
        f"on {backend}{adapt}{batches}",
        file=sys.stderr)
  if backend == "cpu" and kind == "checkpoint" and env_config.heightmap_size >= 64:
    if at_once == 1:
      # measured on a 2-core CPU: checkpoints/best (64 x 64, six objects) with adaptation on the
      # 40 validation scenes, one at a time: 2,892 pushes in 27 min with compilation
      print("note: on a CPU a full-size network takes about 0.5 s per push at 64 x 64 with "
            "adaptation (2 cores), one scene after another: a 40-scene set of six objects takes "
            "about half an hour (27 min for 2,892 pushes); a GPU takes minutes", file=sys.stderr)
    else:
      # with per-scene weights in a batch, 1.36 s per push and scene at 16 scenes (0.48 s alone)
      print("note: on a CPU a full-size network in a batch of scenes is slow: the batch runs "
            "until its longest scene ends, computing every scene's step; a GPU takes minutes",
            file=sys.stderr)


def _evaluate(args, policy: str, eval_config, scene_list, out: str) -> int:
  """One policy on the scene list; writes results, traces and pictures to out."""
  import jax
  from mjxsort import evaluation as ev
  try:
    run = q = mask = None
    if policy in ("heuristic", "random"):
      kind = policy
      base_env = EnvConfig(**cli.overrides_from_args(args, EnvConfig, "env_"))
    else:
      kind = "checkpoint"
      run, q, mask = ev.load_run(policy)
      base_env = run.env
      if eval_config.mask_threshold is not None and not run.agent.use_mask:
        raise ValueError(f"--mask-threshold: {policy} was trained without a mask net (agent.use_mask false)")
    env = ev.env_for_scenes(base_env, scene_list)
    specs = sc.batch_specs(scene_list, env.config)
  except (ValueError, checkpoint.CheckpointError) as e:
    print(f"error: {e}", file=sys.stderr)
    return 2
  os.makedirs(out, exist_ok=True)
  _announce(policy, args.scenes, kind, eval_config, env.config, scene_list)
  # the replays run in the same batches as the scenes themselves: one program, one launch
  n = len(scene_list)
  all_specs = jax.tree.map(lambda *a: np.concatenate(a), *[
      ev.jittered_specs(specs, r, eval_config.replay_jitter_mm, eval_config.seed)
      for r in range(eval_config.replays)])
  timing = {}
  say_compiled = lambda s: print(f"compiled in {s:.1f} s", file=sys.stderr, flush=True)  # noqa: E731
  all_traces = ev.run_episodes(env, all_specs, kind, eval_config, run, q, mask, timing=timing,
                               on_compiled=say_compiled)
  pushes = int(all_traces["valid"].sum())
  timing = dict(compile_s=round(timing["compile_s"], 1), run_s=round(timing["run_s"], 1), pushes=pushes,
                episodes=len(all_traces["valid"]))
  print(f"ran {timing['episodes']} episodes ({pushes} pushes) in {timing['run_s']:.1f} s", file=sys.stderr,
        flush=True)
  gamma = run.agent.gamma if run else 0.99
  replay_records = [ev.episode_records(scene_list, jax.tree.map(lambda x: x[r * n:(r + 1) * n], all_traces), gamma,
                                       env.object_types)
                    for r in range(eval_config.replays)]
  traces = jax.tree.map(lambda x: x[:n], all_traces)
  records = replay_records[0]
  overall = ev.compute_metrics(records)
  subsets = sorted({r["subset"] for r in records})
  per_subset = {s: ev.compute_metrics([r for r in records if r["subset"] == s]) for s in subsets}
  config_dict = run.to_dict() if run else {"env": dataclasses.asdict(env.config)}
  if run:  # the threshold tested with, the run's where none was given
    eval_config = dataclasses.replace(eval_config, mask_threshold=ev.mask_threshold_for(eval_config, run))
  results = dict(overall, per_subset=per_subset, policy=policy, scenes=args.scenes,
                 eval=dataclasses.asdict(eval_config), config=config_dict, machine=machine.describe(env),
                 timing=timing)
  replay_line = ""
  if eval_config.replays > 1:
    per_replay = [_metric_fields(ev.compute_metrics(r)) for r in replay_records]
    summary = _over_seeds(dict(enumerate(per_replay)))
    results["replays"] = dict(jitter_mm=eval_config.replay_jitter_mm, over_replays=summary, per_replay=per_replay)
    replay_line = "\n" + _replays_line(eval_config, per_replay, summary) + "\n"
  name = os.path.basename(os.path.normpath(policy))
  table = ev.results_table([(name, overall)] + [(f"  {s}", m) for s, m in per_subset.items()])
  everything = [r for rs in replay_records for r in rs]
  results["stuck"] = stuck = ev.stuck_summary(everything, env.config)
  results["sorted_by_kind"] = ev.sorted_by_kind(records)
  table += ("\n\n" + _ended_line(replay_records, env.config.max_no_change) + _stuck_line(stuck)
            + _kinds_line(replay_records))
  with open(os.path.join(out, "results.json"), "w") as f:
    json.dump(results, f, indent=1)
  with open(os.path.join(out, "results.md"), "w") as f:
    adapt = ""  # adaptation applies to checkpoints only
    if run:
      adapt = (f", adapt: {eval_config.adapt_optimizer} step of {eval_config.adapt_learning_rate:g}"
               if eval_config.adapt else ", adapt=False")
      if run.agent.use_mask:
        adapt += f", mask threshold {eval_config.mask_threshold:g}"
    f.write(f"# Evaluation of {policy} on {args.scenes} ({len(records)} scenes{adapt})\n\n{table}\n{replay_line}")
  with open(os.path.join(out, "traces.json"), "w") as f:
    json.dump(records, f)
  if eval_config.replays > 1:
    with open(os.path.join(out, "replay_traces.json"), "w") as f:
      json.dump(replay_records[1:], f)  # replay r's episodes at index r - 1
  _pictures(out, env, scene_list, records, traces, args.plot_episodes)
  _stuck_picture(out, env.config, everything, stuck["episodes"])
  if args.video:
    _videos(out, env, scene_list, traces, args.plot_episodes)
  print(table + replay_line)
  print(f"\nwrote {out}/results.md, results.json, traces.json{', replay_traces.json' * (eval_config.replays > 1)} "
        "and pictures")
  return 0


def _ended_line(replay_records, max_no_change: int) -> str:
  """How the uncompleted episodes ended, over the scenes as given and, with replays, over all."""
  from mjxsort import evaluation as ev
  def counts(records):
    ended = ev.ended_by_counts(records)
    return (f"{len(records) - ended['goal']} of {len(records)}: {ended['no_change']} after more than "
            f"{max_no_change} pushes in a row without change, {ended['push_limit']} at the push limit")
  line = f"Not completed: {counts(replay_records[0])}"
  if len(replay_records) > 1:
    line += f"; over all {len(replay_records)} replays {counts([r for rs in replay_records for r in rs])}"
  return line + "."


def _kinds_line(replay_records) -> str:
  """Objects sorted per kind (cubes: the left goal, cuboids: the right), over the scenes as given
  and, with replays, over all."""
  from mjxsort import evaluation as ev
  def counts(kinds):
    share = lambda k: f"{kinds[k]['sorted']} of {kinds[k]['present']}" + (  # noqa: E731
        f" ({100 * kinds[k]['sorted'] / kinds[k]['present']:.0f} %)" if kinds[k]["present"] else "")
    return f"cubes {share('cubes')}, cuboids {share('cuboids')}"
  first = ev.sorted_by_kind(replay_records[0])
  if first is None:
    return ""
  line = f" Sorted: {counts(first)}"
  if len(replay_records) > 1:
    everything = ev.sorted_by_kind([r for rs in replay_records for r in rs])
    line += f"; over all {len(replay_records)} replays {counts(everything)}"
  return line + "."


def _stuck_line(stuck: dict) -> str:
  if not stuck["pushes"]:
    return ""
  share = lambda v: "-" if v is None else f"{100 * v:.0f} %"  # noqa: E731
  return (f" Of the pushes that closed the {stuck['episodes']} no-change truncations, "
          f"{share(stuck['near_edge_share'])} started within {100 * stuck['edge_m']:g} cm of the "
          f"workspace's edge (of all pushes in completed episodes: {share(stuck['completed_near_edge_share'])}); "
          "where they started: stuck_pushes.png.")


def _replays_line(eval_config, per_replay, summary) -> str:
  m = lambda k, spec: _mean_std(summary, k, spec)
  each = ", ".join(f"{r['complete_pct']:.1f}" for r in per_replay)
  return (f"Over {eval_config.replays} replays (the scenes as given, then each object moved by "
          f"N(0, {eval_config.replay_jitter_mm:g} mm) and turned by N(0, "
          f"{eval_config.replay_jitter_mm / 20:g}) rad, a new draw per replay; mean +- std): complete "
          f"{m('complete_pct', '.1f')} % ({each}), G_max {m('gmax_mean', '.2f')}, change "
          f"{m('change_pct', '.1f')} %, N_A {m('na_mean', '.1f')}")


def _pictures(out, env, scene_list, records, traces, n_plot):
  from mjxsort import plots
  c = env.config
  counts = np.zeros((c.heightmap_size, c.heightmap_size))
  orient = np.zeros(c.n_rotations)
  for r in records:
    for a in r["actions"]:
      counts[a[1], a[2]] += 1
      orient[a[0]] += 1
  plots.save_action_heatmap(os.path.join(out, "action_heatmap.png"), counts,
                            "chosen push start pixels (all scenes)")
  plots.save_orientation_histogram(os.path.join(out, "orientations.png"), orient, c.n_rotations)
  for i, r in enumerate(records[:n_plot]):
    k = min(len(r["actions"]), traces["frames"].shape[1])
    if k == 0:  # the scene was complete before the first push: no curve, no strip
      continue
    plots.save_q_curve(os.path.join(out, f"q_values_{i:02d}.png"), r["predicted_q"], r["true_return"],
                       f"{r['scene']}: predicted vs true discounted return")
    plots.save_strip(os.path.join(out, f"strip_{i:02d}.png"), c, traces["frames"][i][:k].astype(np.float32),
                     r["actions"][:k])


def _stuck_picture(out, config, records, n_stuck: int):
  """Start pixels of the pushes that closed the n_stuck no-change truncations (all replays), if any."""
  from mjxsort import evaluation as ev, plots
  stuck = ev.stuck_pushes(records, config.max_no_change)
  if not stuck:
    return
  counts = np.zeros((config.heightmap_size, config.heightmap_size))
  for a in stuck:
    counts[a[1], a[2]] += 1
  plots.save_action_heatmap(os.path.join(out, "stuck_pushes.png"), counts,
                            f"pushes closing the {n_stuck} no-change truncations")


def _videos(out, env, scene_list, traces, n_plot):
  try:
    import mujoco
    renderer = mujoco.Renderer(env.mj_model, 240, 320)
  except Exception as e:  # noqa: BLE001 - no OpenGL backend here
    print(f"warning: no videos: --video needs an OpenGL backend (MUJOCO_GL=egl or osmesa): {e}",
          file=sys.stderr)
    return
  import matplotlib.animation as animation
  import matplotlib.pyplot as plt
  data = mujoco.MjData(env.mj_model)
  for i in range(min(n_plot, len(scene_list))):
    frames = []
    for t in np.nonzero(traces["valid"][i])[0]:
      data.qpos[:] = traces["qpos"][i][t]
      mujoco.mj_forward(env.mj_model, data)
      renderer.update_scene(data, camera="oblique")
      frames.append(renderer.render())
    if not frames:
      continue
    fig = plt.figure(figsize=(3.2, 2.4))
    im = plt.imshow(frames[0])
    plt.axis("off")
    anim = animation.FuncAnimation(fig, lambda f: im.set_data(f), frames=frames, interval=400)
    anim.save(os.path.join(out, f"episode_{i:02d}.gif"), writer="pillow")
    plt.close(fig)
  renderer.close()


if __name__ == "__main__":
  sys.exit(main())
