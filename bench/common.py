"""Shared helpers for the bench scripts: device name, timing, JSON lines."""

import functools
import json
import os
import subprocess
import time

import jax

from mjxsort import cli
from mjxsort.machine import device_name

cli.set_gpu_autotune_level()  # the CLIs' XLA setting (before JAX starts its backend); rows say so

# the benches' --optimizer names for AgentConfig.flatten_optimizer (auto: None, train.py's default)
OPTIMIZER_SETTINGS = {"auto": None, "tree": False, "flat": True}


@functools.lru_cache(maxsize=1)
def git_commit() -> str:
  """HEAD's short hash, with "+changes" where tracked files differ from it (a copy of a working
  tree whose own history is older than the code it holds reads as that older commit otherwise)."""
  try:
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    changed = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                             capture_output=True, text=True).stdout.strip()
  except OSError:
    return "unknown"
  return f"{head}+changes" if head and changed else head or "unknown"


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
