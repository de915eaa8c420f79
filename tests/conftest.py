import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# A persistent compilation cache: the CLI tests start several processes that compile the same
# programs; the cache is inherited by them through the environment.
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", "/tmp/mjxsort-test-jax-cache")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")

import functools  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from mjxsort.env.config import tiny_env_config  # noqa: E402
from mjxsort.env.sorting_env import BinSortEnv, SceneSpec  # noqa: E402


def pytest_collection_modifyitems(items):
  """The slow tests first (a stable sort: otherwise in file order): with -n 2, one of them left for
  last would run alone at the end while the other process has nothing left to do."""
  items.sort(key=lambda item: item.get_closest_marker("slow") is None)


@functools.lru_cache(maxsize=None)
def tiny_env(**overrides) -> BinSortEnv:
  """Tiny environments are cached: building and compiling them is the slow part of the tests."""
  return BinSortEnv(tiny_env_config(**overrides))


@functools.lru_cache(maxsize=None)
def jitted(env):
  return jax.jit(env.reset_to), jax.jit(env.step)


def spec(env, placements):
  """SceneSpec with `placements` = {slot: (x, y, yaw)}; other slots inactive."""
  n = env.config.n_objects
  pos = np.zeros((n, 3), np.float32)
  pos[:, 2] = np.nan
  yaw = np.zeros(n, np.float32)
  active = np.zeros(n, bool)
  for i, (x, y, a) in placements.items():
    pos[i, :2] = (x, y)
    yaw[i] = a
    active[i] = True
  return SceneSpec(pos=pos, yaw=yaw, active=active)


@pytest.fixture
def env11():
  """One cube slot (0) and one cuboid slot (1), 32 x 32 map, 4 rotations."""
  return tiny_env(n_cubes=1, n_cuboids=1)
