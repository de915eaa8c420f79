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


def _extent(half, yaw, theta):
  """Half extent of a box footprint (half sizes x, y; yaw) along the direction theta."""
  rel = yaw - theta
  return jnp.abs(half[..., 0] * jnp.cos(rel)) + jnp.abs(half[..., 1] * jnp.sin(rel))


# Candidate classes of the heuristic, best first (see heuristic_action).
_CLEAR_GOAL, _CLEAR_DIAGONAL, _SIDESTEP_BLOCKED, _BLOCKED_GOAL, _SIDESTEP_OTHER = 0.0, 1.0, 2.0, 3.0, 4.0


def heuristic_action(env: BinSortEnv, state: State, key: jax.Array) -> jax.Array:
  """A scripted policy that uses the true object poses.

  Candidates are, per active object, a push straight towards its goal (cubes to -x, cuboids to +x),
  two pushes 45 degrees off it (where K is a multiple of 8) and two sideways pushes (+-y, where K is
  a multiple of 4), each started just far enough behind the object that the push-height window
  misses it. A candidate is feasible when the start lies inside the workspace and the window there
  is clear of every other object (otherwise the finger would ride over the target). Preference,
  best first: a goal push whose corridor holds no object of the other type (nearest to its goal
  first); a clear diagonal push of an object whose straight push is blocked or infeasible (near a
  wall the diagonal start needs less room behind the object); a sideways push of such an object; a
  blocked goal push; any other sideways push. After k pushes in a row without change it takes the
  (k+1)-th best candidate, so that it never repeats a useless push. Deterministic: `key` is unused.
  Of two sidesteps it prefers the one away from the object blocking the goal push (with none beside
  it, the one towards the centre line), and it does not sidestep an object into the wall (the
  objects it could not sort were stuck in the corners of the wrong region, docs/RESULTS.md)."""
  del key
  c = env.config
  k = c.n_rotations
  qpos = state.data.qpos.reshape(c.n_objects, 7)
  pos, yaw = qpos[:, :2], _yaw(qpos[:, 3:])
  half = jnp.asarray(env.half_sizes)
  types = jnp.asarray(env.object_types)
  goal_sign = jnp.where(types == CUBE, -1.0, 1.0)           # direction of the own goal along x
  distance = c.goal_boundary - goal_sign * pos[:, 0]        # how far each object is from its goal
  goal_rot = jnp.where(types == CUBE, k // 2, 0)
  # candidate 0: straight to the goal; then +-45 degrees off it (K a multiple of 8); then +-y sidesteps
  columns = [goal_rot]
  if k % 8 == 0:
    columns += [(goal_rot + k // 8) % k, (goal_rot - k // 8) % k]
  n_toward = len(columns)
  if k % 4 == 0:
    columns += [jnp.full_like(goal_rot, k // 4), jnp.full_like(goal_rot, 3 * k // 4)]
  rotations = jnp.stack(columns, 1)
  n, m = rotations.shape
  theta = rotations.astype(jnp.float32) * (2 * jnp.pi / k)
  direction = jnp.stack([jnp.cos(theta), jnp.sin(theta)], -1)           # (n, m, 2)
  normal = jnp.stack([-direction[..., 1], direction[..., 0]], -1)
  along = _extent(half[:, None], yaw[:, None], theta)                     # (n, m)
  across = _extent(half[:, None], yaw[:, None], theta + jnp.pi / 2)
  window = (c.window_half_pixels + 1.5) * c.pixel_size
  limit = c.half_size - c.finger_width / 2 - c.wall_margin
  start = jnp.clip(pos[:, None] - direction * (along + window)[..., None], -limit, limit)
  offset = pos[:, None] - start
  behind = jnp.sum(offset * direction, -1)
  sideways = jnp.abs(jnp.sum(offset * normal, -1))
  row, col = hm.world_to_pixel_jnp(c, start[..., 0], start[..., 1])
  height = jax.vmap(lambda r, q: hm.push_height(c, state.obs, r, q))(row.ravel(), col.ravel()).reshape(n, m)
  feasible = (state.active[:, None] & (behind >= along + (c.window_half_pixels + 0.5) * c.pixel_size)
              & (sideways <= 0.5 * across) & (height < 0.005))

  # Corridor: the other objects that the pushed object would run into on its way.
  rel = pos[None, None, :, :] - pos[:, None, None, :]                     # (n, m, n, 2): j - i
  t = jnp.sum(rel * direction[:, :, None], -1)
  s = jnp.abs(jnp.sum(rel * normal[:, :, None], -1))
  theta_j = theta[:, :, None]
  along_j = _extent(half[None, None], yaw[None, None], theta_j)
  across_j = _extent(half[None, None], yaw[None, None], theta_j + jnp.pi / 2)
  is_goal = jnp.arange(m)[None, :] == 0
  is_toward = jnp.arange(m)[None, :] < n_toward                            # straight or diagonal
  reach = jnp.where(is_toward, distance[:, None], 0.06)[..., None]
  other = state.active[None, None, :] & ~jnp.eye(n, dtype=bool)[:, None, :]
  other_type = types[None, None, :] != types[:, None, None]
  in_corridor = other & (t > 0) & (t < reach + along[..., None] + along_j + 0.01) & (
      s < across[..., None] + across_j + 0.005)
  blocked = jnp.any(in_corridor & jnp.where(is_toward[..., None], other_type, True), -1)
  out_along = jnp.sum(pos[:, None] * direction, -1)           # how far out from the centre, along the push
  room = c.half_size - out_along - along                                     # free space to the wall
  # A sidestep away from the centre line that would end within a finger width of the wall counts as
  # blocked: an object in a corner of the wrong region has no room behind it for any goal push.
  # (an object within 5 mm of the centre line has no outward side: float noise must not pick one)
  outward = ~is_toward & (out_along > 0.005)
  blocked = blocked | (~is_toward & (room < 0.03)) | (outward & (room < c.push_length + c.finger_width))
  goal_blocked = blocked[:, 0] | ~feasible[:, 0]
  klass = jnp.where(is_goal, jnp.where(blocked, _BLOCKED_GOAL, _CLEAR_GOAL),
                    jnp.where(is_toward,
                              jnp.where(blocked | ~goal_blocked[:, None], jnp.inf, _CLEAR_DIAGONAL),
                              jnp.where(blocked, jnp.inf,
                                        jnp.where(goal_blocked[:, None], _SIDESTEP_BLOCKED, _SIDESTEP_OTHER))))
  # Of two sidesteps, the one away from the nearest object that blocks the goal push (otherwise it
  # steps back into the same lane), or, with none beside it, the one towards the centre line.
  goal_blockers = in_corridor[:, 0] & other_type[:, 0]                      # (n, n)
  nearest = jnp.argmin(jnp.where(goal_blockers, t[:, 0], jnp.inf), -1)
  blocker_dy = jnp.where(jnp.any(goal_blockers, -1), pos[nearest, 1] - pos[:, 1], 0.0)
  toward_blocker = direction[..., 1] * blocker_dy[:, None] > 0
  worse_side = ~is_toward & jnp.where(jnp.abs(blocker_dy)[:, None] > 1e-3, toward_blocker, outward)
  # Within a class, nearer the goal first.
  within = jnp.clip(distance[:, None] + jnp.where(worse_side, 0.25, 0.0), 0, 0.99)
  score = jnp.where(feasible, klass + within, jnp.inf).ravel()
  # After k pushes without change the scene is the one just pushed: take the (k+1)-th best candidate,
  # so that every retry is a different push (sampling repeated the best one, docs/RESULTS.md).
  # Nothing feasible: the active objects' pushes from wherever their starts clip to, in column
  # order (goal, diagonals, sidesteps), nearest object first.
  fallback = jnp.where(state.active[:, None], jnp.arange(m)[None, :] + within, jnp.inf).ravel()
  score = jnp.where(jnp.any(jnp.isfinite(score)), score, fallback)
  n_ranked = jnp.maximum(jnp.sum(jnp.isfinite(score)), 1)
  pick = jnp.argsort(score)[state.no_change_count % n_ranked]
  i, j = pick // m, pick % m
  return jnp.stack([rotations[i, j], row[i, j], col[i, j]]).astype(jnp.int32)
