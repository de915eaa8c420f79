"""Auto-reset for training: a finished episode continues from a fresh scene.

Resetting means dropping and settling objects, which costs as much physics as a push; computing it
for every scene at every step (as `where` under vmap must) would double the cost. Instead a pool of
freshly reset scenes is made once per chunk of training, and a finished scene is replaced by a
random member of the pool.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mjxsort.env.sorting_env import BinSortEnv, State


def make_reset_pool(env: BinSortEnv, key: jax.Array, size: int) -> State:
  """`size` freshly reset scenes (leading axis = pool index)."""
  return jax.vmap(env.reset)(jax.random.split(key, size))


def _pick(pool: State, index):
  return jax.tree.map(lambda x: x[index], pool)


def auto_reset_step(env: BinSortEnv, state: State, action, pool: State, pool_index) -> tuple[State, State]:
  """Steps one scene. Returns (transition, continuation): `transition` is the stepped state with
  the true next observation, reward and flags; `continuation` is the same state, or a pool scene
  (index `pool_index`) when the episode ended."""
  transition = env.step(state, action)
  done = transition.terminal | transition.truncated
  fresh = _pick(pool, pool_index)
  continuation = jax.tree.map(lambda a, b: jnp.where(done, a, b), fresh, transition)
  return transition, continuation
