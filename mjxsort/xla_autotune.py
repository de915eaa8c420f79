"""XLA's GPU autotuning results, kept in the compilation cache and shipped with the package.

Most of a cold GPU compile of the training chunk is XLA's autotuner timing candidate kernels
(docs/PERFORMANCE.md, forty-seventh session: 72 of a 147-s backend at level 2). XLA keeps each
result in a per-fusion cache directory, one small file per (device description, instruction)
key (jaxlib 0.11's XLA puts them in a subfolder named after a fingerprint, of the device we
think, e.g. `699b92c0fb30cb16/<key>.pb` on an H100; flat files are taken too); JAX points XLA at
`<compilation cache>/xla_gpu_per_fusion_autotune_cache_dir` whenever its persistent cache is on.
Results measured on a card and packed by `bench/xla_autotune_pack.py` ship under
`mjxsort/data/xla_autotune/*.tar.gz`; `seed_from_shipped` copies them into the cache before the
first compile, so that a fresh machine with the same card and software skips most of the timing.
XLA's key names the device but not the software, so an archive is used only
where its manifest's software versions (jaxlib, the CUDA plugin, cuDNN) equal this
installation's; a file already in the cache is never replaced.
"""

from __future__ import annotations

import importlib.metadata
import io
import json
import os
import pathlib
import re
import tarfile

CACHE_SUBDIR = "xla_gpu_per_fusion_autotune_cache_dir"  # the name JAX gives it in its cache dir
SHIPPED_DIR = pathlib.Path(__file__).parent / "data" / "xla_autotune"
MANIFEST = "manifest.json"
# the distributions whose versions decide what XLA's autotuner picks for a given kernel
_SOFTWARE = re.compile(r"^(jaxlib|jax-cuda\d+-plugin|jax-cuda\d+-pjrt|nvidia-cudnn-cu\d+)$")
# one path part of a result: a plain name, never hidden nor a temporary file XLA is writing
_PART = re.compile(r"^[A-Za-z0-9_-][A-Za-z0-9_.-]*$")


def _is_result_name(relative: str) -> bool:
  """`key.pb` or `fingerprint/key.pb`: at most one folder, no hidden or temporary part."""
  parts = relative.split("/")
  return len(parts) <= 2 and all(_PART.match(q) and ".tmp" not in q for q in parts)


def result_files(cache_dir: str) -> list[str]:
  """The results in `cache_dir`'s autotune folder, as paths relative to it ("/"-separated):
  files at its top and in its subfolders one level down."""
  folder = pathlib.Path(cache_dir) / CACHE_SUBDIR
  if not folder.is_dir():
    return []
  found = [p.relative_to(folder).as_posix() for p in [*folder.glob("*"), *folder.glob("*/*")]
           if p.is_file()]
  return sorted(name for name in found if _is_result_name(name))


def software_versions() -> dict[str, str]:
  """{distribution: version} of the installed jaxlib, JAX CUDA plugin and cuDNN packages."""
  versions = {}
  for dist in importlib.metadata.distributions():
    name = re.sub(r"[-_.]+", "-", (dist.metadata["Name"] or "").lower())
    if _SOFTWARE.match(name):
      versions[name] = dist.version
  return dict(sorted(versions.items()))


def _manifest_of(tar: tarfile.TarFile, archive: pathlib.Path) -> dict:
  # pack writes the manifest first, so an archive of other software is not decompressed further
  member = tar.next()
  try:
    if member is None or member.name != MANIFEST:
      member = tar.getmember(MANIFEST)
  except KeyError:
    raise ValueError(f"{archive}: no {MANIFEST} in the archive") from None
  return json.load(tar.extractfile(member))


def read_manifest(archive: pathlib.Path) -> dict:
  with tarfile.open(archive, "r:gz") as tar:
    return _manifest_of(tar, archive)


def results_folder(cache_dir: str) -> pathlib.Path:
  """`cache_dir`'s autotune folder, created (XLA is said not to create it before writing)."""
  folder = pathlib.Path(cache_dir) / CACHE_SUBDIR
  folder.mkdir(parents=True, exist_ok=True)
  return folder


