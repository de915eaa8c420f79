"""Named configurations. `thesis` is the literal thesis schedule (the dataclass defaults)."""

from __future__ import annotations

import dataclasses

from mjxsort.env.config import tiny_env_config
from mjxsort.exploration import ExploreConfig
from mjxsort.networks import tiny_net_config
from mjxsort.replay import ReplayConfig
from mjxsort.dqn import AgentConfig
from mjxsort.training import RunConfig, TrainConfig


def thesis() -> RunConfig:
  return RunConfig()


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


PRESETS = {"thesis": thesis, "tiny": tiny}
DEFAULT_PRESET = "thesis"


def get(name: str) -> RunConfig:
  if name not in PRESETS:
    raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
  return PRESETS[name]()


def with_overrides(config: RunConfig, overrides: dict[str, dict]) -> RunConfig:
  """overrides: {"env": {...}, "agent": {...}, ...}; each dataclass re-validates its fields."""
  parts = {name: dataclasses.replace(getattr(config, name), **values) if values else getattr(config, name)
           for name, values in overrides.items()}
  return dataclasses.replace(config, **parts)
