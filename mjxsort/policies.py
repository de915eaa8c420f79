"""Reference policies: a scripted heuristic that uses the true object poses, and a random policy.

Both are jittable functions `(env, state, key) -> action` for one scene; vmap them for batches.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mjxsort.env import heightmap as hm
from mjxsort.env.scene_xml import CUBE
from mjxsort.env.sorting_env import BinSortEnv, State


def random_action(env: BinSortEnv, state: State, key: jax.Array) -> jax.Array:
  """Uniform over all rotations and pixels."""
  c = env.config
  del state
  hi = jnp.array([c.n_rotations, c.heightmap_size, c.heightmap_size])
  return jax.random.randint(key, (3,), 0, hi).astype(jnp.int32)


def _yaw(quat):
  return 2 * jnp.arctan2(quat[..., 3], quat[..., 0])


def heuristic_action(env: BinSortEnv, state: State, key: jax.Array) -> jax.Array:
  """Push the active object nearest to its goal region straight towards that goal (cubes to -x,
  cuboids to +x), starting far enough behind it that the push-height window misses it. After a push
  without change it picks a random active object instead, to get out of blocked situations."""
  c = env.config
  qpos = state.data.qpos.reshape(c.n_objects, 7)
  pos, yaw = qpos[:, :3], _yaw(qpos[:, 3:])
  half = jnp.asarray(env.half_sizes)
  is_cube = jnp.asarray(env.object_types) == CUBE
  goal_sign = jnp.where(is_cube, -1.0, 1.0)            # direction of the own goal along x
  distance = c.goal_boundary - goal_sign * pos[:, 0]   # how far the object is from its goal
  extent_x = jnp.abs(half[:, 0] * jnp.cos(yaw)) + jnp.abs(half[:, 1] * jnp.sin(yaw))
  behind = extent_x + c.window_half_pixels * c.pixel_size + c.finger_width / 2 + 0.004
  start_x = pos[:, 0] - goal_sign * behind
  limit = c.half_size - c.finger_width / 2 - c.wall_margin
  feasible = state.active & (jnp.abs(start_x) <= limit)
  score = jnp.where(feasible, distance, jnp.inf)
  nearest = jnp.argmin(score)
  random_pick = jax.random.categorical(key, jnp.where(state.active, 0.0, -jnp.inf))
  target = jnp.where(state.no_change_count > 0, random_pick, nearest)
  row, col = hm.world_to_pixel_jnp(c, start_x[target], pos[target, 1])
  rotation = jnp.where(is_cube[target], c.n_rotations // 2, 0)
  return jnp.stack([rotation, row, col]).astype(jnp.int32)
