"""Shipped XLA autotuning results: copied into the compilation cache only for the same software,
never over a file already there, and never outside the cache's autotune folder."""

import importlib.metadata
import io
import json
import tarfile

import jax
import pytest

from mjxsort import cli, xla_autotune

VERSIONS = {"jaxlib": "9.9.9", "jax-cuda13-plugin": "9.9.9", "nvidia-cudnn-cu13": "9.1.0"}


def write_archive(path, members: dict[str, bytes], software=VERSIONS):
  """A shipped archive built by hand (tarfile), independent of xla_autotune.pack."""
  manifest = json.dumps({"device": "NVIDIA H200", "software": software}).encode()
  with tarfile.open(path, "w:gz") as tar:
    for name, data in {"manifest.json": manifest, **members}.items():
      info = tarfile.TarInfo(name)
      info.size = len(data)
      tar.addfile(info, io.BytesIO(data))


def test_seeding_adds_missing_results_and_keeps_existing_ones(tmp_path):
  shipped = tmp_path / "shipped"
  shipped.mkdir()
  write_archive(shipped / "h200.tar.gz", {"k1.textproto": b"shipped 1", "k2.textproto": b"shipped 2"})
  folder = tmp_path / "cache" / "xla_gpu_per_fusion_autotune_cache_dir"
  folder.mkdir(parents=True)
  (folder / "k1.textproto").write_bytes(b"measured here")
  assert xla_autotune.seed_from_shipped(str(tmp_path / "cache"), shipped, VERSIONS) == 1
  assert (folder / "k1.textproto").read_bytes() == b"measured here"
  assert (folder / "k2.textproto").read_bytes() == b"shipped 2"
  assert sorted(p.name for p in folder.iterdir()) == ["k1.textproto", "k2.textproto"]
  assert xla_autotune.seed_from_shipped(str(tmp_path / "cache"), shipped, VERSIONS) == 0


def test_seeding_skips_archives_of_other_software_but_makes_the_folder(tmp_path):
  shipped = tmp_path / "shipped"
  shipped.mkdir()
  write_archive(shipped / "old.tar.gz", {"k1.textproto": b"x"}, software={**VERSIONS, "jaxlib": "0.1"})
  assert xla_autotune.seed_from_shipped(str(tmp_path / "cache"), shipped, VERSIONS) == 0
  folder = tmp_path / "cache" / "xla_gpu_per_fusion_autotune_cache_dir"
  assert folder.is_dir() and not any(folder.iterdir())  # XLA writes its own results only there


def test_an_archive_member_outside_the_folder_is_refused(tmp_path):
  shipped = tmp_path / "shipped"
  shipped.mkdir()
  write_archive(shipped / "bad.tar.gz", {"../escape.textproto": b"x"})
  with pytest.raises(ValueError, match=r"unexpected member '\.\./escape\.textproto'"):
    xla_autotune.seed_from_shipped(str(tmp_path / "cache"), shipped, VERSIONS)
  assert not (tmp_path / "cache" / "escape.textproto").exists()


def test_pack_writes_the_results_and_a_manifest_and_never_overwrites(tmp_path):
  folder = tmp_path / "cache" / "xla_gpu_per_fusion_autotune_cache_dir"
  folder.mkdir(parents=True)
  (folder / "a.textproto").write_bytes(b"result a")
  (folder / ".a.textproto.tmp").write_bytes(b"half-written")
  (folder / "b.textproto.tmp.1234").write_bytes(b"half-written")
  out = tmp_path / "out.tar.gz"
  assert xla_autotune.pack(str(tmp_path / "cache"), str(out), "NVIDIA H200") == 1
  with tarfile.open(out, "r:gz") as tar:
    assert sorted(tar.getnames()) == ["a.textproto", "manifest.json"]
    assert tar.extractfile("a.textproto").read() == b"result a"
    manifest = json.load(tar.extractfile("manifest.json"))
  assert manifest["device"] == "NVIDIA H200" and manifest["results"] == 1
  assert manifest["software"]["jaxlib"] == importlib.metadata.version("jaxlib")
  before = out.read_bytes()
  with pytest.raises(ValueError, match="exists"):
    xla_autotune.pack(str(tmp_path / "cache"), str(out), "NVIDIA H200")
  assert out.read_bytes() == before


