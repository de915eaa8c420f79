"""Batched evaluation on a scene set with the thesis' test protocol and metrics.

Scenes run in parallel (vmap; in batches of `EvalConfig.scenes_at_once`, one after another) under
the training episode rules, with greedy masked actions, no exploration. Test-time adaptation
(thesis / VPG, `mjxsort.adaptation`): after every push, one gradient step on that push for a
per-scene copy of the weights (vmapped), which starts from the checkpoint for every scene.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import time
from typing import Callable, Literal

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.sharding import NamedSharding, PartitionSpec

from mjxsort import checkpoint, policies, scenes as sc, sharding
from mjxsort.adaptation import ADAPT_OPTIMIZERS, Adapter
from mjxsort.dqn import Agent
from mjxsort.env.config import EnvConfig
from mjxsort.env.scene_xml import CUBE
from mjxsort.env.sorting_env import BinSortEnv
from mjxsort.exploration import ucb_action
from mjxsort.networks import apply_mask
from mjxsort.training import RunConfig


@dataclasses.dataclass(frozen=True)
class EvalConfig:
  """Evaluation settings."""

  adapt: bool = True
  """One gradient step on every executed push, on a per-scene copy of the weights."""
  adapt_learning_rate: float = 1e-4
  """Learning rate of the test-time step (thesis: 1e-4)."""
  adapt_optimizer: Literal["training", "sgd"] = "training"
  """Optimisers of the test-time step. training: the thesis' training optimisers at that learning
  rate (Q-net SGD with momentum, weight decay and clip; mask net Adam), their state kept through
  the episode; sgd: plain SGD steps without state (before 2026-12-17)."""
  seed: int = 0
  """Seed (random policy, tie-breaking, the replays' offsets)."""
  strip_frames: int = 12
  """Heightmaps kept per episode for the picture strips."""
  n_devices: int = 0
  """Local devices the scenes are split over; 0: all (the scene list is padded to a multiple)."""
  replays: int = 1
  """Evaluations of the scene set: the scenes as given (the protocol; what results.md's table,
  traces.json and the pictures show), then replays - 1 copies with every object moved and turned
  a little (replay_jitter_mm), a new draw per copy; results.json's "replays" holds each one's
  metrics and their mean and std. One policy's figure moves with the rounding of its arithmetic
  (checkpoints/best: 77.5-95.0 % in five evaluations, docs/RESULTS.md, "One policy on two
  platforms"): the replays show how far."""
  replay_jitter_mm: float = 0.1
  """Std of each object's offset in x and y in a replay, in millimetres; its turn has the std
  replay_jitter_mm / 20 mm in radians (a cube's corner moves about as far). Far below a
  heightmap pixel (6 mm at 64 x 64), but enough to part the trajectories."""
  mask_threshold: float | None = None
  """The test's mask threshold: pushes whose predicted change probability is below it are not
  taken, nor the test step's target. None: the run's (ExploreConfig.mask_threshold, the thesis'
  0.14). An argument of the compiled program, like the test step's size: a sweep compiles once."""
  scenes_at_once: int = 0
  """Scenes each device steps together (vmapped); the scene set runs in batches of this size, one
  batch after another. 0: all at once, except on a CPU with adaptation: 1 there, since a batch's
  per-scene weight copies make grouped convolutions, slow on XLA's CPU (0.48 s per push alone,
  1.36 s per push and scene in a batch of 16), and a batch runs until its longest scene ends."""

  def __post_init__(self):
    if self.adapt_learning_rate <= 0:
      raise ValueError("EvalConfig.adapt_learning_rate must be positive")
    if self.adapt_optimizer not in ADAPT_OPTIMIZERS:
      raise ValueError(f"EvalConfig.adapt_optimizer must be one of {ADAPT_OPTIMIZERS}, "
                       f"got {self.adapt_optimizer!r}")
    if self.mask_threshold is not None and not 0 <= self.mask_threshold < 1:
      raise ValueError(f"EvalConfig.mask_threshold must be in [0, 1), got {self.mask_threshold}")
    if self.n_devices < 0:
      raise ValueError(f"EvalConfig.n_devices must be >= 0, got {self.n_devices}")
    if self.scenes_at_once < 0:
      raise ValueError(f"EvalConfig.scenes_at_once must be >= 0, got {self.scenes_at_once}")
    if self.replays < 1:
      raise ValueError(f"EvalConfig.replays must be >= 1, got {self.replays}")
    if not self.replay_jitter_mm >= 0 or (self.replays > 1 and self.replay_jitter_mm == 0):
      raise ValueError("EvalConfig.replay_jitter_mm must be >= 0, and > 0 with replays > 1, "
                       f"got {self.replay_jitter_mm}")


def max_episode_steps(config: EnvConfig, n_objects: int) -> int:
  return config.base_step_limit + config.step_limit_per_sorted * n_objects


def scenes_at_once(eval_config: EvalConfig, kind: str, n_scenes: int) -> int:
  """Scenes one device steps together (EvalConfig.scenes_at_once, resolved)."""
  if eval_config.scenes_at_once:
    return min(eval_config.scenes_at_once, n_scenes)
  per_scene_weights = kind == "checkpoint" and eval_config.adapt
  return 1 if per_scene_weights and jax.default_backend() == "cpu" else n_scenes


def scene_batch(eval_config: EvalConfig, kind: str, n_scenes: int) -> tuple[int, int]:
  """(devices, scenes per device) of one batch of `run_episodes`: scenes_at_once per device, but
  no more than the devices need to hold every scene once."""
  n_dev = sharding.check_visible(eval_config.n_devices)
  return n_dev, min(scenes_at_once(eval_config, kind, n_scenes), -(-n_scenes // n_dev))


def jittered_specs(specs, replay: int, jitter_mm: float, seed: int = 0):
  """The scenes of `specs` (a batched SceneSpec, numpy) with every active object moved by
  N(0, jitter_mm) in x and y and turned by N(0, jitter_mm / 20 mm) radians; replay 0 is `specs`
  itself. A replay's draw depends only on (seed, replay)."""
  if replay == 0:
    return specs
  rng = np.random.default_rng([seed, replay])
  sigma = jitter_mm * 1e-3
  pos, yaw, active = (np.array(a) for a in (specs.pos, specs.yaw, specs.active))
  offset = rng.normal(0.0, sigma, pos.shape[:-1] + (2,)).astype(pos.dtype)
  turn = rng.normal(0.0, sigma / 0.02, yaw.shape).astype(yaw.dtype)
  pos[..., :2] += np.where(active[..., None], offset, 0)
  yaw += np.where(active, turn, 0)
  return specs.replace(pos=pos, yaw=yaw, active=active)


def env_for_scenes(base: EnvConfig, scene_list) -> BinSortEnv:
  n_cubes, n_cuboids = sc.slots_needed(scene_list)
  return BinSortEnv(dataclasses.replace(base, n_cubes=max(n_cubes, 0), n_cuboids=max(n_cuboids, 0)))


def load_run(policy_dir: str):
  """(RunConfig, q_params, mask_params) of a run or checkpoint directory."""
  cfg_path = os.path.join(policy_dir, "config.json")
  if not os.path.isdir(policy_dir):
    raise checkpoint.CheckpointError(f"policy directory {policy_dir} does not exist")
  if not os.path.exists(cfg_path):
    raise checkpoint.CheckpointError(f"{policy_dir} has no config.json: not a training run")
  config = RunConfig.read(cfg_path)
  if config.train.n_seeds > 1:
    dirs = checkpoint.seed_dirs(policy_dir, config.train.seed, config.train.n_seeds)
    raise checkpoint.CheckpointError(
        f"{policy_dir} holds {config.train.n_seeds} runs side by side; evaluate each of {', '.join(dirs)}")
  agent = Agent(config.agent, config.net, config.env.n_rotations, config.explore.mask_threshold)
  template = jax.eval_shape(lambda: agent.init(jax.random.PRNGKey(0), config.env.heightmap_size))
  q, mask = checkpoint.load_policy(os.path.join(policy_dir, "policy.npz"), template.q_params,
                                   template.mask_params)
  return config, q, mask


def run_episodes(env: BinSortEnv, specs, kind: str, eval_config: EvalConfig, run: RunConfig | None = None,
                 q_params=None, mask_params=None, scene_ids=None,
                 on_compiled: Callable[[float], None] | None = None, timing: dict | None = None):
  """Runs every scene to its end. kind: "checkpoint", "heuristic" or "random". Returns numpy
  traces with a leading scene axis and a time axis of max_episode_steps (entries after a scene's
  end: valid False). A scene's random stream depends only on its id (default: its index), so a
  scene gives the same result in any batch. on_compiled(seconds) is called once the program is
  compiled (or loaded from a cache), before the episodes run; `timing`, if given, gets compile_s
  and run_s (the episodes, their results copied to the host)."""
  n_scenes = specs.pos.shape[0]
  ids = jnp.arange(n_scenes) if scene_ids is None else jnp.asarray(scene_ids)
  # batches of n_dev x per_device scenes, each split over the devices; pad with copies of the
  # first scene so that every batch is full, then drop them
  n_dev, per_device = scene_batch(eval_config, kind, n_scenes)
  batch = n_dev * per_device
  padded = -n_scenes % batch
  take = jnp.concatenate([jnp.arange(n_scenes), jnp.zeros(padded, jnp.int32)])
  specs, ids = jax.tree.map(lambda x: x[take].reshape((-1, batch) + x.shape[1:]), (specs, ids))
  mesh = sharding.make_mesh(n_dev)
  specs, ids = jax.device_put((specs, ids), NamedSharding(mesh, PartitionSpec(None, sharding.SCENE_AXIS)))
  program = episode_program(env.config, kind, eval_config, run)
  args = (specs, ids, (q_params, mask_params), jnp.float32(eval_config.adapt_learning_rate),
          jnp.float32(mask_threshold_for(eval_config, run)))
  # compiled ahead of the call, to tell compiling from running (a minute or more each on a GPU);
  # JAX keeps the executable, so a sweep's next call with the same shapes compiles nothing
  start = time.perf_counter()
  compiled = program.lower(*args).compile()
  compile_s = time.perf_counter() - start
  if on_compiled is not None:
    on_compiled(compile_s)
  start = time.perf_counter()
  out = jax.tree.map(lambda x: np.asarray(x).reshape((-1,) + x.shape[2:])[:n_scenes], compiled(*args))
  if timing is not None:
    timing.update(compile_s=compile_s, run_s=time.perf_counter() - start)
  return out


def mask_threshold_for(eval_config: EvalConfig, run: RunConfig | None) -> float:
  """The mask threshold a checkpoint is tested with: EvalConfig.mask_threshold, else its run's."""
  if eval_config.mask_threshold is not None:
    return eval_config.mask_threshold
  return run.explore.mask_threshold if run is not None else 0.0


def episode_program(env_config: EnvConfig, kind: str, eval_config: EvalConfig, run: RunConfig | None = None):
  """The jitted evaluation of batches of scenes, one after another: (specs, scene_ids, (q_params,
  mask_params), adapt_learning_rate, mask_threshold) -> traces, specs and ids with axes (batch,
  scene in batch). The weights, the adaptation step size and the mask threshold are arguments,
  not constants of the program, so every policy of one configuration (the seeds of a run) and
  every point of a sweep run the same compiled program (eval_config.adapt_learning_rate and
  mask_threshold are unused)."""
  return _episode_program(env_config, kind,
                          dataclasses.replace(eval_config, adapt_learning_rate=1.0, mask_threshold=None), run)


@functools.lru_cache(maxsize=8)
def _episode_program(env_config: EnvConfig, kind: str, eval_config: EvalConfig, run: RunConfig | None):
  env = BinSortEnv(env_config)
  c = env_config
  steps = max_episode_steps(c, c.n_objects)
  gamma = run.agent.gamma if run is not None else 0.99
  if kind == "checkpoint":
    agent = Agent(run.agent, run.net, c.n_rotations, run.explore.mask_threshold)
  adapting = kind == "checkpoint" and eval_config.adapt
  k_frames = eval_config.strip_frames

  def choose(params, mask_threshold, state, key):
    if kind == "heuristic":
      return policies.heuristic_action(env, state, key), jnp.zeros(())
    if kind == "random":
      return policies.random_action(env, state, key), jnp.zeros(())
    qp, mp = params
    q = agent.q_net.apply(qp, state.obs[None])[0]
    if run.agent.use_mask:
      q = apply_mask(q, agent.mask_net.apply(mp, state.obs[None])[0], mask_threshold)
    # greedy over orientations (UCB with c = 0: no exploration at test time)
    a = ucb_action(q, jnp.ones(c.n_rotations), 1, 0.0)
    return a, q[a[1], a[2], a[0]]

  def one_scene(spec, scene_id, params, adapt_learning_rate, mask_threshold):
    if adapting:
      adapter = Adapter(agent, adapt_learning_rate, eval_config.adapt_optimizer, gamma, mask_threshold)
    key = jax.random.fold_in(jax.random.PRNGKey(eval_config.seed), scene_id)
    state = env.reset_to(spec)
    frames = jnp.zeros((k_frames,) + state.obs.shape, jnp.float16)
    # the trace of the whole step limit, written step by step; after a scene's end it keeps these
    # "no push" entries (qpos: the final state's, filled in below)
    trace = dict(valid=jnp.zeros(steps, bool), action=jnp.zeros((steps, 3), jnp.int32),
                 reward=jnp.zeros(steps), q=jnp.zeros(steps), changed=jnp.zeros(steps, bool),
                 qpos=jnp.zeros((steps,) + state.data.qpos.shape, state.data.qpos.dtype))

    # a while loop, not a scan over the step limit: under vmap it runs until the last scene of the
    # batch has ended (most end long before the limit), the ended scenes' carries left unchanged
    def running(carry):
      state, t = carry[0], carry[-1]
      return ~(state.terminal | state.truncated) & (t < steps)

    def body(carry):
      state, params, opt_state, frames, key, trace, t = carry
      key, k = jax.random.split(key)
      action, q_pred = choose(params, mask_threshold, state, k)
      nxt = env.step(state, action)
      if adapting:
        params, opt_state = adapter.step(params, opt_state, state.obs, action, nxt.obs, nxt.reward,
                                         nxt.terminal, nxt.metrics["changed"])
      frames = jnp.where(t >= k_frames, frames,
                         frames.at[jnp.minimum(t, k_frames - 1)].set(state.obs.astype(jnp.float16)))
      now = dict(valid=True, action=action.astype(jnp.int32), reward=nxt.reward, q=q_pred,
                 changed=nxt.metrics["changed"], qpos=state.data.qpos)
      trace = jax.tree.map(lambda buf, x: buf.at[t].set(x), trace, now)
      return nxt, params, opt_state, frames, key, trace, t + 1

    opt_state = adapter.init(params) if adapting else ()
    final, adapted, _, frames, _, trace, t_end = jax.lax.while_loop(
        running, body, (state, params, opt_state, frames, key, trace, jnp.int32(0)))
    ended = jnp.arange(steps) >= t_end
    trace["qpos"] = jnp.where(ended[:, None], final.data.qpos, trace["qpos"])
    # how far test-time adaptation moved this scene's copy of the weights
    delta = optax.global_norm(jax.tree.map(lambda a, b: a - b, adapted, params)) if kind == "checkpoint" else 0.0
    # the truncation's reason: more than max_no_change pushes in a row that changed nothing
    return dict(trace, terminal=final.terminal, truncated=final.truncated,
                stuck=final.truncated & (final.no_change_count > c.max_no_change), sorted=final.sorted_count,
                steps=final.step_count, frames=frames, initial_active=state.active, final_active=final.active,
                adapt_delta=jnp.asarray(delta, jnp.float32))

  batch = jax.vmap(one_scene, in_axes=(0, 0, None, None, None))
  return jax.jit(lambda specs, ids, params, lr, threshold: jax.lax.map(
      lambda b: batch(b[0], b[1], params, lr, threshold), (specs, ids)))


def discounted_returns(rewards: np.ndarray, gamma: float) -> np.ndarray:
  g = np.zeros_like(rewards, dtype=np.float64)
  acc = 0.0
  for t in range(len(rewards) - 1, -1, -1):
    acc = rewards[t] + gamma * acc
    g[t] = acc
  return g


def wilson_interval_pct(successes: int, trials: int, z: float = 1.959964) -> list[float]:
  """Wilson score interval (95 % for the default z) of a success rate, in percent: what the
  scene count alone leaves open about a completion rate (38 of 40 scenes: 83.5-98.6 %). It does
  not cover the spread between float paths of one policy (docs/RESULTS.md)."""
  if trials <= 0 or not 0 <= successes <= trials:
    raise ValueError(f"wilson_interval_pct: need 0 <= successes <= trials, trials > 0; got {successes}/{trials}")
  p, n, z2 = successes / trials, trials, z * z
  centre = (p + z2 / (2 * n)) / (1 + z2 / n)
  half = z / (1 + z2 / n) * np.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
  return [100.0 * max(centre - half, 0.0), 100.0 * min(centre + half, 1.0)]


def compute_metrics(episodes: list[dict]) -> dict:
  """Thesis metrics from per-episode records {completed, sorted, pushes, changes}.
  Complete % and its 95 % Wilson interval over the scenes; G_max mean/std (objects pushed into
  their goal per scene); Change % (over all pushes); N_A mean/std (pushes, over completed scenes
  only). std: population (ddof 0). Where the records say how each episode ended, the
  uncompleted ones' reasons are counted (ended_by: scenes per reason)."""
  if not episodes:
    raise ValueError("no episodes")
  completed = np.array([e["completed"] for e in episodes], bool)
  gmax = np.array([e["sorted"] for e in episodes], float)
  pushes = np.array([e["pushes"] for e in episodes], float)
  changes = np.array([e["changes"] for e in episodes], float)
  na = pushes[completed]
  reasons = {}
  if all("ended_by" in e for e in episodes):
    reasons = dict(ended_by=ended_by_counts(episodes))
  return dict(n_scenes=len(episodes), complete_pct=100.0 * completed.mean(), **reasons,
              complete_ci95=wilson_interval_pct(int(completed.sum()), len(episodes)),
              gmax_mean=float(gmax.mean()), gmax_std=float(gmax.std()),
              change_pct=100.0 * float(changes.sum() / max(pushes.sum(), 1.0)),
              na_mean=float(na.mean()) if na.size else None,
              na_std=float(na.std()) if na.size else None)


def ended_by_counts(records: list[dict]) -> dict[str, int]:
  """Episodes per way of ending ("goal", "no_change", "push_limit"; episode_records' ended_by)."""
  return {reason: sum(r["ended_by"] == reason for r in records) for reason in ("goal", "no_change", "push_limit")}


def episode_records(scene_list, traces, gamma: float, object_types=None) -> list[dict]:
  """One record per scene of `run_episodes`' traces. ended_by: "goal", "no_change" (truncated after
  more than EnvConfig.max_no_change pushes in a row without change) or "push_limit". With the env's
  object_types (slot -> CUBE / CUBOID) also, per kind, the objects in the scene at its start and
  those sorted (gone by its end: an object leaves the scene only into its own goal)."""
  records = []
  is_cube = None if object_types is None else np.asarray(object_types) == CUBE
  for i, s in enumerate(scene_list):
    valid = traces["valid"][i]
    n = int(valid.sum())
    rewards = traces["reward"][i][:n]
    completed = bool(traces["terminal"][i])
    ended_by = "goal" if completed else "no_change" if traces["stuck"][i] else "push_limit"
    records.append(dict(
        scene=s.name, subset=s.subset, completed=completed, ended_by=ended_by,
        truncated=bool(traces["truncated"][i]), sorted=int(traces["sorted"][i]), pushes=n,
        changes=int(traces["changed"][i][:n].sum()),
        actions=traces["action"][i][:n].tolist(), rewards=[float(r) for r in rewards],
        predicted_q=[float(q) for q in traces["q"][i][:n]],
        true_return=[float(g) for g in discounted_returns(rewards, gamma)]))
    if is_cube is not None:
      start = np.asarray(traces["initial_active"][i], bool)
      gone = start & ~np.asarray(traces["final_active"][i], bool)
      records[-1].update(cubes=int((start & is_cube).sum()), cuboids=int((start & ~is_cube).sum()),
                         sorted_cubes=int((gone & is_cube).sum()), sorted_cuboids=int((gone & ~is_cube).sum()))
  return records


def sorted_by_kind(records: list[dict]) -> dict | None:
  """Objects sorted and objects in the scenes, per kind, summed over the records (None without the
  per-kind fields): a policy that has learnt one goal only sorts most of one kind, little of the
  other."""
  if not records or any("sorted_cubes" not in r for r in records):
    return None
  return {kind: dict(sorted=sum(r[f"sorted_{kind}"] for r in records), present=sum(r[kind] for r in records))
          for kind in ("cubes", "cuboids")}


def stuck_pushes(records: list[dict], max_no_change: int) -> list[list[int]]:
  """The pushes ([rotation, row, column]) that ended every episode the no-change rule truncated:
  each such episode's last max_no_change + 1 pushes, none of which changed the scene."""
  return [a for r in records if r["ended_by"] == "no_change" for a in r["actions"][-(max_no_change + 1):]]


def near_edge_share(actions, size: int, pixels: int) -> float | None:
  """Share of pushes starting within `pixels` of the heightmap's edge (the walls); None for none."""
  if not actions:
    return None
  rows, cols = np.asarray(actions)[:, 1], np.asarray(actions)[:, 2]
  edge = np.minimum(np.minimum(rows, cols), np.minimum(size - 1 - rows, size - 1 - cols))
  return float(np.mean(edge < pixels))


def stuck_summary(records: list[dict], config: EnvConfig, edge_m: float = 0.03) -> dict:
  """Where the no-change truncations happen: their closing pushes (stuck_pushes) against every
  push of the completed episodes, as the share starting within edge_m of the workspace's edge.
  (checkpoints/best: 52 % of its stuck pushes against 20 %, docs/RESULTS.md.)"""
  size = config.heightmap_size
  pixels = max(1, round(edge_m / config.workspace_size * size))
  stuck = stuck_pushes(records, config.max_no_change)
  done = [a for r in records if r["completed"] for a in r["actions"]]
  return dict(episodes=ended_by_counts(records)["no_change"], pushes=len(stuck),
              edge_m=edge_m, near_edge_share=near_edge_share(stuck, size, pixels),
              completed_near_edge_share=near_edge_share(done, size, pixels))


def results_table(rows: list[tuple[str, dict]], extra_cols=()) -> str:
  head = ["Model", *[c for c, _ in extra_cols], "Complete %", "95 % CI", "G_max mean", "G_max std",
          "Change %", "N_A mean", "N_A std"]
  lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
  fmt = lambda v, spec: "-" if v is None else format(v, spec)

  def ci(m):
    interval = m.get("complete_ci95")
    if interval is None and m.get("n_scenes") and m.get("complete_pct") is not None:
      # a results.json written before the interval was stored: the same from its counts
      interval = wilson_interval_pct(round(m["complete_pct"] * m["n_scenes"] / 100), m["n_scenes"])
    return "-" if interval is None else "{:.1f}-{:.1f}".format(*interval)
  for name, m in rows:
    cells = [name, *[str(get(m)) for _, get in extra_cols],
             fmt(m["complete_pct"], ".1f"), ci(m), fmt(m["gmax_mean"], ".3f"), fmt(m["gmax_std"], ".2f"),
             fmt(m["change_pct"], ".1f"), fmt(m["na_mean"], ".1f"), fmt(m["na_std"], ".1f")]
    lines.append("| " + " | ".join(cells) + " |")
  return "\n".join(lines)
