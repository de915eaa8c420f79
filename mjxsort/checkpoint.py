"""Checkpoints: the whole TrainState (resume) and the policy alone (evaluation, shipping).

Run directory layout:
  config.json              the RunConfig
  metrics.jsonl            one line per chunk
  policy.npz               Q-net and mask-net parameters (a few MB)
  checkpoint/state.npz     every leaf of the TrainState, replay included
  checkpoint/meta.json     iteration of the checkpoint
  seed<N>/                 with --n-seeds > 1: each seed's config.json, metrics.jsonl, policy.npz
  snapshots/iteration-NNNNNN/  with a snapshot interval: config.json and policy.npz of that
                           iteration (in each seed<N>/ with several seeds)
Files are written to a temporary name and renamed, so a crash never leaves a half-written file.
"""

from __future__ import annotations

import json
import os
import zipfile

import jax
import numpy as np
from flax import traverse_util


class CheckpointError(ValueError):
  pass


def _atomic_savez(path, arrays: dict):
  tmp = path + ".tmp.npz"
  np.savez(tmp, **arrays)
  os.replace(tmp, path)


def write_json(path, obj):
  """obj as JSON in path, written to a temporary name and renamed."""
  tmp = path + ".tmp"
  with open(tmp, "w") as f:
    json.dump(obj, f, indent=1)
  os.replace(tmp, path)


def seed_dirs(run_dir: str, seed: int, n_seeds: int) -> list[str]:
  """Where each seed's config, metrics and policy live: the run directory itself for one seed,
  run_dir/seed<N> for each of several seeds trained side by side."""
  if n_seeds == 1:
    return [run_dir]
  return [os.path.join(run_dir, f"seed{seed + i}") for i in range(n_seeds)]


def side_by_side_seed_dirs(run_dir: str) -> list[str]:
  """The seed directories of a run that trained several seeds side by side (by its config.json),
  else []."""
  path = os.path.join(run_dir, "config.json")
  if not os.path.isfile(path):
    return []
  with open(path) as f:
    try:
      config = json.load(f)
    except ValueError as e:
      raise CheckpointError(f"{path}: not valid JSON: {e}") from None
  train = config.get("train", {}) if isinstance(config, dict) else None
  if not isinstance(train, dict):
    raise CheckpointError(f"{path}: expected a run configuration (an object with a 'train' object)")
  n = train.get("n_seeds", 1)
  return seed_dirs(run_dir, train.get("seed", 0), n) if n > 1 else []


def save_snapshot(run_dir: str, iteration: int, q_params, mask_params) -> str:
  """Keep the policy of this iteration as a run directory of its own (config.json + policy.npz)
  under run_dir/snapshots/; returns its path."""
  path = os.path.join(run_dir, "snapshots", f"iteration-{iteration:06d}")
  os.makedirs(path, exist_ok=True)
  save_policy(os.path.join(path, "policy.npz"), q_params, mask_params)
  with open(os.path.join(run_dir, "config.json")) as f:
    write_json(os.path.join(path, "config.json"), json.load(f))
  return path


def save_state(run_dir: str, state, iteration: int):
  d = os.path.join(run_dir, "checkpoint")
  os.makedirs(d, exist_ok=True)
  leaves = jax.tree.leaves(jax.device_get(state))
  _atomic_savez(os.path.join(d, "state.npz"), {f"leaf_{i:05d}": np.asarray(x) for i, x in enumerate(leaves)})
  write_json(os.path.join(d, "meta.json"), {"iteration": int(iteration), "n_leaves": len(leaves)})


def _read_npz(path: str, what: str) -> dict[str, np.ndarray]:
  """All arrays of the .npz `path`, or a CheckpointError saying what is wrong with the file."""
  if not zipfile.is_zipfile(path):  # np.load would try it as a pickle and say so
    raise CheckpointError(f"{what} {path} is not an .npz archive (mjxsort writes one)")
  try:
    with np.load(path) as f:
      return {k: f[k] for k in f.files}
  except Exception as e:  # noqa: BLE001 - a truncated or damaged archive gets the same clear message
    raise CheckpointError(f"{what} {path} is not readable: {e}") from None


def load_state(run_dir: str, template):
  """Loads a TrainState saved by save_state into the structure of `template` (may be abstract)."""
  path = os.path.join(run_dir, "checkpoint", "state.npz")
  if not os.path.exists(path):
    raise CheckpointError(f"no checkpoint in {run_dir} (expected {path})")
  leaves, treedef = jax.tree.flatten(template)
  arrays = _read_npz(path, "checkpoint")
  try:
    stored = [arrays[f"leaf_{i:05d}"] for i in range(len(arrays))]
  except KeyError as e:
    raise CheckpointError(f"checkpoint {path} lacks array {e}: not written by save_state") from None
  if len(stored) != len(leaves):
    raise CheckpointError(f"checkpoint {path} has {len(stored)} arrays, this configuration needs "
                          f"{len(leaves)}: it was made with a different configuration")
  for i, (a, t) in enumerate(zip(stored, leaves)):
    if a.shape != t.shape or a.dtype != t.dtype:
      raise CheckpointError(f"checkpoint {path}: array {i} is {a.dtype}{list(a.shape)}, this "
                            f"configuration needs {t.dtype}{list(t.shape)}")
  return jax.tree.unflatten(treedef, [jax.numpy.asarray(a) for a in stored])


def _flat(params, prefix):
  return {f"{prefix}/{'/'.join(k)}": np.asarray(v)
          for k, v in traverse_util.flatten_dict(jax.device_get(params)).items()}


def save_policy(path: str, q_params, mask_params):
  arrays = _flat(q_params, "q")
  arrays.update(_flat(mask_params, "mask"))
  _atomic_savez(path, arrays)


def load_policy(path: str, q_template, mask_template):
  """Returns (q_params, mask_params) shaped like the templates, or a CheckpointError naming the
  first mismatch (a different resolution, rotation count or architecture)."""
  if not os.path.exists(path):
    raise CheckpointError(f"policy file {path} does not exist")
  stored = _read_npz(path, "policy file")
  out = []
  for prefix, template in (("q", q_template), ("mask", mask_template)):
    flat = traverse_util.flatten_dict(template)
    loaded = {}
    for k, t in flat.items():
      name = f"{prefix}/{'/'.join(k)}"
      if name not in stored:
        raise CheckpointError(f"policy {path} lacks parameter {name}: different architecture")
      if stored[name].shape != tuple(t.shape):
        raise CheckpointError(f"policy {path}: parameter {name} has shape {stored[name].shape}, "
                              f"this configuration needs {tuple(t.shape)} (different rotations, "
                              f"channels or levels)")
      loaded[k] = jax.numpy.asarray(stored[name], t.dtype)
    extra = [k for k in stored if k.startswith(prefix + "/") and tuple(k.split("/")[1:]) not in flat]
    if extra:
      raise CheckpointError(f"policy {path} has parameters this architecture lacks, e.g. {extra[0]}")
    out.append(traverse_util.unflatten_dict(loaded))
  return out[0], out[1]
