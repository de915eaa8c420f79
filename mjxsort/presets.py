"""Named configurations. `thesis` (the default) is the literal thesis schedule (the dataclass
defaults); `fast` spends a shorter run on many scenes in parallel, for one GPU in minutes."""

from __future__ import annotations

import dataclasses

from mjxsort.env.config import EnvConfig, tiny_env_config
from mjxsort.exploration import ExploreConfig
from mjxsort.networks import NetConfig, tiny_net_config
from mjxsort.replay import ReplayConfig
from mjxsort.dqn import AgentConfig
from mjxsort.training import RunConfig, TrainConfig


def thesis() -> RunConfig:
  return RunConfig()


def fast() -> RunConfig:
  """Meant for one GPU in minutes: one seed per run (more seeds: one run each, or --n-seeds N
  side by side), 16 scenes per iteration and 2 updates of batch 32 (the thesis: 1 scene, 1 update
  of 15), on a 64 x 64 heightmap (6.25 mm pixels; the thesis: 224 x 224, 1.8 mm) with the
  thesis-size nets in bf16. 3,000 iterations = 48,000 pushes and 5,900 updates. Schedules in
  iterations: epsilon decays over the first 600, learning starts after 800 pushes, a target update
  every 120 iterations (240 updates; with 60, i.e. 120 updates, the predicted Q overestimated and
  the same seed completed 10 % of the protocol after 4,900 iterations, against 60 % after 4,000),
  the gamma schedule over the first 300 iterations. With the GPU defaults (flat optimiser, 1x1
  convolutions as products) an iteration takes 78-81 ms on an H100 or H200 and compiling the chunk
  126-198 s with the shipped autotuning results. One 9-minute command per seed gave six seeds
  2,700-4,300 iterations and 5.0-72.5 % of the protocol (31 % on average); `checkpoints/best` is
  a run of 6,000 iterations in two commands with a target refresh every 240 iterations
  (docs/RESULTS.md). Two updates per iteration, not one: with one, the same command gave more
  iterations, fewer updates and less learning."""
  return RunConfig(
      env=EnvConfig(heightmap_size=64),
      net=NetConfig(compute_dtype="bfloat16"),
      agent=AgentConfig(target_update_interval=120, gamma_schedule_iterations=300),
      replay=ReplayConfig(capacity=10000, batch_size=32),
      explore=ExploreConfig(epsilon_decay_iterations=600, learning_starts=50),
      train=TrainConfig(iterations=3000, n_envs=16, updates_per_iteration=2, chunk_iterations=100,
                        checkpoint_interval=1000))


def tiny() -> RunConfig:
  """Learns on a 2-core CPU in a few minutes per seed: 32 x 32 map, 4 rotations, one cube and one
  cuboid, tiny nets, short schedules, 8 scenes in parallel, 2 updates of batch 15 per iteration
  (3.75 samples per push). 1,000 iterations: at 600 several seeds had only begun to learn; with
  1 update per iteration (the preset until 2026-12-16) 4 seeds sorted 0.45 of 2 objects per
  episode at the end, with 2 updates 1.08 at 1.5 x the CPU time, and more per CPU second
  (docs/RESULTS.md, "Updates per push")."""
  return RunConfig(
      # at 12.5 mm pixels a pushed cube changes only a few pixels: a lower change threshold
      env=tiny_env_config(n_cubes=1, n_cuboids=1, change_pixels_224=100),
      net=tiny_net_config(),
      agent=AgentConfig(target_update_interval=25),
      replay=ReplayConfig(capacity=1000),
      explore=ExploreConfig(epsilon_decay_iterations=250, learning_starts=40),
      train=TrainConfig(iterations=1000, n_envs=8, updates_per_iteration=2, chunk_iterations=50,
                        checkpoint_interval=200, reset_pool_size=16))


PRESETS = {"fast": fast, "thesis": thesis, "tiny": tiny}
DEFAULT_PRESET = "thesis"  # until a fast schedule is shown to learn as well (docs/RESULTS.md)


def get(name: str) -> RunConfig:
  if name not in PRESETS:
    raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
  return PRESETS[name]()


def with_overrides(config: RunConfig, overrides: dict[str, dict]) -> RunConfig:
  """overrides: {"env": {...}, "agent": {...}, ...}; each dataclass re-validates its fields."""
  parts = {name: dataclasses.replace(getattr(config, name), **values) if values else getattr(config, name)
           for name, values in overrides.items()}
  return dataclasses.replace(config, **parts)
