"""The README's set-up commands and CI stay in step; the bench tools' attribution of a profile."""

import os
import re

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
