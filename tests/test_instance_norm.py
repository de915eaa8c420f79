"""The hand-written instance norm against flax's InstanceNorm (autodiff through its own code)."""

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjxsort.instance_norm import instance_norm


def _reference(x, scale, bias, relu):
  ref = nn.InstanceNorm(epsilon=1e-5, use_fast_variance=False)
  y = ref.apply({"params": {"scale": scale, "bias": bias}}, x.astype(jnp.float32))
  return jax.nn.relu(y) if relu else y


def _inputs():
  k = jax.random.split(jax.random.PRNGKey(0), 4)
  # offset and spread differ per channel, as after a convolution
  x = 3.0 + jax.random.normal(k[0], (2, 6, 5, 3)) * jnp.array([0.5, 2.0, 0.1])
  scale = 1.0 + 0.3 * jax.random.normal(k[1], (3,))
  bias = 0.2 * jax.random.normal(k[2], (3,))
  weights = jax.random.normal(k[3], x.shape)  # a loss that weights every output differently
  return x, scale, bias, weights


@pytest.mark.parametrize("relu", [False, True])
def test_forward_and_gradients_match_flax_in_float32(relu):
  x, scale, bias, w = _inputs()
  ours = lambda x, s, b: jnp.sum(w * instance_norm(x, s, b, 1e-5, relu))
  ref = lambda x, s, b: jnp.sum(w * _reference(x, s, b, relu))
  np.testing.assert_allclose(instance_norm(x, scale, bias, 1e-5, relu), _reference(x, scale, bias, relu),
                             rtol=1e-5, atol=1e-5)
  for g_ours, g_ref in zip(jax.grad(ours, (0, 1, 2))(x, scale, bias), jax.grad(ref, (0, 1, 2))(x, scale, bias)):
    np.testing.assert_allclose(g_ours, g_ref, rtol=1e-4, atol=1e-4)


def test_bfloat16_input_keeps_dtype_and_float32_statistics():
  x, scale, bias, w = _inputs()
  xb = x.astype(jnp.bfloat16)
  y = instance_norm(xb, scale, bias, 1e-5, True)
  assert y.dtype == jnp.bfloat16
  ref = _reference(xb.astype(jnp.float32), scale, bias, True)
  np.testing.assert_allclose(np.asarray(y, np.float32), ref, atol=3e-2)  # bf16 has 8 mantissa bits
  gx, gs, gb = jax.grad(lambda x, s, b: jnp.sum(w * instance_norm(x, s, b, 1e-5, True).astype(jnp.float32)),
                        (0, 1, 2))(xb, scale, bias)
  assert gx.dtype == jnp.bfloat16 and gs.dtype == jnp.float32 and gb.dtype == jnp.float32
  rx, rs, rb = jax.grad(lambda x, s, b: jnp.sum(w * _reference(x, s, b, True)), (0, 1, 2))(
      xb.astype(jnp.float32), scale, bias)
  np.testing.assert_allclose(np.asarray(gs), rs, rtol=3e-2, atol=3e-2)
  np.testing.assert_allclose(np.asarray(gx, np.float32), rx, rtol=5e-2, atol=5e-2 * float(jnp.max(jnp.abs(rx))))
