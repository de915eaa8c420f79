"""How far the masked solver (EnvConfig.solver_without_control_flow) drifts from MJX's own loops
on full protocol scenes, next to how far MJX's own loops drift from themselves when every object
starts 1 micrometre further along +x: the yardstick of a chaotic multi-contact scene.

  python bench/solver_drift.py [--scenes 6] [--pushes 6] [--size 224]

Per scene one JSON line: the largest object-position difference (m) after the reset's settle and
after each push, both pairs pushed by the same heuristic actions (chosen on MJX's own run). A
difference of metres means an object was sorted (parked) in one run and not in the other.
"""

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import jax  # noqa: E402
import numpy as np  # noqa: E402

from common import emit  # noqa: E402
from mjxsort import policies, scenes as sc  # noqa: E402
from mjxsort.env.config import EnvConfig  # noqa: E402
from mjxsort.env.sorting_env import BinSortEnv  # noqa: E402


def main():
  p = argparse.ArgumentParser()
  p.add_argument("--scenes", type=int, default=6, help="the protocol's first N scenes")
  p.add_argument("--pushes", type=int, default=6)
  p.add_argument("--size", type=int, default=224)
  args = p.parse_args()
  envs = {masked: BinSortEnv(EnvConfig(heightmap_size=args.size, solver_without_control_flow=masked))
          for masked in (False, True)}
  reset = {m: jax.jit(e.reset_to) for m, e in envs.items()}
  step = {m: jax.jit(e.step) for m, e in envs.items()}
  act = jax.jit(lambda s, k: policies.heuristic_action(envs[False], s, k))
  env = envs[False]
  gap = lambda a, b: float(np.max(np.abs(np.asarray(env.object_positions(a.data))
                                         - np.asarray(env.object_positions(b.data)))))
  for scene in sc.load_scenes("protocol")[:args.scenes]:
    spec = jax.tree.map(lambda x: x[0], sc.batch_specs([scene], env.config))
    shifted = spec.replace(pos=spec.pos + np.array([1e-6, 0, 0], np.float32))
    own, masked, own_shifted = reset[False](spec), reset[True](spec), reset[False](shifted)
    masked_gap, shifted_gap = [gap(own, masked)], [gap(own, own_shifted)]
    for i in range(args.pushes):
      if bool(own.terminal):
        break
      action = act(own, jax.random.PRNGKey(i))
      own, masked, own_shifted = step[False](own, action), step[True](masked, action), step[False](own_shifted, action)
      masked_gap.append(gap(own, masked))
      shifted_gap.append(gap(own, own_shifted))
    emit(bench="solver_drift", scene=scene.name, masked_vs_mjx_m=masked_gap, mjx_vs_mjx_shifted_1um_m=shifted_gap)


if __name__ == "__main__":
  main()
