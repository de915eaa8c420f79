"""Operations in the `fast` update's StableHLO (batch 32, 64 x 64, bf16, flat optimiser), lowered on
the CPU, with NetConfig.conv_as_matmul none and all. Run: JAX_PLATFORMS=cpu python count_ops.py"""
import jax, jax.numpy as jnp, re, collections
from mjxsort.dqn import Agent, AgentConfig
from mjxsort.networks import NetConfig
from mjxsort.replay import Batch
for mode in ("none", "all"):
  agent = Agent(AgentConfig(flatten_optimizer=True), NetConfig(compute_dtype="bfloat16", conv_as_matmul=mode), 8)
  n, b = 64, 32
  learner = agent.init(jax.random.PRNGKey(0), n)
  obs = jnp.zeros((b, n, n))
  batch = Batch(index=jnp.arange(b), obs=obs, next_obs=obs, action=jnp.tile(jnp.array([[1, 10, 10]]), (b, 1)),
                reward=jnp.zeros(b), terminal=jnp.zeros(b, bool), changed=jnp.ones(b, bool), label=jnp.zeros(b))
  text = jax.jit(agent.update).lower(learner, batch).as_text()
  ops = collections.Counter(re.findall(r"stablehlo\.(\w+)", text))
  print(mode, {k: ops[k] for k in ("convolution", "dot_general", "while", "case", "if", "sort", "scatter", "custom_call", "reduce_window", "select_and_scatter")})
