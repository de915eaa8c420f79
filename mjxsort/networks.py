"""Flax models: the Hourglass Q-net and the mask net (no training logic here).

Layout follows the public Hourglass push code: residual blocks with instance norm, a 4-level
hourglass with residual skip branches, max-pool down, nearest up, and a 7x7 head giving one map per
push orientation at full resolution. The Q head has no final ReLU, so Q can be negative.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Literal

import flax.linen as nn
import jax
import jax.numpy as jnp

from mjxsort import cpu_conv
from mjxsort.instance_norm import instance_norm


@dataclasses.dataclass(frozen=True)
class NetConfig:
  """Architecture of the Q-net and the mask net."""

  q_channels: tuple[int, int, int] = (32, 64, 128)
  """Q-net channels: front conv, hourglass input, across the hourglass."""
  mask_channels: tuple[int, int, int] = (16, 32, 64)
  """Mask-net channels, same roles."""
  levels: int = 4
  """Hourglass levels (the map size must be divisible by 2**levels)."""
  skip_blocks: int = 3
  """Residual blocks in each skip branch."""
  latent_blocks: int = 3
  """Residual blocks at the bottom of the hourglass."""
  height_scale: float = 0.1
  """Input normalisation: heights are divided by this (metres)."""
  compute_dtype: Literal["float32", "bfloat16"] = "float32"
  """Dtype of convolutions (parameters and norm statistics stay float32)."""
  float32_head: bool = False
  """The output convolution's result (Q-values, mask logits) in float32, its operands in
  compute_dtype. False: in compute_dtype, as before 2026-12-24; with bfloat16 a GPU then returns
  Q in steps of 1/32 to 1/16 at 4 to 16 (ties, which argmax breaks by index; a test-time step's
  change shows in the greedy choice only once it crosses a step), while XLA's CPU backend keeps
  most of the float32 sums. Not the default until measured on a GPU (docs/RESULTS.md, "One policy on
  two platforms")."""
  conv_as_matmul: Literal["auto", "none", "pointwise", "all"] = "auto"
  """Convolutions written as matrix products over channels, the same sums and parameters:
  "pointwise" the 1x1 ones (two of the three in every residual block, and the shortcuts; 53 of a
  thesis-size forward's 80), "all" every one (a k x k convolution as one product of its k*k
  shifted copies side by side, k*k times the input's memory). On a GPU a product is a cuBLAS or
  Triton kernel that XLA keeps inside its command buffers (CUDA graphs), where a cuDNN
  convolution is launched from the host on its own and splits them (docs/PERFORMANCE.md,
  sixtieth session). "none": cuDNN's (XLA's) convolutions. On one H200 "pointwise" cut the
  `fast` update by 13 % and an iteration by 10 %, "all" made the update 67 % slower (sixty-first
  session); a whole `fast` run with it on an H100 learned as the others (sixty-second session).
  "auto" (the default): "pointwise" on a GPU, "none" elsewhere (XLA's CPU convolutions are not
  launches of their own); a run's config.json keeps the value it used."""

  def __post_init__(self):
    for name in ("q_channels", "mask_channels"):
      ch = getattr(self, name)
      if len(ch) != 3 or any(c < 2 for c in ch):
        raise ValueError(f"NetConfig.{name} must be 3 channel counts >= 2, got {ch!r}")
    if self.levels < 1:
      raise ValueError(f"NetConfig.levels must be >= 1, got {self.levels}")
    if self.conv_as_matmul not in ("auto", "none", "pointwise", "all"):
      raise ValueError("NetConfig.conv_as_matmul must be auto, none, pointwise or all, "
                       f"got {self.conv_as_matmul!r}")

  @property
  def dtype(self):
    return jnp.bfloat16 if self.compute_dtype == "bfloat16" else jnp.float32


def matmul_conv(lhs, rhs, window_strides, padding, lhs_dilation=None, rhs_dilation=None,
                dimension_numbers=None, feature_group_count=1, precision=None,
                preferred_element_type=None, **kwargs):
  """A stride-1, unpadded NHWC/HWIO convolution (the signature flax.linen.Conv calls) as one
  product over channels: the kernel's kh * kw shifted views of the input side by side, times the
  kernel as a (kh * kw * in, out) matrix. Flax also calls it on shapes alone, to size the output."""
  kh, kw = rhs.shape[:2]
  plain = cpu_conv.stride1_unpadded(window_strides, padding, lhs_dilation, rhs_dilation)
  if lhs.ndim != 4 or not plain or feature_group_count != 1 or kwargs:
    raise ValueError(f"matmul_conv: a stride-1 unpadded NHWC convolution expected, got input "
                     f"{lhs.shape}, kernel {rhs.shape}, padding {padding!r}")
  h, w = lhs.shape[1] - kh + 1, lhs.shape[2] - kw + 1
  views = [lhs[:, i:i + h, j:j + w, :] for i in range(kh) for j in range(kw)]
  patches = views[0] if len(views) == 1 else jnp.concatenate(views, axis=-1)
  return jnp.einsum("bhwk,ko->bhwo", patches, rhs.reshape(-1, rhs.shape[-1]), precision=precision,
                    preferred_element_type=preferred_element_type)


def _replicate_conv(x, features, kernel, dtype, name=None, kernel_init=nn.initializers.lecun_normal(),
                    float32_result=False, conv_as_matmul="none"):
  pad = kernel // 2
  if pad:
    x = jnp.pad(x, ((0, 0), (pad, pad), (pad, pad), (0, 0)), mode="edge")
  if conv_as_matmul == "all" or (conv_as_matmul == "pointwise" and kernel == 1):
    conv = matmul_conv  # its gradients are products too, canonical on a CPU as well
  else:
    # on a CPU, gradients as canonical convolutions: XLA's own run 10-20x slower inside loops (cpu_conv)
    conv = cpu_conv.conv_general_dilated if cpu_conv.wanted() else None
  if float32_result:
    conv = functools.partial(conv or jax.lax.conv_general_dilated, preferred_element_type=jnp.float32)
  return nn.Conv(features, (kernel, kernel), padding="VALID", dtype=dtype, name=name,
                 kernel_init=kernel_init, conv_general_dilated=conv)(x)


# The head starts near zero: with default init the initial Q-maps span about +-12, and the max over
# 400k actions in the target is then a large overestimate from the first update on.
HEAD_INIT = nn.initializers.variance_scaling(1e-3, "fan_in", "truncated_normal")


class Norm(nn.Module):
  """Instance norm with affine parameters (float32), statistics in float32, optional fused ReLU."""

  relu: bool = False

  @nn.compact
  def __call__(self, x):
    c = x.shape[-1]
    scale = self.param("scale", nn.initializers.ones, (c,), jnp.float32)
    bias = self.param("bias", nn.initializers.zeros, (c,), jnp.float32)
    return instance_norm(x, scale, bias, 1e-5, self.relu)


class ResidualBlock(nn.Module):
  features: int
  dtype: jnp.dtype = jnp.float32
  conv_as_matmul: str = "none"  # NetConfig.conv_as_matmul

  @nn.compact
  def __call__(self, x):
    mid = max(1, self.features // 2)
    conv = functools.partial(_replicate_conv, dtype=self.dtype, conv_as_matmul=self.conv_as_matmul)
    y = Norm(relu=True)(conv(x, mid, 1))
    y = Norm(relu=True)(conv(y, mid, 3))
    y = Norm()(conv(y, self.features, 1))
    shortcut = x if x.shape[-1] == self.features else conv(x, self.features, 1)
    return Norm(relu=True)(y + shortcut)


class Hourglass(nn.Module):
  features: int
  levels: int
  skip_blocks: int
  latent_blocks: int
  dtype: jnp.dtype = jnp.float32
  conv_as_matmul: str = "none"

  @nn.compact
  def __call__(self, x):
    block = functools.partial(ResidualBlock, self.features, self.dtype, self.conv_as_matmul)
    skip = x
    for _ in range(self.skip_blocks):
      skip = block()(skip)
    low = nn.max_pool(x, (2, 2), strides=(2, 2))
    low = block()(low)
    if self.levels > 1:
      low = Hourglass(self.features, self.levels - 1, self.skip_blocks, self.latent_blocks, self.dtype,
                      self.conv_as_matmul)(low)
    else:
      for _ in range(self.latent_blocks):
        low = block()(low)
    low = block()(low)
    up = jnp.repeat(jnp.repeat(low, 2, axis=1), 2, axis=2)  # nearest upsampling
    return skip + up


class HourglassNet(nn.Module):
  """(B, H, W) heights in metres -> (B, H, W, n_outputs) maps (float32)."""

  channels: tuple[int, int, int]
  n_outputs: int
  levels: int = 4
  skip_blocks: int = 3
  latent_blocks: int = 3
  height_scale: float = 0.1
  dtype: jnp.dtype = jnp.float32
  float32_head: bool = False  # NetConfig.float32_head
  conv_as_matmul: str = "none"  # NetConfig.conv_as_matmul

  @nn.compact
  def __call__(self, heights):
    front, middle, across = self.channels
    x = (heights.astype(jnp.float32) / self.height_scale)[..., None].astype(self.dtype)
    x = Norm(relu=True)(_replicate_conv(x, front, 7, self.dtype, conv_as_matmul=self.conv_as_matmul))
    x = ResidualBlock(front, self.dtype, self.conv_as_matmul)(x)
    x = ResidualBlock(middle, self.dtype, self.conv_as_matmul)(x)
    x = Hourglass(across, self.levels, self.skip_blocks, self.latent_blocks, self.dtype,
                  self.conv_as_matmul)(x)
    return _replicate_conv(x, self.n_outputs, 7, self.dtype, name="head", kernel_init=HEAD_INIT,
                           float32_result=self.float32_head,
                           conv_as_matmul=self.conv_as_matmul).astype(jnp.float32)


def conv_as_matmul_for(config: NetConfig, backend: str) -> str:
  """NetConfig.conv_as_matmul as used on `backend` (jax.default_backend()): "auto" is a GPU's
  "pointwise", elsewhere "none"."""
  if config.conv_as_matmul != "auto":
    return config.conv_as_matmul
  return "pointwise" if backend == "gpu" else "none"


def resolved_for_backend(config: NetConfig, backend: str) -> NetConfig:
  """The config with conv_as_matmul decided for `backend` where it is "auto"."""
  return dataclasses.replace(config, conv_as_matmul=conv_as_matmul_for(config, backend))


def _make_net(config: NetConfig, channels, n_rotations: int) -> HourglassNet:
  return HourglassNet(channels, n_rotations, config.levels, config.skip_blocks, config.latent_blocks,
                      config.height_scale, config.dtype, config.float32_head,
                      conv_as_matmul_for(config, jax.default_backend()))


def make_q_net(config: NetConfig, n_rotations: int) -> HourglassNet:
  return _make_net(config, config.q_channels, n_rotations)


def make_mask_net(config: NetConfig, n_rotations: int) -> HourglassNet:
  """Outputs logits; sigmoid(logit) is the predicted probability that a push changes the scene."""
  return _make_net(config, config.mask_channels, n_rotations)


MASKED_Q = -1e9  # Q of actions the mask net predicts to change nothing (finite, unlike -float max)


def apply_mask(q: jax.Array, mask_logits: jax.Array, threshold: float) -> jax.Array:
  """Q of actions whose change probability is below `threshold` set to MASKED_Q."""
  return jnp.where(jax.nn.sigmoid(mask_logits) < threshold, MASKED_Q, q)


def tiny_net_config(**overrides) -> NetConfig:
  values = dict(q_channels=(4, 8, 8), mask_channels=(4, 4, 4), levels=2, skip_blocks=1, latent_blocks=1)
  values.update(overrides)
  return NetConfig(**values)
