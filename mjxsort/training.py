"""The training run as pure functions: `make_train(config)` gives `init(key) -> TrainState` and
`run_chunk(state, length) -> (state, metrics)`, a loop over `length` iterations. One iteration:
act in n_envs scenes (epsilon-greedy near objects / UCB over masked Q), step them with auto-reset,
store the transitions, and (after learning_starts) do updates_per_iteration Double-DQN + mask
updates, refresh priorities, and update the target net on schedule.
"""

from __future__ import annotations

import dataclasses
import json
import typing
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from mjxsort import exploration, replay as rp, sharding
from mjxsort.checkpoint import CheckpointError
from mjxsort.cli import is_flag_type
from mjxsort.dqn import Agent, AgentConfig, Learner, pick
from mjxsort.env.config import EnvConfig
from mjxsort.env.scene_xml import CUBE
from mjxsort.env.sorting_env import BinSortEnv, State
from mjxsort.env.wrappers import auto_reset_step, live_pool_indices, make_reset_pool, pick_from_pool
from mjxsort.exploration import ExploreConfig
from mjxsort.networks import NetConfig
from mjxsort.replay import Replay, ReplayConfig


@dataclasses.dataclass(frozen=True)
class TrainConfig:
  """Schedule of the run (thesis: 40,000 iterations, one scene, one update per iteration)."""

  iterations: int = 40000
  """Training iterations (each: one push in every scene, then the updates)."""
  n_envs: int = 1
  """Scenes stepped in parallel per iteration."""
  updates_per_iteration: int = 1
  """Gradient steps per iteration (after learning_starts)."""
  chunk_iterations: int = 500
  """Iterations per jitted chunk (one program for every chunk length), between host-side logging."""
  checkpoint_interval: int = 5000
  """Iterations between checkpoints (rounded up to whole chunks)."""
  snapshot_interval: int = 0
  """Every this many iterations (rounded up to whole chunks) also keep the policy of that moment in
  snapshots/iteration-NNNNNN/ (config.json + policy.npz: a run directory for evaluate.py), so that
  the test protocol can be run along one training run. 0: keep only the latest policy."""
  reset_pool_size: int = 64
  """Fresh scenes made at every chunk start; finished episodes continue from one of them."""
  seed: int = 0
  """PRNG seed: the whole run is a function of it."""
  n_devices: int = 0
  """Local devices the scenes are split over (data parallel); 0: the most that divide n_envs."""
  n_seeds: int = 1
  """Independent runs trained side by side in one program (vmapped), with seeds seed, seed + 1,
  ...; each equals the single run of its seed. Runs on one device."""
  pad_acting_to_batch: bool = False
  """Run acting's Q and mask forward on the n_envs maps padded with empty ones to the replay batch
  size (when n_envs is smaller): acting's convolutions then have the update's shapes, and XLA's GPU
  autotuner, which times each distinct convolution of a program once, has fewer to time. The same
  actions (the nets treat every map on its own); costs forward passes on the padding."""

  def __post_init__(self):
    for name in ("iterations", "n_envs", "updates_per_iteration", "chunk_iterations",
                 "checkpoint_interval", "reset_pool_size", "n_seeds"):
      if getattr(self, name) <= 0:
        raise ValueError(f"TrainConfig.{name} must be positive, got {getattr(self, name)}")
    for name in ("n_devices", "snapshot_interval"):
      if getattr(self, name) < 0:
        raise ValueError(f"TrainConfig.{name} must be >= 0, got {getattr(self, name)}")


