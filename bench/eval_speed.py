"""Evaluation speed: seconds per push of a checkpoint with test-time adaptation, for scene batches
of each size (`EvalConfig.scenes_at_once`), on the first scenes of a scene set with every episode
cut to the same number of pushes (so a batch does not wait for its longest scene).

  python bench/eval_speed.py [--policy checkpoints/best] [--scenes validation] [--n-scenes 4]
                             [--pushes 3] [--at-once 1,4]
"""

import argparse
import dataclasses
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from common import emit  # noqa: E402
from mjxsort import cli, evaluation as ev, scenes as sc  # noqa: E402


def main():
  p = argparse.ArgumentParser()
  p.add_argument("--policy", default="checkpoints/best")
  p.add_argument("--scenes", default="validation", help="a shipped scene set's name or a scene file")
  p.add_argument("--n-scenes", type=int, default=4,
                 help="the set's first scenes; more than the set holds repeats it (as replays do)")
  p.add_argument("--pushes", type=int, default=3, help="every episode is cut to this many pushes")
  p.add_argument("--at-once", default="1,4", help="scene batch sizes (EvalConfig.scenes_at_once)")
  p.add_argument("--adapt-optimizer", default="sgd", choices=("training", "sgd"))
  p.add_argument("--adapt-lr", type=float, default=3e-4)
  args = p.parse_args()
  cli.enable_compilation_cache()  # as evaluate.py does: the first call is a user's first call
  run, q, mask = ev.load_run(args.policy)
  scene_set = sc.load_scenes(args.scenes)
  scene_list = [scene_set[i % len(scene_set)] for i in range(args.n_scenes)]
  # the step limit alone ends every episode (no extra steps per sorted object)
  env_config = dataclasses.replace(run.env, base_step_limit=args.pushes, step_limit_per_sorted=0)
  run = dataclasses.replace(run, env=env_config)
  env = ev.env_for_scenes(env_config, scene_list)
  specs = sc.batch_specs(scene_list, env.config)
  for at_once in (int(b) for b in args.at_once.split(",")):
    cfg = ev.EvalConfig(adapt_optimizer=args.adapt_optimizer, adapt_learning_rate=args.adapt_lr,
                        scenes_at_once=at_once)
    t0 = time.perf_counter()
    first_timing = {}
    ev.run_episodes(env, specs, "checkpoint", cfg, run, q, mask, timing=first_timing)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = ev.run_episodes(env, specs, "checkpoint", cfg, run, q, mask)
    seconds = time.perf_counter() - t0
    pushes = int(out["valid"].sum())
    emit(bench="eval_speed", policy=args.policy, scenes=args.scenes, n_scenes=len(scene_list),
         scenes_at_once=at_once, heightmap=env_config.heightmap_size, pushes=pushes,
         first_call_s=round(first, 1), compile_s=round(first_timing["compile_s"], 1), seconds=round(seconds, 2),
         s_per_push=round(seconds / max(pushes, 1), 3))


if __name__ == "__main__":
  main()
