"""Full training iteration speed (act + env step + store + sample + update), compile time included,
and with --breakdown the time of each part of an iteration measured on its own.

  python bench/train_speed.py [--n-envs 1,16,64] [--updates 1] [--chunk 50] [--dtype float32] [--breakdown]
                              [--preset thesis|fast|tiny] [--profile DIR] [--pad-acting]
                              [--joint-next-forward] [--optimizer auto|tree|flat] [--batch-size B]
                              [--profile-compile DIR] [--barrier DIR:N]
  (--pad-acting: TrainConfig.pad_acting_to_batch; --joint-next-forward: AgentConfig's; compare
  compile_s in separate processes, since XLA keeps the autotuning results of one compilation for
  the next in the same process. --profile-compile traces the compilation and prints where the
  compiler's host time goes. --barrier DIR:N, for N such processes started side by side: each
  compiles, then waits until all N have compiled and times its chunks alone, one process at a
  time, so that no timing runs beside another's compilation or timing)
"""

import argparse
import dataclasses
import fcntl
import glob
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import jax  # noqa: E402

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import profile_summary  # noqa: E402
from common import OPTIMIZER_SETTINGS, emit, timed  # noqa: E402
from mjxsort import dqn, exploration, networks, presets, replay as rp  # noqa: E402
from mjxsort.env import heightmap as hm  # noqa: E402
from mjxsort.env.wrappers import make_reset_pool  # noqa: E402
from mjxsort.training import PROFILE_SCOPES, make_train  # noqa: E402


def main():
  p = argparse.ArgumentParser()
  p.add_argument("--n-envs", default="1,16,64")
  p.add_argument("--updates", type=int, default=1)
  p.add_argument("--chunk", type=int, default=50)
  p.add_argument("--dtype", default="float32")
  p.add_argument("--preset", default="thesis")
  p.add_argument("--pad-acting", action="store_true", help="acting padded to the update's batch")
  p.add_argument("--breakdown", action="store_true", help="also time acting, physics, heightmap, replay and update apart")
  p.add_argument("--profile", default="", metavar="DIR",
                 help="also trace one chunk per configuration into DIR/envsN and print the device time "
                      "per named scope of the training step (act, env_step/physics, update, ...) and per kernel")
  p.add_argument("--profile-iterations", type=int, default=2, help="iterations traced by --profile")
  p.add_argument("--joint-next-forward", action="store_true", help="AgentConfig.joint_next_forward")
  p.add_argument("--optimizer", choices=tuple(OPTIMIZER_SETTINGS), default="auto",
                 help="AgentConfig.flatten_optimizer: auto (None, by backend, as train.py), tree, flat")
  p.add_argument("--batch-size", type=int, default=0, help="ReplayConfig.batch_size (0: the preset's)")
  p.add_argument("--profile-compile", default="", metavar="DIR",
                 help="trace each compilation into DIR/envsN and print the compiler's host time per event")
  p.add_argument("--barrier", default="", metavar="DIR:N",
                 help="time only after N processes given the same DIR have compiled, one at a time")
  p.add_argument("--timed-chunks", type=int, default=1, help="chunks timed after the first (the best is reported)")
  args = p.parse_args()
  barrier_dir, _, barrier_n = args.barrier.partition(":")
  if args.barrier and not barrier_n.isdigit():
    p.error(f"--barrier must be DIR:N, got {args.barrier!r}")
  if args.timed_chunks < 1:
    p.error(f"--timed-chunks must be at least 1, got {args.timed_chunks}")
  if args.barrier and "XLA_PYTHON_CLIENT_MEM_FRACTION" not in os.environ:
    # N processes on one GPU: each takes its share, not JAX's default 75 % each (read when JAX
    # starts its backend, after this; without it the later processes abort out of memory)
    os.environ["XLA_PYTHON_CLIENT_MEM_FRACTION"] = str(round(0.9 / int(barrier_n), 3))
  for n_envs in (int(x) for x in args.n_envs.split(",")):
    base = presets.get(args.preset)
    rows = base.env.ray_rows_per_chunk if n_envs <= 256 else 8
    config = presets.with_overrides(base, dict(
        env=dict(ray_rows_per_chunk=rows), net=dict(compute_dtype=args.dtype),
        explore=dict(learning_starts=0),
        agent=dict(joint_next_forward=args.joint_next_forward,
                   flatten_optimizer=OPTIMIZER_SETTINGS[args.optimizer]),
        replay=dict(batch_size=args.batch_size or base.replay.batch_size),
        train=dict(n_envs=n_envs, updates_per_iteration=args.updates, chunk_iterations=args.chunk,
                   reset_pool_size=max(64, n_envs), pad_acting_to_batch=args.pad_acting)))
    env, agent, init, run_chunk = make_train(config)
    state = jax.jit(init)(jax.random.PRNGKey(0))
    # train.py's program: the chunk length is an argument
    length = np.int32(args.chunk)
    compile_dir = os.path.join(args.profile_compile, f"envs{n_envs}") if args.profile_compile else ""
    t0 = time.perf_counter()  # compile_s: tracing and lowering included, as in the figures before
    lowered = jax.jit(run_chunk, donate_argnums=0).lower(state, length)
    lower_s = time.perf_counter() - t0
    if compile_dir:  # the trace holds the compiler's work only (see profile_summary.compile_trace)
      chunk, _ = profile_summary.traced_compile(lowered, compile_dir, n_envs=n_envs, pad_acting_to_batch=args.pad_acting,
                                                joint_next_forward=args.joint_next_forward)
    else:
      chunk = lowered.compile()
    compile_s = time.perf_counter() - t0
    lock = wait_for_others(barrier_dir, int(barrier_n)) if args.barrier else None
    # the first chunk fills the replay past one batch where n_envs x chunk >= the batch size, so that
    # every timed iteration updates (updates_in_chunk in the output says whether it did)
    state, m = chunk(state, length)
    jax.block_until_ready(m)
    chunk_s = []
    for _ in range(args.timed_chunks):
      t0 = time.perf_counter()
      state, m = chunk(state, length)
      jax.block_until_ready(m)
      chunk_s.append(time.perf_counter() - t0)
    if lock is not None:
      lock.close()  # releases the flock: the next process times
    per_it = min(chunk_s) / args.chunk
    emit(bench="train_speed", n_envs=n_envs, updates_per_iteration=args.updates, dtype=args.dtype,
         preset=args.preset, pad_acting_to_batch=args.pad_acting, joint_next_forward=args.joint_next_forward,
         flatten_optimizer=dqn.flatten_optimizer_for(config.agent, jax.default_backend()),
         conv_as_matmul=networks.conv_as_matmul_for(config.net, jax.default_backend()),
         batch_size=config.replay.batch_size,
         iteration_ms=per_it * 1e3, pushes_per_s=n_envs / per_it, updates_per_s=args.updates / per_it,
         compile_s=compile_s, lower_s=lower_s, compile_traced=bool(compile_dir), side_by_side=int(barrier_n or 1),
         chunk_ms_per_iteration=[round(c / args.chunk * 1e3, 2) for c in chunk_s],
         updates_in_chunk=float(m["updates"]))
    if args.profile:
      # a few iterations only (the program takes any chunk length): a trace of a whole chunk holds
      # thousands of device operations per update, too many to write and read back in minutes
      trace_dir = os.path.join(args.profile, f"envs{n_envs}")
      traced = min(args.profile_iterations, args.chunk)
      with jax.profiler.trace(trace_dir, create_perfetto_trace=True):
        state, m = chunk(state, np.int32(traced))
        jax.block_until_ready(m)
      profile_summary.emit_summary(trace_dir, steps=traced, top=15, hlo_text=chunk.as_text(),
                                   scopes=PROFILE_SCOPES, n_envs=n_envs)  # a step = an iteration
    if args.breakdown:
      emit(bench="train_breakdown", n_envs=n_envs, dtype=args.dtype, iteration_ms=per_it * 1e3,
           **breakdown(config, env, agent, state))


