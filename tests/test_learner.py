"""Q-net, masking, targets, replay, exploration and schedules against hand computation."""

import dataclasses

import chex
import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from mjxsort import exploration, networks, replay as rp
from mjxsort.dqn import Agent, AgentConfig, Learner, mean_value_and_grad
from mjxsort.exploration import ExploreConfig
from mjxsort.networks import NetConfig, tiny_net_config
from mjxsort.replay import Batch, ReplayConfig


def test_q_net_shape_and_negative_values():
  net = networks.make_q_net(tiny_net_config(), 4)
  params = net.init(jax.random.PRNGKey(0), jnp.zeros((1, 32, 32)))
  x = jax.random.uniform(jax.random.PRNGKey(1), (3, 32, 32), maxval=0.05)
  apply = jax.jit(net.apply)  # one program per batch size; op-by-op dispatch is slower on a CPU
  q = apply(params, x)
  chex.assert_shape(q, (3, 32, 32, 4))
  chex.assert_type(q, jnp.float32)
  assert float(q.min()) < 0 < float(q.max())  # no final ReLU
  # instance norm: each image is processed independently of the batch
  np.testing.assert_allclose(apply(params, x[:1]), q[:1], atol=1e-5)


def _equations(jaxpr):
  """Every equation of a jaxpr, those inside custom_vjp (the CPU's gradient form of flax's
  convolutions) and other sub-jaxprs included."""
  for e in jaxpr.eqns:
    yield e
    for p in e.params.values():
      for sub in (p if isinstance(p, (tuple, list)) else [p]):
        inner = getattr(sub, "jaxpr", sub)
        if hasattr(inner, "eqns"):
          yield from _equations(inner)


def _primitive_counts(jaxpr, names):
  counts = dict.fromkeys(names, 0)
  for e in _equations(jaxpr):
    if e.primitive.name in counts:
      counts[e.primitive.name] += 1
  return counts


def test_float32_head_makes_the_output_convolution_return_float32():
  """What a GPU runs: the head's convolution itself returns float32 (a bfloat16 result comes out
  of cuDNN rounded; XLA's CPU backend keeps float32 sums either way, so values cannot tell)."""
  x = jax.random.uniform(jax.random.PRNGKey(1), (2, 32, 32), maxval=0.05)
  config = tiny_net_config(compute_dtype="bfloat16")

  def conv_results(float32_head):
    net = networks.make_q_net(dataclasses.replace(config, float32_head=float32_head), 4)
    params = net.init(jax.random.PRNGKey(0), x[:1])
    jaxpr = jax.make_jaxpr(net.apply)(params, x).jaxpr
    found = [(e.invars[0].aval.dtype, e.outvars[0].aval.dtype) for e in _equations(jaxpr)
             if e.primitive.name == "conv_general_dilated"]
    return found, net.apply(params, x)

  found, q = conv_results(True)
  assert found[-1] == (jnp.bfloat16, jnp.float32) and q.dtype == jnp.float32
  assert all(out == jnp.bfloat16 for _, out in found[:-1])  # every other convolution as it was
  found, _ = conv_results(False)
  assert all(pair == (jnp.bfloat16, jnp.bfloat16) for pair in found)


@pytest.mark.parametrize("mode, counts", [
    # the tiny net (levels 2, 1 skip and 1 latent block): 9 residual blocks with a 3x3 and two 1x1
    # each, one 1x1 shortcut (4 -> 8 channels), the 7x7 front and head: 11 k x k and 19 1x1
    ("pointwise", {"conv_general_dilated": 11, "dot_general": 19}),
    ("all", {"conv_general_dilated": 0, "dot_general": 30})])
