"""Array-based rank-prioritized replay, all in device arrays, usable inside jit.

Sampling (VPG / thesis): transitions are ranked by priority (|TD error|); with the "power" scheme
the j-th lowest of n (j = 0..n-1) is drawn with probability (2j + 1) / n^2, the discrete form of
numpy's power(2) law that VPG draws from; "schaul" uses P(i) = rank(i)^-alpha / sum (rank 1 = the
highest priority). A batch is drawn without replacement (Gumbel top-k, the same law as drawing one
at a time and renormalising) and always holds the newest transition(s).
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import jax
import jax.numpy as jnp
from flax import struct


@dataclasses.dataclass(frozen=True)
class ReplayConfig:
  """Replay buffer and batch."""

  capacity: int = 2500
  """Transitions kept; the oldest is overwritten."""
  batch_size: int = 15
  """Transitions per update, the newest included."""
  prioritization: Literal["power", "schaul", "uniform"] = "power"
  """power: VPG's power law over ranks; schaul: (1/rank)^alpha; uniform: no prioritisation."""
  power_exponent: float = 2.0
  """Exponent a of the power law: rank j of n has probability ((j+1)^a - j^a) / n^a."""
  schaul_alpha: float = 0.7
  """alpha of Schaul et al.'s rank-based scheme."""
  newest_in_batch: int = 1
  """How many of the newest transitions are always in the batch."""
  obs_dtype: Literal["float16", "float32"] = "float16"
  """Storage dtype of heightmaps."""

  def __post_init__(self):
    if self.capacity < 2:
      raise ValueError(f"ReplayConfig.capacity must be >= 2, got {self.capacity}")
    if not 1 <= self.batch_size <= self.capacity:
      raise ValueError(f"ReplayConfig.batch_size must be in 1..capacity, got {self.batch_size}")
    if not 0 <= self.newest_in_batch <= self.batch_size:
      raise ValueError(f"ReplayConfig.newest_in_batch must be in 0..batch_size, got {self.newest_in_batch}")
    if self.power_exponent <= 0:
      raise ValueError("ReplayConfig.power_exponent must be positive")


@struct.dataclass
class Replay:
  obs: jax.Array        # (N, H, W)
  next_obs: jax.Array   # (N, H, W)
  action: jax.Array     # (N, 3) int32
  reward: jax.Array     # (N,) float32
  terminal: jax.Array   # (N,) bool
  changed: jax.Array    # (N,) bool
  label: jax.Array      # (N,) float32, the stored target of the "none" (VPG) mode
  priority: jax.Array   # (N,) float32
  count: jax.Array      # () int32 transitions ever added


@struct.dataclass
class Batch:
  index: jax.Array
  obs: jax.Array
  next_obs: jax.Array
  action: jax.Array
  reward: jax.Array
  terminal: jax.Array
  changed: jax.Array
  label: jax.Array


def init_replay(config: ReplayConfig, map_size: int) -> Replay:
  n, dt = config.capacity, jnp.dtype(config.obs_dtype)
  return Replay(
      obs=jnp.zeros((n, map_size, map_size), dt), next_obs=jnp.zeros((n, map_size, map_size), dt),
      action=jnp.zeros((n, 3), jnp.int32), reward=jnp.zeros(n, jnp.float32),
      terminal=jnp.zeros(n, bool), changed=jnp.zeros(n, bool), label=jnp.zeros(n, jnp.float32),
      priority=jnp.zeros(n, jnp.float32), count=jnp.zeros((), jnp.int32))


def size(replay: Replay) -> jax.Array:
  return jnp.minimum(replay.count, replay.priority.shape[0])


def add(replay: Replay, obs, next_obs, action, reward, terminal, changed, label) -> Replay:
  """Adds a batch of E transitions (leading axis E); they enter with the highest priority."""
  n = replay.priority.shape[0]
  e = action.shape[0]
  idx = (replay.count + jnp.arange(e)) % n
  valid = jnp.arange(n) < size(replay)
  top = jnp.max(jnp.where(valid, replay.priority, 0.0))
  top = jnp.where(replay.count > 0, top, 1.0)
  return replay.replace(
      obs=replay.obs.at[idx].set(obs.astype(replay.obs.dtype)),
      next_obs=replay.next_obs.at[idx].set(next_obs.astype(replay.obs.dtype)),
      action=replay.action.at[idx].set(action), reward=replay.reward.at[idx].set(reward),
      terminal=replay.terminal.at[idx].set(terminal), changed=replay.changed.at[idx].set(changed),
      label=replay.label.at[idx].set(label), priority=replay.priority.at[idx].set(top),
      count=replay.count + e)


def newest_indices(replay: Replay, k: int) -> jax.Array:
  n = replay.priority.shape[0]
  return (replay.count - 1 - jnp.arange(k)) % n


def sampling_logits(config: ReplayConfig, replay: Replay, exclude: jax.Array) -> jax.Array:
  """Log-probabilities (unnormalised) of drawing each slot; -inf for empty or excluded slots."""
  n = replay.priority.shape[0]
  valid = (jnp.arange(n) < size(replay)) & ~exclude
  m = jnp.sum(valid)
  # ascending rank among valid slots; invalid ones sorted last
  key = jnp.where(valid, replay.priority, jnp.inf)
  order = jnp.argsort(key, stable=True)
  rank_asc = jnp.zeros(n, jnp.int32).at[order].set(jnp.arange(n, dtype=jnp.int32))
  j = rank_asc.astype(jnp.float32)
  a = config.power_exponent
  if config.prioritization == "power":
    logits = jnp.log((j + 1) ** a - j ** a)
  elif config.prioritization == "schaul":
    rank_desc = m.astype(jnp.float32) - j  # 1 = highest priority
    logits = -config.schaul_alpha * jnp.log(jnp.maximum(rank_desc, 1.0))
  else:
    logits = jnp.zeros(n)
  return jnp.where(valid, logits, -jnp.inf)


def sample(config: ReplayConfig, replay: Replay, key: jax.Array) -> Batch:
  """Batch of `batch_size` distinct slots: the newest ones plus prioritised draws. Needs at least
  batch_size transitions in the buffer."""
  n = replay.priority.shape[0]
  k_new = config.newest_in_batch
  newest = newest_indices(replay, k_new)
  exclude = jnp.zeros(n, bool).at[newest].set(k_new > 0)
  logits = sampling_logits(config, replay, exclude)
  gumbel = jax.random.gumbel(key, (n,))
  _, drawn = jax.lax.top_k(logits + gumbel, config.batch_size - k_new)
  index = jnp.concatenate([newest, drawn]).astype(jnp.int32)
  return Batch(index=index, obs=replay.obs[index].astype(jnp.float32),
               next_obs=replay.next_obs[index].astype(jnp.float32), action=replay.action[index],
               reward=replay.reward[index], terminal=replay.terminal[index],
               changed=replay.changed[index], label=replay.label[index])


def update_priorities(replay: Replay, index: jax.Array, td_error: jax.Array) -> Replay:
  return replay.replace(priority=replay.priority.at[index].set(jnp.abs(td_error).astype(jnp.float32)))