@dataclasses.dataclass(frozen=True)
class RunConfig:
  env: EnvConfig = EnvConfig()
  net: NetConfig = NetConfig()
  agent: AgentConfig = AgentConfig()
  replay: ReplayConfig = ReplayConfig()
  explore: ExploreConfig = ExploreConfig()
  train: TrainConfig = TrainConfig()

  def __post_init__(self):
    if self.replay.batch_size % self.agent.update_splits:
      raise ValueError(f"AgentConfig.update_splits ({self.agent.update_splits}) must divide "
                       f"ReplayConfig.batch_size ({self.replay.batch_size})")

  def to_dict(self) -> dict:
    return dataclasses.asdict(self)

  @staticmethod
  def read(path: str) -> "RunConfig":
    """The configuration in a run's config.json; a CheckpointError names the file and the field."""
    with open(path) as f:
      try:
        return RunConfig.from_dict(json.load(f))
      except (ValueError, TypeError) as e:  # malformed JSON or a field of the wrong type
        raise CheckpointError(f"{path}: {e}") from None

  @staticmethod
  def from_dict(d: dict) -> "RunConfig":
    def build(cls, values):
      if not isinstance(values, dict):
        raise ValueError(f"{cls.__name__}: expected an object of fields, got {values!r}")
      fields = {f.name: f for f in dataclasses.fields(cls)}
      hints = typing.get_type_hints(cls)
      unknown = set(values) - set(fields)
      if unknown:
        raise ValueError(f"unknown {cls.__name__} fields {sorted(unknown)}")
      out = {}
      for k, v in values.items():
        default = fields[k].default
        if is_flag_type(hints[k]) and default is None:  # bool | None
          if not (v is None or isinstance(v, bool)):
            raise ValueError(f"{cls.__name__}.{k}: expected true, false or null, got {v!r}")
        elif not _matches_default_type(default, v):
          raise ValueError(f"{cls.__name__}.{k}: expected {_type_name(default)}, got {v!r}")
        out[k] = tuple(v) if isinstance(default, tuple) else v
      return cls(**out)
    # runs from before conv_as_matmul existed ran lax's convolutions (the same sums)
    return RunConfig(env=build(EnvConfig, d.get("env", {})),
                     net=build(NetConfig, {"conv_as_matmul": "none", **d.get("net", {})}),
                     # runs from before flatten_optimizer existed trained per array
                     agent=build(AgentConfig, {"flatten_optimizer": False, **d.get("agent", {})}),
                     replay=build(ReplayConfig, d.get("replay", {})),
                     explore=build(ExploreConfig, d.get("explore", {})),
                     train=build(TrainConfig, d.get("train", {})))


def _matches_default_type(default, v) -> bool:
  """Whether a config.json value has the type of the field's default (every config field's
  default has its annotated type; None defaults take a string or None; floats take integers)."""
  if default is None:
    return v is None or isinstance(v, str)
  if isinstance(default, bool):
    return isinstance(v, bool)
  if isinstance(default, int):
    return isinstance(v, int) and not isinstance(v, bool)
  if isinstance(default, float):
    return isinstance(v, (int, float)) and not isinstance(v, bool)
  if isinstance(default, tuple):
    return isinstance(v, (list, tuple)) and len(v) == len(default) and all(
        _matches_default_type(d, x) for d, x in zip(default, v))
  return isinstance(v, type(default))


def _type_name(default) -> str:
  if default is None:
    return "a string or null"
  if isinstance(default, tuple):
    return f"a list of {len(default)} " + {int: "integers", float: "numbers"}.get(type(default[0]), "values")
  return {bool: "true or false", int: "an integer", float: "a number", str: "a string"}.get(
      type(default), type(default).__name__)


def padded_forward(fn, rows: int, *args):
  """fn(*args) with every arg padded with zeros (empty maps) to `rows` along its leading axis (if
  it has fewer), the result cut back. For nets without batch statistics this equals fn(*args); it
  gives the forward pass the shapes of another batch."""
  n = args[0].shape[0]
  if rows <= n:
    return fn(*args)
  pad = lambda x: jnp.concatenate([x, jnp.zeros((rows - n,) + x.shape[1:], x.dtype)])
  return fn(*map(pad, args))[:n]


@struct.dataclass
class TrainState:
  learner: Learner
  replay: Replay
  env_state: State        # batched over n_envs
  episode_return: jax.Array
  ucb_counts: jax.Array   # (K,) greedy choices per orientation, starting at 1
  iteration: jax.Array    # () int32 iterations done
  key: jax.Array


# the jax.named_scope names of the training step (here and in mjxsort/env/sorting_env.py), by which
# a profile's kernels are attributed to its parts (bench/train_speed.py --profile)
PROFILE_SCOPES = ("act", "env_step", "physics", "heightmap", "replay_add", "replay_sample", "update",
                  "replay_priorities", "reset_pool")