def test_conv_as_matmul_keeps_the_parameters_and_the_sums_of_the_convolutions(mode, counts):
  """NetConfig.conv_as_matmul: the same parameters (a checkpoint of either loads in the other),
  the same outputs and gradients as lax's convolutions, with per-scene weights too (the
  test-time step), and the convolutions it names gone from the program."""
  config = dataclasses.replace(tiny_net_config(), conv_as_matmul="none")
  conv_net = networks.make_q_net(config, 4)
  dot_net = networks.make_q_net(dataclasses.replace(config, conv_as_matmul=mode), 4)
  x = jax.random.uniform(jax.random.PRNGKey(1), (2, 32, 32), maxval=0.05)
  params = conv_net.init(jax.random.PRNGKey(0), x[:1])
  other = dot_net.init(jax.random.PRNGKey(0), x[:1])
  assert jax.tree.structure(other) == jax.tree.structure(params)
  for a, b in zip(jax.tree.leaves(params), jax.tree.leaves(other)):
    np.testing.assert_array_equal(a, b)
  # the head starts near zero: the sums compared on a head of ordinary size
  head = params["params"]["head"]["kernel"]
  params["params"]["head"]["kernel"] = jax.random.normal(jax.random.PRNGKey(2), head.shape) * 0.1
  q_conv, q_dot = jax.jit(conv_net.apply)(params, x), jax.jit(dot_net.apply)(params, x)
  assert 1.0 < float(jnp.abs(q_conv).max()) < 30.0
  # float32 sums in another order, through instance norms: ~2e-5 apart on values up to ~13
  np.testing.assert_allclose(q_dot, q_conv, atol=1e-4, rtol=1e-4)
  loss = lambda net: jax.jit(jax.grad(lambda p: jnp.sum(net.apply(p, x)[..., 1] ** 2)))
  # as one vector: a bias before an instance norm has a true gradient of 0 and gets rounding noise
  g_conv, g_dot = (jax.flatten_util.ravel_pytree(loss(net)(params))[0] for net in (conv_net, dot_net))
  assert float(jnp.linalg.norm(g_dot - g_conv)) < 1e-4 * float(jnp.linalg.norm(g_conv))
  scene_params = jax.tree.map(lambda p: jnp.stack([p, 1.1 * p]), params)
  per_scene = lambda net: jax.jit(jax.vmap(lambda p, o: net.apply(p, o[None])[0]))(scene_params, x)
  np.testing.assert_allclose(per_scene(dot_net), per_scene(conv_net), atol=1e-4, rtol=1e-4)
  names = ("conv_general_dilated", "dot_general")
  assert _primitive_counts(jax.make_jaxpr(conv_net.apply)(params, x).jaxpr, names) == {
      "conv_general_dilated": 30, "dot_general": 0}
  assert _primitive_counts(jax.make_jaxpr(dot_net.apply)(params, x).jaxpr, names) == counts


def test_matmul_conv_against_lax_and_its_refusals():
  """One 3 x 3 convolution with 3 in and 5 out channels against lax's, in bfloat16 with float32
  results as the head runs it; a strided or padded one is refused by name."""
  x = jax.random.normal(jax.random.PRNGKey(0), (2, 6, 7, 3))
  w = jax.random.normal(jax.random.PRNGKey(1), (3, 3, 3, 5))
  spec = jax.lax.conv_dimension_numbers(x.shape, w.shape, ("NHWC", "HWIO", "NHWC"))
  want = jax.lax.conv_general_dilated(x, w, (1, 1), "VALID", dimension_numbers=spec)
  got = networks.matmul_conv(x, w, (1, 1), "VALID", dimension_numbers=spec)
  chex.assert_shape(got, (2, 4, 5, 5))
  np.testing.assert_allclose(got, want, atol=1e-4, rtol=1e-4)
  half = networks.matmul_conv(x.astype(jnp.bfloat16), w.astype(jnp.bfloat16), (1, 1), "VALID",
                              preferred_element_type=jnp.float32)
  assert half.dtype == jnp.float32
  np.testing.assert_allclose(half, want, atol=0.1, rtol=0.05)
  with pytest.raises(ValueError, match="stride-1 unpadded"):
    networks.matmul_conv(x, w, (2, 2), "VALID")
  with pytest.raises(ValueError, match="stride-1 unpadded"):
    networks.matmul_conv(x, w, (1, 1), "SAME")
  with pytest.raises(ValueError, match="conv_as_matmul must be auto, none, pointwise or all, got 'some'"):
    NetConfig(conv_as_matmul="some")


