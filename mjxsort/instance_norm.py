"""Instance norm (+ optional ReLU) with statistics in float32 and a hand-written backward pass.

The forward pass keeps only its input (in the activation dtype) and two per-(sample, channel)
float32 statistics for the backward pass, which recomputes the normalised values from them,
instead of the full-size float32 intermediates autodiff through `flax.linen.InstanceNorm` on a
float32 copy may keep. Measured on an H100 (docs/PERFORMANCE.md) this gains only ~2 % per update
and ~13 % compile time: XLA had fused most of those casts already. The backward takes the three
gradients from two sums per (sample, channel) instead of four full-size reductions: 2.6 and
7.5 % off the `fast` training iteration in two same-machine pairs on an H100
(docs/PERFORMANCE.md, fifty-fifth session).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

_AXES = (1, 2)  # (B, H, W, C): statistics over H, W per sample and channel


def _normalise(x, mean, rstd):
  return (x.astype(jnp.float32) - mean) * rstd


def _statistics(x, eps):
  x32 = x.astype(jnp.float32)
  mean = jnp.mean(x32, axis=_AXES, keepdims=True)
  var = jnp.mean(jnp.square(x32 - mean), axis=_AXES, keepdims=True)  # two-pass: no cancellation
  return mean, jax.lax.rsqrt(var + eps)


def _fwd(x, scale, bias, eps, relu):
  mean, rstd = _statistics(x, eps)
  y = _normalise(x, mean, rstd) * scale + bias
  if relu:
    y = jnp.maximum(y, 0.0)
  return y.astype(x.dtype), (x, scale, bias, mean, rstd)


@functools.partial(jax.custom_vjp, nondiff_argnums=(3, 4))
def instance_norm(x, scale, bias, eps: float = 1e-5, relu: bool = False):
  """x (B, H, W, C) any float dtype; scale, bias (C,) float32. Returns x's dtype."""
  return _fwd(x, scale, bias, eps, relu)[0]


def _bwd(eps, relu, res, dy):
  x, scale, bias, mean, rstd = res
  xhat = _normalise(x, mean, rstd)
  dy = dy.astype(jnp.float32)
  if relu:
    dy = jnp.where(xhat * scale + bias > 0, dy, 0.0)
  # two full-size reductions per (sample, channel), shared by all three gradients (XLA fuses
  # them into one pass); dscale, dbias and the mean terms of dx are their sums and scalings
  sum_dy = jnp.sum(dy, axis=_AXES, keepdims=True)
  sum_dy_xhat = jnp.sum(dy * xhat, axis=_AXES, keepdims=True)
  n = x.shape[1] * x.shape[2]
  dscale = jnp.sum(sum_dy_xhat, axis=(0, 1, 2))
  dbias = jnp.sum(sum_dy, axis=(0, 1, 2))
  dx = (rstd * scale) * (dy - sum_dy / n - xhat * (sum_dy_xhat / n))
  return dx.astype(x.dtype), dscale.astype(scale.dtype), dbias.astype(bias.dtype)


instance_norm.defvjp(_fwd, _bwd)
