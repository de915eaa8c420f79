"""Data parallelism over local devices with JAX's own SPMD partitioner (jit with shardings).

One code path for 1..N devices: a 1-D `Mesh` whose axis is the scene axis. Scene-batched arrays
(environment states, episode returns, evaluation scenes, the replay buffer's slots and the learner's
batch) are split along their leading axis; parameters, optimiser states and counters are replicated.
XLA inserts the collectives, so the loss mean over a sharded batch gives gradients averaged across
devices. With one device every sharding is trivial and the program is the single-device one.

Multi-host: call `jax.distributed.initialize()` on every host before anything else touches JAX
(`train.py --distributed`); `jax.devices()` then lists every host's devices and the same mesh spans
them.
"""

from __future__ import annotations

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

SCENE_AXIS = "scenes"


def check_visible(requested: int) -> int:
  """requested devices, or all visible ones for 0; ValueError when more are asked for than exist."""
  available = len(jax.devices())
  if requested < 0:
    raise ValueError(f"n_devices must be >= 0, got {requested}")
  if requested > available:
    raise ValueError(f"n_devices {requested} asked for, but only {available} devices are visible")
  return requested or available


def device_count_for(n_scenes: int, requested: int = 0) -> int:
  """Devices to use for n_scenes parallel scenes. requested 0: the most local devices that divide
  n_scenes evenly. A request that does not fit raises ValueError."""
  available = check_visible(requested)
  if requested == 0:
    return max(d for d in range(1, available + 1) if n_scenes % d == 0)
  if n_scenes % requested:
    raise ValueError(f"n_envs {n_scenes} is not a multiple of n_devices {requested}: every device "
                     f"steps the same number of scenes")
  return requested


def make_mesh(n_devices: int) -> Mesh:
  return Mesh(np.asarray(jax.devices()[:n_devices]), (SCENE_AXIS,))


def replicated(mesh: Mesh) -> NamedSharding:
  return NamedSharding(mesh, PartitionSpec())


def scene_sharded(mesh: Mesh) -> NamedSharding:
  return NamedSharding(mesh, PartitionSpec(SCENE_AXIS))


def split_leading(mesh: Mesh, tree):
  """A sharding per leaf: split along axis 0 where its length divides evenly, else replicated."""
  n = mesh.devices.size

  def one(x):
    shape = getattr(x, "shape", ())
    return scene_sharded(mesh) if len(shape) >= 1 and shape[0] % n == 0 else replicated(mesh)
  return jax.tree.map(one, tree)


def constrain_leading(mesh: Mesh | None, tree):
  """with_sharding_constraint to split_leading inside a jitted function; a no-op without a mesh."""
  if mesh is None or mesh.devices.size == 1:
    return tree
  return jax.lax.with_sharding_constraint(tree, split_leading(mesh, tree))