def wait_for_others(directory, n, patience_s=300.0):
  """Marks this process compiled in `directory`, waits until n have (at most patience_s: a process
  that failed does not hold the others), then takes the directory's lock (returned open; closing
  it lets the next process time). One --n-envs per process."""
  os.makedirs(directory, exist_ok=True)
  open(os.path.join(directory, f"compiled.{os.getpid()}"), "w").close()
  deadline = time.monotonic() + patience_s
  while len(glob.glob(os.path.join(directory, "compiled.*"))) < n and time.monotonic() < deadline:
    time.sleep(1.0)
  lock = open(os.path.join(directory, "timing.lock"), "w")
  fcntl.flock(lock, fcntl.LOCK_EX)
  return lock


def breakdown(config, env, agent, state):
  """Milliseconds per iteration of each part, each jitted and timed alone on the run's own state."""
  ex, rc, tc = config.explore, config.replay, config.train
  s = state.env_state
  act = jax.jit(lambda l, o: jax.vmap(exploration.ucb_action, (0, None, None, None))(
      agent.masked_q_maps(l, o), state.ucb_counts, 100, ex.ucb_c))
  _, act_s = timed(act, state.learner, s.obs)
  actions = act(state.learner, s.obs)
  physics = jax.jit(jax.vmap(lambda st, a: env._simulate_push(st.data, *env.push_geometry(st.obs, a))))
  _, physics_s = timed(physics, s, actions, repeats=3)
  heightmap = jax.jit(jax.vmap(lambda st: hm.cast_heightmap(config.env, env.model, st.data)))
  _, heightmap_s = timed(heightmap, s, repeats=3)
  step = jax.jit(jax.vmap(env.step))
  _, step_s = timed(step, s, actions, repeats=3)

  def replay_part(replay, key):
    replay = rp.add(replay, s.obs, s.obs, actions, jnp.zeros(tc.n_envs), jnp.zeros(tc.n_envs, bool),
                    jnp.ones(tc.n_envs, bool), jnp.zeros(tc.n_envs))
    batch = rp.sample(rc, replay, key)
    return rp.update_priorities(replay, batch.index, jnp.ones(rc.batch_size)), batch
  replay_fn = jax.jit(replay_part)
  _, replay_s = timed(replay_fn, state.replay, jax.random.PRNGKey(0))
  _, batch = replay_fn(state.replay, jax.random.PRNGKey(0))
  update = jax.jit(agent.update)
  _, update_s = timed(update, state.learner, batch)
  pool = jax.jit(lambda key: make_reset_pool(env, key, tc.reset_pool_size))
  _, pool_s = timed(pool, jax.random.PRNGKey(1), repeats=2)
  ms = lambda x: x * 1e3
  return dict(act_ms=ms(act_s), env_step_ms=ms(step_s), physics_ms=ms(physics_s),
              heightmap_ms=ms(heightmap_s), replay_ms=ms(replay_s),
              update_ms=ms(update_s) * tc.updates_per_iteration,
              reset_pool_ms_per_iteration=ms(pool_s) / tc.chunk_iterations)


if __name__ == "__main__":
  main()
