"""Double DQN on the executed pixel, its ablations, and the mask net's update.

Targets (y) for a transition (s, a, r, s', terminal):
  double: y = r + gamma (1 - terminal) Q_target(s', argmax_a' masked Q_online(s', a'))
  plain:  y = r + gamma (1 - terminal) max_a' Q_target(s', a')
  none:   y = the label stored when the transition was made (VPG: r + gamma max Q_online(s') if
          the push changed the scene, else r)
Truncation is not terminal, so truncated transitions bootstrap. The mask is used for the argmax
only, never for the target net's evaluation or for Q(s, a) of the stored action.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Literal

import jax
import jax.numpy as jnp
import optax
from flax import struct

from mjxsort import networks
from mjxsort.replay import Batch


@dataclasses.dataclass(frozen=True)
class AgentConfig:
  """Q-learning: discount, targets, loss and optimisers."""

  gamma: float = 0.99
  """(Final) discount factor, in [0, 1)."""
  gamma_schedule: bool = False
  """Grow gamma from 0 to its final value over gamma_schedule_iterations, at target updates."""
  gamma_schedule_iterations: int = 10000
  """Length of the gamma schedule."""
  target: Literal["double", "plain", "none"] = "double"
  """double: Double DQN; plain: DQN with a target net; none: VPG's labels stored at acting time."""
  loss: Literal["huber", "mse"] = "huber"
  """Loss on the executed pixel."""
  huber_delta: float = 1.0
  """Huber loss threshold."""
  target_update_interval: int = 250
  """Hard target-net update every this many iterations, i.e. every this many x
  updates_per_iteration updates (the thesis: one update per iteration); the update count is what
  the Q's stability follows. The thesis does not state its period; 250 is ours (Stable
  Baselines3's DQN, which the thesis built on, defaults to 10,000 steps)."""
  learning_rate: float = 1e-3
  """Q-net SGD learning rate."""
  momentum: float = 0.9
  """Q-net SGD momentum."""
  weight_decay: float = 2e-5
  """Q-net weight decay (added to the gradient, as PyTorch SGD does)."""
  grad_clip: float = 10.0
  """Global-norm gradient clip of the Q-net."""
  use_mask: bool = True
  """Train and apply the mask net."""
  mask_learning_rate: float = 1e-3
  """Mask-net Adam learning rate."""
  mask_snapshot: str | None = None
  """Directory of a checkpoint whose mask net is loaded at the start (None: train from scratch)."""
  update_splits: int = 1
  """Compute each update's gradients on this many equal parts of the batch, one after another, and
  average them: the same update up to float rounding (the nets have no batch statistics) with
  about 1/N of the activation memory. The batch size must divide by it. At 224 x 224 a float32
  update of batch 15 needs ~28 GiB of working memory on a CPU, in 5 parts ~4 GiB. Without the
  flag, train.py raises it by itself when the compiled program does not fit the free memory."""
  joint_next_forward: bool = False
  """Double DQN: run the online Q-net and the mask net on s and s' as one batch of 2B (the s'
  half without gradient) instead of a pass each. The same update up to float rounding, in fewer
  and larger kernels: faster where an update is bound by its kernel count (small maps), slower
  where it is bound by memory traffic (224 x 224), as the backward pass then runs over 2B."""
  flatten_optimizer: bool | None = None
  """Run both optimisers on one flat vector of all parameters (optax.flatten) instead of one small
  computation per parameter array (362 per net): the same steps up to float rounding in the
  global norm, in fewer kernels. None: on a GPU yes (the `fast` update at batch 32: 35.9 against
  52.8 ms and a 103- against 129-s compile on an H200), elsewhere no (on a CPU the tiny
  iteration is 5 % slower flat). train.py writes the value it used into config.json, since a
  checkpoint's optimiser states are flat or per array; --resume keeps it, and a run from
  before the option resumes per array."""

  def __post_init__(self):
    if not 0.0 <= self.gamma < 1.0:
      raise ValueError(f"AgentConfig.gamma must be in [0, 1), got {self.gamma}")
    for name in ("learning_rate", "mask_learning_rate", "grad_clip", "huber_delta",
                 "target_update_interval"):
      if getattr(self, name) <= 0:
        raise ValueError(f"AgentConfig.{name} must be positive, got {getattr(self, name)}")
    if self.target not in ("double", "plain", "none"):
      raise ValueError(f"AgentConfig.target must be double, plain or none, got {self.target!r}")
    if self.loss not in ("huber", "mse"):
      raise ValueError(f"AgentConfig.loss must be huber or mse, got {self.loss!r}")
    if self.update_splits < 1:
      raise ValueError(f"AgentConfig.update_splits must be >= 1, got {self.update_splits}")
    if not (self.flatten_optimizer is None or isinstance(self.flatten_optimizer, bool)):
      raise ValueError("AgentConfig.flatten_optimizer must be True, False or None (by backend), "
                       f"got {self.flatten_optimizer!r}")


