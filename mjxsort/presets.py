"""Named configurations. `thesis` (the default) is the literal thesis schedule (the dataclass
defaults); `fast` spends a shorter run on many scenes in parallel, for one GPU in minutes."""

from __future__ import annotations

import dataclasses

from mjxsort.env.config import tiny_env_config
from mjxsort.exploration import ExploreConfig
from mjxsort.networks import NetConfig, tiny_net_config
from mjxsort.replay import ReplayConfig
from mjxsort.dqn import AgentConfig
from mjxsort.training import RunConfig, TrainConfig


def thesis() -> RunConfig:
  return RunConfig()


def fast() -> RunConfig:
  """One GPU in under 9 minutes, compilation included (measured on an H100: ~4 min to compile,
  386 ms per iteration): 16 scenes per iteration and 3 updates of batch 15 (the thesis: 1 scene,
  1 update), bf16 convolutions, 700 iterations = 11,200 pushes and ~1,950 updates. Schedules in
  iterations cover the same shares of the run as in the thesis (epsilon decay over the first half,
  learning after ~800 pushes, a target update every 300 updates, the gamma schedule over the first
  quarter). Not yet shown to reach the thesis' quality: see docs/RESULTS.md."""
  return RunConfig(
      net=NetConfig(compute_dtype="bfloat16"),
      agent=AgentConfig(target_update_interval=100, gamma_schedule_iterations=175),
      replay=ReplayConfig(capacity=10000),
      explore=ExploreConfig(epsilon_decay_iterations=350, learning_starts=50),
      train=TrainConfig(iterations=700, n_envs=16, updates_per_iteration=3, chunk_iterations=100,
                        checkpoint_interval=700))


def tiny() -> RunConfig:
  """Learns on a 2-core CPU in a few minutes: 32 x 32 map, 4 rotations, one cube and one cuboid,
  tiny nets, short schedules, 8 scenes in parallel."""
  return RunConfig(
      # at 12.5 mm pixels a pushed cube changes only a few pixels: a lower change threshold
      env=tiny_env_config(n_cubes=1, n_cuboids=1, change_pixels_224=100),
      net=tiny_net_config(),
      agent=AgentConfig(target_update_interval=25),
      replay=ReplayConfig(capacity=1000),
      explore=ExploreConfig(epsilon_decay_iterations=250, learning_starts=40),
      train=TrainConfig(iterations=600, n_envs=8, chunk_iterations=50, checkpoint_interval=200,
                        reset_pool_size=16))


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
