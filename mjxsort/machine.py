"""What a training run or an evaluation ran on, written beside its results: figures from different
cards or library versions do not compare, and one default follows the backend (the solver's loops,
EnvConfig.solver_without_control_flow)."""

from __future__ import annotations

import importlib.metadata


def _version(package: str) -> str:
  try:
    return importlib.metadata.version(package)
  except importlib.metadata.PackageNotFoundError:
    return "not installed"


def device_name() -> str:
  """The first device's kind ("NVIDIA H100 80GB HBM3"), or its platform where it has none ("cpu")."""
  import jax
  device = jax.devices()[0]
  return getattr(device, "device_kind", device.platform)


def describe(env=None) -> dict:
  """Backend, first device's kind, device count, library versions; with `env` (a BinSortEnv),
  whether its physics runs the masked solver."""
  import jax
  out = dict(backend=jax.default_backend(), device=device_name(),
             n_devices=jax.device_count(),
             versions={p: _version(p) for p in ("jax", "jaxlib", "mujoco", "mujoco-mjx", "flax", "optax")})
  if env is not None:
    out["masked_solver"] = env.masked_solver
  return out