def test_conv_as_matmul_defaults_to_pointwise_on_a_gpu_only():
  """"auto", the default, is "pointwise" on a GPU (products inside XLA's command buffers) and
  "none" elsewhere; a setting of the user's wins on either, and the nets are built with it."""
  assert NetConfig().conv_as_matmul == "auto"
  assert networks.conv_as_matmul_for(NetConfig(), "gpu") == "pointwise"
  assert networks.conv_as_matmul_for(NetConfig(), "cpu") == "none"
  for setting in ("none", "pointwise", "all"):
    assert all(networks.conv_as_matmul_for(NetConfig(conv_as_matmul=setting), b) == setting for b in ("gpu", "cpu"))
  assert networks.resolved_for_backend(NetConfig(levels=2), "gpu") == NetConfig(levels=2, conv_as_matmul="pointwise")
  backend = jax.default_backend()
  assert networks.make_q_net(NetConfig(), 8).conv_as_matmul == networks.conv_as_matmul_for(NetConfig(), backend)
  assert networks.make_mask_net(NetConfig(conv_as_matmul="all"), 8).conv_as_matmul == "all"


def test_thesis_size_q_net_parameter_count():
  net = networks.make_q_net(NetConfig(), 8)
  shapes = jax.eval_shape(net.init, jax.random.PRNGKey(0), jnp.zeros((1, 224, 224)))
  n = sum(int(np.prod(x.shape)) for x in jax.tree.leaves(shapes))
  assert 1.0e6 < n < 1.6e6, n  # public Hourglass code: ~1.3-1.5M parameters at 32/64/128


def test_mask_sets_low_probability_actions_to_large_negative():
  q = jnp.array([[1.0, -2.0], [3.0, 0.5]])
  logits = jnp.log(jnp.array([[0.5, 0.1], [0.13, 0.15]]) / (1 - jnp.array([[0.5, 0.1], [0.13, 0.15]])))
  masked = networks.apply_mask(q, logits, 0.14)
  np.testing.assert_allclose(masked, [[1.0, networks.MASKED_Q], [networks.MASKED_Q, 0.5]])


class FixedAgent(Agent):
  """Q-maps given by hand: q_params / target_params / mask_params are the maps themselves."""

  def q_maps(self, params, obs):
    return params

  def masked_q_maps(self, learner, obs):
    if not self.config.use_mask:
      return learner.q_params
    return networks.apply_mask(learner.q_params, learner.mask_params, 0.14)


def _hand_learner(online, target, mask_logits, gamma):
  return Learner(q_params=online, target_params=target, mask_params=mask_logits, q_opt=None,
                 mask_opt=None, gamma=jnp.asarray(gamma), updates=jnp.zeros((), jnp.int32))


def _batch(reward, terminal, label=None):
  b = len(reward)
  return Batch(index=jnp.arange(b), obs=jnp.zeros((b, 2, 2)), next_obs=jnp.zeros((b, 2, 2)),
               action=jnp.zeros((b, 3), jnp.int32), reward=jnp.asarray(reward, jnp.float32),
               terminal=jnp.asarray(terminal), changed=jnp.ones(b, bool),
               label=jnp.zeros(b) if label is None else jnp.asarray(label, jnp.float32))


def test_double_plain_and_stored_targets_by_hand():
  # two transitions, maps (B=2, H=2, W=2, K=1)
  online = jnp.array([[[[5.0], [1.0]], [[2.0], [0.0]]], [[[0.0], [4.0]], [[1.0], [3.0]]]])
  target = jnp.array([[[[0.5], [7.0]], [[1.5], [2.0]]], [[[9.0], [0.25]], [[1.0], [3.0]]]])
  # mask hides online's best pixel (0,0) of transition 0: argmax becomes (1,0) with Q 2.0
  probs = jnp.where(jnp.arange(2)[None, :, None, None] + jnp.arange(2)[None, None, :, None] == 0,
                    jnp.array([0.01, 0.9])[:, None, None, None], 0.9)
  logits = jnp.log(probs / (1 - probs))
  learner = _hand_learner(online, target, logits, 0.9)
  batch = _batch([1.0, -0.5], [False, False])
  agent = FixedAgent(AgentConfig(target="double"), tiny_net_config(), 1)
  # transition 0: masked argmax (1,0) -> target 1.5; transition 1: argmax (0,1) -> target 0.25
  np.testing.assert_allclose(agent.targets(learner, batch), [1.0 + 0.9 * 1.5, -0.5 + 0.9 * 0.25])
  plain = FixedAgent(AgentConfig(target="plain"), tiny_net_config(), 1)
  np.testing.assert_allclose(plain.targets(learner, batch), [1.0 + 0.9 * 7.0, -0.5 + 0.9 * 9.0])
  none = FixedAgent(AgentConfig(target="none"), tiny_net_config(), 1)
  np.testing.assert_allclose(none.targets(learner, _batch([1.0, 2.0], [False, False], [3.0, 4.0])), [3.0, 4.0])
  no_mask = FixedAgent(AgentConfig(target="double", use_mask=False), tiny_net_config(), 1)
  np.testing.assert_allclose(no_mask.targets(learner, batch), [1.0 + 0.9 * 0.5, -0.5 + 0.9 * 0.25])


