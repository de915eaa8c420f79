"""Host-side driver of a training run: chunks, logging, checkpoints, pictures."""

from __future__ import annotations

import json
import math
import os
import shutil
import sys
import time

import jax
import numpy as np

from mjxsort import checkpoint, sharding
from mjxsort.training import RunConfig, make_train, state_shardings


class _TensorBoard:
  def __init__(self, run_dir):
    try:
      from tensorboardX import SummaryWriter
      self.writer = SummaryWriter(os.path.join(run_dir, "tb"))
    except ImportError:
      self.writer = None

  def log(self, row):
    if self.writer is None:
      return
    for k, v in row.items():
      if isinstance(v, (int, float)) and v is not None and k != "iteration":
        self.writer.add_scalar(k, v, row["iteration"])
    self.writer.flush()


def load_mask_snapshot(agent, learner, path, map_size):
  template_q = jax.eval_shape(lambda: agent.init(jax.random.PRNGKey(0), map_size)).q_params
  _, mask = checkpoint.load_policy(os.path.join(path, "policy.npz"), template_q, learner.mask_params)
  return learner.replace(mask_params=mask, mask_opt=agent.mask_tx.init(mask))


def train_loop(config: RunConfig, run_dir: str, resume: bool, quiet: bool, progress_cls, summarize, warn,
               time_limit_s: float | None = None):
  t_start = time.time()
  warn(config)
  tc = config.train
  try:
    n_devices = sharding.device_count_for(tc.n_envs, tc.n_devices)
  except ValueError as e:
    print(f"error: {e}", file=sys.stderr)
    return 2
  mesh = sharding.make_mesh(n_devices)
  if n_devices > 1:
    print(f"splitting {tc.n_envs} scenes over {n_devices} devices", file=sys.stderr)
  env, agent, init, run_chunk = make_train(config, mesh)
  key = jax.random.PRNGKey(tc.seed)
  template = jax.eval_shape(init, key)
  shardings = state_shardings(mesh, template)
  if resume:
    try:
      state = jax.device_put(checkpoint.load_state(run_dir, template), shardings)
    except checkpoint.CheckpointError as e:
      print(f"error: {e}", file=sys.stderr)
      return 2
    print(f"resuming {run_dir} at iteration {int(state.iteration)}", file=sys.stderr)
  else:
    if os.path.isdir(run_dir):
      for name in os.listdir(run_dir):  # --force: replace the old run's files
        p = os.path.join(run_dir, name)
        shutil.rmtree(p) if os.path.isdir(p) else os.remove(p)
    os.makedirs(run_dir, exist_ok=True)
    with open(os.path.join(run_dir, "config.json"), "w") as f:
      json.dump(config.to_dict(), f, indent=1)
    state = jax.jit(init, out_shardings=shardings)(key)
    if config.agent.mask_snapshot:
      try:
        learner = load_mask_snapshot(agent, state.learner, config.agent.mask_snapshot,
                                     config.env.heightmap_size)
      except checkpoint.CheckpointError as e:
        print(f"error: --mask-snapshot: {e}", file=sys.stderr)
        return 2
      state = jax.device_put(state.replace(learner=learner), shardings)

  chunk = jax.jit(run_chunk, static_argnums=1, donate_argnums=0,
                  out_shardings=(shardings, sharding.replicated(mesh)))
  tb = _TensorBoard(run_dir)
  start_it = int(state.iteration)
  progress = progress_cls(tc.iterations, start_it, quiet)
  metrics_path = os.path.join(run_dir, "metrics.jsonl")
  it = start_it
  last_saved = start_it
  while it < tc.iterations:
    length = min(tc.chunk_iterations, tc.iterations - it)
    t0 = time.time()
    new_state, raw = chunk(state, length)
    raw = jax.device_get(raw)
    wall = time.time() - t0
    row = summarize(raw, it + length, wall)
    if row["loss"] is not None and not math.isfinite(row["loss"]):
      print(f"\nerror: loss became {row['loss']} in iterations {it}..{it + length}; stopping. The "
            f"last good checkpoint (iteration {last_saved}) is kept in {run_dir}", file=sys.stderr)
      return 3
    state = new_state
    it += length
    with open(metrics_path, "a") as f:
      f.write(json.dumps(row) + "\n")
    tb.log(row)
    cr = row["completion_rate"]
    progress.show(it, f"complete {cr:.2f}" if cr is not None else "")
    out_of_time = time_limit_s is not None and time.time() - t_start > time_limit_s
    if it - last_saved >= tc.checkpoint_interval or it >= tc.iterations or out_of_time:
      checkpoint.save_state(run_dir, state, it)
      checkpoint.save_policy(os.path.join(run_dir, "policy.npz"), state.learner.q_params,
                             state.learner.mask_params)
      last_saved = it
    if out_of_time and it < tc.iterations:
      print(f"\nstopped at the time limit after iteration {it} of {tc.iterations}; "
            f"--resume {run_dir} continues", file=sys.stderr)
      break
  try:
    from mjxsort import plots
    with open(metrics_path) as f:
      rows = [json.loads(line) for line in f]
    plots.save_learning_curves(os.path.join(run_dir, "learning_curve.png"), rows)
  except Exception as e:  # noqa: BLE001 - a picture must not fail a finished run
    print(f"warning: learning curve not drawn: {e}", file=sys.stderr)
  print(f"done: {run_dir}", file=sys.stderr)
  return 0