def test_the_cli_cache_seeds_shipped_results_and_survives_a_broken_archive(tmp_path, monkeypatch, capsys):
  before = jax.config.jax_compilation_cache_dir
  shipped = tmp_path / "shipped"
  shipped.mkdir()
  write_archive(shipped / "here.tar.gz", {"k.textproto": b"r"}, software=xla_autotune.software_versions())
  monkeypatch.setattr(xla_autotune, "SHIPPED_DIR", shipped)
  monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path / "cache"))
  monkeypatch.delenv("MJXSORT_COMPILE_CACHE", raising=False)
  try:
    assert cli.enable_compilation_cache() == str(tmp_path / "cache")
    assert (tmp_path / "cache" / "xla_gpu_per_fusion_autotune_cache_dir" / "k.textproto").read_bytes() == b"r"
    (shipped / "zz-broken.tar.gz").write_bytes(b"not a tar")
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path / "cache2"))
    assert cli.enable_compilation_cache() == str(tmp_path / "cache2")
    assert "warning: shipped XLA autotuning results not used" in capsys.readouterr().err
    monkeypatch.setenv("MJXSORT_SHIPPED_AUTOTUNE", "0")
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path / "cache3"))
    assert cli.enable_compilation_cache() == str(tmp_path / "cache3")
    assert not any((tmp_path / "cache3" / "xla_gpu_per_fusion_autotune_cache_dir").iterdir())
  finally:
    jax.config.update("jax_compilation_cache_dir", before)


def test_results_in_a_fingerprint_subfolder_are_packed_and_seeded_with_their_folder(tmp_path):
  """jaxlib 0.11's XLA writes `<fingerprint>/<key>.pb` (seen on an H100); both layouts travel."""
  folder = tmp_path / "cache" / "xla_gpu_per_fusion_autotune_cache_dir"
  (folder / "699b92c0fb30cb16").mkdir(parents=True)
  (folder / "699b92c0fb30cb16" / "ec7e.pb").write_bytes(b"nested result")
  (folder / "699b92c0fb30cb16" / ".ec7f.pb.tmp").write_bytes(b"half-written")
  (folder / "flat.textproto").write_bytes(b"flat result")
  out = tmp_path / "out.tar.gz"
  assert xla_autotune.pack(str(tmp_path / "cache"), str(out), "NVIDIA H100") == 2
  with tarfile.open(out, "r:gz") as tar:
    assert sorted(tar.getnames()) == ["699b92c0fb30cb16/ec7e.pb", "flat.textproto", "manifest.json"]
  shipped = tmp_path / "shipped"
  shipped.mkdir()
  write_archive(shipped / "h100.tar.gz", {"699b92c0fb30cb16/ec7e.pb": b"nested result",
                                          "699b92c0fb30cb16/ec80.pb": b"another"})
  fresh = tmp_path / "fresh"
  assert xla_autotune.seed_from_shipped(str(fresh), shipped, VERSIONS) == 2
  seeded = fresh / "xla_gpu_per_fusion_autotune_cache_dir" / "699b92c0fb30cb16"
  assert sorted(p.name for p in seeded.iterdir()) == ["ec7e.pb", "ec80.pb"]
  assert (seeded / "ec80.pb").read_bytes() == b"another"


@pytest.mark.parametrize("member", ["a/b/c.pb", ".hidden/k.pb", "fp/.k.pb", "/abs.pb", "fp/../k.pb"])
def test_members_deeper_than_one_folder_or_hidden_are_refused(tmp_path, member):
  shipped = tmp_path / "shipped"
  shipped.mkdir()
  write_archive(shipped / "bad.tar.gz", {member: b"x"})
  with pytest.raises(ValueError, match="unexpected member"):
    xla_autotune.seed_from_shipped(str(tmp_path / "cache"), shipped, VERSIONS)
  assert [p.name for p in (tmp_path / "cache").rglob("*")] == ["xla_gpu_per_fusion_autotune_cache_dir"]


def test_every_shipped_archive_has_a_manifest_naming_its_card_software_and_results():
  archives = sorted(xla_autotune.SHIPPED_DIR.glob("*.tar.gz"))
  assert archives, "mjxsort/data/xla_autotune/ ships no archive"
  for archive in archives:
    manifest = xla_autotune.read_manifest(archive)
    assert manifest["device"].startswith("NVIDIA "), archive
    software = manifest["software"]
    assert "jaxlib" in software and any(k.startswith("nvidia-cudnn") for k in software), archive
    with tarfile.open(archive, "r:gz") as tar:
      results = [m for m in tar.getmembers() if m.name != "manifest.json"]
    assert len(results) == manifest["results"] > 0, archive
    assert all(m.isfile() and len(m.name.split("/")) <= 2 and not m.name.startswith(".")
               for m in results), archive


