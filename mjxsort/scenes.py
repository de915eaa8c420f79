"""Scene files (format "mjxsort-scenes/1") and the thesis' test protocol.

A scene file is JSON:
  {"format": "mjxsort-scenes/1",
   "scenes": [{"name": str, "subset": str (optional),
               "objects": [{"type": "cube"|"cuboid", "x": m, "y": m, "yaw": rad,
                            "z": m (optional; default: dropped to rest on the table)}]}]}
x, y are table coordinates (origin at the table centre, x to the right, y away from the robot).

`python -m mjxsort.scenes [--out FILE]` writes the protocol (40 scenes: 25 training-like,
10 with a random split of the 6 objects between the types, 5 challenging arrangements).
`--cubes 1 --cuboids 1` writes the same protocol for a smaller task (the shipped "protocol-2",
for `--preset tiny`): its random split keeps at least one object of each type, as the thesis'
does, and its challenging scenes keep the first cubes and cuboids of each 6-object arrangement.
`--set validation` writes 40 held-out scenes drawn the same way from another seed (shipped as
"validation" and "validation-2"), for choosing settings without tuning on the test scenes.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
from importlib import resources

import numpy as np

from mjxsort.env.config import EnvConfig

FORMAT = "mjxsort-scenes/1"
OBJECT_TYPES = ("cube", "cuboid")
PROTOCOL_SEED = 2022
VALIDATION_SEED = 2023


class SceneFileError(ValueError):
  """A scene file that cannot be used; the message names the scene and the field."""


@dataclasses.dataclass(frozen=True)
class SceneObject:
  type: str
  x: float
  y: float
  yaw: float = 0.0
  z: float | None = None


@dataclasses.dataclass(frozen=True)
class Scene:
  name: str
  objects: tuple[SceneObject, ...]
  subset: str = "custom"

  @property
  def n_cubes(self) -> int:
    return sum(o.type == "cube" for o in self.objects)

  @property
  def n_cuboids(self) -> int:
    return sum(o.type == "cuboid" for o in self.objects)


# --- reading and writing ---------------------------------------------------------------------------
def _number(value, where):
  if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
    raise SceneFileError(f"{where}: expected a finite number, got {value!r}")
  return float(value)


def parse_scenes(doc, source="scene file", workspace_half=0.2) -> list[Scene]:
  if not isinstance(doc, dict):
    raise SceneFileError(f"{source}: top level must be an object with 'format' and 'scenes'")
  if doc.get("format") != FORMAT:
    raise SceneFileError(f"{source}: field 'format' must be {FORMAT!r}, got {doc.get('format')!r}")
  raw = doc.get("scenes")
  if not isinstance(raw, list) or not raw:
    raise SceneFileError(f"{source}: field 'scenes' must be a non-empty list")
  scenes, names = [], set()
  for i, s in enumerate(raw):
    if not isinstance(s, dict):
      raise SceneFileError(f"{source}: scene #{i} must be an object")
    name = s.get("name")
    if not isinstance(name, str) or not name:
      raise SceneFileError(f"{source}: scene #{i}: field 'name' must be a non-empty string")
    if name in names:
      raise SceneFileError(f"{source}: scene '{name}': duplicate name")
    names.add(name)
    objs = s.get("objects")
    if not isinstance(objs, list) or not objs:
      raise SceneFileError(f"{source}: scene '{name}': field 'objects' must be a non-empty list")
    parsed = []
    for j, o in enumerate(objs):
      where = f"{source}: scene '{name}': objects[{j}]"
      if not isinstance(o, dict):
        raise SceneFileError(f"{where} must be an object")
      unknown = set(o) - {"type", "x", "y", "yaw", "z"}
      if unknown:
        raise SceneFileError(f"{where}: unknown field(s) {sorted(unknown)}")
      if o.get("type") not in OBJECT_TYPES:
        raise SceneFileError(f"{where}.type: must be one of {OBJECT_TYPES}, got {o.get('type')!r}")
      for key in ("x", "y"):
        if key not in o:
          raise SceneFileError(f"{where}.{key}: missing")
        v = _number(o[key], f"{where}.{key}")
        if abs(v) >= workspace_half:
          raise SceneFileError(f"{where}.{key}: {v} lies outside the table (|{key}| < {workspace_half})")
      yaw = _number(o.get("yaw", 0.0), f"{where}.yaw")
      z = o.get("z")
      if z is not None:
        z = _number(z, f"{where}.z")
        if z < 0:
          raise SceneFileError(f"{where}.z: {z} is below the table")
      parsed.append(SceneObject(o["type"], float(o["x"]), float(o["y"]), yaw, z))
    subset = s.get("subset", "custom")
    if not isinstance(subset, str):
      raise SceneFileError(f"{source}: scene '{name}': field 'subset' must be a string")
    scenes.append(Scene(name, tuple(parsed), subset))
  return scenes


SHIPPED = {"protocol": "protocol.json", "protocol-2": "protocol-2.json",
           "validation": "validation.json", "validation-2": "validation-2.json"}
"""Scene sets shipped with the package, by name: the thesis' protocol, its 2-object version, and a
held-out validation set of each size (for choosing settings without looking at the test scenes)."""


def load_scenes(path) -> list[Scene]:
  """Reads a scene file, or a shipped scene set for a name in SHIPPED ("protocol", ...)."""
  if str(path) in SHIPPED:
    text = resources.files("mjxsort.data").joinpath(SHIPPED[str(path)]).read_text()
    return parse_scenes(json.loads(text), str(path))
  try:
    with open(path) as f:
      doc = json.load(f)
  except FileNotFoundError:
    raise SceneFileError(f"scene file {path} does not exist (shipped scene sets: "
                         f"{', '.join(SHIPPED)})") from None
  except json.JSONDecodeError as e:
    raise SceneFileError(f"scene file {path} is not valid JSON: {e}") from None
  return parse_scenes(doc, str(path))


def scenes_to_doc(scenes) -> dict:
  out = []
  for s in scenes:
    objs = []
    for o in s.objects:
      d = {"type": o.type, "x": round(o.x, 5), "y": round(o.y, 5), "yaw": round(o.yaw, 5)}
      if o.z is not None:
        d["z"] = o.z
      objs.append(d)
    out.append({"name": s.name, "subset": s.subset, "objects": objs})
  return {"format": FORMAT, "scenes": out}


def save_scenes(scenes, path, force=False) -> None:
  if os.path.exists(path) and not force:
    raise FileExistsError(f"{path} exists; pass --force to overwrite it")
  with open(path, "w") as f:
    json.dump(scenes_to_doc(scenes), f, indent=1)
    f.write("\n")


# --- converting to the environment's arrays -------------------------------------------------------
def slots_needed(scenes) -> tuple[int, int]:
  """(n_cubes, n_cuboids) slots an environment needs to hold every scene."""
  return max(s.n_cubes for s in scenes), max(s.n_cuboids for s in scenes)


def scene_arrays(scene: Scene, config: EnvConfig):
  """Arrays (pos (n, 3) with NaN z = resting, yaw (n,), active (n,)) in the env's slot order:
  the scene's cubes fill the cube slots, its cuboids the cuboid slots."""
  if scene.n_cubes > config.n_cubes or scene.n_cuboids > config.n_cuboids:
    raise SceneFileError(
        f"scene '{scene.name}' has {scene.n_cubes} cubes and {scene.n_cuboids} cuboids, but the "
        f"environment has only {config.n_cubes} cube and {config.n_cuboids} cuboid slots")
  n = config.n_objects
  pos = np.zeros((n, 3), np.float32)
  pos[:, 2] = np.nan
  yaw = np.zeros(n, np.float32)
  active = np.zeros(n, bool)
  next_slot = {"cube": 0, "cuboid": config.n_cubes}
  for o in scene.objects:
    i = next_slot[o.type]
    next_slot[o.type] += 1
    pos[i] = (o.x, o.y, np.nan if o.z is None else o.z)
    yaw[i] = o.yaw
    active[i] = True
  return pos, yaw, active


