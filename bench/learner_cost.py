"""XLA's own cost estimate of one Double-DQN update (FLOPs and bytes accessed of the compiled
program) and the time floors they imply on a card's peaks. Compiles only; runs on any backend (the
bytes depend on the backend's fusion decisions, the FLOPs do not).

  python bench/learner_cost.py [--batch 15] [--dtype bfloat16] [--size 224] [--seeds 1]
      [--peak-tflops 989] [--peak-tbps 3.35]     (H100 SXM: dense bf16 989 TFLOP/s, HBM3 3.35 TB/s)
"""

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from common import emit  # noqa: E402
from mjxsort.dqn import Agent, AgentConfig  # noqa: E402
from mjxsort.networks import NetConfig  # noqa: E402
from mjxsort.replay import Batch  # noqa: E402


def main():
  p = argparse.ArgumentParser()
  p.add_argument("--batch", type=int, default=15)
  p.add_argument("--dtype", default="bfloat16")
  p.add_argument("--size", type=int, default=224)
  p.add_argument("--seeds", type=int, default=1, help="learners vmapped side by side (train.py --n-seeds)")
  p.add_argument("--peak-tflops", type=float, default=989.0)
  p.add_argument("--peak-tbps", type=float, default=3.35)
  args = p.parse_args()
  b, n = args.batch, args.size
  agent = Agent(AgentConfig(), NetConfig(compute_dtype=args.dtype), 8)
  learner = jax.eval_shape(lambda: agent.init(jax.random.PRNGKey(0), n))
  f32 = lambda *s: jax.ShapeDtypeStruct(s, jnp.float32)
  batch = Batch(index=jax.ShapeDtypeStruct((b,), jnp.int32), obs=f32(b, n, n), next_obs=f32(b, n, n),
                action=jax.ShapeDtypeStruct((b, 3), jnp.int32), reward=f32(b),
                terminal=jax.ShapeDtypeStruct((b,), jnp.bool_), changed=jax.ShapeDtypeStruct((b,), jnp.bool_),
                label=f32(b))
  update = agent.update
  if args.seeds > 1:
    stacked = lambda x: jax.ShapeDtypeStruct((args.seeds,) + x.shape, x.dtype)
    learner, batch = jax.tree.map(stacked, (learner, batch))
    update = jax.vmap(update)
  cost = jax.jit(update).lower(learner, batch).compile().cost_analysis()
  cost = cost[0] if isinstance(cost, (list, tuple)) else cost
  flops, moved = float(cost.get("flops", 0.0)), float(cost.get("bytes accessed", 0.0))
  emit(bench="learner_cost", dtype=args.dtype, batch=b, size=n, seeds=args.seeds, backend=jax.default_backend(),
       gflop=flops / 1e9, gbytes_accessed=moved / 1e9,
       flop_floor_ms=flops / (args.peak_tflops * 1e12) * 1e3,
       memory_floor_ms=moved / (args.peak_tbps * 1e12) * 1e3,
       peaks=f"{args.peak_tflops} TFLOP/s, {args.peak_tbps} TB/s")


if __name__ == "__main__":
  main()
