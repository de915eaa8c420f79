"""Full training iteration speed (act + env step + store + sample + update), compile time included.

  python bench/train_speed.py [--n-envs 1,16,64] [--updates 1] [--chunk 50] [--dtype float32]
"""

import argparse
import dataclasses
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import jax  # noqa: E402

from common import emit  # noqa: E402
from mjxsort import presets  # noqa: E402
from mjxsort.training import make_train  # noqa: E402


def main():
  p = argparse.ArgumentParser()
  p.add_argument("--n-envs", default="1,16,64")
  p.add_argument("--updates", type=int, default=1)
  p.add_argument("--chunk", type=int, default=50)
  p.add_argument("--dtype", default="float32")
  p.add_argument("--preset", default="thesis")
  args = p.parse_args()
  for n_envs in (int(x) for x in args.n_envs.split(",")):
    base = presets.get(args.preset)
    rows = base.env.ray_rows_per_chunk if n_envs <= 256 else 8
    config = presets.with_overrides(base, dict(
        env=dict(ray_rows_per_chunk=rows), net=dict(compute_dtype=args.dtype),
        explore=dict(learning_starts=0),
        train=dict(n_envs=n_envs, updates_per_iteration=args.updates, chunk_iterations=args.chunk,
                   reset_pool_size=max(64, n_envs))))
    _, _, init, run_chunk = make_train(config)
    state = jax.jit(init)(jax.random.PRNGKey(0))
    # fill the replay past one batch first so that every timed iteration updates
    chunk = jax.jit(run_chunk, static_argnums=1, donate_argnums=0)
    t0 = time.perf_counter()
    state, m = chunk(state, args.chunk)
    jax.block_until_ready(m)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    state, m = chunk(state, args.chunk)
    jax.block_until_ready(m)
    per_chunk = time.perf_counter() - t0
    per_it = per_chunk / args.chunk
    emit(bench="train_speed", n_envs=n_envs, updates_per_iteration=args.updates, dtype=args.dtype,
         iteration_ms=per_it * 1e3, pushes_per_s=n_envs / per_it, updates_per_s=args.updates / per_it,
         compile_s=first - per_chunk, updates_in_chunk=float(m["updates"]))


if __name__ == "__main__":
  main()