def test_terminal_does_not_bootstrap_but_truncated_does():
  q = jnp.full((2, 2, 2, 1), 4.0)
  learner = _hand_learner(q, q, jnp.zeros_like(q), 0.5)
  agent = FixedAgent(AgentConfig(), tiny_net_config(), 1)
  # a truncated transition is stored with terminal=False: it bootstraps
  np.testing.assert_allclose(agent.targets(learner, _batch([12.0, -0.5], [True, False])), [12.0, -0.5 + 2.0])


def test_stored_label_is_vpg_rule():
  q = jnp.full((2, 2, 2, 1), 4.0)
  learner = _hand_learner(q, q, jnp.zeros_like(q) + 5.0, 0.5)
  agent = FixedAgent(AgentConfig(target="none"), tiny_net_config(), 1)
  label = agent.stored_label(learner, jnp.array([1.0, 1.0]), jnp.zeros((2, 2, 2)),
                             jnp.array([True, False]), jnp.array([False, False]))
  np.testing.assert_allclose(label, [1.0 + 0.5 * 4.0, 1.0])  # no change: label is r


def test_update_moves_q_of_executed_pixel_towards_target():
  agent = Agent(AgentConfig(gamma=0.0, learning_rate=1e-2), tiny_net_config(), 4)
  learner = agent.init(jax.random.PRNGKey(0), 32)
  obs = jax.random.uniform(jax.random.PRNGKey(1), (15, 32, 32), maxval=0.04)
  action = jnp.tile(jnp.array([[1, 10, 12]]), (15, 1))
  batch = Batch(index=jnp.arange(15), obs=obs, next_obs=obs, action=action, reward=jnp.full(15, 2.0),
                terminal=jnp.zeros(15, bool), changed=jnp.ones(15, bool), label=jnp.zeros(15))
  update = jax.jit(agent.update)
  q_of_pushed_pixel = jax.jit(lambda p: jnp.mean(agent.q_maps(p, obs)[:, 10, 12, 1]))
  before = float(q_of_pushed_pixel(learner.q_params))
  for _ in range(20):
    learner, info = update(learner, batch)
  after = float(q_of_pushed_pixel(learner.q_params))
  assert abs(after - 2.0) < abs(before - 2.0) * 0.5, (before, after)
  chex.assert_shape(info["td_error"], (15,))
  assert int(learner.updates) == 20


def test_target_update_and_gamma_schedule():
  agent = Agent(AgentConfig(gamma=0.99, gamma_schedule=True, gamma_schedule_iterations=1000,
                            target_update_interval=100), tiny_net_config(), 4)
  learner = agent.init(jax.random.PRNGKey(0), 32)
  assert float(learner.gamma) == 0.0
  learner = learner.replace(q_params=jax.tree.map(lambda x: x + 1.0, learner.q_params))
  l50 = agent.maybe_update_target(learner, 50)
  assert float(l50.gamma) == 0.0
  leaf = lambda p: jax.tree.leaves(p)[0]
  assert not np.allclose(leaf(l50.target_params), leaf(l50.q_params))
  l300 = agent.maybe_update_target(learner, 300)
  assert float(l300.gamma) == pytest.approx(0.99 * 0.3)
  np.testing.assert_allclose(leaf(l300.target_params), leaf(l300.q_params))
  assert float(agent.maybe_update_target(learner, 2000).gamma) == pytest.approx(0.99)


