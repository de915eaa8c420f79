"""Environment throughput: pushes/s (push + settle + heightmap + reward) per batch size, the
single-push latency, and the split between physics and heightmap.

  python bench/env_speed.py [--batches 1,64,256,1024,4096] [--size 224] [--set timestep=0.01 ...]

The JSON line's config names solver_without_control_flow as the environment used it (its default,
None, resolved by the backend).
"""

import argparse
import dataclasses
import os
import sys
import typing

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from common import emit, timed  # noqa: E402
from mjxsort import exploration  # noqa: E402
from mjxsort.cli import is_flag_type  # noqa: E402
from mjxsort.env import heightmap as hm  # noqa: E402
from mjxsort.env.config import EnvConfig  # noqa: E402
from mjxsort.env.sorting_env import BinSortEnv  # noqa: E402


def main():
  p = argparse.ArgumentParser()
  p.add_argument("--batches", default="1,64,256,1024,4096")
  p.add_argument("--size", type=int, default=224)
  p.add_argument("--rows-per-chunk", type=int, default=0, help="0: pick by batch size")
  p.add_argument("--split-batch", type=int, default=0, help="batch at which physics and heightmap are timed apart")
  p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                 help="EnvConfig field override, e.g. --set push_steps=16 (repeatable)")
  args = p.parse_args()
  overrides = {}
  for item in args.set:
    name, _, value = item.partition("=")
    if name not in EnvConfig.__dataclass_fields__ or not value:
      raise ValueError(f"--set {item!r}: expected FIELD=VALUE with an EnvConfig field")
    if is_flag_type(typing.get_type_hints(EnvConfig)[name]):
      if value.lower() not in ("true", "false"):
        raise ValueError(f"--set {item!r}: {name} takes true or false")
      overrides[name] = value.lower() == "true"
    else:
      overrides[name] = type(getattr(EnvConfig(), name))(value)
  explore = exploration.ExploreConfig()
  for batch in (int(b) for b in args.batches.split(",")):
    rows = args.rows_per_chunk or (28 if batch <= 256 else 8 if batch <= 1024 else 4)
    config = EnvConfig(heightmap_size=args.size, ray_rows_per_chunk=rows, **overrides)
    env = BinSortEnv(config)
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), batch))
    keys = jax.random.split(jax.random.PRNGKey(1), batch)
    actions = jax.jit(jax.vmap(lambda s, k: exploration.random_action(explore, s.obs, config.n_rotations, k)))(states, keys)
    step = jax.jit(jax.vmap(env.step))
    compile_s, best = timed(step, states, actions, repeats=3)
    physics_s = heightmap_s = float("nan")
    if batch == args.split_batch:
      physics = jax.jit(jax.vmap(lambda s, a: env._simulate_push(s.data, *env.push_geometry(s.obs, a))))
      _, physics_s = timed(physics, states, actions, repeats=3)
      heightmap = jax.jit(jax.vmap(lambda s: hm.cast_heightmap(config, env.model, s.data)))
      _, heightmap_s = timed(heightmap, states, repeats=3)
    emit(bench="env_speed", batch=batch, size=args.size, rows_per_chunk=rows,
         substeps=config.push_substeps, pushes_per_s=batch / best, step_ms=best * 1e3,
         physics_ms=physics_s * 1e3, heightmap_ms=heightmap_s * 1e3, compile_s=compile_s,
         config={k: v for k, v in dataclasses.asdict(config).items()
                 if k in ("timestep", "solver_iterations", "ls_iterations",
                           "descend_steps", "push_steps", "lift_steps", "settle_steps")}
         | {"solver_without_control_flow": env.masked_solver})


if __name__ == "__main__":
  main()