def state_shardings(mesh, state: TrainState) -> TrainState:
  """Shardings of a TrainState (arrays or shapes): scene-batched fields and replay slots split over
  the mesh's scene axis, everything else replicated."""
  rep = sharding.replicated(mesh)
  return TrainState(learner=jax.tree.map(lambda _: rep, state.learner),
                    replay=sharding.split_leading(mesh, state.replay),
                    env_state=sharding.split_leading(mesh, state.env_state),
                    episode_return=sharding.split_leading(mesh, state.episode_return),
                    ucb_counts=rep, iteration=rep, key=rep)


# What one iteration reports; a chunk reports their sums, and the last epsilon and gamma.
# cubes_left / cuboids_left: objects of each kind still on the table when an episode ends, so that
# a policy which has learnt only one goal shows it in training (sorted alone hides which side)
ITERATION_METRICS = ("episodes", "completed", "sorted", "cubes_left", "cuboids_left", "episode_return",
                     "episode_length", "pushes", "changes", "loss", "mask_loss", "updates", "q_sum",
                     "q_count", "target_sum")


def make_train(config: RunConfig, mesh=None):
  """(env, agent, init, run_chunk). With a mesh, scene-batched arrays and the learner's batch are
  constrained to be split over its devices (see mjxsort.sharding); results equal the 1-device run
  up to float reassociation."""
  env = BinSortEnv(config.env)
  agent = Agent(config.agent, config.net, config.env.n_rotations, config.explore.mask_threshold)
  tc, ex, rc = config.train, config.explore, config.replay
  size = config.env.heightmap_size
  k_rot = config.env.n_rotations
  is_cube = jnp.asarray(env.object_types == CUBE)  # (n_objects,)
  n_envs = tc.n_envs
  act_rows = rc.batch_size if tc.pad_acting_to_batch else n_envs

  def init(key) -> TrainState:
    key, k_learner, k_env = jax.random.split(key, 3)
    learner = agent.init(k_learner, size)
    k_pool, k_pick = jax.random.split(k_env)
    pool = make_reset_pool(env, k_pool, n_envs + tc.reset_pool_size)
    env_state = pick_from_pool(pool, live_pool_indices(pool, k_pick, n_envs))
    return TrainState(learner=learner, replay=rp.init_replay(rc, size), env_state=env_state,
                      episode_return=jnp.zeros(n_envs, jnp.float32),
                      ucb_counts=jnp.ones(k_rot, jnp.float32),
                      iteration=jnp.zeros((), jnp.int32), key=key)

  def act(ts: TrainState, key):
    obs = ts.env_state.obs
    t = ts.iteration + 1
    k_rand, k_coin = jax.random.split(key)
    q = padded_forward(lambda o: agent.masked_q_maps(ts.learner, sharding.constrain_leading(mesh, o)),
                       act_rows, obs)
    greedy = jax.vmap(exploration.ucb_action, (0, None, None, None))(q, ts.ucb_counts, t, ex.ucb_c)
    rand = jax.vmap(lambda h, k: exploration.random_action(ex, h, k_rot, k))(
        obs, jax.random.split(k_rand, n_envs))
    eps = exploration.epsilon(ex, ts.iteration)
    explore = jax.random.uniform(k_coin, (n_envs,)) < eps
    action = jnp.where(explore[:, None], rand, greedy)
    counts = ts.ucb_counts + jnp.sum(jax.nn.one_hot(greedy[:, 0], k_rot) * (~explore)[:, None], 0)
    q_chosen = pick(q, action)
    return action, counts, explore, q_chosen, eps

  def learn(learner: Learner, replay: Replay, key):
    def one(i, carry):
      learner, replay, sums = carry
      with jax.named_scope("replay_sample"):
        batch = sharding.constrain_leading(mesh, rp.sample(rc, replay, jax.random.fold_in(key, i)))
      with jax.named_scope("update"):
        learner, info = agent.update(learner, batch)
      with jax.named_scope("replay_priorities"):
        replay = rp.update_priorities(replay, batch.index, info["td_error"])
      sums = (sums[0] + info["loss"], sums[1] + info["mask_loss"], sums[2] + jnp.mean(info["target_mean"]))
      return learner, replay, sums
    zero = jnp.zeros((), jnp.float32)
    return jax.lax.fori_loop(0, tc.updates_per_iteration, one, (learner, replay, (zero, zero, zero)))

  def iteration(carry, _):
    ts, pool = carry
    ts = ts.replace(env_state=sharding.constrain_leading(mesh, ts.env_state))
    key, k_act, k_pool, k_learn = jax.random.split(ts.key, 4)
    # each part under its named scope (PROFILE_SCOPES)
    with jax.named_scope("act"):
      action, counts, explore, q_chosen, eps = act(ts, k_act)
    with jax.named_scope("env_step"):
      pool_index = live_pool_indices(pool, k_pool, n_envs)
      transition, cont = jax.vmap(lambda s, a, i: auto_reset_step(env, s, a, pool, i))(
          ts.env_state, action, pool_index)
    changed = transition.metrics["changed"]
    if config.agent.target == "none":
      label = padded_forward(lambda *a: agent.stored_label(ts.learner, *a), act_rows,
                             transition.reward, transition.obs, changed, transition.terminal)
    else:
      label = jnp.zeros(n_envs, jnp.float32)
    with jax.named_scope("replay_add"):
      replay = rp.add(ts.replay, ts.env_state.obs, transition.obs, action, transition.reward,
                      transition.terminal, changed, label)
    can_learn = (ts.iteration >= ex.learning_starts) & (rp.size(replay) >= rc.batch_size)
    zero = jnp.zeros((), jnp.float32)
    learner, replay, (loss, mask_loss, target_sum) = jax.lax.cond(
        can_learn, lambda: learn(ts.learner, replay, k_learn),
        lambda: (ts.learner, replay, (zero, zero, zero)))
    learner = agent.maybe_update_target(learner, ts.iteration + 1)

    done = transition.terminal | transition.truncated
    ep_return = ts.episode_return + transition.reward
    greedy = ~explore
    metrics = dict(
        episodes=jnp.sum(done), completed=jnp.sum(transition.terminal),
        sorted=jnp.sum(jnp.where(done, transition.sorted_count, 0)),
        cubes_left=jnp.sum(done[:, None] & transition.active & is_cube),
        cuboids_left=jnp.sum(done[:, None] & transition.active & ~is_cube),
        episode_return=jnp.sum(jnp.where(done, ep_return, 0.0)),
        episode_length=jnp.sum(jnp.where(done, transition.step_count, 0)),
        pushes=jnp.asarray(n_envs), changes=jnp.sum(changed),
        loss=loss, mask_loss=mask_loss, updates=can_learn * tc.updates_per_iteration,
        q_sum=jnp.sum(jnp.where(greedy, q_chosen, 0.0)), q_count=jnp.sum(greedy),
        target_sum=target_sum)
    assert tuple(metrics) == ITERATION_METRICS, tuple(metrics)
    metrics = {k: jnp.asarray(v, jnp.float32) for k, v in metrics.items()}
    cont = sharding.constrain_leading(mesh, cont)
    ts = ts.replace(learner=learner, replay=replay, env_state=cont,
                    episode_return=jnp.where(done, 0.0, ep_return), ucb_counts=counts,
                    iteration=ts.iteration + 1, key=key)
    return (ts, pool), (metrics, eps, learner.gamma)

  def run_chunk(ts: TrainState, length):
    """`length` iterations, a traced int32 (or a Python int): the jitted chunk is one program for
    every length, so a run's last, shorter chunk needs no compilation of its own."""
    key, k_pool = jax.random.split(ts.key)
    with jax.named_scope("reset_pool"):
      pool = make_reset_pool(env, k_pool, tc.reset_pool_size)

    def body(_, carry):
      inner, sums, _, _ = carry
      inner, (metrics, eps, gamma) = iteration(inner, None)
      sums = {k: sums[k] + metrics[k] for k in ITERATION_METRICS}
      return inner, sums, jnp.asarray(eps, jnp.float32), jnp.asarray(gamma, jnp.float32)

    zero = jnp.zeros((), jnp.float32)
    (ts, _), summary, eps, gamma = jax.lax.fori_loop(
        0, length, body, ((ts.replace(key=key), pool), {k: zero for k in ITERATION_METRICS}, zero, zero))
    return ts, dict(summary, epsilon=eps, gamma=gamma)

  return env, agent, init, run_chunk