def test_epsilon_schedule():
  cfg = ExploreConfig(epsilon_start=0.9, epsilon_end=0.05, epsilon_decay_iterations=20000, learning_starts=800)
  assert float(exploration.epsilon(cfg, 0)) == 1.0  # explore only before learning starts
  assert float(exploration.epsilon(cfg, 10000)) == pytest.approx(0.475)
  assert float(exploration.epsilon(cfg, 20000)) == pytest.approx(0.05)
  assert float(exploration.epsilon(cfg, 39000)) == pytest.approx(0.05)


def test_ucb_picks_rarely_chosen_orientation():
  q = jnp.zeros((4, 4, 3)).at[1, 2, 0].set(1.0).at[3, 3, 2].set(0.8)
  counts = jnp.array([100.0, 100.0, 1.0])
  assert list(np.asarray(exploration.ucb_action(q, counts, 1000, 0.0))) == [0, 1, 2]
  assert list(np.asarray(exploration.ucb_action(q, counts, 1000, 1.0))) == [2, 3, 3]  # 0.8 + 2.6


def test_random_pushes_start_only_near_objects():
  cfg = ExploreConfig(dilation_kernel_224=34)
  heights = jnp.zeros((224, 224)).at[100:110, 50:60].set(0.04)
  region = np.asarray(exploration.near_object_region(cfg, heights))
  # 34-pixel max-pool, padding 17, trimmed to 224: output i covers input i-17..i+16, so object
  # rows 100..109 give rows 84..126 and cols 50..59 give cols 34..76
  rows, cols = np.nonzero(region)
  assert (rows.min(), rows.max(), cols.min(), cols.max()) == (84, 126, 34, 76)
  keys = jax.random.split(jax.random.PRNGKey(0), 400)
  acts = np.asarray(jax.vmap(lambda k: exploration.random_action(cfg, heights, 8, k))(keys))
  assert region[acts[:, 1], acts[:, 2]].all()
  assert set(acts[:, 0]) == set(range(8))


def _filled(cfg, priorities):
  r = rp.init_replay(cfg, 2)
  n = len(priorities)
  r = rp.add(r, jnp.zeros((n, 2, 2)), jnp.zeros((n, 2, 2)), jnp.zeros((n, 3), jnp.int32),
             jnp.zeros(n), jnp.zeros(n, bool), jnp.zeros(n, bool), jnp.zeros(n))
  return r.replace(priority=r.priority.at[:n].set(jnp.asarray(priorities, jnp.float32)))


def test_replay_power_law_sampling_frequencies():
  cfg = ReplayConfig(capacity=8, batch_size=2, newest_in_batch=1)
  prios = [0.5, 3.0, 0.1, 2.0, 1.0, 0.7, 4.0, 9.0]  # slot 7 is the newest: always in the batch
  r = _filled(cfg, prios)
  draws = jax.jit(jax.vmap(lambda k: rp.sample(cfg, r, k).index))(jax.random.split(jax.random.PRNGKey(0), 40000))
  draws = np.asarray(draws)
  assert (draws[:, 0] == 7).all()
  freq = np.bincount(draws[:, 1], minlength=8)[:7] / len(draws)
  # the other 7 by ascending priority: slots 2,0,5,4,3,1,6 get (2j+1)/49
  expected = np.zeros(7)
  for j, slot in enumerate([2, 0, 5, 4, 3, 1, 6]):
    expected[slot] = (2 * j + 1) / 49
  sigma = np.sqrt(expected * (1 - expected) / len(draws))
  assert np.all(np.abs(freq - expected) < 5 * sigma + 1e-4), (freq, expected)


