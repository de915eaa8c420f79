"""Working memory of the compiled training program of a preset (XLA's memory_analysis of a chunk):
what decides whether a configuration fits a card or a CPU machine. Compiles only.

  python bench/train_memory.py [--preset thesis] [--chunk 2] [--update-splits 1,3,5]
"""

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import jax  # noqa: E402
import numpy as np  # noqa: E402

from common import emit  # noqa: E402
from mjxsort import presets, sharding  # noqa: E402
from mjxsort.training import make_train  # noqa: E402


def main():
  p = argparse.ArgumentParser()
  p.add_argument("--preset", default="thesis")
  p.add_argument("--chunk", type=int, default=2, help="iterations per compiled chunk")
  p.add_argument("--update-splits", default="1", help="comma-separated AgentConfig.update_splits")
  args = p.parse_args()
  mesh = sharding.make_mesh(1)
  for splits in [int(s) for s in args.update_splits.split(",")]:
    config = presets.with_overrides(presets.get(args.preset), {"agent": {"update_splits": splits}})
    _, _, init, run_chunk = make_train(config, mesh)
    state = jax.eval_shape(init, jax.random.PRNGKey(0))
    t0 = time.time()
    m = jax.jit(run_chunk).lower(state, np.int32(args.chunk)).compile().memory_analysis()
    gib = 2 ** 30
    emit(bench="train_memory", preset=args.preset, update_splits=splits, chunk=args.chunk,
         compile_s=round(time.time() - t0, 1), temp_gib=round(m.temp_size_in_bytes / gib, 2),
         state_gib=round(m.argument_size_in_bytes / gib, 2), output_gib=round(m.output_size_in_bytes / gib, 2))


if __name__ == "__main__":
  main()
