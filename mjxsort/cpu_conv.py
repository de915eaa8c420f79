"""A stride-1 VALID convolution whose gradients are written as forward convolutions, for the CPU.

XLA's CPU backend runs a convolution fast (Eigen) only in its canonical form, batch-spatial-feature
in and out. Autodiff's input and weight gradients are convolutions in other forms, which XLA
rewrites to the canonical one in a program's top level but, as of jax 0.10, not inside a while
loop: there they stay as they are and run 10-20x slower. Every update of a training chunk runs
inside `lax.scan`, and evaluation's test-time step inside `lax.while_loop`, so on a CPU both paid
it (docs/PERFORMANCE.md, twenty-first session). The gradients here are the same sums, written as
canonical forward convolutions:
  dx = conv(g padded by k - 1, the kernel flipped, in and out channels swapped)
  dW = conv(x with batch and channels swapped, g as the kernel), its output (in, kh, kw, out).
Used on the CPU only (`networks`); a GPU keeps XLA's own gradient convolutions, and so does a CPU
with MJXSORT_XLA_CONV_GRADIENTS=1 (bench/learner_cost.py: it counts the GPU program's convolutions).
"""

from __future__ import annotations

import functools
import os

import jax
import jax.numpy as jnp
from jax import lax

_SPEC = ("NHWC", "HWIO", "NHWC")


def wanted() -> bool:
  """Whether the networks built now use `conv_general_dilated` below."""
  return jax.default_backend() == "cpu" and os.environ.get("MJXSORT_XLA_CONV_GRADIENTS") != "1"


def _forward(x, w, out_dtype=None):
  return lax.conv_general_dilated(x, w, (1, 1), "VALID", dimension_numbers=_SPEC,
                                  preferred_element_type=out_dtype)


@functools.partial(jax.custom_vjp, nondiff_argnums=(2,))
def conv_valid(x: jax.Array, w: jax.Array, out_dtype=None) -> jax.Array:
  """x (B, H, W, I), w (kh, kw, I, O) -> (B, H - kh + 1, W - kw + 1, O), stride 1, no padding;
  out_dtype: the result's dtype (lax's preferred_element_type; None: the operands')."""
  return _forward(x, w, out_dtype)


def _conv_fwd(x, w, out_dtype):
  return _forward(x, w, out_dtype), (x, w)


def _conv_bwd(out_dtype, res, g):
  x, w = res
  kh, kw = w.shape[0] - 1, w.shape[1] - 1
  g = g.astype(x.dtype)
  dx = _forward(jnp.pad(g, ((0, 0), (kh, kh), (kw, kw), (0, 0))), jnp.transpose(w[::-1, ::-1], (0, 1, 3, 2)))
  dw = _forward(jnp.transpose(x, (3, 1, 2, 0)), jnp.transpose(g, (1, 2, 0, 3)))
  return dx.astype(x.dtype), jnp.transpose(dw, (1, 2, 0, 3)).astype(w.dtype)


conv_valid.defvjp(_conv_fwd, _conv_bwd)


def stride1_unpadded(window_strides, padding, lhs_dilation=None, rhs_dilation=None) -> bool:
  """Whether lax.conv_general_dilated's arguments describe a stride-1, undilated, unpadded one."""
  def ones(v):
    return v is None or all(int(d) == 1 for d in v)
  unpadded = padding == "VALID" or (not isinstance(padding, str) and all(tuple(p) == (0, 0) for p in padding))
  return unpadded and ones(window_strides) and ones(lhs_dilation) and ones(rhs_dilation)


def conv_general_dilated(lhs, rhs, window_strides, padding, lhs_dilation=None, rhs_dilation=None,
                         dimension_numbers=None, feature_group_count=1, precision=None,
                         preferred_element_type=None, **kwargs):
  """`lax.conv_general_dilated` (the signature flax.linen.Conv calls) through `conv_valid` where it
  is the 2-D stride-1 unpadded NHWC/HWIO case, else lax's own."""
  nhwc = lhs.ndim == 4 and dimension_numbers == lax.conv_dimension_numbers(lhs.shape, rhs.shape, _SPEC)
  if (nhwc and stride1_unpadded(window_strides, padding, lhs_dilation, rhs_dilation)
      and feature_group_count == 1 and precision is None and not kwargs and lhs.dtype == rhs.dtype):
    return conv_valid(lhs, rhs, preferred_element_type)
  return lax.conv_general_dilated(lhs, rhs, window_strides, padding, lhs_dilation, rhs_dilation,
                                  dimension_numbers, feature_group_count, precision=precision,
                                  preferred_element_type=preferred_element_type, **kwargs)