def test_replay_schaul_sampling_frequencies():
  cfg = ReplayConfig(capacity=5, batch_size=1, newest_in_batch=0, prioritization="schaul", schaul_alpha=1.0)
  r = _filled(cfg, [0.1, 0.4, 0.3, 0.2, 0.5])
  draws = np.asarray(jax.jit(jax.vmap(lambda k: rp.sample(cfg, r, k).index))(
      jax.random.split(jax.random.PRNGKey(1), 40000)))[:, 0]
  freq = np.bincount(draws, minlength=5) / len(draws)
  ranks = np.array([5, 2, 3, 4, 1])  # 1 = highest priority
  expected = (1 / ranks) / np.sum(1 / ranks)
  assert np.all(np.abs(freq - expected) < 5 * np.sqrt(expected * (1 - expected) / len(draws)))


def test_replay_batch_is_distinct_and_wraps_around():
  cfg = ReplayConfig(capacity=6, batch_size=4, newest_in_batch=1)
  r = rp.init_replay(cfg, 2)
  for step in range(4):  # 4 adds of 2 = 8 transitions into 6 slots
    rew = jnp.array([2.0 * step, 2.0 * step + 1])
    r = rp.add(r, jnp.zeros((2, 2, 2)), jnp.zeros((2, 2, 2)), jnp.zeros((2, 3), jnp.int32), rew,
               jnp.zeros(2, bool), jnp.zeros(2, bool), jnp.zeros(2))
  assert int(rp.size(r)) == 6 and int(r.count) == 8
  np.testing.assert_array_equal(np.asarray(r.reward), [6, 7, 2, 3, 4, 5])  # slots 0, 1 overwritten
  b = jax.jit(lambda k: rp.sample(cfg, r, k))(jax.random.PRNGKey(3))
  assert int(b.index[0]) == 1 and float(b.reward[0]) == 7.0  # newest
  assert len(set(np.asarray(b.index).tolist())) == 4


def test_new_transitions_get_max_priority_and_refresh():
  cfg = ReplayConfig(capacity=4, batch_size=2)
  r = _filled(cfg, [0.2, 5.0])
  r = rp.update_priorities(r, jnp.array([1]), jnp.array([-0.3]))
  np.testing.assert_allclose(np.asarray(r.priority[:2]), [0.2, 0.3])
  r = rp.add(r, jnp.zeros((1, 2, 2)), jnp.zeros((1, 2, 2)), jnp.zeros((1, 3), jnp.int32), jnp.zeros(1),
             jnp.zeros(1, bool), jnp.zeros(1, bool), jnp.zeros(1))
  assert float(r.priority[2]) == pytest.approx(0.3)


def test_config_errors():
  with pytest.raises(ValueError, match="gamma"):
    AgentConfig(gamma=1.0)
  with pytest.raises(ValueError, match="target"):
    AgentConfig(target="triple")
  with pytest.raises(ValueError, match="batch_size"):
    ReplayConfig(batch_size=0)
  with pytest.raises(ValueError, match="ucb_c"):
    ExploreConfig(ucb_c=-1)
  with pytest.raises(ValueError, match="update_splits"):
    AgentConfig(update_splits=0)
  from mjxsort.training import RunConfig
  with pytest.raises(ValueError, match=r"update_splits \(4\) must divide ReplayConfig.batch_size \(15\)"):
    RunConfig(agent=AgentConfig(update_splits=4))


