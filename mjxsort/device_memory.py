"""Does a compiled program fit the device? Checked before it runs, so that a configuration too big
for the machine stops with an error that names the knob, not with an allocator crash mid-run."""

from __future__ import annotations

import jax


class DoesNotFitError(ValueError):
  """`suggestion`: config overrides ({"agent": {...}}) expected to fit, or None."""

  def __init__(self, message: str, suggestion: dict | None = None):
    super().__init__(message)
    self.suggestion = suggestion


def available_bytes(device) -> int | None:
  """Memory the program may still allocate on `device`: the allocator's limit less what is in use
  on an accelerator, MemAvailable of /proc/meminfo on a CPU; None where neither can be read."""
  stats = None
  try:
    stats = device.memory_stats()
  except Exception:  # some backends do not implement it
    pass
  if stats and "bytes_limit" in stats:
    return int(stats["bytes_limit"]) - int(stats.get("bytes_in_use", 0))
  if device.platform == "cpu":
    try:
      with open("/proc/meminfo") as f:
        for line in f:
          if line.startswith("MemAvailable:"):
            return int(line.split()[1]) * 1024
    except OSError:
      pass
  return None


def needed_bytes(compiled) -> int | None:
  """Memory a compiled program allocates beyond its (already resident) arguments: its temporaries
  and the outputs that do not reuse a donated argument's buffer."""
  try:
    m = compiled.memory_analysis()
  except Exception:
    return None
  if m is None:
    return None
  return int(m.temp_size_in_bytes) + max(0, int(m.output_size_in_bytes) - int(m.alias_size_in_bytes))


def check_fits(compiled, what: str, advise, device=None):
  """Raises DoesNotFitError when `compiled` needs more than is free on `device`; its message
  names `what` and the hint of advise(needed, free) -> (hint, suggestion), which it carries."""
  device = device or jax.local_devices()[0]
  need, free = needed_bytes(compiled), available_bytes(device)
  if need is None or free is None or need <= free:
    return
  hint, suggestion = advise(need, free)
  gib = 2 ** 30
  raise DoesNotFitError(f"{what} needs {need / gib:.1f} GiB of working memory, {device.platform} "
                        f"device {device.id} has {free / gib:.1f} GiB free. {hint}", suggestion)
