"""`python train.py`: train a push-sorting Q-policy. Every field of the configuration is a flag."""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

from mjxsort import cli, presets
from mjxsort.dqn import AgentConfig
from mjxsort.env.config import EnvConfig
from mjxsort.exploration import ExploreConfig
from mjxsort.networks import NetConfig
from mjxsort.replay import ReplayConfig
from mjxsort.training import RunConfig, TrainConfig

SECTIONS = (("env", EnvConfig), ("net", NetConfig), ("agent", AgentConfig), ("replay", ReplayConfig),
            ("explore", ExploreConfig), ("train", TrainConfig))
ALIASES = {"heightmap_size": ("--resolution",), "n_rotations": ("--rotations",),
           "batch_size": ("--batch",), "capacity": ("--buffer",), "use_mask": ("--mask",)}


def build_parser() -> argparse.ArgumentParser:
  p = argparse.ArgumentParser(description=__doc__)
  p.add_argument("--preset", default=presets.DEFAULT_PRESET, choices=sorted(presets.PRESETS),
                 help="base configuration that the flags modify (default: %(default)s)")
  p.add_argument("--out-dir", default=None, help="run directory (default: runs/<preset>-seed<seed>)")
  p.add_argument("--force", action="store_true", help="replace an existing run directory's contents")
  p.add_argument("--resume", default=None, metavar="DIR", help="continue the run in DIR exactly")
  p.add_argument("--quiet", action="store_true", help="no progress bar")
  p.add_argument("--time-limit", type=float, default=None, metavar="MIN",
                 help="stop, with a checkpoint, at the first chunk boundary from which one more "
                      "chunk, as long as the last, would end past MIN minutes of wall time (startup "
                      "and compilation included); --resume continues exactly")
  p.add_argument("--distributed", action="store_true",
                 help="several hosts: call jax.distributed.initialize() first (see README)")
  for name, cls in SECTIONS:
    cli.add_dataclass_flags(p, cls, title=f"{name} ({cls.__name__})", aliases=ALIASES)
  return p


def config_from_args(args) -> RunConfig:
  base = presets.get(args.preset)
  return presets.with_overrides(base, {name: cli.overrides_from_args(args, cls) for name, cls in SECTIONS})


def _fmt_time(s):
  s = int(s)
  return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


class Progress:
  def __init__(self, total, start, quiet):
    self.total, self.start_it, self.quiet, self.t0 = total, start, quiet, time.time()

  def show(self, it, extra=""):
    if self.quiet:
      return
    frac = it / self.total
    done = it - self.start_it
    elapsed = time.time() - self.t0
    eta = elapsed / done * (self.total - it) if done else float("nan")
    bar = "#" * int(30 * frac)
    eta_s = _fmt_time(eta) if math.isfinite(eta) else "?"
    sys.stderr.write(f"\r[{bar:<30}] {it}/{self.total} eta {eta_s} {extra}   ")
    sys.stderr.flush()
    if it >= self.total:
      sys.stderr.write("\n")


def summarize(raw: dict, iteration: int, wall: float) -> dict:
  r = {k: float(v) for k, v in raw.items()}
  ep = max(r["episodes"], 1.0)
  return dict(
      iteration=iteration, episodes=int(r["episodes"]),
      completion_rate=r["completed"] / ep if r["episodes"] else None,
      objects_sorted=r["sorted"] / ep if r["episodes"] else None,
      cubes_left=r["cubes_left"] / ep if r["episodes"] else None,
      cuboids_left=r["cuboids_left"] / ep if r["episodes"] else None,
      episode_return=r["episode_return"] / ep if r["episodes"] else None,
      episode_length=r["episode_length"] / ep if r["episodes"] else None,
      change_rate=r["changes"] / max(r["pushes"], 1.0),
      loss=r["loss"] / r["updates"] if r["updates"] else None,
      mask_loss=r["mask_loss"] / r["updates"] if r["updates"] else None,
      mean_target=r["target_sum"] / r["updates"] if r["updates"] else None,
      mean_q=r["q_sum"] / r["q_count"] if r["q_count"] else None,
      epsilon=r["epsilon"], gamma=r["gamma"], updates=int(r["updates"]),
      updates_per_s=r["updates"] / wall, pushes_per_s=r["pushes"] / wall, wall_s=wall)


