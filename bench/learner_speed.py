"""Learner throughput: full Double-DQN update (online Q fwd+bwd on s, online + target Q fwd on s',
mask fwd on s', mask fwd+bwd on s) per batch size and dtype, and greedy acting for many scenes.

  python bench/learner_speed.py [--batches 15,64,256] [--dtypes float32,bfloat16] [--act 1024]
      [--norm fused,flax] [--size 224] [--seeds 1,3] [--next-forward separate,joint] [--profile DIR]
      [--profile-compile DIR] [--optimizer auto|tree,flat] [--conv-as-matmul auto|none,pointwise,all]

--seeds S vmaps the update over S independent learners (as `train.py --n-seeds S` does), each with
its own batch: the figure is the time of all S updates together.

--norm flax swaps in flax.linen.InstanceNorm (float32 statistics through a float32 copy of the
activations, autodiff backward), the implementation the hand-written norm replaced, for comparison.

--next-forward joint times the update with AgentConfig.joint_next_forward (each net run once on
concat(s, s') instead of once on each).

--conv-as-matmul pointwise / all times the nets with NetConfig.conv_as_matmul (their 1x1 / all
convolutions as matrix products over channels, the same parameters), none with cuDNN's
convolutions; auto, the default, is train.py's (pointwise on a GPU, none elsewhere). Each line
names the one used.

--profile-compile DIR traces the first configuration's compilation and prints where the compiler's
host time goes (its passes, autotuning, code generation; bench/profile_summary.py).
"""

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import flax.linen as nn  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

import profile_summary  # noqa: E402
from common import OPTIMIZER_SETTINGS, emit, timed  # noqa: E402
from mjxsort import dqn, networks  # noqa: E402
from mjxsort.dqn import Agent, AgentConfig  # noqa: E402
from mjxsort.exploration import ucb_action  # noqa: E402
from mjxsort.networks import NetConfig  # noqa: E402
from mjxsort.replay import Batch  # noqa: E402

FUSED_NORM = networks.Norm


class FlaxNorm(nn.Module):
  relu: bool = False

  @nn.compact
  def __call__(self, x):
    y = nn.InstanceNorm(epsilon=1e-5, dtype=jnp.float32, use_fast_variance=False)(x.astype(jnp.float32))
    return (nn.relu(y) if self.relu else y).astype(x.dtype)


