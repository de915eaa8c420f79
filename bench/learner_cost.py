"""XLA's own cost estimate of one Double-DQN update, or of greedy acting for many scenes (FLOPs
and bytes accessed of the compiled program), and the time floors they imply on a card's peaks.
Compiles only; runs on any backend (the bytes depend on the backend's fusion decisions, the FLOPs
do not).

  python bench/learner_cost.py [--batch 15] [--dtype bfloat16] [--size 224] [--seeds 1]
      [--act SCENES] [--peak-tflops 989] [--peak-tbps 3.35] [--flatten-optimizer]
      (H100 SXM: dense bf16 989 TFLOP/s, HBM3 3.35 TB/s)
  `kernels` counts the compiled program's top-level operations that launch work (fusions,
  convolutions, copies, ...; on this backend: a GPU fuses more, sideways too), the count an
  update bound by its kernels' number is bound by; --flatten-optimizer with
  AgentConfig.flatten_optimizer.
  --act SCENES: the acting program instead (Q + mask forward on every rotation, UCB, argmax), as
  bench/learner_speed.py times it.
  python bench/learner_cost.py --chunk PRESET [--pad-acting] [--joint-next-forward]: the distinct
  convolutions and matrix products of that preset's whole training chunk (train.py's program on a
  GPU, the masked solver included; lowered only, no costs: it holds loops); --pad-acting with
  TrainConfig.pad_acting_to_batch, --joint-next-forward with AgentConfig.joint_next_forward.
The networks are built with XLA's own gradient convolutions, as on a GPU (not mjxsort.cpu_conv's).
"""

import argparse
import os
import re
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from common import emit  # noqa: E402
from mjxsort.dqn import Agent, AgentConfig  # noqa: E402
from mjxsort.networks import NetConfig  # noqa: E402
from mjxsort.replay import Batch  # noqa: E402


_CONV_TYPES = re.compile(r"stablehlo\.convolution.*: \((tensor<[^>]+>), (tensor<[^>]+>)\) -> (tensor<[^>]+>)")
_ITEM_BYTES = {"bf16": 2, "f16": 2, "f32": 4, "f64": 8}


def _tensor_bytes(tensor_type: str) -> int:
  *dims, dtype = tensor_type[len("tensor<"):-1].split("x")
  count = 1
  for d in dims:
    count *= int(d)
  return count * _ITEM_BYTES[dtype]


def conv_io_bytes(stablehlo_text: str) -> tuple[int, int]:
  """(convolutions, bytes their operands and results take) in the program as written. Each
  convolution is its own kernel on a GPU (cuDNN reads its input and filter from memory and writes
  its output), so this is a lower bound on the memory traffic whatever XLA fuses around them."""
  convs = [m.groups() for m in map(_CONV_TYPES.search, stablehlo_text.splitlines()) if m]
  return len(convs), sum(_tensor_bytes(t) for conv in convs for t in conv)


def convolution_signatures(stablehlo_text: str) -> set[str]:
  """The distinct convolutions of a program: each one's window, dimensions, dtypes and shapes."""
  return set(re.findall(r"stablehlo\.convolution\(%[^,]+, %[^)]+\)(.*)", stablehlo_text))


def distinct_convolutions(stablehlo_text: str) -> int:
  """Convolutions that differ in shapes, dtypes or window: XLA's GPU autotuner times candidate
  kernels once per distinct one in a compilation, so this counts its work."""
  return len(convolution_signatures(stablehlo_text))


def dot_signatures(stablehlo_text: str) -> set[str]:
  """The distinct matrix products (dot_general) of a program: dimensions, precision and shapes.
  On a GPU XLA may emit each as a Triton kernel whose tilings its autotuner compiles and times."""
  return set(re.findall(r"stablehlo\.dot_general\s+%[^,]+, %[^,]+,(.*)", stablehlo_text))


