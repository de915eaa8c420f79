"""vmap equals one-by-one, determinism, auto-reset, scene files, protocol, play CLI."""

import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from conftest import jitted, tiny_env
from mjxsort import policies, scenes
from mjxsort.env.wrappers import auto_reset_step, make_reset_pool

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_vmapped_batch_equals_one_by_one_and_is_deterministic():
  """Separated objects: dropped piles are chaotic, so float-order differences between a batched
  and a single computation would grow there; here they must stay at float precision."""
  env = tiny_env(n_cubes=2, n_cuboids=2)
  specs = scenes.batch_specs([
      scenes.Scene(f"s{i}", (scenes.SceneObject("cube", -0.05 + 0.01 * i, 0.0, 0.1 * i),
                             scenes.SceneObject("cube", 0.08, 0.1 - 0.02 * i),
                             scenes.SceneObject("cuboid", 0.05, -0.1, 0.3 * i)))
      for i in range(3)], env.config)
  actions = jnp.array([[0, 16, 8], [0, 16, 9], [0, 16, 10]], jnp.int32)  # push each cube 0 to +x
  run = lambda sp, a: env.step(env.reset_to(sp), a)
  batch = jax.jit(jax.vmap(run))(specs, actions)
  single = jax.jit(run)
  for i in range(3):
    one = single(jax.tree.map(lambda x: x[i], specs), actions[i])
    np.testing.assert_allclose(np.asarray(batch.data.qpos[i]), np.asarray(one.data.qpos), atol=1e-4)
    np.testing.assert_allclose(np.asarray(batch.obs[i]), np.asarray(one.obs), atol=1e-4)
    assert float(batch.reward[i]) == float(one.reward)
    assert bool(batch.metrics["changed"][i]) == bool(one.metrics["changed"])
  assert np.any(np.asarray(batch.metrics["changed"]))
  key = jax.random.PRNGKey(4)
  first, second = (jax.jit(env.reset)(key) for _ in range(2))
  np.testing.assert_array_equal(np.asarray(first.data.qpos), np.asarray(second.data.qpos))


def test_auto_reset_replaces_finished_scenes_only():
  env = tiny_env(n_cubes=1, n_cuboids=1, max_no_change=0)
  pool = jax.jit(lambda k: make_reset_pool(env, k, 4))(jax.random.PRNGKey(0))
  state = jax.jit(env.reset)(jax.random.PRNGKey(5))
  empty = jnp.array([0, 1, 1], jnp.int32)  # corner push: no change, and max_no_change=0 truncates
  transition, cont = jax.jit(lambda s, a: auto_reset_step(env, s, a, pool, 2))(state, empty)
  assert bool(transition.truncated)
  np.testing.assert_allclose(np.asarray(transition.obs), np.asarray(state.obs), atol=1e-4)  # true s'
  np.testing.assert_array_equal(np.asarray(cont.obs), np.asarray(pool.obs[2]))
  assert int(cont.step_count) == 0


def test_protocol_file_is_shipped_and_matches_generator(tmp_path):
  shipped = scenes.load_scenes("protocol")
  assert len(shipped) == 40
  subsets = [s.subset for s in shipped]
  assert subsets.count("training") == 25 and subsets.count("random_split") == 10
  assert subsets.count("challenging") == 5
  assert all(s.n_cubes + s.n_cuboids == 6 for s in shipped)
  assert any(s.n_cubes != 3 for s in shipped if s.subset == "random_split")
  out = tmp_path / "p.json"
  subprocess.run([sys.executable, "-m", "mjxsort.scenes", "--out", str(out)], check=True, cwd=ROOT)
  assert scenes.load_scenes(out) == shipped  # deterministic
  r = subprocess.run([sys.executable, "-m", "mjxsort.scenes", "--out", str(out)], cwd=ROOT,
                     capture_output=True, text=True)
  assert r.returncode != 0 and "exists" in r.stderr