def batch_specs(scenes, config: EnvConfig):
  """A batched SceneSpec (leading axis = scene) for `jax.vmap(env.reset_to)`."""
  from mjxsort.env.sorting_env import SceneSpec
  arrays = [scene_arrays(s, config) for s in scenes]
  return SceneSpec(pos=np.stack([a[0] for a in arrays]), yaw=np.stack([a[1] for a in arrays]),
                   active=np.stack([a[2] for a in arrays]))


# --- the protocol -----------------------------------------------------------------------------------
def _random_objects(rng, n_cubes, n_cuboids, config):
  """Objects drawn like a training scene's, drawn again while every one of them would start in its
  own goal region (a scene with nothing to do; at 6 objects it never happens in the protocol)."""
  sx, sy = config.spawn_region
  types = ["cube"] * n_cubes + ["cuboid"] * n_cuboids
  while True:
    objects = tuple(SceneObject(t, float(rng.uniform(-sx / 2, sx / 2)), float(rng.uniform(-sy / 2, sy / 2)),
                                float(rng.uniform(0, 2 * math.pi))) for t in types)
    if not all(o.x < -config.goal_boundary if o.type == "cube" else o.x > config.goal_boundary
               for o in objects):
      return objects


def _challenging(config: EnvConfig) -> list[Scene]:
  c, (lx, ly, _) = config.cube_size, config.cuboid_size
  gap = 0.004
  cube = lambda x, y, yaw=0.0: SceneObject("cube", x, y, yaw)
  cuboid = lambda x, y, yaw=0.0: SceneObject("cuboid", x, y, yaw)
  packed = (cube(-c - gap, ly / 2 + gap / 2), cube(0, ly / 2 + gap / 2), cube(c + gap, ly / 2 + gap / 2),
            cuboid(-lx / 2 - gap / 2, -ly / 2 - gap / 2), cuboid(lx / 2 + gap / 2, -ly / 2 - gap / 2),
            cuboid(0, -3 * ly / 2 - 1.5 * gap))
  g = config.goal_boundary + config.goal_region_width / 2 - 0.01  # 4 cm inside the wrong region
  swapped = (cube(g, -0.1), cube(g, 0.0), cube(g, 0.1),
             cuboid(-g, -0.1, math.pi / 2), cuboid(-g, 0.0, math.pi / 2), cuboid(-g, 0.1, math.pi / 2))
  column = tuple(SceneObject(t, 0.0, -0.125 + i * 0.05, 0.0)
                 for i, t in enumerate(["cuboid", "cube", "cuboid", "cube", "cuboid", "cube"]))
  mixed_row = tuple(SceneObject(t, -0.11 + i * 0.044, 0.0, math.pi / 2 if t == "cuboid" else 0.0)
                    for i, t in enumerate(["cuboid", "cube", "cuboid", "cube", "cuboid", "cube"]))
  by_walls = (cube(0.06, 0.17), cube(-0.06, -0.17), cube(0.0, 0.17), cuboid(-0.06, 0.17),
              cuboid(0.06, -0.17), cuboid(0.0, -0.17))
  return [Scene("challenge_packed", packed, "challenging"),
          Scene("challenge_swapped_goals", swapped, "challenging"),
          Scene("challenge_column", column, "challenging"),
          Scene("challenge_mixed_row", mixed_row, "challenging"),
          Scene("challenge_by_walls", by_walls, "challenging")]