def main():
  p = argparse.ArgumentParser()
  p.add_argument("--batches", default="15,64,256")
  p.add_argument("--dtypes", default="float32,bfloat16")
  p.add_argument("--size", type=int, default=224)
  p.add_argument("--act", default="1024", help="scene counts for greedy acting ('' for none)")
  p.add_argument("--norm", default="fused", help="fused (mjxsort's) and/or flax")
  p.add_argument("--seeds", default="1", help="learners vmapped side by side")
  p.add_argument("--next-forward", default="separate", help="separate and/or joint (AgentConfig.joint_next_forward)")
  p.add_argument("--optimizer", default="auto",
                 help="auto (train.py's: flat on a GPU), tree and/or flat (AgentConfig.flatten_optimizer)")
  p.add_argument("--conv-as-matmul", default="auto",
                 help="auto (train.py's: pointwise on a GPU), none, pointwise and/or all: which of the "
                      "nets' convolutions run as products (NetConfig.conv_as_matmul)")
  p.add_argument("--profile", default="", metavar="DIR",
                 help="also trace 5 updates of the first configuration into DIR (jax.profiler, Perfetto "
                      "trace) and print where their device time goes (bench/profile_summary.py)")
  p.add_argument("--profile-compile", default="", metavar="DIR",
                 help="trace the first configuration's compilation into DIR and print the compiler's host time per event")
  args = p.parse_args()
  bad = [o for o in args.optimizer.split(",") if o not in OPTIMIZER_SETTINGS]
  if bad:  # before any configuration is compiled
    raise SystemExit(f"--optimizer: one of {', '.join(OPTIMIZER_SETTINGS)}, got {bad[0]!r}")
  bad = [o for o in args.conv_as_matmul.split(",") if o not in ("auto", "none", "pointwise", "all")]
  if bad:
    raise SystemExit(f"--conv-as-matmul: auto, none, pointwise and/or all, got {bad[0]!r}")
  profiled = compile_profiled = False
  n = args.size
  forwards = args.next_forward.split(",")
  for dtype, norm, forward, optimizer, matmul in (
      (d, m, f, o, w) for m in args.norm.split(",") for d in args.dtypes.split(",") for f in forwards
      for o in args.optimizer.split(",") for w in args.conv_as_matmul.split(",")):
    networks.Norm = FlaxNorm if norm == "flax" else FUSED_NORM
    agent = Agent(AgentConfig(joint_next_forward=forward == "joint", flatten_optimizer=OPTIMIZER_SETTINGS[optimizer]),
                  NetConfig(compute_dtype=dtype, conv_as_matmul=matmul), 8)
    optimizer = "flat" if dqn.flatten_optimizer_for(agent.config, jax.default_backend()) else "tree"
    matmul = networks.conv_as_matmul_for(agent.net_config, jax.default_backend())
    for seeds, b in ((int(s), int(x)) for s in args.seeds.split(",") for x in args.batches.split(",")):
      stack = lambda tree: jax.tree.map(lambda x: jnp.broadcast_to(x, (seeds,) + x.shape), tree)
      learner = jax.vmap(agent.init, (0, None))(jax.random.split(jax.random.PRNGKey(0), seeds), n)
      update = jax.jit(jax.vmap(agent.update), donate_argnums=0)
      k = jax.random.PRNGKey(b)
      obs = jax.random.uniform(k, (b, n, n), maxval=0.05)
      row, col = n * 100 // 224, n * 90 // 224
      batch = stack(Batch(index=jnp.arange(b), obs=obs, next_obs=obs[::-1],
                          action=jnp.tile(jnp.array([[1, row, col]]), (b, 1)), reward=jnp.zeros(b),
                          terminal=jnp.zeros(b, bool), changed=jnp.ones(b, bool), label=jnp.zeros(b)))
      traced = bool(args.profile_compile) and not compile_profiled
      t0 = time.perf_counter()
      if traced:  # lowered outside the trace, which then holds the compiler's work only
        compile_profiled = True
        update, _ = profile_summary.traced_compile(update.lower(learner, batch), args.profile_compile,
                                                   dtype=dtype, batch=b, size=n, next_forward=forward)
      learner, info = update(learner, batch)
      jax.block_until_ready(info)
      compile_s = time.perf_counter() - t0
      reps = 20
      t0 = time.perf_counter()
      for _ in range(reps):
        learner, info = update(learner, batch)
      jax.block_until_ready(info)
      per = (time.perf_counter() - t0) / reps
      emit(bench="learner_update", dtype=dtype, norm=norm, next_forward=forward, optimizer=optimizer,
           conv_as_matmul=matmul, seeds=seeds, batch=b, size=n,
           update_ms=per * 1e3, updates_per_s=seeds / per, samples_per_s=seeds * b / per,
           compile_s=compile_s, compile_traced=traced)
      if args.profile and not profiled:
        profiled = True
        with jax.profiler.trace(args.profile, create_perfetto_trace=True):
          for _ in range(5):
            learner, info = update(learner, batch)
          jax.block_until_ready(info)
        profile_summary.emit_summary(args.profile, steps=5, dtype=dtype, batch=b, next_forward=forward,
                                     conv_as_matmul=matmul)  # a step = an update
    learner = agent.init(jax.random.PRNGKey(0), n)
    for scenes in (int(x) for x in args.act.split(",") if x and forward == forwards[0]):
      obs = jax.random.uniform(jax.random.PRNGKey(3), (scenes, n, n), maxval=0.05)
      act = jax.jit(lambda l, o: jax.vmap(ucb_action, (0, None, None, None))(
          agent.masked_q_maps(l, o), jnp.ones(8), 10, 1.0))
      compile_s, best = timed(act, learner, obs, repeats=3)
      emit(bench="greedy_act", dtype=dtype, norm=norm, conv_as_matmul=matmul, scenes=scenes, size=n, act_ms=best * 1e3, compile_s=compile_s)


if __name__ == "__main__":
  main()