def test_the_shipped_archives_seed_a_fresh_cache_for_their_own_software_only(tmp_path):
  for archive in sorted(xla_autotune.SHIPPED_DIR.glob("*.tar.gz")):
    manifest = xla_autotune.read_manifest(archive)
    cache = tmp_path / archive.name
    other = {**manifest["software"], "jaxlib": "0.0.1"}
    assert xla_autotune.seed_from_shipped(str(cache), versions=other) == 0
    added = xla_autotune.seed_from_shipped(str(cache), versions=manifest["software"])
    assert added >= manifest["results"]  # archives of the same software all seed
    assert len(xla_autotune.result_files(str(cache))) == added
    assert xla_autotune.seed_from_shipped(str(cache), versions=manifest["software"]) == 0


def test_the_pack_script_counts_and_packs_the_fingerprint_layout(tmp_path, monkeypatch, capsys):
  """bench/xla_autotune_pack.py, as PACK_AUTOTUNE=1 runs it after a GPU training run."""
  import os
  import sys
  sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "bench"))
  import xla_autotune_pack
  folder = tmp_path / "cache" / "xla_gpu_per_fusion_autotune_cache_dir" / "699b92c0fb30cb16"
  folder.mkdir(parents=True)
  for key in ("a", "b", "c"):
    (folder / f"{key}.pb").write_bytes(b"123")
  (tmp_path / "cache" / "jit_run_chunk-0123-cache").write_bytes(b"executable")
  monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path / "cache"))
  assert xla_autotune_pack.main(["count"]) == 0
  row = json.loads(capsys.readouterr().out)
  assert (row["autotune_results"], row["autotune_bytes"]) == (3, 9)
  assert xla_autotune_pack.main(["pack", str(tmp_path / "out.tar.gz")]) == 0
  assert json.loads(capsys.readouterr().out)["packed"] == 3
  assert xla_autotune_pack.main(["drop-executables"]) == 0
  assert json.loads(capsys.readouterr().out)["dropped_files"] == 1
  assert len(xla_autotune.result_files(str(tmp_path / "cache"))) == 3  # the results stay


def test_extend_adds_the_new_results_of_the_shipped_cards_folder_only(tmp_path, capsys):
  """A machine's cache holds every card's seeded results, each in its fingerprint folder: the
  extended archive takes the new ones of the shipped archive's folder alone, keeps the shipped
  file where both hold one, and counts them in the manifest."""
  import os
  import sys
  sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "bench"))
  import xla_autotune_pack
  write_archive(tmp_path / "shipped.tar.gz", {"h100/a.pb": b"old", "h100/b.pb": b"b"})
  write_archive(tmp_path / "new.tar.gz", {"h100/a.pb": b"other", "h100/c.pb": b"c",
                                          "h200/d.pb": b"d", "e.pb": b"flat"})
  out = tmp_path / "out.tar.gz"
  argv = ["extend", str(tmp_path / "shipped.tar.gz"), str(tmp_path / "new.tar.gz"), str(out)]
  assert xla_autotune_pack.main(argv) == 0
  assert json.loads(capsys.readouterr().out)["results"] == 3
  with tarfile.open(out, "r:gz") as tar:
    members = {m.name: tar.extractfile(m).read() for m in tar.getmembers()}
  manifest = json.loads(members.pop("manifest.json"))
  assert members == {"h100/a.pb": b"old", "h100/b.pb": b"b", "h100/c.pb": b"c"}
  assert manifest == {"device": "NVIDIA H200", "software": VERSIONS, "results": 3}
  assert xla_autotune_pack.main(argv) == 2  # never over an existing file
  assert "exists" in capsys.readouterr().err
  write_archive(tmp_path / "other.tar.gz", {"h100/f.pb": b"f"}, software={**VERSIONS, "jaxlib": "0.0.1"})
  argv = ["extend", str(tmp_path / "shipped.tar.gz"), str(tmp_path / "other.tar.gz"), str(tmp_path / "o2.tar.gz")]
  assert xla_autotune_pack.main(argv) == 2
  assert "different software" in capsys.readouterr().err
  assert not (tmp_path / "o2.tar.gz").exists()
