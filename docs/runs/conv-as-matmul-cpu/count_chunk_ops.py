"""Operations in the `fast` training chunk's StableHLO (the GPU's masked solver), lowered on the
CPU, with NetConfig.conv_as_matmul none and all: what else than convolutions would keep XLA's
command buffers from holding a whole iteration. Run: JAX_PLATFORMS=cpu python count_chunk_ops.py"""
import collections
import re

import jax

from mjxsort import presets
from mjxsort.training import make_train

for mode in ("none", "all"):
  config = presets.with_overrides(presets.get("fast"), dict(net=dict(conv_as_matmul=mode),
                                                            env=dict(solver_without_control_flow=True)))
  _, agent, init, run_chunk = make_train(config)
  state = jax.eval_shape(init, jax.random.PRNGKey(0))
  text = jax.jit(run_chunk).lower(state, 2).as_text()
  ops = collections.Counter(re.findall(r"stablehlo\.(\w+)", text))
  calls = collections.Counter(re.findall(r"custom_call @(\w+)", text))
  print(mode, {k: ops[k] for k in ("convolution", "dot_general", "while", "case", "if", "sort", "custom_call")},
        dict(calls))