def test_two_object_protocol_is_shipped_and_keeps_the_design(tmp_path):
  """protocol-2 (for `--preset tiny`): the thesis protocol's 40 scenes with 1 cube and 1 cuboid;
  no scene starts with every object already in its own goal region (x < -0.1 m for cubes, > +0.1
  m for cuboids), and the challenging scenes are the 6-object ones cut down to their first cube
  and cuboid, placed where they were."""
  small = scenes.load_scenes("protocol-2")
  full = scenes.load_scenes("protocol")
  assert [s.name for s in small] == [s.name for s in full]
  assert all(s.n_cubes == 1 and s.n_cuboids == 1 for s in small)
  in_own_goal = lambda o: o.x < -0.1 if o.type == "cube" else o.x > 0.1
  assert not any(all(in_own_goal(o) for o in s.objects) for s in small)
  for cut, whole in zip(small[-5:], full[-5:]):
    assert cut.subset == whole.subset == "challenging"
    first = [next(o for o in whole.objects if o.type == t) for t in ("cube", "cuboid")]
    assert sorted(cut.objects, key=lambda o: o.type) == first, cut.name
  out = tmp_path / "p2.json"
  subprocess.run([sys.executable, "-m", "mjxsort.scenes", "--cubes", "1", "--cuboids", "1", "--out",
                  str(out)], check=True, cwd=ROOT)
  assert scenes.load_scenes(out) == small  # deterministic
  r = subprocess.run([sys.executable, "-m", "mjxsort.scenes", "--cubes", "4", "--out", str(tmp_path / "x.json")],
                     cwd=ROOT, capture_output=True, text=True)
  assert r.returncode != 0 and "1 to 3 cubes" in r.stderr


def test_validation_sets_are_shipped_and_held_out_from_the_protocol(tmp_path):
  """validation / validation-2: 40 scenes each (30 training-like, 10 random split) of the protocol's
  sizes, none sharing an object placement with any protocol scene of either size, and
  regenerated by `--set validation` exactly."""
  placements = lambda sets: {(o.type, o.x, o.y) for name in sets for s in scenes.load_scenes(name)
                             for o in s.objects}
  for name, per_scene in (("validation", 6), ("validation-2", 2)):
    held_out = scenes.load_scenes(name)
    assert [s.subset for s in held_out] == ["training"] * 30 + ["random_split"] * 10
    assert all(s.n_cubes + s.n_cuboids == per_scene for s in held_out)
    assert all(s.name.startswith("val_") for s in held_out)
  assert not placements(["validation", "validation-2"]) & placements(["protocol", "protocol-2"])
  for name, counts in (("validation", "3"), ("validation-2", "1")):
    out = tmp_path / f"{name}.json"
    subprocess.run([sys.executable, "-m", "mjxsort.scenes", "--set", "validation", "--cubes", counts,
                    "--cuboids", counts, "--out", str(out)], check=True, cwd=ROOT)
    assert scenes.load_scenes(out) == scenes.load_scenes(name), name


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d.update(format="other/2"), "field 'format'"),
    (lambda d: d["scenes"][0].pop("name"), "scene #0: field 'name'"),
    (lambda d: d["scenes"][1]["objects"][2].update(type="sphere"), "scene 'b': objects\\[2\\].type"),
    (lambda d: d["scenes"][1]["objects"][0].update(x="left"), "scene 'b': objects\\[0\\].x"),
    (lambda d: d["scenes"][0]["objects"][0].update(y=0.5), "outside the table"),
    (lambda d: d["scenes"][0]["objects"][0].pop("x"), "objects\\[0\\].x: missing"),
    (lambda d: d["scenes"][1].update(name="a"), "duplicate"),
])
def test_malformed_scene_file_names_scene_and_field(tmp_path, mutate, message):
  doc = {"format": "mjxsort-scenes/1", "scenes": [
      {"name": "a", "objects": [{"type": "cube", "x": 0.0, "y": 0.0, "yaw": 0.0}]},
      {"name": "b", "objects": [{"type": "cube", "x": 0.0, "y": 0.0},
                                {"type": "cuboid", "x": 0.1, "y": 0.0},
                                {"type": "cube", "x": 0.05, "y": 0.05}]}]}
  mutate(doc)
  path = tmp_path / "bad.json"
  path.write_text(json.dumps(doc))
  with pytest.raises(scenes.SceneFileError, match=message):
    scenes.load_scenes(path)


def test_unknown_scene_set_name_lists_the_shipped_sets():
  with pytest.raises(scenes.SceneFileError, match="validation-3 does not exist.*protocol-2, validation"):
    scenes.load_scenes("validation-3")


def test_scene_needs_enough_slots():
  s = scenes.Scene("many", tuple(scenes.SceneObject("cube", 0.0, 0.0) for _ in range(3)))
  with pytest.raises(scenes.SceneFileError, match="'many' has 3 cubes"):
    scenes.scene_arrays(s, tiny_env(n_cubes=2, n_cuboids=1).config)