def test_update_in_splits_is_the_whole_batch_update():
  """update_splits computes the gradient on parts of the batch in sequence; the result must be the
  whole batch's gradient (reference: autodiff of the batch-mean loss written out here) and the same
  update of both nets."""
  net = networks.make_q_net(tiny_net_config(), 4)
  obs = jax.random.uniform(jax.random.PRNGKey(1), (15, 32, 32), maxval=0.04)
  action = jnp.stack([jnp.arange(15) % 4, jnp.arange(15) * 2, 31 - jnp.arange(15)], axis=1)
  y = jnp.linspace(-1.0, 3.0, 15)
  params = net.init(jax.random.PRNGKey(0), obs[:1])
  # (each computation jitted: op-by-op dispatch takes longer on a CPU than compiling it whole)
  ref_loss, ref_grads = jax.jit(jax.value_and_grad(lambda p: jnp.mean(optax.huber_loss(
      net.apply(p, obs)[jnp.arange(15), action[:, 1], action[:, 2], action[:, 0]], y))))(params)

  def loss_fn(p, part):
    o, a, t = part
    q = net.apply(p, o)[jnp.arange(o.shape[0]), a[:, 1], a[:, 2], a[:, 0]]
    return jnp.mean(optax.huber_loss(q, t)), q

  for splits in (3, 5):
    (loss, q), grads = jax.jit(lambda p: mean_value_and_grad(loss_fn, p, (obs, action, y), splits))(params)
    chex.assert_shape(q, (15,))
    np.testing.assert_allclose(loss, ref_loss, rtol=1e-5)
    for g, r in zip(jax.tree.leaves(grads), jax.tree.leaves(ref_grads)):
      np.testing.assert_allclose(g, r, rtol=1e-4, atol=1e-6)
  with pytest.raises(ValueError, match="does not divide the batch size 15"):
    mean_value_and_grad(loss_fn, params, (obs, action, y), 4)

  batch = Batch(index=jnp.arange(15), obs=obs, next_obs=obs[::-1], action=action, reward=y,
                terminal=jnp.arange(15) % 4 == 0, changed=jnp.arange(15) % 3 == 0, label=jnp.zeros(15))
  whole, parts = (Agent(AgentConfig(update_splits=n), tiny_net_config(), 4) for n in (1, 5))
  learner = whole.init(jax.random.PRNGKey(2), 32)
  (a, info_a), (b, info_b) = jax.jit(whole.update)(learner, batch), jax.jit(parts.update)(learner, batch)
  np.testing.assert_allclose(info_a["loss"], info_b["loss"], rtol=1e-5)
  np.testing.assert_allclose(info_a["mask_loss"], info_b["mask_loss"], rtol=1e-5)
  for u, v in zip(jax.tree.leaves(a.q_params), jax.tree.leaves(b.q_params)):
    np.testing.assert_allclose(u, v, rtol=1e-4, atol=1e-6)
  # mask net: its head only. Conv biases ahead of an instance norm have zero gradient in exact
  # arithmetic, and Adam's first step turns their rounding noise into +-learning_rate.
  head = lambda p: p["params"]["head"]["kernel"]
  np.testing.assert_allclose(head(a.mask_params), head(b.mask_params), rtol=1e-4, atol=1e-6)