def _warn_if_cpu(config: RunConfig):
  import jax
  if jax.default_backend() != "cpu" or config.env.heightmap_size <= 64:
    return
  t = config.train
  # one full-size update at batch 2 takes ~7.5 s on a 2-core CPU; scale by batch and count
  seconds = t.iterations * t.updates_per_iteration * 3.75 * config.replay.batch_size
  print(f"warning: no accelerator found; this configuration would take about "
        f"{seconds / 86400:.0f} days on this CPU. Try --preset tiny for a run that learns in "
        f"minutes.", file=sys.stderr)


def main(argv=None):
  args = build_parser().parse_args(argv)
  error = cli.prepare_compiler()
  if error:
    print(f"error: {error}", file=sys.stderr)
    return 2
  if args.distributed:
    import jax
    jax.distributed.initialize()
  try:
    if args.resume:
      run_dir = args.resume
      cfg_path = os.path.join(run_dir, "config.json")
      if not os.path.exists(cfg_path):
        raise ValueError(f"--resume {run_dir}: no config.json there")
      config = RunConfig.read(cfg_path)
      extra = cli.overrides_from_args(args, TrainConfig)
      config = presets.with_overrides(config, {"train": {k: v for k, v in extra.items() if k == "iterations"}})
      if args.update_splits is not None:  # memory only: the state and the updates stay the same
        config = presets.with_overrides(config, {"agent": {"update_splits": args.update_splits}})
    else:
      config = config_from_args(args)
      t = config.train
      seeds = f"seed{t.seed}" if t.n_seeds == 1 else f"seeds{t.seed}-{t.seed + t.n_seeds - 1}"
      run_dir = args.out_dir or os.path.join("runs", f"{args.preset}-{seeds}")
      if os.path.isdir(run_dir) and os.listdir(run_dir) and not args.force:
        raise ValueError(f"run directory {run_dir} exists and is not empty; pass --force to "
                         f"replace it, --resume {run_dir} to continue it, or choose --out-dir")
      if os.path.exists(run_dir) and not os.path.isdir(run_dir):
        raise ValueError(f"--out-dir {run_dir} is a file")
    if config.train.chunk_iterations > config.train.iterations:
      config = presets.with_overrides(config, {"train": {"chunk_iterations": config.train.iterations}})
    if args.time_limit is not None and not args.time_limit > 0:
      raise ValueError(f"--time-limit must be a positive number of minutes, got {args.time_limit}")
  except (ValueError, TypeError) as e:
    print(f"error: {e}", file=sys.stderr)
    return 2
  from mjxsort.device_memory import DoesNotFitError
  from mjxsort.run import train_loop
  limit_s = args.time_limit * 60 if args.time_limit else None
  warn = _warn_if_cpu
  for attempt in range(2):
    try:
      return train_loop(config, run_dir, resume=bool(args.resume), quiet=args.quiet,
                        progress_cls=Progress, summarize=summarize, warn=warn, time_limit_s=limit_s)
    except DoesNotFitError as e:
      # the split count changes memory only, not the run: choose it when the user did not
      if attempt or e.suggestion is None or args.update_splits is not None:
        print(f"error: {e}", file=sys.stderr)
        return 2
      config = presets.with_overrides(config, e.suggestion)
      print(f"note: {e}\nnote: continuing with --update-splits {config.agent.update_splits}",
            file=sys.stderr)
      warn = lambda c: None


if __name__ == "__main__":
  sys.exit(main())
