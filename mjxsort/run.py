"""Host-side driver of a training run: chunks, logging, checkpoints, pictures."""

from __future__ import annotations

import concurrent.futures
import dataclasses
import json
import math
import os
import shutil
import sys
import time

import jax
import numpy as np

from mjxsort import checkpoint, device_memory, dqn, machine, networks, sharding
from mjxsort.training import RunConfig, make_train, state_shardings


class _TensorBoard:
  def __init__(self, run_dir):
    try:
      from tensorboardX import SummaryWriter
      self.writer = SummaryWriter(os.path.join(run_dir, "tb"))
    except ImportError:
      self.writer = None

  def log(self, row, prefix=""):
    if self.writer is None:
      return
    for k, v in row.items():
      if isinstance(v, (int, float)) and v is not None and k != "iteration":
        self.writer.add_scalar(prefix + k, v, row["iteration"])
    self.writer.flush()


def load_mask_snapshot(agent, learner, path, map_size):
  template_q = jax.eval_shape(lambda: agent.init(jax.random.PRNGKey(0), map_size)).q_params
  _, mask = checkpoint.load_policy(os.path.join(path, "policy.npz"), template_q, learner.mask_params)
  return learner.replace(mask_params=mask, mask_opt=agent.mask_tx.init(mask))


def _write_configs(run_dir: str, dirs: list[str], config: RunConfig):
  """config.json of the run and, with several seeds, of each seed's directory (as its single run);
  written atomically, since a resume rewrites them."""
  tc = config.train
  seeds = [(d, dataclasses.replace(config, train=dataclasses.replace(tc, seed=tc.seed + i, n_seeds=1)))
           for i, d in enumerate(dirs if tc.n_seeds > 1 else [])]
  for d, c in [(run_dir, config), *seeds]:
    checkpoint.write_json(os.path.join(d, "config.json"), c.to_dict())


def _note_machine(dirs: list[str], env, resumed: bool, started: float):
  """One line per start of the run (a resumed run may be on another machine) in machine.jsonl."""
  row = dict(started=time.strftime("%Y-%m-%dT%H:%M:%S%z", time.localtime(started)), resumed=resumed,
             **machine.describe(env))
  for d in dirs:
    with open(os.path.join(d, "machine.jsonl"), "a") as f:
      f.write(json.dumps(row) + "\n")


def _side_by_side(tc, init, run_chunk):
  """(key, init, run_chunk) for tc.n_seeds runs, vmapped over the seeds when there are several;
  run i starts from PRNGKey(seed + i), as the single run of that seed does."""
  if tc.n_seeds == 1:
    return jax.random.PRNGKey(tc.seed), init, run_chunk
  keys = jax.vmap(jax.random.PRNGKey)(tc.seed + jax.numpy.arange(tc.n_seeds))
  return keys, jax.vmap(init), lambda state, length: jax.vmap(lambda s: run_chunk(s, length))(state)


def _seed_slice(tree, i: int, n_seeds: int):
  return tree if n_seeds == 1 else jax.tree.map(lambda x: x[i], tree)