def seed_from_shipped(cache_dir: str, shipped_dir: pathlib.Path | None = None,
                      versions: dict[str, str] | None = None) -> int:
  """Copies the shipped autotuning results (`shipped_dir`, default SHIPPED_DIR) whose manifest
  matches `versions` (default: this installation's) into `cache_dir`'s autotune folder. Skips
  files already there. Returns the number of files added."""
  target = results_folder(cache_dir)
  archives = sorted(pathlib.Path(SHIPPED_DIR if shipped_dir is None else shipped_dir).glob("*.tar.gz"))
  if not archives:
    return 0
  versions = software_versions() if versions is None else versions
  added = 0
  for archive in archives:
    with tarfile.open(archive, "r:gz") as tar:
      if _manifest_of(tar, archive).get("software") != versions:
        continue  # another jaxlib, plugin or cuDNN: its picks may not exist or be best here
      for member in tar.getmembers():
        name = member.name
        if name == MANIFEST or not member.isfile():
          continue
        if not _is_result_name(name):
          raise ValueError(f"{archive}: unexpected member {name!r} "
                           "(results are KEY or FINGERPRINT/KEY, plain names)")
        path = target / name
        if path.exists():
          continue
        path.parent.mkdir(exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.seeding")  # processes may seed side by side
        tmp.write_bytes(tar.extractfile(member).read())
        try:  # a whole file or none (XLA may read the folder meanwhile); a link never replaces
          os.link(tmp, path)
          added += 1
        except FileExistsError:  # written meanwhile by XLA or another process: theirs stays
          pass
        finally:
          tmp.unlink()
  return added


def pack(cache_dir: str, out_path: str, device: str, software: dict[str, str] | None = None) -> int:
  """Writes the autotune folder's results and a manifest (device, software versions: `software`,
  default this installation's) to the tar.gz `out_path`, which must not exist. Returns the number
  of results packed."""
  source = pathlib.Path(cache_dir) / CACHE_SUBDIR
  if os.path.exists(out_path):
    raise ValueError(f"{out_path} exists; choose another name")
  files = result_files(cache_dir)  # not files being written (temporary names)
  software = software_versions() if software is None else software
  manifest = json.dumps({"device": device, "software": software, "results": len(files)},
                        indent=1).encode()
  with tarfile.open(out_path, "w:gz") as tar:
    _add_bytes(tar, MANIFEST, manifest)
    for name in files:
      tar.add(source / name, arcname=name)
  return len(files)


def _add_bytes(tar: tarfile.TarFile, name: str, data: bytes) -> None:
  info = tarfile.TarInfo(name)
  info.size = len(data)
  tar.addfile(info, io.BytesIO(data))


def extend(shipped: str, new: str, out_path: str) -> int:
  """Writes to the tar.gz `out_path` (which must not exist) the results of the archive `shipped`
  and those of the archive `new` that lie in the fingerprint folders `shipped` holds, i.e. the
  same card's (a machine's cache also holds the other cards' seeded results, each in its own
  folder); a result in both keeps `shipped`'s file. The manifest is `shipped`'s with the new
  count. Both must be of the same software. Returns the number of results written."""
  if os.path.exists(out_path):
    raise ValueError(f"{out_path} exists; choose another name")
  results, manifests = {}, []
  for is_new, archive in ((False, shipped), (True, new)):
    with tarfile.open(archive, "r:gz") as tar:
      manifests.append(_manifest_of(tar, pathlib.Path(archive)))
      if is_new and manifests[0].get("software") != manifests[1].get("software"):
        raise ValueError(f"{shipped} and {new} are of different software: "
                         f"{manifests[0].get('software')} against {manifests[1].get('software')}")
      folders = {name.rpartition("/")[0] for name in results}
      for member in tar.getmembers():
        if member.name == MANIFEST or not member.isfile():
          continue
        if not _is_result_name(member.name):
          raise ValueError(f"{archive}: unexpected member {member.name!r}")
        if is_new and member.name.rpartition("/")[0] not in folders:
          continue  # another card's folder
        results.setdefault(member.name, tar.extractfile(member).read())
  manifest = json.dumps({**manifests[0], "results": len(results)}, indent=1).encode()
  with tarfile.open(out_path, "w:gz") as tar:
    for name, data in {MANIFEST: manifest, **dict(sorted(results.items()))}.items():
      _add_bytes(tar, name, data)
  return len(results)