def test_play_cli_writes_steps_and_pngs(tmp_path):
  scene = {"format": "mjxsort-scenes/1", "scenes": [
      {"name": "one", "objects": [{"type": "cube", "x": -0.08, "y": 0.0, "yaw": 0.0},
                                  {"type": "cuboid", "x": 0.05, "y": 0.1, "yaw": 0.0}]},
      {"name": "two", "objects": [{"type": "cube", "x": 0.0, "y": 0.0, "yaw": 0.0},
                                  {"type": "cube", "x": 0.1, "y": 0.0, "yaw": 0.0}]}]}
  f = tmp_path / "s.json"
  f.write_text(json.dumps(scene))
  out = tmp_path / "out"
  # 32 x 32 map, 4 rotations: r=2 pushes towards -x from just right of the cube (row 16, col 13)
  cmd = [sys.executable, "-m", "mjxsort.play", "--scene", str(f), "--actions", "2:16:13,0:2:2",
         "--out", str(out), "--env-heightmap-size", "32", "--env-ray-rows-per-chunk", "32",
         "--env-n-rotations", "4"]
  subprocess.run(cmd, check=True, cwd=ROOT, capture_output=True)
  steps = json.loads((out / "steps.json").read_text())["steps"]
  assert [s["reward"] for s in steps] == [2.0, -0.5]
  assert steps[0]["objects_sorted"] == 1 and not steps[0]["objects"][0]["active"]
  # slots for every scene of the file, as evaluate.py makes them (2 cubes, 1 cuboid), so that an
  # evaluation trace replays push for push
  assert [o["type"] for o in steps[0]["objects"]] == ["cube", "cube", "cuboid"]
  assert not steps[0]["objects"][1]["active"]
  assert (out / "step_001.png").stat().st_size > 1000
  r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)  # refuses to overwrite
  assert r.returncode != 0 and "exists" in r.stderr
  bad = cmd[:6] + ["9:0:0"] + cmd[7:]
  bad[bad.index(str(out))] = str(tmp_path / "o2")
  r = subprocess.run(bad, cwd=ROOT, capture_output=True, text=True)
  assert r.returncode != 0 and "rotation 9 out of range" in r.stderr


def test_heuristic_and_random_policies_on_tiny_protocol_subset():
  """The heuristic sorts far more objects than the random policy (tiny 32 x 32 map, 4 rotations;
  the full protocol is `python evaluate.py --policy heuristic`, figures in docs/PERFORMANCE.md).
  Measured here with the earlier straight-push heuristic: 2 of 6 scenes complete, 3.5 objects
  sorted per scene; random none. The bounds hold for both."""
  shipped = [s for s in scenes.load_scenes("protocol") if s.subset == "training"][:6]
  env = tiny_env(n_cubes=3, n_cuboids=3)
  # both policies in one program (one physics compile): the first copy of the scenes heuristic,
  # the second random
  n = 2 * len(shipped)
  specs = scenes.batch_specs(shipped + shipped, env.config)
  heuristic = np.arange(n) < len(shipped)

  @jax.jit
  def run(specs, key):
    states = jax.vmap(env.reset_to)(specs)
    def choose(st, k, h):
      return jnp.where(h, policies.heuristic_action(env, st, k), policies.random_action(env, st, k))
    def body(s, k):
      a = jax.vmap(choose)(s, jax.random.split(k, n), heuristic)
      nxt = jax.vmap(env.step)(s, a)
      done = s.terminal | s.truncated
      return jax.tree.map(lambda x, y: jnp.where(done.reshape((-1,) + (1,) * (x.ndim - 1)), x, y), s, nxt), None
    return jax.lax.scan(body, states, jax.random.split(key, 60))[0]
  final = run(specs, jax.random.PRNGKey(0))
  terminal, sorted_count = np.asarray(final.terminal), np.asarray(final.sorted_count)
  results = {name: (float(np.mean(terminal[rows])), float(np.mean(sorted_count[rows])))
             for name, rows in (("heuristic", heuristic), ("random", ~heuristic))}
  assert results["heuristic"][1] >= 2.5 and results["random"][1] <= 1.0, results
  assert results["heuristic"][0] > results["random"][0], results