def train_loop(config: RunConfig, run_dir: str, resume: bool, quiet: bool, progress_cls, summarize, warn,
               time_limit_s: float | None = None):
  t_start = time.time()
  # the optimiser states' layout and the nets' program are fixed by the run: config.json keeps
  # the values used here
  backend = jax.default_backend()
  config = dataclasses.replace(config, agent=dqn.resolved_for_backend(config.agent, backend),
                               net=networks.resolved_for_backend(config.net, backend))
  warn(config)
  tc = config.train
  n_seeds = tc.n_seeds
  try:
    if n_seeds > 1 and tc.n_devices > 1:
      raise ValueError(f"n_seeds {n_seeds} runs vmapped on one device; n_devices {tc.n_devices} "
                       f"cannot be combined with it")
    n_devices = 1 if n_seeds > 1 else sharding.device_count_for(tc.n_envs, tc.n_devices)
  except ValueError as e:
    print(f"error: {e}", file=sys.stderr)
    return 2
  mesh = sharding.make_mesh(n_devices)
  if n_devices > 1:
    print(f"splitting {tc.n_envs} scenes over {n_devices} devices", file=sys.stderr)
  env, agent, init, run_chunk = make_train(config, mesh)
  key, init, run_chunk = _side_by_side(tc, init, run_chunk)
  template = jax.eval_shape(init, key)
  shardings = state_shardings(mesh, template)
  dirs = checkpoint.seed_dirs(run_dir, tc.seed, n_seeds)
  # the chunk length is an argument: one program for the whole run, compiled ahead so that its
  # time is reported apart
  jitted = jax.jit(run_chunk, donate_argnums=0, out_shardings=(shardings, sharding.replicated(mesh)))
  length_arg = jax.ShapeDtypeStruct((), np.int32)
  pending = None  # (start time, future) of the compilation started early
  compiler = concurrent.futures.ThreadPoolExecutor(1)
  if resume:
    try:
      state = jax.device_put(checkpoint.load_state(run_dir, template), shardings)
    except checkpoint.CheckpointError as e:
      print(f"error: {e}", file=sys.stderr)
      return 2
    at = int(jax.numpy.max(state.iteration))
    if tc.iterations < at:
      print(f"error: --resume {run_dir}: the run is at iteration {at}, past --iterations {tc.iterations}",
            file=sys.stderr)
      return 2
    print(f"resuming {run_dir} at iteration {at}", file=sys.stderr)
    _write_configs(run_dir, dirs, config)  # the run goes on to the --iterations given now
  else:
    if os.path.isdir(run_dir):
      _empty(run_dir)  # --force: replace the old run's files
    for d in dict.fromkeys([run_dir, *dirs]):
      os.makedirs(d, exist_ok=True)  # each seed's directory is a run directory of its own, for evaluate.py
    _write_configs(run_dir, dirs, config)
    if not config.agent.mask_snapshot:  # (its loading may still fail and return: no compile left running)
      # the chunk's program compiles in a thread (XLA releases the GIL) while the initial state's
      # own program compiles and runs: it needs only the state's shapes and shardings
      abstract = jax.tree.map(lambda x, s: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=s, weak_type=x.weak_type),
                              template, shardings)
      pending = (time.time(), compiler.submit(jitted.lower(abstract, length_arg).compile))
    state = jax.jit(init, out_shardings=shardings)(key)
    if config.agent.mask_snapshot:
      try:
        learner = load_mask_snapshot(agent, _seed_slice(state.learner, 0, n_seeds), config.agent.mask_snapshot,
                                     config.env.heightmap_size)
      except checkpoint.CheckpointError as e:
        print(f"error: --mask-snapshot: {e}", file=sys.stderr)
        return 2
      if n_seeds > 1:
        mask = lambda x: jax.numpy.broadcast_to(x, (n_seeds,) + x.shape)
        learner = state.learner.replace(mask_params=jax.tree.map(mask, learner.mask_params),
                                        mask_opt=jax.tree.map(mask, learner.mask_opt))
      state = jax.device_put(state.replace(learner=learner), shardings)

  def compile_chunk():
    if pending is not None:
      t0, future = pending
      executable = future.result()
    else:
      t0 = time.time()
      executable = jitted.lower(state, length_arg).compile()
    compile_s = time.time() - t0
    print(f"compiled the training chunk in {compile_s:.1f} s", file=sys.stderr)
    device_memory.check_fits(executable, "the training program",
                             lambda need, free: _memory_advice(config, need, free), mesh.devices.flat[0])
    return executable, compile_s

  _note_machine(list(dict.fromkeys([run_dir, *dirs])), env, resume, t_start)
  tb = _TensorBoard(run_dir)
  start_it = int(jax.numpy.max(state.iteration))
  progress = progress_cls(tc.iterations, start_it, quiet)
  it = start_it
  last_saved = start_it
  if it < tc.iterations:
    try:
      run, compile_s = compile_chunk()
    except device_memory.DoesNotFitError:
      if not resume:
        _empty(run_dir)  # nothing trained: as if never run, so that a new start needs no --force
      raise
  while it < tc.iterations:
    length = min(tc.chunk_iterations, tc.iterations - it)
    t0 = time.time()
    new_state, raw = run(state, np.int32(length))
    raw = jax.device_get(raw)
    wall = time.time() - t0
    rows = [dict(summarize(_seed_slice(raw, i, n_seeds), it + length, wall), compile_s=compile_s)
            for i in range(n_seeds)]
    bad = [row["loss"] for row in rows if row["loss"] is not None and not math.isfinite(row["loss"])]
    if bad:
      print(f"\nerror: loss became {bad[0]} in iterations {it}..{it + length}; stopping. The "
            f"last good checkpoint (iteration {last_saved}) is kept in {run_dir}", file=sys.stderr)
      return 3
    state = new_state
    it += length
    compile_s = 0.0  # reported with the first chunk only
    for d, row in zip(dirs, rows):
      with open(os.path.join(d, "metrics.jsonl"), "a") as f:
        f.write(json.dumps(row) + "\n")
      tb.log(row, prefix=f"{os.path.basename(d)}/" if n_seeds > 1 else "")
    rates = [row["completion_rate"] for row in rows if row["completion_rate"] is not None]
    progress.show(it, f"complete {sum(rates) / len(rates):.2f}" if rates else "")
    # stop where another chunk, as long as this one took, would end past the limit
    next_length = min(tc.chunk_iterations, tc.iterations - it)
    out_of_time = (time_limit_s is not None
                   and time.time() - t_start + wall * next_length / length > time_limit_s)
    save = it - last_saved >= tc.checkpoint_interval or it >= tc.iterations or out_of_time
    si = tc.snapshot_interval
    snapshot = si and it // si > (it - length) // si  # this chunk crossed a multiple of the interval
    if save:
      checkpoint.save_state(run_dir, state, it)
      last_saved = it
    for i, d in enumerate(dirs if save or snapshot else []):
      learner = _seed_slice(state.learner, i, n_seeds)
      policy = jax.device_get((learner.q_params, learner.mask_params))  # once for both files
      if save:
        checkpoint.save_policy(os.path.join(d, "policy.npz"), *policy)
      if snapshot:
        checkpoint.save_snapshot(d, it, *policy)
    if out_of_time and it < tc.iterations:
      print(f"\nstopped at the time limit after iteration {it} of {tc.iterations}; "
            f"--resume {run_dir} continues", file=sys.stderr)
      break
  _draw_learning_curves(run_dir, dirs)
  print(f"done: {run_dir}", file=sys.stderr)
  return 0


