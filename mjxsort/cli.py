"""Command-line flags generated 1:1 from config dataclasses (field docstrings become the help)."""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import os
import sys
import tarfile
import typing

from mjxsort import xla_autotune

DEFAULT_COMPILE_CACHE = os.path.join("~", ".cache", "mjxsort", "jax")


def compilation_cache_dir() -> str:
  """JAX_COMPILATION_CACHE_DIR if set, else ~/.cache/mjxsort/jax."""
  return os.environ.get("JAX_COMPILATION_CACHE_DIR") or os.path.expanduser(DEFAULT_COMPILE_CACHE)


def prepare_compiler() -> str | None:
  """The CLIs' compiler set-up, before JAX starts its backend: XLA's GPU autotuning level, then
  the compilation cache. Returns an error message for bad settings, else None."""
  try:
    set_gpu_autotune_level()
  except ValueError as e:
    return str(e)
  enable_compilation_cache()
  return None


def enable_compilation_cache() -> str:
  """Keeps compiled programs on disk (JAX's persistent cache): a second run with the same shapes
  and settings, e.g. another seed, skips compilation, which takes minutes on a GPU. The place is
  JAX_COMPILATION_CACHE_DIR if set, else ~/.cache/mjxsort/jax; MJXSORT_COMPILE_CACHE=0 turns it
  off. XLA's GPU autotuning results shipped with the package for this software go into its
  autotune folder first (`mjxsort.xla_autotune`; MJXSORT_SHIPPED_AUTOTUNE=0 leaves them out).
  Returns the directory ("" when off)."""
  import jax
  if os.environ.get("MJXSORT_COMPILE_CACHE") == "0":
    return ""
  path = compilation_cache_dir()
  jax.config.update("jax_compilation_cache_dir", path)
  xla_caches = jax.config.jax_persistent_cache_enable_xla_caches or ""
  if xla_caches == "all" or xla_autotune.CACHE_SUBDIR in xla_caches:
    try:
      if os.environ.get("MJXSORT_SHIPPED_AUTOTUNE") == "0":
        xla_autotune.results_folder(path)
      else:
        xla_autotune.seed_from_shipped(path)
    except (OSError, ValueError, tarfile.TarError) as e:  # a slower compile, not a failed run
      print(f"warning: shipped XLA autotuning results not used: {e}", file=sys.stderr)
  return path


GPU_AUTOTUNE_LEVEL = 2


def set_gpu_autotune_level(environ=os.environ) -> str:
  """Adds --xla_gpu_autotune_level=2 to XLA_FLAGS unless they name a level already. XLA still
  times every convolution and fusion candidate, on initialised buffers, but skips level 4's
  (its default) re-initialisation and comparison of results: on an H200 that cut the `fast`
  training chunk's backend compile from 185 to 147 s at the same iteration time
  (docs/PERFORMANCE.md, forty-seventh session). MJXSORT_GPU_AUTOTUNE_LEVEL=4 keeps XLA's
  default. Must run before JAX starts its backend, which reads XLA_FLAGS once. Returns XLA_FLAGS."""
  flags = environ.get("XLA_FLAGS", "")
  level = environ.get("MJXSORT_GPU_AUTOTUNE_LEVEL", str(GPU_AUTOTUNE_LEVEL))
  if level not in {str(n) for n in range(5)}:
    raise ValueError(f"MJXSORT_GPU_AUTOTUNE_LEVEL must be 0-4, got {level!r}")
  if "xla_gpu_autotune_level" not in flags:
    flags = f"{flags} --xla_gpu_autotune_level={level}".strip()
    environ["XLA_FLAGS"] = flags
  return flags


def field_docs(cls) -> dict[str, str]:
  """The string literal that follows each field in the class body, as its documentation."""
  try:
    tree = ast.parse(inspect.getsource(cls).lstrip())
  except (OSError, TypeError):
    return {}
  docs, body = {}, tree.body[0].body
  for node, nxt in zip(body, body[1:]):
    if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
        and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant)
        and isinstance(nxt.value.value, str)):
      docs[node.target.id] = " ".join(nxt.value.value.split())
  return docs


def _flag(name: str) -> str:
  return "--" + name.replace("_", "-")


def is_flag_type(tp) -> bool:
  """bool, or bool | None (None: a default decided elsewhere): an on/off flag pair."""
  return tp is bool or set(typing.get_args(tp)) == {bool, type(None)}


def _parser_for(tp):
  origin = typing.get_origin(tp)
  if origin is tuple:
    inner = typing.get_args(tp)[0]
    return lambda s: tuple(inner(v) for v in s.split(","))
  if tp is bool:
    return None
  if origin is typing.Union or str(origin) == "<class 'types.UnionType'>":
    args = [a for a in typing.get_args(tp) if a is not type(None)]
    base = args[0]
    return lambda s: None if s.lower() == "none" else base(s)
  return tp


def add_dataclass_flags(parser: argparse.ArgumentParser, cls, prefix: str = "", skip=(),
                        title: str | None = None, aliases: dict | None = None):
  """Adds one flag per field of `cls` (default None = keep the dataclass default); `aliases` maps
  a field name to extra flag spellings."""
  aliases = aliases or {}
  group = parser.add_argument_group(title or cls.__name__)
  hints = typing.get_type_hints(cls)
  docs = field_docs(cls)
  for f in dataclasses.fields(cls):
    if f.name in skip:
      continue
    tp = hints[f.name]
    dest = prefix + f.name
    help_text = f"{docs.get(f.name, '')} (default: {f.default!r})".replace("%", "%%")
    if is_flag_type(tp):
      group.add_argument(_flag(prefix + f.name), *aliases.get(f.name, ()), dest=dest,
                         action=argparse.BooleanOptionalAction, default=None, help=help_text)
    else:
      kwargs = dict(dest=dest, default=None, type=_parser_for(tp), help=help_text)
      if typing.get_origin(tp) is typing.Literal:
        kwargs.update(type=str, choices=typing.get_args(tp))
      group.add_argument(_flag(prefix + f.name), *aliases.get(f.name, ()), **kwargs)


def overrides_from_args(args: argparse.Namespace, cls, prefix: str = "") -> dict:
  """The flags of `cls` that were given on the command line."""
  out = {}
  for f in dataclasses.fields(cls):
    value = getattr(args, prefix + f.name, None)
    if value is not None:
      out[f.name] = value
  return out