def main():
  os.environ["MJXSORT_XLA_CONV_GRADIENTS"] = "1"  # the GPU program's convolutions, also on a CPU
  p = argparse.ArgumentParser()
  p.add_argument("--batch", type=int, default=15)
  p.add_argument("--dtype", default="bfloat16")
  p.add_argument("--size", type=int, default=224)
  p.add_argument("--seeds", type=int, default=1, help="learners vmapped side by side (train.py --n-seeds)")
  p.add_argument("--act", type=int, default=0, help="scenes for the acting program (0: the update)")
  p.add_argument("--peak-tflops", type=float, default=989.0)
  p.add_argument("--peak-tbps", type=float, default=3.35)
  p.add_argument("--chunk", default="", metavar="PRESET", help="count the training chunk's convolutions")
  p.add_argument("--pad-acting", action="store_true", help="--chunk with pad_acting_to_batch")
  p.add_argument("--joint-next-forward", action="store_true", help="--chunk with joint_next_forward")
  p.add_argument("--flatten-optimizer", action="store_true", help="AgentConfig.flatten_optimizer")
  args = p.parse_args()
  if args.chunk:
    return chunk_convolutions(args.chunk, args.pad_acting, args.joint_next_forward)
  if args.act and args.seeds > 1:
    p.error("--act measures one learner's acting program; leave --seeds at 1")
  b, n = args.batch, args.size
  agent = Agent(AgentConfig(flatten_optimizer=args.flatten_optimizer), NetConfig(compute_dtype=args.dtype), 8)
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
  if args.act:
    from mjxsort.exploration import ucb_action
    obs = f32(args.act, n, n)
    program = jax.jit(lambda l, o: jax.vmap(ucb_action, (0, None, None, None))(
        agent.masked_q_maps(l, o), jnp.ones(8), 10, 1.0)).lower(learner, obs)
  else:
    program = jax.jit(update).lower(learner, batch)
  text = program.as_text()
  if "stablehlo.while" in text:
    raise SystemExit("the program holds a loop: its static convolution count would undercount")
  n_convs, io_bytes = conv_io_bytes(text)
  compiled = program.compile()
  kernels = entry_kernels(compiled.as_text())
  cost = compiled.cost_analysis()
  cost = cost[0] if isinstance(cost, (list, tuple)) else cost
  flops, moved = float(cost.get("flops", 0.0)), float(cost.get("bytes accessed", 0.0))
  emit(bench="act_cost" if args.act else "learner_cost", dtype=args.dtype, batch=args.act or b, size=n, seeds=args.seeds, backend=jax.default_backend(),
       gflop=flops / 1e9, gbytes_accessed=moved / 1e9,
       flop_floor_ms=flops / (args.peak_tflops * 1e12) * 1e3,
       memory_floor_ms=moved / (args.peak_tbps * 1e12) * 1e3,
       convolutions=n_convs, distinct_convolutions=distinct_convolutions(text), conv_io_gbytes=io_bytes / 1e9,
       conv_io_floor_ms=io_bytes / (args.peak_tbps * 1e12) * 1e3,
       flatten_optimizer=args.flatten_optimizer, kernels=sum(kernels.values()),
       kernels_by_op=dict(sorted(kernels.items(), key=lambda kv: -kv[1])),
       peaks=f"{args.peak_tflops} TFLOP/s, {args.peak_tbps} TB/s")


_NO_KERNEL = {"parameter", "constant", "get-tuple-element", "tuple", "bitcast"}
_ENTRY_OP = re.compile(r"^\s*(?:ROOT )?\S+ = [^=]*? ([a-z][\w-]*)\(")


def entry_kernels(hlo_text: str) -> dict[str, int]:
  """Top-level operations of a compiled program's ENTRY computation that run as kernels, by
  opcode (parameters, constants, tuples and bitcasts are not)."""
  entry = hlo_text[hlo_text.index("\nENTRY"):]
  entry = entry[:entry.index("\n}") if "\n}" in entry else len(entry)]
  counts: dict[str, int] = {}
  for line in entry.splitlines()[1:]:
    m = _ENTRY_OP.match(line)
    if m and m.group(1) not in _NO_KERNEL:
      counts[m.group(1)] = counts.get(m.group(1), 0) + 1
  return counts


def chunk_convolutions(preset: str, pad_acting: bool, joint_next_forward: bool = False):
  from mjxsort import presets, replay as rp
  from mjxsort.training import make_train
  config = presets.with_overrides(presets.get(preset), dict(train=dict(pad_acting_to_batch=pad_acting),
                                                           agent=dict(joint_next_forward=joint_next_forward),
                                                           env=dict(solver_without_control_flow=True)))
  _, agent, init, run_chunk = make_train(config)
  state = jax.eval_shape(init, jax.random.PRNGKey(0))
  text = jax.jit(run_chunk).lower(state, 2).as_text()
  update = jax.jit(agent.update).lower(state.learner, jax.eval_shape(
      lambda r: rp.sample(config.replay, r, jax.random.PRNGKey(0)), state.replay)).as_text()
  emit(bench="chunk_convolutions", preset=preset, pad_acting_to_batch=pad_acting,
       joint_next_forward=joint_next_forward, backend=jax.default_backend(),
       n_envs=config.train.n_envs, batch=config.replay.batch_size, size=config.env.heightmap_size,
       distinct_convolutions=distinct_convolutions(text), update_distinct_convolutions=distinct_convolutions(update),
       dots=text.count("stablehlo.dot_general"), distinct_dots=len(dot_signatures(text)))


if __name__ == "__main__":
  main()