@struct.dataclass
class Learner:
  q_params: Any
  target_params: Any
  mask_params: Any
  q_opt: Any
  mask_opt: Any
  gamma: jax.Array      # () current discount (grows under the schedule)
  updates: jax.Array    # () int32 gradient steps so far


def pick(q_maps: jax.Array, action: jax.Array) -> jax.Array:
  """Q of the executed action: q_maps (B, H, W, K), action (B, 3) = (r, row, col) -> (B,)."""
  b = jnp.arange(q_maps.shape[0])
  return q_maps[b, action[:, 1], action[:, 2], action[:, 0]]


def double_dqn_target(reward, terminal, gamma, q_online_next, q_target_next) -> jax.Array:
  """r + gamma (1 - terminal) Q_target(s', argmax_a' Q_online(s', a')), with Q_online already
  masked; the maps are (B, H, W, K)."""
  b = q_online_next.shape[0]
  best = jnp.argmax(q_online_next.reshape(b, -1), axis=1)
  next_value = q_target_next.reshape(b, -1)[jnp.arange(b), best]
  return reward + gamma * (1.0 - terminal.astype(jnp.float32)) * next_value


def mean_value_and_grad(loss_fn, params, data, splits: int):
  """jax.value_and_grad(loss_fn, has_aux=True)(params, data) for a loss_fn that returns the mean
  over the leading (batch) axis of `data` and a per-sample aux, computed on `splits` equal parts
  in sequence (lax.scan) so that only one part's activations are alive at a time."""
  if splits == 1:
    return jax.value_and_grad(loss_fn, has_aux=True)(params, data)
  batch = jax.tree.leaves(data)[0].shape[0]
  if batch % splits:
    raise ValueError(f"update_splits = {splits} does not divide the batch size {batch}")
  parts = jax.tree.map(lambda a: a.reshape((splits, batch // splits) + a.shape[1:]), data)

  def one_part(total, part):
    (loss, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(params, part)
    return jax.tree.map(jnp.add, total, (loss, grads)), aux

  zero = (jnp.zeros(()), jax.tree.map(jnp.zeros_like, params))
  (loss, grads), aux = jax.lax.scan(one_part, zero, parts)
  mean = jax.tree.map(lambda x: x / splits, (loss, grads))
  return (mean[0], jax.tree.map(lambda a: a.reshape((batch,) + a.shape[2:]), aux)), mean[1]


def td_loss(config: AgentConfig, prediction, target):
  if config.loss == "huber":
    return optax.huber_loss(prediction, target, delta=config.huber_delta)
  return (prediction - target) ** 2  # as PyTorch's MSELoss


def q_optimizer(config: AgentConfig, learning_rate: float) -> optax.GradientTransformation:
  """The thesis' Q-net optimiser: global-norm clip, weight decay, SGD with momentum."""
  return optax.chain(optax.clip_by_global_norm(config.grad_clip),
                     optax.add_decayed_weights(config.weight_decay),
                     optax.sgd(learning_rate, momentum=config.momentum))


def mask_optimizer(learning_rate: float) -> optax.GradientTransformation:
  """The mask net's optimiser (Adam, after Ewerton et al., as in the thesis)."""
  return optax.adam(learning_rate)


def flatten_optimizer_for(agent: AgentConfig, backend: str) -> bool:
  """AgentConfig.flatten_optimizer as used on `backend` (jax.default_backend()): None is a GPU's."""
  return agent.flatten_optimizer if agent.flatten_optimizer is not None else backend == "gpu"


def resolved_for_backend(agent: AgentConfig, backend: str) -> AgentConfig:
  """The config with flatten_optimizer decided for `backend` where it is None."""
  return dataclasses.replace(agent, flatten_optimizer=flatten_optimizer_for(agent, backend))


class Agent:
  """The Q-net and mask net with their optimisers; all methods are pure and jittable."""

  def __init__(self, agent: AgentConfig, net: networks.NetConfig, n_rotations: int,
               mask_threshold: float = 0.14):
    self.config, self.net_config, self.n_rotations = agent, net, n_rotations
    self.mask_threshold = mask_threshold
    self.q_net = networks.make_q_net(net, n_rotations)
    self.mask_net = networks.make_mask_net(net, n_rotations)
    self.q_tx = q_optimizer(agent, agent.learning_rate)
    self.mask_tx = mask_optimizer(agent.mask_learning_rate)
    if flatten_optimizer_for(agent, jax.default_backend()):
      self.q_tx, self.mask_tx = optax.flatten(self.q_tx), optax.flatten(self.mask_tx)

  def init(self, key, map_size: int) -> Learner:
    kq, km = jax.random.split(key)
    dummy = jnp.zeros((1, map_size, map_size), jnp.float32)
    q_params = self.q_net.init(kq, dummy)
    mask_params = self.mask_net.init(km, dummy)
    c = self.config
    gamma0 = 0.0 if c.gamma_schedule else c.gamma
    # a copy, not the same buffers: the training step donates its input state
    return Learner(q_params=q_params, target_params=jax.tree.map(jnp.copy, q_params), mask_params=mask_params,
                   q_opt=self.q_tx.init(q_params), mask_opt=self.mask_tx.init(mask_params),
                   gamma=jnp.asarray(gamma0, jnp.float32), updates=jnp.zeros((), jnp.int32))

  # --- forward passes ----------------------------------------------------------------------------
  def q_maps(self, params, obs):
    return self.q_net.apply(params, obs)

  def masked_q_maps(self, learner: Learner, obs):
    """Q-maps with the mask applied (when the mask net is used)."""
    q = self.q_maps(learner.q_params, obs)
    if not self.config.use_mask:
      return q
    logits = self.mask_net.apply(learner.mask_params, obs)
    return networks.apply_mask(q, logits, self.mask_threshold)

  def targets(self, learner: Learner, batch: Batch) -> jax.Array:
    c = self.config
    if c.target == "none":
      return batch.label
    q_target_next = self.q_maps(learner.target_params, batch.next_obs)
    if c.target == "double":
      return double_dqn_target(batch.reward, batch.terminal, learner.gamma,
                               self.masked_q_maps(learner, batch.next_obs), q_target_next)
    next_value = jnp.max(q_target_next.reshape(q_target_next.shape[0], -1), axis=1)
    bootstrap = learner.gamma * (1.0 - batch.terminal.astype(jnp.float32))
    return batch.reward + bootstrap * next_value

  def stored_label(self, learner: Learner, reward, next_obs, changed, terminal):
    """VPG's label for target mode "none", computed when the transition is made."""
    q = self.masked_q_maps(learner, next_obs)
    best = jnp.max(q.reshape(q.shape[0], -1), axis=1)
    bootstrap = learner.gamma * (changed & ~terminal).astype(jnp.float32)
    return reward + bootstrap * best

  # --- update ------------------------------------------------------------------------------------
  def update(self, learner: Learner, batch: Batch):
    """One gradient step of the Q-net, then of the mask net, on the same batch."""
    if self.config.joint_next_forward and self.config.target == "double":
      return self._joint_update(learner, batch)
    y = jax.lax.stop_gradient(self.targets(learner, batch))

    splits = self.config.update_splits

    def q_loss(params, part):
      obs, action, target = part
      q_sa = pick(self.q_maps(params, obs), action)
      return jnp.mean(td_loss(self.config, q_sa, target)), q_sa

    (loss, q_sa), grads = mean_value_and_grad(q_loss, learner.q_params, (batch.obs, batch.action, y), splits)

    mask_loss, mgrads = jnp.zeros(()), None
    if self.config.use_mask:
      def m_loss(params, part):
        obs, action, changed = part
        logits = pick(self.mask_net.apply(params, obs), action)
        return jnp.mean(optax.sigmoid_binary_cross_entropy(logits, changed.astype(jnp.float32))), logits
      (mask_loss, _), mgrads = mean_value_and_grad(m_loss, learner.mask_params,
                                                   (batch.obs, batch.action, batch.changed), splits)

    return self._apply(learner, grads, mgrads, loss, mask_loss, q_sa, y)

  def _apply(self, learner: Learner, grads, mgrads, loss, mask_loss, q_sa, y):
    """Both optimiser steps (the mask net's where mgrads is given) and the update's info."""
    updates, q_opt = self.q_tx.update(grads, learner.q_opt, learner.q_params)
    q_params = optax.apply_updates(learner.q_params, updates)
    mask_params, mask_opt = learner.mask_params, learner.mask_opt
    if mgrads is not None:
      mupdates, mask_opt = self.mask_tx.update(mgrads, learner.mask_opt, learner.mask_params)
      mask_params = optax.apply_updates(learner.mask_params, mupdates)
    learner = learner.replace(q_params=q_params, q_opt=q_opt, mask_params=mask_params,
                              mask_opt=mask_opt, updates=learner.updates + 1)
    info = dict(loss=loss, mask_loss=mask_loss, td_error=q_sa - y, q_mean=jnp.mean(q_sa),
                target_mean=jnp.mean(y))
    return learner, info

  def _joint_update(self, learner: Learner, batch: Batch):
    """update() for Double DQN with joint_next_forward: each net sees concat(s, s') once. The
    mask net goes first, so that its s' half (pre-update weights, as in update()) can mask the
    online argmax inside the Q-net's pass."""
    c, splits = self.config, self.config.update_splits
    both = lambda s, s_next: jnp.concatenate([s, s_next], axis=0)
    q_target_next = jax.lax.stop_gradient(self.q_maps(learner.target_params, batch.next_obs))

    mask_loss, mgrads = jnp.zeros(()), None
    mask_next = jnp.zeros(batch.reward.shape, jnp.float32)  # placeholder, unused without the mask
    if c.use_mask:
      def m_loss(params, part):
        obs, next_obs, action, changed = part
        out = self.mask_net.apply(params, both(obs, next_obs))
        logits = pick(out[:obs.shape[0]], action)
        loss = jnp.mean(optax.sigmoid_binary_cross_entropy(logits, changed.astype(jnp.float32)))
        return loss, jax.lax.stop_gradient(out[obs.shape[0]:])
      (mask_loss, mask_next), mgrads = mean_value_and_grad(
          m_loss, learner.mask_params, (batch.obs, batch.next_obs, batch.action, batch.changed), splits)

    def q_loss(params, part):
      obs, next_obs, action, reward, terminal, target_next, m_next = part
      b = obs.shape[0]
      q = self.q_maps(params, both(obs, next_obs))
      q_online_next = jax.lax.stop_gradient(q[b:])
      if c.use_mask:
        q_online_next = networks.apply_mask(q_online_next, m_next, self.mask_threshold)
      y = jax.lax.stop_gradient(double_dqn_target(reward, terminal, learner.gamma, q_online_next, target_next))
      q_sa = pick(q[:b], action)
      return jnp.mean(td_loss(c, q_sa, y)), (q_sa, y)

    data = (batch.obs, batch.next_obs, batch.action, batch.reward, batch.terminal, q_target_next, mask_next)
    (loss, (q_sa, y)), grads = mean_value_and_grad(q_loss, learner.q_params, data, splits)
    return self._apply(learner, grads, mgrads, loss, mask_loss, q_sa, y)

  def maybe_update_target(self, learner: Learner, iteration) -> Learner:
    """Hard target update every target_update_interval iterations; the gamma schedule moves only
    then, so targets do not shift between target updates."""
    c = self.config
    due = (iteration % c.target_update_interval) == 0
    target = jax.tree.map(lambda t, q: jnp.where(due, q, t), learner.target_params, learner.q_params)
    gamma = learner.gamma
    if c.gamma_schedule:
      scheduled = c.gamma * jnp.minimum(1.0, iteration / c.gamma_schedule_iterations)
      gamma = jnp.where(due, scheduled, gamma).astype(jnp.float32)
    return learner.replace(target_params=target, gamma=gamma)
