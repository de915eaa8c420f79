"""The README's set-up commands and CI stay in step; stdout stays free for the benches' JSON lines;
the bench tools' attribution of a profile and their count of convolution traffic."""

import os
import re
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _readme_commands():
  lines = open(os.path.join(ROOT, "README.md")).read().splitlines()
  return [line.strip() for line in lines if line.startswith("    python3 -m venv")]


def test_ci_runs_the_readme_test_command():
  commands = _readme_commands()
  assert len(commands) >= 2
  assert "train.py --gamma 0.99" in commands[0]
  assert "pytest" in commands[1]
  ci = open(os.path.join(ROOT, ".ci", "run")).read()
  assert commands[1] in ci.splitlines()


def test_importing_the_environment_prints_nothing_on_stdout():
  # MJX prints a note on stdout when its optional Warp backend is missing (as in CI)
  done = subprocess.run([sys.executable, "-c", "import mjxsort.env"], capture_output=True, text=True,
                        cwd=ROOT, check=True)
  assert done.stdout == ""


def test_profile_scopes_name_the_parts_of_a_compiled_program():
  """bench/profile_summary.py attributes each compiled instruction to the named scopes in its
  op_name, through the wrappers that transformations add (vmap(physics), transpose(jvp(update)))."""
  import sys

  import jax
  import jax.numpy as jnp
  sys.path.insert(0, os.path.join(ROOT, "bench"))
  import profile_summary

  def physics(r):
    with jax.named_scope("physics"):
      return jnp.sin(r) * 2.0

  def loss(w, y):
    with jax.named_scope("update"):
      return jnp.sum(jnp.tanh(y @ w))

  def f(w, x):  # the transformations outside the scopes, as in the training step
    y = jax.vmap(physics)(x)
    return y.sum() + jax.grad(loss)(w, y).sum()

  w, x = jnp.ones((8, 8)), jnp.ones((4, 8))
  hlo = jax.jit(f).lower(w, x).compile().as_text()
  scopes = profile_summary.op_scopes(hlo, ("physics", "update"))
  found = set(scopes.values())
  assert {"physics", "update"} <= found, found
  assert set(scopes) <= set(re.findall(r"%([\w.\-]+) = ", hlo))  # the keys are instruction names
  times = profile_summary.scope_times({name: 1.0 for name in scopes} | {"not_in_program": 2.0}, scopes)
  assert times["other"] >= 2.0 and sum(times.values()) == len(scopes) + 2.0


def test_conv_io_bytes_counts_each_convolution_and_its_operands():
  """bench/learner_cost.py's memory floor: input, filter and output bytes of every convolution,
  forward and the two backward ones, against sizes computed by hand; and its count of distinct
  convolutions (the autotuner's work)."""
  import sys

  import jax
  import jax.numpy as jnp
  sys.path.insert(0, os.path.join(ROOT, "bench"))
  import learner_cost

  def conv(x, w):  # NHWC, HWIO, "SAME" 3 x 3: (2, 8, 8, 3) * (3, 3, 3, 5) -> (2, 8, 8, 5)
    return jax.lax.conv_general_dilated(x, w, (1, 1), "SAME", dimension_numbers=("NHWC", "HWIO", "NHWC"))

  x, w = jnp.ones((2, 8, 8, 3), jnp.bfloat16), jnp.ones((3, 3, 3, 5), jnp.bfloat16)
  forward = jax.jit(conv).lower(x, w).as_text()
  assert learner_cost.conv_io_bytes(forward) == (1, 2 * (2 * 8 * 8 * 3 + 3 * 3 * 3 * 5 + 2 * 8 * 8 * 5))
  both_grads = jax.jit(jax.value_and_grad(lambda x, w: conv(x, w).astype(jnp.float32).sum(), (0, 1)))
  both_grads = both_grads.lower(x, w).as_text()
  n_convs, moved = learner_cost.conv_io_bytes(both_grads)
  # forward + input gradient + filter gradient: each reads two of (x, w, dy) and writes the third
  # (padding may add a few bytes to an operand's shape, never take any away)
  hand = 2 * 3 * (2 * 8 * 8 * 3 + 3 * 3 * 3 * 5 + 2 * 8 * 8 * 5)
  assert n_convs == 3 and hand <= moved <= 1.5 * hand, (n_convs, moved, hand)
  assert learner_cost.distinct_convolutions(both_grads) == 3
  twice = jax.jit(lambda x, w: conv(x, w) + conv(2 * x, w)).lower(x, w).as_text()
  assert learner_cost.conv_io_bytes(twice)[0] == 2 and learner_cost.distinct_convolutions(twice) == 1
  # matrix products: two of one shape and one of another, by hand
  a, b = jnp.ones((4, 3)), jnp.ones((3, 5))
  dots = jax.jit(lambda a, b: (a @ b, (2 * a) @ b, b.T @ a.T)).lower(a, b).as_text()
  assert dots.count("stablehlo.dot_general") == 3 and len(learner_cost.dot_signatures(dots)) == 2
  # kernels of a compiled program, against an entry computation written by hand
  hlo = """HloModule m

%fused_computation (p: f32[4]) -> f32[4] {
  %p = f32[4]{0} parameter(0)
  ROOT %n = f32[4]{0} negate(f32[4]{0} %p)
}

ENTRY %main (a: f32[4], b: f32[4]) -> (f32[4], f32[4]) {
  %a = f32[4]{0} parameter(0)
  %b = f32[4]{0} parameter(1)
  %c = f32[] constant(1)
  %f1 = f32[4]{0} fusion(f32[4]{0} %a), kind=kLoop, calls=%fused_computation
  %f2 = f32[4]{0} fusion(f32[4]{0} %b), kind=kLoop, calls=%fused_computation
  %cp = f32[4]{0} copy(f32[4]{0} %f2)
  %bc = f32[2,2]{1,0} bitcast(f32[4]{0} %cp)
  ROOT %t = (f32[4]{0}, f32[4]{0}) tuple(f32[4]{0} %f1, f32[4]{0} %cp)
}
"""
  assert learner_cost.entry_kernels(hlo) == {"fusion": 2, "copy": 1}
