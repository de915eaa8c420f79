"""Replay a scripted push sequence on one scene.

  python -m mjxsort.play --scene FILE.json --actions "r:row:col,r:row:col" --out DIR

Writes DIR/steps.json (per push: action, reward, change flag, objects sorted, terminal, truncated,
object positions) and DIR/step_NNN.png heightmaps with the push drawn.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys

import jax
import numpy as np

from mjxsort import cli, scenes
from mjxsort.env.config import EnvConfig


def parse_actions(text: str):
  actions = []
  for i, item in enumerate(filter(None, (t.strip() for t in text.split(",")))):
    parts = item.split(":")
    if len(parts) != 3:
      raise ValueError(f"action #{i} {item!r}: expected r:row:col")
    try:
      actions.append(np.array([int(p) for p in parts], np.int32))
    except ValueError:
      raise ValueError(f"action #{i} {item!r}: r, row and col must be integers") from None
  if not actions:
    raise ValueError("--actions is empty")
  return actions


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--scene", required=True, help="scene file (JSON), or 'protocol'")
  p.add_argument("--scene-name", default=None, help="scene to play (default: the first)")
  p.add_argument("--actions", required=True, help='comma-separated pushes "r:row:col"')
  p.add_argument("--out", required=True, help="output directory (must not exist unless --force)")
  p.add_argument("--force", action="store_true", help="write into an existing output directory")
  cli.add_dataclass_flags(p, EnvConfig, prefix="env_", skip=("n_cubes", "n_cuboids"))
  args = p.parse_args(argv)
  try:
    scene_list = scenes.load_scenes(args.scene)
    if args.scene_name is not None:
      match = [s for s in scene_list if s.name == args.scene_name]
      if not match:
        raise ValueError(f"scene '{args.scene_name}' not in {args.scene}")
      scene = match[0]
    else:
      scene = scene_list[0]
    # slots for every scene of the file, as evaluate.py makes them: the parked slots take part in
    # the physics' float rounding, so only the same slots replay an evaluation trace push for push
    n_cubes, n_cuboids = scenes.slots_needed(scene_list)
    config = EnvConfig(**cli.overrides_from_args(args, EnvConfig, "env_"), n_cubes=n_cubes,
                       n_cuboids=n_cuboids)
    actions = parse_actions(args.actions)
    from mjxsort.env.sorting_env import BinSortEnv
    env = BinSortEnv(config)
    for a in actions:
      env.check_action(a)
    if os.path.exists(args.out) and not args.force:
      raise ValueError(f"output directory {args.out} exists; pass --force to write into it")
  except ValueError as e:
    sys.exit(f"error: {e}")
  os.makedirs(args.out, exist_ok=True)
  from mjxsort import plots
  specs = scenes.batch_specs([scene], config)
  state = jax.jit(env.reset_to)(jax.tree.map(lambda x: x[0], specs))
  step = jax.jit(env.step)
  records = []
  plots.save_heightmap(os.path.join(args.out, "step_000.png"), config, np.asarray(state.obs),
                       title=f"{scene.name}: start")
  for i, a in enumerate(actions, 1):
    before = np.asarray(state.obs)
    state = step(state, a)
    positions = np.asarray(env.object_positions(state.data))
    records.append(dict(
        step=i, action=[int(v) for v in a], reward=float(state.reward),
        changed=bool(state.metrics["changed"]), newly_sorted=int(state.metrics["newly_sorted"]),
        objects_sorted=int(state.sorted_count), terminal=bool(state.terminal),
        truncated=bool(state.truncated),
        objects=[dict(type="cube" if t == 0 else "cuboid", active=bool(act),
                      x=float(q[0]), y=float(q[1]), z=float(q[2]))
                 for t, act, q in zip(env.object_types, np.asarray(state.active), positions)]))
    plots.save_heightmap(os.path.join(args.out, f"step_{i:03d}.png"), config, before, action=a,
                         title=f"push {i}: r={a[0]} row={a[1]} col={a[2]}  reward {float(state.reward):+.1f}")
    if bool(state.terminal) or bool(state.truncated):
      break
  with open(os.path.join(args.out, "steps.json"), "w") as f:
    json.dump(dict(scene=scene.name, config=dataclasses.asdict(config), steps=records), f, indent=1)
  print(f"wrote {len(records)} steps to {args.out}")


if __name__ == "__main__":
  main()
