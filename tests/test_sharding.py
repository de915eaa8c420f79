"""One code path for 1..N devices: the same tiny run on 1 and on 4 (virtual CPU) devices agrees."""

import os
import subprocess
import sys

import jax
import pytest

from mjxsort import sharding

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Runs in a fresh process: the virtual device count must be set before JAX starts.
SCRIPT = r"""
import json, sys
import jax, numpy as np
from mjxsort import evaluation as ev, presets, replay as rp, scenes as sc, sharding
from mjxsort.training import make_train, state_shardings

assert len(jax.devices()) == 4, jax.devices()
cfg = presets.with_overrides(presets.tiny(), dict(
    train=dict(n_envs=4, updates_per_iteration=1, chunk_iterations=8, reset_pool_size=4),
    # one iteration, learning from the first (4 scenes fill the batch of 4): one push per scene,
    # before the physics amplifies float reassociation (24 physics steps per push: starts 0.1 mm
    # apart end up to 6 mm apart in the C engine too); over 8 pushes, one 2-core machine saw 5
    # against 8 changes, after which the two runs' replays and losses differ
    explore=dict(learning_starts=0), replay=dict(capacity=64, batch_size=4)))
results = {}
for n in (1, 4):
  mesh = sharding.make_mesh(n)
  _, agent, init, run_chunk = make_train(cfg, mesh)
  shardings = state_shardings(mesh, jax.eval_shape(init, jax.random.PRNGKey(0)))
  if n == 1:
    state = initial = jax.jit(init, out_shardings=shardings)(jax.random.PRNGKey(0))
  else:  # the same initial state, split over the devices (compiling init again would take ~40 s)
    state = jax.device_put(initial, shardings)
  chunk = jax.jit(run_chunk, static_argnums=1, out_shardings=(shardings, sharding.replicated(mesh)))
  state, metrics = chunk(state, 1)
  obs_devices = len(state.env_state.obs.sharding.device_set)
  if n == 1:
    learner, batch = state.learner, rp.sample(cfg.replay, state.replay, jax.random.PRNGKey(5))
  results[n] = dict(metrics={k: float(v) for k, v in metrics.items()},
                    params=[np.asarray(x).tolist() for x in jax.tree.leaves(state.learner.q_params)],
                    obs=np.asarray(state.env_state.obs).tolist(), obs_devices=obs_devices)
# the learner alone, on one fixed batch: the data-parallel update equals the 1-device one
for n in (1, 4):
  mesh = sharding.make_mesh(n)
  update = jax.jit(agent.update, in_shardings=(sharding.replicated(mesh), sharding.split_leading(mesh, batch)))
  new, _ = update(jax.device_put(learner, sharding.replicated(mesh)), jax.device_put(batch, sharding.split_leading(mesh, batch)))
  results[f"update{n}"] = [np.asarray(x).tolist() for x in jax.tree.leaves(new.q_params)]
scene_list = [sc.Scene(s.name, s.objects[:1] + s.objects[3:4], s.subset)
              for s in sc.load_scenes("protocol") if s.subset == "training"][:3]
env = ev.env_for_scenes(cfg.env, scene_list)
specs = sc.batch_specs(scene_list, env.config)
# a batch holds devices x scenes per device, no more per device than every scene once needs
results["batch"] = [ev.scene_batch(ev.EvalConfig(n_devices=4), "heuristic", 3),
                    ev.scene_batch(ev.EvalConfig(n_devices=4, scenes_at_once=2), "heuristic", 10),
                    ev.scene_batch(ev.EvalConfig(n_devices=4, scenes_at_once=5), "heuristic", 10)]
for n in (1, 4):
  traces = ev.run_episodes(env, specs, "heuristic", ev.EvalConfig(n_devices=n))
  results[f"eval{n}"] = dict(sorted=traces["sorted"].tolist(), steps=traces["steps"].tolist(),
                             first_actions=traces["action"][:, :1].tolist())
print("RESULT " + json.dumps(results))
"""


def test_device_count_rules():
  n = len(jax.devices())
  assert sharding.device_count_for(6, 0) == max(d for d in range(1, n + 1) if 6 % d == 0)
  with pytest.raises(ValueError, match="only"):
    sharding.device_count_for(8, n + 1)
  if n == 1:
    assert sharding.device_count_for(3, 1) == 1


@pytest.mark.slow
def test_one_and_four_devices_agree():
  import json

  import numpy as np
  env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4", JAX_PLATFORMS="cpu")
  r = subprocess.run([sys.executable, "-c", SCRIPT], cwd=ROOT, env=env, capture_output=True, text=True)
  assert r.returncode == 0, r.stderr[-3000:]
  lines = [x for x in r.stdout.splitlines() if x.startswith("RESULT ")]
  assert lines, r.stdout[-2000:] + r.stderr[-2000:]
  out = json.loads(lines[-1][len("RESULT "):])
  one, four = out["1"], out["4"]
  assert out["batch"] == [[4, 1], [4, 2], [4, 3]]  # 10 scenes over 4 devices: 3 each at most
  assert four["obs_devices"] == 4 and one["obs_devices"] == 1
  assert one["metrics"]["updates"] == four["metrics"]["updates"] > 0
  for k in ("pushes", "changes", "episodes", "sorted"):
    assert one["metrics"][k] == four["metrics"][k], k
  # Float reassociation moves an object edge by a fraction of a pixel, which flips a pixel's
  # height, so the whole iteration agrees loosely...
  np.testing.assert_allclose(one["metrics"]["loss"], four["metrics"]["loss"], rtol=3e-2, atol=5e-3)
  assert np.mean(np.abs(np.asarray(one["obs"]) - np.asarray(four["obs"])) > 1e-3) < 0.01
  for a, b in zip(one["params"], four["params"]):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=5e-3)
  # ...and the data-parallel update on one batch agrees tightly with the 1-device update.
  for a, b in zip(out["update1"], out["update4"]):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-6)
  # Evaluation split over devices: a scene sent to the wrong slot, or a padding copy leaking in,
  # changes its first push; from the second on, a float flip may part the two (one machine saw a
  # scene's second push differ), so the outcomes agree only loosely.
  e1, e4 = out["eval1"], out["eval4"]
  assert e1["first_actions"] == e4["first_actions"]
  assert abs(sum(e1["sorted"]) - sum(e4["sorted"])) <= 1, (e1["sorted"], e4["sorted"])
