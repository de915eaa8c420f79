"""Test-time adaptation (thesis, after Zeng et al.'s VPG): after every push, one gradient step on
that push, on a per-scene copy of the weights that starts from the checkpoint at every episode.

The Q-net steps towards r + gamma (1 - terminal) max masked Q(s') of the scene's own weights (the
checkpoint has no target net to spare), the mask net towards the push's change flag. VPG, which
the thesis follows, takes the test step with its training optimiser at a tenth of the training
rate; the thesis' test rate is 1e-4 against 1e-3. Optimiser "training" (the default) does the
same: SGD with momentum 0.9, weight decay and gradient clip for the Q-net, and for the mask net
its training optimiser, Adam (the thesis names none for the mask net's test step), their states
living through the episode like the weights. So a push repeated without change is pushed down
harder each time (momentum), and Adam moves each mask weight by about the learning rate whatever
the size of its gradient. "sgd" takes plain SGD steps without state (this package's adaptation
before 2026-12-17).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import optax

from mjxsort.dqn import Agent, mask_optimizer, pick, q_optimizer, td_loss
from mjxsort.networks import apply_mask

ADAPT_OPTIMIZERS = ("training", "sgd")


class Adapter:
  """init(params) -> optimiser state; step(params, opt_state, obs, action, next_obs, reward,
  terminal, changed) -> (params, opt_state) for one scene; params = (q_params, mask_params)."""

  def __init__(self, agent: Agent, learning_rate, optimizer: str, gamma: float, mask_threshold=None):
    # learning_rate, mask_threshold: floats or traced scalars (the evaluation program takes them as
    # arguments); mask_threshold None: the agent's
    if optimizer not in ADAPT_OPTIMIZERS:
      raise ValueError(f"adaptation optimizer {optimizer!r}: choose one of {ADAPT_OPTIMIZERS}")
    self.agent, self.gamma = agent, gamma
    self.mask_threshold = agent.mask_threshold if mask_threshold is None else mask_threshold
    if optimizer == "training":
      self.q_tx, self.mask_tx = q_optimizer(agent.config, learning_rate), mask_optimizer(learning_rate)
    else:
      self.q_tx = self.mask_tx = optax.sgd(learning_rate)

  def init(self, params) -> tuple[Any, Any]:
    qp, mp = params
    return self.q_tx.init(qp), self.mask_tx.init(mp)

  def step(self, params, opt_state, obs, action, next_obs, reward, terminal, changed):
    agent, (qp, mp), (q_opt, mask_opt) = self.agent, params, opt_state
    obs, next_obs, action = obs[None], next_obs[None], action[None]
    q_next = agent.q_net.apply(qp, next_obs)[0]
    if agent.config.use_mask:
      q_next = apply_mask(q_next, agent.mask_net.apply(mp, next_obs)[0], self.mask_threshold)
    y = jax.lax.stop_gradient(reward + self.gamma * (1.0 - terminal) * jnp.max(q_next))
    gq = jax.grad(lambda p: td_loss(agent.config, pick(agent.q_net.apply(p, obs), action)[0], y))(qp)
    updates, q_opt = self.q_tx.update(gq, q_opt, qp)
    qp = optax.apply_updates(qp, updates)
    if agent.config.use_mask:
      target = changed.astype(jnp.float32)
      gm = jax.grad(lambda p: optax.sigmoid_binary_cross_entropy(
          pick(agent.mask_net.apply(p, obs), action)[0], target))(mp)
      updates, mask_opt = self.mask_tx.update(gm, mask_opt, mp)
      mp = optax.apply_updates(mp, updates)
    return (qp, mp), (q_opt, mask_opt)
