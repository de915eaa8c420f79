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


def live_pool_indices(pool: State, key: jax.Array, n: int) -> jax.Array:
  """n random pool indices among scenes that still hold objects (a scene whose objects all
  started inside their own goal regions is already terminal and must not be stepped)."""
  live = ~pool.terminal
  logits = jnp.where(jnp.any(live), jnp.where(live, 0.0, -jnp.inf), 0.0)
  return jax.random.categorical(key, logits, shape=(n,))


def pick_from_pool(pool: State, index) -> State:
  return jax.tree.map(lambda x: x[index], pool)


def auto_reset_step(env: BinSortEnv, state: State, action, pool: State, pool_index) -> tuple[State, State]:
  """Steps one scene. Returns (transition, continuation): `transition` is the stepped state with
  the true next observation, reward and flags; `continuation` is the same state, or a pool scene
  (index `pool_index`) when the episode ended."""
  transition = env.step(state, action)
  done = transition.terminal | transition.truncated
  fresh = pick_from_pool(pool, pool_index)
  continuation = jax.tree.map(lambda a, b: jnp.where(done, a, b), fresh, transition)
  return transition, continuation
