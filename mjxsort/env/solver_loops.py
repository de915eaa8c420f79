"""MJX's constraint solver without control flow: the same iterations, each one computed and then
kept or dropped by `jnp.where` on the solver's own loop condition, in unrolled scans.

Why: on a GPU every trip of an XLA while loop (MJX's solver loop) and every `lax.cond` (inside
its line search) hands a predicate back to the host. At batch 1 a push takes 23.8 ms on an H200
with MJX's 4 iterations and 8.9 ms with 1 (which skips the while loop); with this module's
loops it takes 16.8 ms against 22.3 ms for MJX's own, and a batch of 4096 does 12,192 instead of
10,545 pushes/s (docs/PERFORMANCE.md, thirty-second session); on an H100 17.2 ms and 11,007
pushes/s (forty-third session). MJX has no switch for it, so while
a physics step is traced the two loops of MJX's solver module are swapped for the masked ones;
the arithmetic per iteration is MJX's own. On a CPU, which has no such round trips, the masked
loops only add work (every iteration runs after convergence too) and compile time, hence the
default by backend (`masked_solver_for`).
"""

from __future__ import annotations

import contextlib
import threading

import jax
import jax.numpy as jnp
from mujoco.mjx._src import solver as mjx_solver

# train.py traces the initial state and the training chunk in two threads; the swap is global to
# MJX's solver module, so tracing under it is serialised.
_LOCK = threading.RLock()


def masked_solver_for(setting: bool | None, backend: str) -> bool:
  """EnvConfig.solver_without_control_flow as used on `backend` (jax.default_backend()): None
  means on for GPUs only."""
  return backend == "gpu" if setting is None else bool(setting)


def masked_loop(cond, body, value, trips: int):
  """`lax.while_loop(cond, body, value)` for loops that stop within `trips` trips: every trip
  computes `body` and keeps it where `cond` still held."""
  def trip(v, _):
    keep_going = cond(v)
    stepped = body(v)
    return jax.tree.map(lambda old, new: jnp.where(keep_going, new, old), v, stepped), None
  return jax.lax.scan(trip, value, None, length=trips, unroll=True)[0]


class _Lax:
  """`jax.lax` as MJX's solver sees it: while loops bounded by the solver's iteration count."""

  def __init__(self, trips: int):
    self._trips = trips

  def __getattr__(self, name):
    return getattr(jax.lax, name)

  def while_loop(self, cond, body, value):
    return masked_loop(cond, body, value, self._trips)


class _Jax:
  def __init__(self, trips: int):
    self.lax = _Lax(trips)

  def __getattr__(self, name):
    return getattr(jax, name)


@contextlib.contextmanager
def without_control_flow(solver_iterations: int):
  """While active, MJX's solver traces as `solver_iterations` masked iterations, each with a
  masked line search (its `ls_iterations` steps)."""
  with _LOCK:
    if isinstance(mjx_solver.jax, _Jax):  # already swapped by an enclosing call
      yield
      return
    if mjx_solver.jax is not jax or not callable(getattr(mjx_solver, "_while_loop_scan", None)):
      raise RuntimeError(
          "EnvConfig.solver_without_control_flow: this mujoco-mjx's solver module "
          "(mujoco.mjx._src.solver) is not laid out as the version it was written for "
          "(3.17: lax.while_loop over iterations, _while_loop_scan for the line search); "
          "leave the option off")
    saved = mjx_solver.jax, mjx_solver._while_loop_scan
    mjx_solver.jax = _Jax(solver_iterations)
    mjx_solver._while_loop_scan = masked_loop
    try:
      yield
    finally:
      mjx_solver.jax, mjx_solver._while_loop_scan = saved