def _first_of_each(scene: Scene, n_cubes: int, n_cuboids: int) -> Scene:
  cubes = [o for o in scene.objects if o.type == "cube"][:n_cubes]
  cuboids = [o for o in scene.objects if o.type == "cuboid"][:n_cuboids]
  return dataclasses.replace(scene, objects=tuple(o for o in scene.objects if o in cubes or o in cuboids))


def _check_counts(n_cubes, n_cuboids):
  if not (1 <= n_cubes <= 3 and 1 <= n_cuboids <= 3):
    raise ValueError(f"the protocol and validation sets take 1 to 3 cubes and 1 to 3 cuboids, "
                     f"got {n_cubes} and {n_cuboids}")


def _drawn_scenes(rng, prefix, n_training, n_split, n_cubes, n_cuboids, config) -> list[Scene]:
  """Training-like scenes, then scenes with a random split of the objects between the types (at
  least one object of each type)."""
  total = n_cubes + n_cuboids
  scenes = [Scene(f"{prefix}train_like_{i:02d}", _random_objects(rng, n_cubes, n_cuboids, config), "training")
            for i in range(n_training)]
  for i in range(n_split):
    cubes = int(rng.integers(1, total))
    scenes.append(Scene(f"{prefix}random_split_{i:02d}", _random_objects(rng, cubes, total - cubes, config),
                        "random_split"))
  return scenes