def _empty(run_dir: str):
  for name in os.listdir(run_dir):
    p = os.path.join(run_dir, name)
    shutil.rmtree(p) if os.path.isdir(p) else os.remove(p)


def _memory_advice(config: RunConfig, need: int, free: int):
  """(hint, config overrides) for a program that does not fit: the fewest update splits above the
  current ones that should (the update's activations dominate the working memory and shrink at
  least as 1/splits), else smaller settings."""
  splits, batch = config.agent.update_splits, config.replay.batch_size
  for n in range(splits + 1, batch + 1):
    if batch % n == 0 and need * splits / n < 0.8 * free:
      return (f"Try --update-splits {n} (each update's gradient computed on {n} parts of the batch "
              f"one after another: the same update with less memory).", {"agent": {"update_splits": n}})
  return "Try a smaller --batch, --heightmap-size or --n-envs, or --compute-dtype bfloat16.", None


def _draw_learning_curves(run_dir: str, dirs: list[str]):
  try:
    from mjxsort import plots
    runs = {}
    for d in dirs:
      with open(os.path.join(d, "metrics.jsonl")) as f:
        runs[os.path.basename(d)] = [json.loads(line) for line in f]
      plots.save_learning_curves(os.path.join(d, "learning_curve.png"), runs[os.path.basename(d)])
    if len(dirs) > 1:
      plots.save_learning_curves(os.path.join(run_dir, "learning_curve.png"), runs)
  except Exception as e:  # noqa: BLE001 - a picture must not fail a finished run
    print(f"warning: learning curve not drawn: {e}", file=sys.stderr)
