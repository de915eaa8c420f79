"""The thesis' exploration: epsilon-greedy with random pushes near objects, UCB over orientations."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp


@dataclasses.dataclass(frozen=True)
class ExploreConfig:
  """Exploration schedule and action selection."""

  epsilon_start: float = 0.9
  """epsilon at the first iteration."""
  epsilon_end: float = 0.05
  """epsilon after the decay, kept until the end."""
  epsilon_decay_iterations: int = 20000
  """Iterations over which epsilon falls linearly."""
  learning_starts: int = 800
  """The first iterations only explore (random pushes) and do not train."""
  ucb_c: float = 1.0
  """UCB confidence c over orientations; 0 = plain greedy."""
  object_height: float = 0.01
  """Pixels taller than this (m) count as objects for the random-push region."""
  dilation_kernel_224: int = 34
  """Max-pool kernel (pixels at 224 x 224, ~6 cm) that grows the object pixels into the region
  random pushes start from; scaled with the map size."""
  mask_threshold: float = 0.14
  """Actions whose mask probability is below this are masked out."""

  def __post_init__(self):
    for name in ("epsilon_start", "epsilon_end"):
      if not 0.0 <= getattr(self, name) <= 1.0:
        raise ValueError(f"ExploreConfig.{name} must be in [0, 1], got {getattr(self, name)}")
    if self.ucb_c < 0:
      raise ValueError(f"ExploreConfig.ucb_c must be >= 0, got {self.ucb_c}")
    if self.epsilon_decay_iterations < 0 or self.learning_starts < 0:
      raise ValueError("ExploreConfig iteration counts must be >= 0")


def epsilon(config: ExploreConfig, iteration) -> jax.Array:
  frac = jnp.clip(iteration / max(config.epsilon_decay_iterations, 1), 0.0, 1.0)
  eps = config.epsilon_start + frac * (config.epsilon_end - config.epsilon_start)
  return jnp.where(iteration < config.learning_starts, 1.0, eps)


def dilation_kernel(config: ExploreConfig, map_size: int) -> int:
  return max(1, int(round(config.dilation_kernel_224 * map_size / 224)))


def near_object_region(config: ExploreConfig, heights: jax.Array) -> jax.Array:
  """(H, W) bool: inside the max-pool dilation of object pixels (kernel k, zero padding k/2,
  trimmed to the map, as in the thesis)."""
  k = dilation_kernel(config, heights.shape[-1])
  tall = (heights > config.object_height).astype(jnp.float32)
  lo, hi = k // 2, k - 1 - k // 2
  grown = jax.lax.reduce_window(tall, 0.0, jax.lax.max, (k, k), (1, 1), ((lo, hi), (lo, hi)))
  return grown > 0


def random_action(config: ExploreConfig, heights: jax.Array, n_rotations: int, key) -> jax.Array:
  """Uniform rotation; uniform pixel in the near-object region (anywhere if there is none)."""
  kr, kp = jax.random.split(key)
  region = near_object_region(config, heights).reshape(-1)
  region = jnp.where(jnp.any(region), region, True)
  flat = jax.random.categorical(kp, jnp.where(region, 0.0, -jnp.inf))
  w = heights.shape[-1]
  r = jax.random.randint(kr, (), 0, n_rotations)
  return jnp.stack([r, flat // w, flat % w]).astype(jnp.int32)


def ucb_action(q_masked: jax.Array, counts: jax.Array, t, c: float) -> jax.Array:
  """argmax_r (max_pixels Q_r + c sqrt(ln t / N_r)), then the best pixel of that rotation.
  q_masked: (H, W, K); counts: (K,) greedy choices per rotation (starting at 1)."""
  h, w, k = q_masked.shape
  per_rotation = q_masked.reshape(h * w, k)
  best = jnp.max(per_rotation, axis=0)
  bonus = c * jnp.sqrt(jnp.log(jnp.maximum(t, 1).astype(jnp.float32)) / counts)
  r = jnp.argmax(best + bonus)
  flat = jnp.argmax(per_rotation[:, r])
  return jnp.stack([r, flat // w, flat % w]).astype(jnp.int32)