def make_protocol(config: EnvConfig = EnvConfig(), seed: int = PROTOCOL_SEED, n_cubes: int = 3,
                  n_cuboids: int = 3) -> list[Scene]:
  """The thesis' 40 test scenes (3 cubes and 3 cuboids), generated deterministically from `seed`;
  other counts give the same design for a task of that size (at most 3 of each)."""
  _check_counts(n_cubes, n_cuboids)
  scenes = _drawn_scenes(np.random.default_rng(seed), "", 25, 10, n_cubes, n_cuboids, config)
  return scenes + [_first_of_each(s, n_cubes, n_cuboids) for s in _challenging(config)]


def make_validation(config: EnvConfig = EnvConfig(), seed: int = VALIDATION_SEED, n_cubes: int = 3,
                    n_cuboids: int = 3) -> list[Scene]:
  """40 held-out scenes drawn as the protocol's are, from another seed: 30 training-like and 10
  with a random split, names prefixed "val_". For choosing what the thesis leaves open (the test
  step's size, a checkpoint) without tuning on the test scenes. The protocol's 5 hand-made
  arrangements have no drawn counterpart, so they are left out here rather than repeated."""
  _check_counts(n_cubes, n_cuboids)
  return _drawn_scenes(np.random.default_rng(seed), "val_", 30, 10, n_cubes, n_cuboids, config)


def main(argv=None):
  p = argparse.ArgumentParser(description="Write the thesis test protocol, or the validation set, as a "
                              "scene file.")
  p.add_argument("--set", choices=("protocol", "validation"), default="protocol",
                 help="protocol: the 40 test scenes; validation: 40 held-out scenes drawn the same way")
  p.add_argument("--out", default=None, help="default: the shipped file of this set and these counts "
                 "(protocol.json / validation.json for 3 + 3, protocol-2.json / validation-2.json for 1 + 1); "
                 "other counts need --out")
  p.add_argument("--seed", type=int, default=None, help="default: the shipped file's seed "
                 f"({PROTOCOL_SEED} for the protocol, {VALIDATION_SEED} for the validation set)")
  p.add_argument("--cubes", type=int, default=3, help="cubes per scene (1-3; the thesis: 3)")
  p.add_argument("--cuboids", type=int, default=3, help="cuboids per scene (1-3; the thesis: 3)")
  p.add_argument("--force", action="store_true", help="overwrite an existing file")
  args = p.parse_args(argv)
  make, seed = {"protocol": (make_protocol, PROTOCOL_SEED),
                "validation": (make_validation, VALIDATION_SEED)}[args.set]
  if args.out is None:
    # never let a smaller set default onto the thesis-size file
    suffix = {(3, 3): "", (1, 1): "-2"}.get((args.cubes, args.cuboids))
    if suffix is None:
      p.error(f"--out is needed for {args.cubes} cubes and {args.cuboids} cuboids "
              "(no shipped file of these counts)")
    args.out = os.path.join(os.path.dirname(__file__), "data", SHIPPED[args.set + suffix])
  try:
    save_scenes(make(seed=seed if args.seed is None else args.seed, n_cubes=args.cubes, n_cuboids=args.cuboids),
                args.out, force=args.force)
  except (FileExistsError, ValueError) as e:
    raise SystemExit(f"error: {e}")
  print(f"wrote {args.out}")


if __name__ == "__main__":
  main()
