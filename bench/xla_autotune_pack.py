"""XLA's autotuning results in the compilation cache: pack them for shipping, count them (and the
size of XLA's kernel cache where JAX keeps one), or drop the cached executables alone (so that the next compile is measured with the autotuning results
but without a compiled program to load).

  python bench/xla_autotune_pack.py pack OUT.tar.gz   # results + manifest (device, versions)
  python bench/xla_autotune_pack.py count
  python bench/xla_autotune_pack.py drop-executables
  python bench/xla_autotune_pack.py extend SHIPPED.tar.gz NEW.tar.gz OUT.tar.gz
      # SHIPPED's results and NEW's in SHIPPED's (its card's) fingerprint folders

The cache is JAX_COMPILATION_CACHE_DIR if set, else train.py's default (~/.cache/mjxsort/jax).
A packed archive goes to mjxsort/data/xla_autotune/ to ship (mjxsort.xla_autotune). Prints one
JSON line.
"""

import argparse
import json
import os
import pathlib
import sys
import tarfile

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from mjxsort import cli, xla_autotune  # noqa: E402


def main(argv=None):
  parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  parser.add_argument("action", choices=["pack", "count", "drop-executables", "extend"])
  parser.add_argument("out", nargs="*", help="pack: the archive to write (must not exist); "
                      "extend: SHIPPED NEW OUT")
  args = parser.parse_args(argv)
  if args.action == "extend":
    if len(args.out) != 3:
      parser.error("extend needs SHIPPED.tar.gz NEW.tar.gz OUT.tar.gz")
    try:
      written = xla_autotune.extend(*args.out)
    except (OSError, ValueError, tarfile.TarError) as e:
      print(f"error: {e}", file=sys.stderr)
      return 2
    print(json.dumps(dict(action="extend", out=args.out[2], results=written)), flush=True)
    return 0
  cache = cli.compilation_cache_dir()
  folder = pathlib.Path(cache) / xla_autotune.CACHE_SUBDIR
  results = [folder / name for name in xla_autotune.result_files(cache)]
  kernels = pathlib.Path(cache) / "xla_gpu_kernel_cache_file"  # jax_persistent_cache_enable_xla_caches=all
  row = dict(action=args.action, cache=cache, autotune_results=len(results),
             autotune_bytes=sum(p.stat().st_size for p in results),
             kernel_cache_bytes=kernels.stat().st_size if kernels.is_file() else None)
  if args.action == "pack":
    if len(args.out) != 1:
      parser.error("pack needs OUT.tar.gz")
    from mjxsort.machine import device_name
    try:
      row["packed"] = xla_autotune.pack(cache, args.out[0], device_name())
    except ValueError as e:
      print(f"error: {e}", file=sys.stderr)
      return 2
    row["software"] = xla_autotune.software_versions()
  elif args.action == "drop-executables":
    dropped = 0
    for p in pathlib.Path(cache).iterdir() if os.path.isdir(cache) else []:
      # JAX's entries are files at the top; XLA's caches (folders, the kernel cache file) are
      # named after their XLA flags
      if p.is_file() and not p.name.startswith("xla_"):
        p.unlink()
        dropped += 1
    row["dropped_files"] = dropped
  print(json.dumps(row), flush=True)
  return 0


if __name__ == "__main__":
  sys.exit(main())
