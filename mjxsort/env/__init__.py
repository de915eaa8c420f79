"""The bin-sorting environment."""

from mjxsort.env.config import EnvConfig, tiny_env_config
from mjxsort.env.sorting_env import BinSortEnv, SceneSpec, State

__all__ = ["EnvConfig", "tiny_env_config", "BinSortEnv", "SceneSpec", "State"]
