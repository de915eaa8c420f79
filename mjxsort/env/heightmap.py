"""Top-down depth heightmap by vertical ray casting with `mjx.ray`."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from mjxsort.env.config import EnvConfig
from mjxsort.env.scene_xml import RAY_GEOM_GROUPS


def pixel_centres(config: EnvConfig) -> tuple[np.ndarray, np.ndarray]:
  """World x of each column and y of each row: x = -size/2 + (col + 0.5) * res (same for y)."""
  c = -config.half_size + (np.arange(config.heightmap_size) + 0.5) * config.pixel_size
  return c.astype(np.float32), c.astype(np.float32)


def pixel_to_world(config: EnvConfig, row, col):
  """World (x, y) of a pixel centre; works on numbers and arrays."""
  x = -config.half_size + (col + 0.5) * config.pixel_size
  y = -config.half_size + (row + 0.5) * config.pixel_size
  return x, y


def world_to_pixel(config: EnvConfig, x, y):
  """Pixel (row, col) containing world (x, y), as integers clipped to the map."""
  n = config.heightmap_size
  col = np.clip(np.floor((np.asarray(x) + config.half_size) / config.pixel_size), 0, n - 1)
  row = np.clip(np.floor((np.asarray(y) + config.half_size) / config.pixel_size), 0, n - 1)
  return row.astype(np.int32), col.astype(np.int32)


def cast_heightmap(config: EnvConfig, model: mjx.Model, data: mjx.Data):
  """Returns (heights (H, W) float32 in metres above the table, geom ids (H, W) int32, -1 = none).

  `data` needs up-to-date geom poses (after mjx.step, mjx.forward or mjx.kinematics). Rays are cast
  in chunks of rows to bound memory when this is vmapped over many scenes.
  """
  xs, ys = pixel_centres(config)
  n, rows = config.heightmap_size, config.rows_per_chunk
  origin_z = config.ray_origin_height
  down = jnp.array([0.0, 0.0, -1.0])

  def cast_one(x, y):
    return mjx.ray(model, data, jnp.stack([x, y, origin_z]), down, geomgroup=RAY_GEOM_GROUPS)

  def cast_rows(row_ys):
    gx, gy = jnp.meshgrid(jnp.asarray(xs), row_ys)  # (rows, W)
    return jax.vmap(jax.vmap(cast_one))(gx, gy)

  chunks = jnp.asarray(ys).reshape(n // rows, rows)
  dist, geom = jax.lax.map(cast_rows, chunks)
  dist, geom = dist.reshape(n, n), geom.reshape(n, n)
  heights = jnp.where(dist < 0, 0.0, jnp.maximum(origin_z - dist, 0.0))
  return heights.astype(jnp.float32), geom.astype(jnp.int32)


def changed_pixels(config: EnvConfig, before: jax.Array, after: jax.Array) -> jax.Array:
  """Number of pixels whose height changed by more than change_height and less than
  change_max_height (VPG's change detection)."""
  diff = jnp.abs(after.astype(jnp.float32) - before.astype(jnp.float32))
  return jnp.sum((diff > config.change_height) & (diff < config.change_max_height), axis=(-2, -1))


def push_height(config: EnvConfig, heights: jax.Array, row, col) -> jax.Array:
  """VPG rule: the maximum height within a finger-width window around (row, col)."""
  k = config.window_half_pixels
  padded = jnp.pad(heights, k)  # zero padding: outside the map is table level
  window = jax.lax.dynamic_slice(padded, (row, col), (2 * k + 1, 2 * k + 1))
  return jnp.max(window)


def world_to_pixel_jnp(config: EnvConfig, x, y):
  """Jittable world_to_pixel."""
  n = config.heightmap_size
  col = jnp.clip(jnp.floor((x + config.half_size) / config.pixel_size), 0, n - 1)
  row = jnp.clip(jnp.floor((y + config.half_size) / config.pixel_size), 0, n - 1)
  return row.astype(jnp.int32), col.astype(jnp.int32)