def _heuristic_push(*objects):
  """The heuristic's first push on a tiny 4-rotation scene of one cube and one cuboid: rotation
  and the world x, y of the start pixel's centre (the heightmap convention, written out here)."""
  env = tiny_env(n_cubes=1, n_cuboids=1)
  state = jax.jit(env.reset_to)(jax.tree.map(lambda x: x[0], scenes.batch_specs([scenes.Scene("s", objects)], env.config)))
  assert np.asarray(state.active).all()
  action = np.asarray(jax.jit(lambda s: policies.heuristic_action(env, s, jax.random.PRNGKey(0)))(state))
  c = env.config
  return int(action[0]), c.pixel_size * (action[2] + 0.5) - c.half_size, c.pixel_size * (action[1] + 0.5) - c.half_size


def test_heuristic_sidesteps_a_blocked_object_towards_the_centre_line():
  """Hand-built: a cube in the wrong (right) region at y = 0.12 and a cuboid beside it at x = 0.08,
  so each blocks the other's goal push. The cuboid (nearer its goal) must be sidestepped, and
  towards the centre line (-y, rotation 3 of 4), not into the +y wall, where it would end 1 cm from
  the wall in a corner of the table (the failure in docs/RESULTS.md). Both sidesteps used to tie
  and the +y one won."""
  rotation, x, y = _heuristic_push(scenes.SceneObject("cube", 0.15, 0.12, 0.0),
                                   scenes.SceneObject("cuboid", 0.08, 0.12, 0.0))
  assert rotation == 3, rotation                      # -y: 3 * 90 degrees from +x
  assert abs(x - 0.08) < 0.04 and y > 0.14, (x, y)    # the finger starts on the cuboid's +y side


def test_heuristic_sidesteps_away_from_the_object_that_blocks_the_goal_push():
  """Hand-built, below the centre line: a cuboid at (0, -0.06) whose +x push is blocked by a cube
  at (0.07, -0.04), 2 cm to its +y side. Stepping towards the centre line (+y) would put it back
  in the cube's lane; the heuristic must step it away (-y, rotation 3 of 4)."""
  rotation, x, y = _heuristic_push(scenes.SceneObject("cube", 0.07, -0.04, 0.0),
                                   scenes.SceneObject("cuboid", 0.0, -0.06, 0.0))
  assert rotation == 3, rotation
  assert abs(x) < 0.04 and y > -0.04, (x, y)        # the finger starts on the cuboid's +y side


def test_heuristic_retries_a_different_push_after_each_push_without_change():
  """After k pushes without change the scene is the one just pushed, so a repeat is useless: on one
  scene, the actions at no-change counts 0, 1 and 2 must be three different pushes, and the first
  the goal push of the object nearest to its goal (the cuboid at x = 0.07, +x: rotation 0)."""
  env = tiny_env(n_cubes=1, n_cuboids=1)
  objects = [scenes.SceneObject("cube", -0.05, 0.08, 0.0), scenes.SceneObject("cuboid", 0.07, -0.05, 0.0)]
  state = jax.jit(env.reset_to)(jax.tree.map(lambda x: x[0], scenes.batch_specs([scenes.Scene("s", objects)], env.config)))
  act = jax.jit(lambda s, n: policies.heuristic_action(env, s.replace(no_change_count=n), jax.random.PRNGKey(0)))
  actions = [tuple(int(v) for v in act(state, jnp.int32(n))) for n in range(3)]
  assert len(set(actions)) == 3, actions
  assert actions[0][0] == 0, actions


def test_protocol_cli_defaults_to_the_shipped_file_of_its_counts():
  # 1 + 1 defaults to protocol-2.json (present, so refused without --force), never protocol.json
  thesis_file = os.path.join(ROOT, "mjxsort", "data", "protocol.json")
  with open(thesis_file, "rb") as f:
    thesis = f.read()
  r = subprocess.run([sys.executable, "-m", "mjxsort.scenes", "--cubes", "1", "--cuboids", "1"], cwd=ROOT,
                     capture_output=True, text=True)
  assert r.returncode != 0 and "protocol-2.json" in r.stderr
  r = subprocess.run([sys.executable, "-m", "mjxsort.scenes", "--cubes", "2"], cwd=ROOT, capture_output=True,
                     text=True)
  assert r.returncode != 0 and "--out is needed" in r.stderr
  with open(thesis_file, "rb") as f:
    assert f.read() == thesis
