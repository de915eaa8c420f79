"""Shared helpers for the bench scripts: device name, timing, JSON lines."""

import json
import os
import subprocess
import time

import jax

from mjxsort import cli
from mjxsort.machine import device_name

cli.set_gpu_compiler_flags()  # the CLIs' XLA settings (before JAX starts its backend); rows say so


def git_commit() -> str:
  try:
    return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
  except OSError:
    return "unknown"


def timed(fn, *args, repeats=5):
  """(compile+first-call seconds, best seconds per call over `repeats`) of a jitted fn."""
  t0 = time.perf_counter()
  out = fn(*args)
  jax.block_until_ready(out)
  first = time.perf_counter() - t0
  best = float("inf")
  for _ in range(repeats):
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    best = min(best, time.perf_counter() - t0)
  return first, best


def emit(**row):
  row.setdefault("device", device_name())
  row.setdefault("commit", git_commit())
  if os.environ.get("XLA_FLAGS"):  # a figure taken under non-default XLA flags says so
    row.setdefault("xla_flags", os.environ["XLA_FLAGS"])
  print(json.dumps(row), flush=True)
