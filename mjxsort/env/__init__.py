"""The bin-sorting environment."""

import contextlib
import sys

# MJX prints its optional Warp backend's import failures on stdout, where the benches write their
# JSON lines: sent to stderr instead (here, before any module below imports MJX)
with contextlib.redirect_stdout(sys.stderr):
  from mujoco import mjx  # noqa: F401

from mjxsort.env.config import EnvConfig, tiny_env_config  # noqa: E402
from mjxsort.env.sorting_env import BinSortEnv, SceneSpec, State  # noqa: E402

__all__ = ["EnvConfig", "tiny_env_config", "BinSortEnv", "SceneSpec", "State"]
