"""mjxsort.cpu_conv: the CPU convolution's gradients against lax's autodiff, and the form XLA gets."""

import collections
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax import lax

from mjxsort import cpu_conv, presets
from mjxsort.adaptation import Adapter
from mjxsort.dqn import Agent

SPEC = ("NHWC", "HWIO", "NHWC")


def _lax_conv(x, w):
  return lax.conv_general_dilated(x, w, (1, 1), "VALID", dimension_numbers=SPEC)


@pytest.mark.parametrize("kernel", [(1, 1), (3, 3), (7, 7), (3, 5)])
def test_gradients_match_lax_autodiff(kernel):
  kx, kw, kg = jax.random.split(jax.random.PRNGKey(0), 3)
  x = jax.random.normal(kx, (2, 11, 12, 3))
  w = jax.random.normal(kw, (*kernel, 3, 4))
  g = jax.random.normal(kg, (2, 11 - kernel[0] + 1, 12 - kernel[1] + 1, 4))
  out, vjp = jax.vjp(cpu_conv.conv_valid, x, w)
  ref_out, ref_vjp = jax.vjp(_lax_conv, x, w)
  np.testing.assert_allclose(out, ref_out, rtol=1e-5, atol=1e-5)
  for got, want in zip(vjp(g), ref_vjp(g)):
    assert got.shape == want.shape and got.dtype == want.dtype
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-4)
  # bfloat16 activations and kernel, as in the bf16 nets: the same sums, rounded
  xb, wb, gb = (a.astype(jnp.bfloat16) for a in (x, w, g))
  got = jax.vjp(cpu_conv.conv_valid, xb, wb)[1](gb)
  want = ref_vjp(g)
  for a, b in zip(got, want):
    assert a.dtype == jnp.bfloat16
    np.testing.assert_allclose(np.float32(a), b, rtol=0, atol=0.05 * float(jnp.abs(b).max()))


def test_a_float32_result_of_bfloat16_operands_matches_lax_autodiff():
  """The nets' output convolution (NetConfig.float32_head): bfloat16 in, float32 out."""
  kx, kw, kg = jax.random.split(jax.random.PRNGKey(2), 3)
  x = jax.random.normal(kx, (2, 9, 9, 3)).astype(jnp.bfloat16)
  w = jax.random.normal(kw, (7, 7, 3, 4)).astype(jnp.bfloat16)
  g = jax.random.normal(kg, (2, 3, 3, 4))
  lax_f32 = lambda x, w: lax.conv_general_dilated(x, w, (1, 1), "VALID", dimension_numbers=SPEC,
                                                  preferred_element_type=jnp.float32)
  out, vjp = jax.vjp(lambda x, w: cpu_conv.conv_valid(x, w, jnp.float32), x, w)
  ref_out, ref_vjp = jax.vjp(lax_f32, x, w)
  assert out.dtype == jnp.float32
  # the sums of bfloat16 products in float32, against float32 arithmetic on the same operands
  exact = _lax_conv(np.float32(x), np.float32(w))
  np.testing.assert_allclose(out, exact, rtol=1e-5, atol=1e-4)
  np.testing.assert_allclose(ref_out, exact, rtol=1e-5, atol=1e-4)
  assert np.mean(np.float32(out) == np.float32(out.astype(jnp.bfloat16))) < 0.1  # not rounded
  for got, want in zip(vjp(g), ref_vjp(g.astype(jnp.float32))):
    assert got.dtype == want.dtype == jnp.bfloat16
    np.testing.assert_allclose(np.float32(got), np.float32(want), rtol=0, atol=0.02 * float(jnp.abs(np.float32(want)).max()))
  dn = lax.conv_dimension_numbers(x.shape, w.shape, SPEC)
  routed = cpu_conv.conv_general_dilated(x, w, (1, 1), "VALID", dimension_numbers=dn,
                                         preferred_element_type=jnp.float32)
  np.testing.assert_array_equal(routed, out)


def test_vmapped_over_weights_matches_lax_autodiff():
  """Per-scene weights (evaluation's adaptation, vmapped seeds): batched kernels."""
  kx, kw = jax.random.split(jax.random.PRNGKey(1))
  x = jax.random.normal(kx, (3, 2, 8, 8, 2))
  w = jax.random.normal(kw, (3, 3, 3, 2, 5))
  loss = lambda conv: lambda w, x: jnp.sum(jnp.sin(conv(x, w)))
  got = jax.vmap(jax.grad(loss(cpu_conv.conv_valid), argnums=(0, 1)))(w, x)
  want = jax.vmap(jax.grad(loss(_lax_conv), argnums=(0, 1)))(w, x)
  for a, b in zip(got, want):
    np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-4)


def test_other_convolutions_go_to_lax():
  x, w = jnp.ones((1, 8, 8, 2)), jnp.ones((3, 3, 2, 4))
  dn = lax.conv_dimension_numbers(x.shape, w.shape, SPEC)
  strided = cpu_conv.conv_general_dilated(x, w, (2, 2), "VALID", dimension_numbers=dn)
  assert strided.shape == (1, 3, 3, 4)
  padded = cpu_conv.conv_general_dilated(x, w, (1, 1), "SAME", dimension_numbers=dn)
  np.testing.assert_allclose(padded, lax.conv_general_dilated(x, w, (1, 1), "SAME", dimension_numbers=dn))


def test_a_test_time_step_in_a_loop_has_only_canonical_convolutions_on_the_cpu():
  """What the module is for: XLA's CPU backend runs only the batch-spatial-feature form fast, and
  does not rewrite autodiff's gradient convolutions to it inside loops. Every convolution of the
  loop (forward, both gradients, also vmapped over per-scene weights) must be in that form."""
  assert jax.default_backend() == "cpu"
  run = presets.tiny()
  agent = Agent(run.agent, run.net, run.env.n_rotations, run.explore.mask_threshold)
  n = run.env.heightmap_size
  learner = agent.init(jax.random.PRNGKey(0), n)
  params = (learner.q_params, learner.mask_params)
  adapter = Adapter(agent, 3e-4, "sgd", 0.99)
  obs, action = jnp.full((n, n), 0.01), jnp.array([1, 3, 3])

  def loop(carry):
    def body(_, c):
      return adapter.step(*c, obs, action, obs, jnp.float32(-0.5), jnp.float32(0), jnp.bool_(True))
    return lax.fori_loop(0, 3, body, carry)

  carry = (params, adapter.init(params))
  for fn, args in ((loop, carry), (jax.vmap(loop), jax.tree.map(lambda a: jnp.stack([a, a]), carry))):
    text = jax.jit(fn).lower(args).compile().as_text()
    forms = collections.Counter(re.findall(r"= \S+ convolution\(.*?dim_labels=(\S+?),", text))
    assert sum(forms.values()) > 20 and set(forms) == {"b01f_01io->b01f"}, forms