def test_joint_next_forward_is_the_same_double_dqn_update():
  """joint_next_forward runs each net once on concat(s, s'): its targets must be Double DQN's,
  written out here from separate forward passes of the nets, and its update the separate path's."""
  n, b = 32, 6
  obs = jax.random.uniform(jax.random.PRNGKey(1), (b, n, n), maxval=0.04)
  next_obs = jax.random.uniform(jax.random.PRNGKey(2), (b, n, n), maxval=0.04)
  action = jnp.stack([jnp.arange(b) % 4, jnp.arange(b) * 3, 31 - jnp.arange(b)], axis=1)
  reward, terminal = jnp.linspace(-0.5, 2.0, b), jnp.arange(b) % 3 == 0
  batch = Batch(index=jnp.arange(b), obs=obs, next_obs=next_obs, action=action, reward=reward,
                terminal=terminal, changed=jnp.arange(b) % 2 == 0, label=jnp.zeros(b))
  # threshold 0.5: the near-zero initial mask logits mask about half of the actions
  separate = Agent(AgentConfig(gamma=0.9), tiny_net_config(), 4, mask_threshold=0.5)
  learner = separate.init(jax.random.PRNGKey(0), n)
  learner = learner.replace(target_params=separate.init(jax.random.PRNGKey(3), n).q_params)

  @jax.jit  # (one program: op-by-op dispatch takes longer on a CPU)
  def reference(learner):
    q_online = separate.q_net.apply(learner.q_params, next_obs)
    keep = jax.nn.sigmoid(separate.mask_net.apply(learner.mask_params, next_obs)) >= 0.5
    best = jnp.argmax(jnp.where(keep, q_online, -jnp.inf).reshape(b, -1), axis=1)
    q_target = separate.q_net.apply(learner.target_params, next_obs).reshape(b, -1)[jnp.arange(b), best]
    y = reward + 0.9 * (1.0 - terminal) * q_target
    q_sa = separate.q_net.apply(learner.q_params, obs)[jnp.arange(b), action[:, 1], action[:, 2], action[:, 0]]
    return jnp.mean(keep), q_sa, y

  keep_share, q_sa, y = reference(learner)
  assert 0.1 < float(keep_share) < 0.9

  ref, ref_info = jax.jit(separate.update)(learner, batch)
  head = lambda p: p["params"]["head"]["kernel"]
  for splits in (1, 3):
    joint = Agent(AgentConfig(gamma=0.9, joint_next_forward=True, update_splits=splits), tiny_net_config(), 4,
                  mask_threshold=0.5)
    out, info = jax.jit(joint.update)(learner, batch)
    np.testing.assert_allclose(info["td_error"], q_sa - y, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(info["mask_loss"], ref_info["mask_loss"], rtol=1e-5)
    for u, v in zip(jax.tree.leaves(out.q_params), jax.tree.leaves(ref.q_params)):
      np.testing.assert_allclose(u, v, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(head(out.mask_params), head(ref.mask_params), rtol=1e-4, atol=1e-6)


def test_flatten_optimizer_defaults_to_flat_on_a_gpu_only():
  from mjxsort.dqn import flatten_optimizer_for, resolved_for_backend
  assert flatten_optimizer_for(AgentConfig(), "gpu") and not flatten_optimizer_for(AgentConfig(), "cpu")
  for setting in (True, False):  # a setting of the user's wins on either
    assert all(flatten_optimizer_for(AgentConfig(flatten_optimizer=setting), b) is setting for b in ("gpu", "cpu"))
  assert resolved_for_backend(AgentConfig(gamma=0.5), "gpu") == AgentConfig(gamma=0.5, flatten_optimizer=True)
  with pytest.raises(ValueError, match="AgentConfig.flatten_optimizer must be True, False or None"):
    AgentConfig(flatten_optimizer="yes")


def test_flatten_optimizer_takes_the_per_array_optimisers_steps():
  """flatten_optimizer runs both optimisers on one vector of all parameters: two updates (so that
  SGD's momentum and Adam's moments carry over) must move every Q-net parameter as optax's
  per-array chain does, and the optimiser state must be that one vector."""
  n, b = 32, 6
  obs = jax.random.uniform(jax.random.PRNGKey(1), (b, n, n), maxval=0.04)
  action = jnp.stack([jnp.arange(b) % 4, jnp.arange(b) * 3, 31 - jnp.arange(b)], axis=1)
  batch = Batch(index=jnp.arange(b), obs=obs, next_obs=obs[::-1], action=action,
                reward=jnp.linspace(-0.5, 2.0, b), terminal=jnp.arange(b) % 3 == 0,
                changed=jnp.arange(b) % 2 == 0, label=jnp.zeros(b))
  # a small clip, so that the global norm (over all arrays, or over the one vector) decides the step
  tree, flat = (Agent(AgentConfig(grad_clip=0.05, learning_rate=0.5, flatten_optimizer=f), tiny_net_config(), 4)
                for f in (False, True))
  start_tree, start_flat = tree.init(jax.random.PRNGKey(0), n), flat.init(jax.random.PRNGKey(0), n)
  n_params = sum(x.size for x in jax.tree.leaves(start_flat.q_params))
  assert n_params in [x.size for x in jax.tree.leaves(start_flat.q_opt)]
  assert max(x.size for x in jax.tree.leaves(start_tree.q_opt)) < n_params

  def two_updates(agent, learner):
    learner, _ = agent.update(learner, batch)
    return agent.update(learner, batch)[0]

  a = jax.jit(lambda l: two_updates(tree, l))(start_tree)
  c = jax.jit(lambda l: two_updates(flat, l))(start_flat)
  moved = [np.abs(u - v).max() for u, v in zip(jax.tree.leaves(a.q_params), jax.tree.leaves(start_tree.q_params))]
  assert max(moved) > 1e-3
  for u, v in zip(jax.tree.leaves(a.q_params), jax.tree.leaves(c.q_params)):
    np.testing.assert_allclose(u, v, rtol=1e-4, atol=1e-6)
  head = lambda p: p["params"]["head"]["kernel"]  # see the test above on the mask net's biases
  np.testing.assert_allclose(head(a.mask_params), head(c.mask_params), rtol=1e-4, atol=1e-6)
