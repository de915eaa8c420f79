"""Thesis metrics, the evaluate.py CLI with reference policies, adaptation, batching, errors."""

import hashlib
import json
import os
import re
import subprocess
import sys

import jax
import numpy as np
import pytest

from mjxsort import evaluation as ev, presets, scenes as sc
from mjxsort.env.sorting_env import SceneSpec
from mjxsort.evaluation import EvalConfig
from mjxsort.training import RunConfig
from small_run import SMALL_FLAGS, SMALL_RUN_PROGRAMS

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY_ENV_FLAGS = ["--env-heightmap-size", "32", "--env-n-rotations", "4", "--env-timestep", "0.01",
                  "--env-descend-steps", "3", "--env-push-steps", "20", "--env-lift-steps", "3",
                  "--env-settle-steps", "8", "--env-reset-settle-steps", "40"]


def test_metrics_from_hand_made_traces():
  episodes = [dict(completed=True, sorted=6, pushes=20, changes=19),
              dict(completed=True, sorted=6, pushes=30, changes=27),
              dict(completed=False, sorted=4, pushes=66, changes=50),
              dict(completed=False, sorted=5, pushes=8, changes=2)]
  m = ev.compute_metrics(episodes)
  assert m["complete_pct"] == 50.0
  assert m["gmax_mean"] == pytest.approx(5.25)
  assert m["gmax_std"] == pytest.approx(np.sqrt((0.75 ** 2 * 2 + 1.25 ** 2 + 0.25 ** 2) / 4))
  assert m["change_pct"] == pytest.approx(100 * 98 / 124)
  assert m["na_mean"] == 25.0 and m["na_std"] == 5.0  # completed scenes only
  none = ev.compute_metrics([dict(completed=False, sorted=0, pushes=6, changes=0)])
  assert none["na_mean"] is None and none["complete_pct"] == 0.0


def test_sorted_by_kind_from_hand_made_traces():
  # slots: cube, cube, cuboid; scene 0 starts with all three and ends with cube 1 and the cuboid
  # left, scene 1 starts without cube 1 and ends empty
  traces = dict(valid=np.ones((2, 3), bool), reward=np.zeros((2, 3)), terminal=np.array([False, True]),
                truncated=np.array([True, False]), stuck=np.array([True, False]), sorted=np.array([1, 2]),
                changed=np.ones((2, 3), bool), action=np.zeros((2, 3, 3), int), q=np.zeros((2, 3)),
                initial_active=np.array([[1, 1, 1], [1, 0, 1]], bool),
                final_active=np.array([[0, 1, 1], [0, 0, 0]], bool))
  scene_list = [sc.Scene(f"s{i}", [], "training") for i in range(2)]
  records = ev.episode_records(scene_list, traces, 0.99, object_types=np.array([0, 0, 1]))
  assert [(r["cubes"], r["cuboids"], r["sorted_cubes"], r["sorted_cuboids"]) for r in records] == [
      (2, 1, 1, 0), (1, 1, 1, 1)]
  assert ev.sorted_by_kind(records) == dict(cubes=dict(sorted=2, present=3), cuboids=dict(sorted=1, present=2))
  assert ev.sorted_by_kind(ev.episode_records(scene_list, traces, 0.99)) is None  # no kinds given


def test_completion_interval_is_wilsons():
  # published: 0 of 10 -> 0-27.75 %; by hand from the formula: 38 of 40 -> 83.50-98.62 %
  assert ev.wilson_interval_pct(0, 10) == pytest.approx([0.0, 27.75], abs=0.01)
  assert ev.wilson_interval_pct(38, 40) == pytest.approx([83.50, 98.62], abs=0.01)
  assert ev.wilson_interval_pct(10, 10)[1] == pytest.approx(100.0)
  z = 1.959964
  for k, n in ((3, 40), (20, 40), (31, 40), (7, 9)):
    lo, hi = (b / 100 for b in ev.wilson_interval_pct(k, n))
    for p in (lo, hi):  # the bounds are the rates whose score test is exactly at z
      assert (k / n - p) ** 2 == pytest.approx(z * z * p * (1 - p) / n, rel=1e-9)
    assert lo < k / n < hi
  m = ev.compute_metrics([dict(completed=c, sorted=1, pushes=3, changes=1) for c in [True] * 38 + [False] * 2])
  assert m["complete_ci95"] == pytest.approx([83.50, 98.62], abs=0.01)
  for bad in ((1, 0), (-1, 4), (5, 4)):
    with pytest.raises(ValueError, match="successes"):
      ev.wilson_interval_pct(*bad)


def test_replays_jitter_each_active_object_by_the_stated_spread():
  n_scenes, n_objects = 4000, 6
  rng = np.random.default_rng(0)
  pos = rng.uniform(-0.1, 0.1, (n_scenes, n_objects, 3)).astype(np.float32)
  pos[..., 2] = np.nan  # resting on the table
  active = rng.random((n_scenes, n_objects)) < 0.7
  specs = SceneSpec(pos=pos, yaw=rng.uniform(0, 6, (n_scenes, n_objects)).astype(np.float32), active=active)
  assert ev.jittered_specs(specs, 0, 0.1) is specs
  one = ev.jittered_specs(specs, 1, 0.1)
  dx = (np.asarray(one.pos) - pos)[..., :2]
  dyaw = np.asarray(one.yaw) - np.asarray(specs.yaw)
  # N(0, 0.1 mm) in x and y, N(0, 0.1 / 20 rad) in yaw, for the active objects only
  assert np.std(dx[active]) == pytest.approx(1e-4, rel=0.03) and abs(np.mean(dx[active])) < 3e-6
  assert np.std(dyaw[active]) == pytest.approx(0.005, rel=0.03)
  assert np.all(dx[~active] == 0) and np.all(dyaw[~active] == 0)
  assert np.all(np.isnan(np.asarray(one.pos)[..., 2])) and np.array_equal(np.asarray(one.active), active)
  np.testing.assert_array_equal(ev.jittered_specs(specs, 1, 0.1).pos, one.pos)  # a draw per (seed, replay)
  assert not np.allclose(ev.jittered_specs(specs, 2, 0.1).pos[active], one.pos[active])
  assert not np.allclose(ev.jittered_specs(specs, 1, 0.1, seed=1).pos[active], one.pos[active])
  for bad in (dict(replays=0), dict(replays=2, replay_jitter_mm=0.0), dict(replay_jitter_mm=-1.0)):
    with pytest.raises(ValueError, match="replay"):
      EvalConfig(**bad)


def test_compare_pairs_two_evaluations_scene_by_scene(tmp_path):
  from mjxsort import evaluate_cli

  def write(name, completed):
    d = tmp_path / name
    d.mkdir()
    traces = [dict(scene=f"s{i}", completed=c, sorted=6 if c else 4, pushes=10 + i) for i, c in enumerate(completed)]
    (d / "traces.json").write_text(json.dumps(traces))
    (d / "results.json").write_text(json.dumps(ev.compute_metrics(
        [dict(t, changes=t["pushes"]) for t in traces])))
    return str(d)

  a = write("cpu", [True, True, False, True])
  b = write("gpu", [True, False, False, False])
  text = evaluate_cli.compare([a, b])
  assert "| cpu |" in text and "75.0" in text and "25.0" in text
  assert "1 of 4 completed in every evaluation, 1 in none, 2 in some" in text
  assert "| s1 | *6 / 11 | 4 / 11 |" in text and "| s3 | *6 / 13 | 4 / 13 |" in text
  assert "| s0 |" not in text and "| s2 |" not in text
  other = write("other-scenes", [True, True, True])  # a different scene set: nothing to pair
  assert "Per scene" not in evaluate_cli.compare([a, other])


def test_pictures_skip_an_episode_that_was_complete_before_the_first_push(tmp_path):
  """A scene whose objects all start in their own goal regions ends at once: no strip for it,
  the other pictures are drawn."""
  from types import SimpleNamespace
  from mjxsort import evaluate_cli
  cfg = presets.tiny().env
  n = cfg.heightmap_size
  records = [dict(scene="done", actions=[], predicted_q=[], true_return=[]),
             dict(scene="one", actions=[[1, 3, 4]], predicted_q=[1.0], true_return=[2.0])]
  traces = dict(frames=np.zeros((2, 1, n, n), np.float32))
  evaluate_cli._pictures(str(tmp_path), SimpleNamespace(config=cfg), None, records, traces, 2)
  assert not (tmp_path / "strip_00.png").exists()
  assert (tmp_path / "strip_01.png").exists() and (tmp_path / "action_heatmap.png").exists()


def test_discounted_return_by_hand():
  np.testing.assert_allclose(ev.discounted_returns(np.array([-0.5, 2.0, 12.0]), 0.5),
                             [-0.5 + 0.5 * 2 + 0.25 * 12, 2 + 0.5 * 12, 12])


def _tiny_protocol(tmp_path, n=4, objects=slice(0, 3)):
  """The first n training-like protocol scenes, cut down to a few objects (2 cubes, 1 cuboid)."""
  scenes = [s for s in sc.load_scenes("protocol") if s.subset == "training"][:n]
  doc = sc.scenes_to_doc([sc.Scene(s.name, (s.objects[:2] + s.objects[3:4])[objects], s.subset)
                          for s in scenes])
  path = tmp_path / "tiny.json"
  path.write_text(json.dumps(doc))
  return path


def _evaluate(args):
  return subprocess.run([sys.executable, "evaluate.py", *args], cwd=ROOT, capture_output=True, text=True)


def _evaluate_here(capsys, args):
  """evaluate.py's main in this process, so that it runs the programs this process has compiled
  already: (exit code, stderr). (The script itself runs in the test below.)"""
  from mjxsort import evaluate_cli
  capsys.readouterr()
  code = evaluate_cli.main(args)
  return code, capsys.readouterr().err


def test_heuristic_completes_and_random_does_not_through_cli(tmp_path):
  scenes = _tiny_protocol(tmp_path)
  results = {}
  for policy in ("heuristic", "random"):
    out = tmp_path / policy
    video = ["--video"] if policy == "heuristic" else []
    r = _evaluate(["--policy", policy, "--scenes", str(scenes), "--out", str(out), *TINY_ENV_FLAGS, *video])
    assert r.returncode == 0, r.stderr
    # announced before the silent batch: 4 scenes of 3 objects, 60 + 20 x 3 pushes at most
    assert f"evaluating {policy} on {scenes}: 4 scenes, at most 120 pushes each, on cpu" in r.stderr
    results[policy] = json.loads((out / "results.json").read_text())
    assert (results[policy]["machine"]["backend"], results[policy]["machine"]["masked_solver"]) == ("cpu", False)
    assert "| Complete %" in (out / "results.md").read_text()
    for picture in ("action_heatmap.png", "orientations.png", "q_values_00.png", "strip_00.png"):
      assert (out / picture).stat().st_size > 1000
  _check_video(tmp_path / "heuristic")
  assert results["heuristic"]["complete_pct"] >= 75, results["heuristic"]
  assert results["random"]["complete_pct"] <= 25, results["random"]
  # how each episode ended, told apart by its rewards (a push that changes nothing and sorts
  # nothing earns the negative no-change reward alone): more than 5 such pushes at the end of an
  # uncompleted episode is the no-change rule, fewer the push limit
  for policy in ("heuristic", "random"):
    records = json.loads((tmp_path / policy / "traces.json").read_text())
    for e in records:
      trailing = next((k for k, r in enumerate(reversed(e["rewards"])) if r >= 0), len(e["rewards"]))
      expected = "goal" if e["completed"] else "no_change" if trailing > 5 else "push_limit"
      assert e["ended_by"] == expected, (policy, e["scene"], e["rewards"])
    ended = results[policy]["ended_by"]
    assert ended == {r: sum(e["ended_by"] == r for e in records) for r in ("goal", "no_change", "push_limit")}
    assert sum(ended.values()) == 4
  assert any(e["ended_by"] != "goal" for e in json.loads((tmp_path / "random" / "traces.json").read_text()))
  # per kind: the scene file's cubes and cuboids outside their own goal (x < -0.1 m is the left,
  # cubes', x > 0.1 m the right, cuboids'; those inside leave at reset: the file's 2 + 1 become
  # 1 + 0, 1 + 1, 2 + 1, 2 + 1), and the sorted ones adding up to the env's own count of objects
  # pushed into their goal (a completed scene: all of each kind)
  edge = 0.4 / 2 - 0.1
  in_play = {d["name"]: (sum(o["type"] == "cube" and o["x"] >= -edge for o in d["objects"]),
                         sum(o["type"] == "cuboid" and o["x"] <= edge for o in d["objects"]))
             for d in json.loads(scenes.read_text())["scenes"]}
  assert list(in_play.values()) == [(1, 0), (1, 1), (2, 1), (2, 1)]
  for policy in ("heuristic", "random"):
    records = json.loads((tmp_path / policy / "traces.json").read_text())
    for e in records:
      assert (e["cubes"], e["cuboids"]) == in_play[e["scene"]], e["scene"]
      assert e["sorted_cubes"] + e["sorted_cuboids"] == e["sorted"], e
      if e["completed"]:
        assert (e["sorted_cubes"], e["sorted_cuboids"]) == in_play[e["scene"]], e
    kinds = results[policy]["sorted_by_kind"]
    assert kinds == {k: dict(sorted=sum(e[f"sorted_{k}"] for e in records),
                             present=sum(n[i] for n in in_play.values()))
                     for i, k in enumerate(("cubes", "cuboids"))}
    assert f"Sorted: cubes {kinds['cubes']['sorted']} of 6" in (tmp_path / policy / "results.md").read_text()
  for key in ("complete_pct", "gmax_mean", "gmax_std", "change_pct", "na_mean", "na_std",
              "per_subset", "n_scenes", "config"):
    assert key in results["heuristic"]
  r = _evaluate(["--compare", str(tmp_path / "heuristic"), str(tmp_path / "random")])
  assert r.returncode == 0 and "heuristic" in r.stdout and "random" in r.stdout
  # two of the scenes with a jittered replay each: the batch of 4 as above, the same program;
  # replay 0 is the scenes as given, episode for episode the run above
  (tmp_path / "half").mkdir()
  half = _tiny_protocol(tmp_path / "half", n=2)
  r = _evaluate(["--policy", "heuristic", "--scenes", str(half), "--out", str(tmp_path / "replayed"),
                 "--replays", "2", *TINY_ENV_FLAGS, "--plot-episodes", "0"])
  assert r.returncode == 0, r.stderr
  assert "2 scenes x 2 replays" in r.stderr
  replayed = json.loads((tmp_path / "replayed" / "results.json").read_text())
  whole = json.loads((tmp_path / "heuristic" / "traces.json").read_text())[:2]
  assert json.loads((tmp_path / "replayed" / "traces.json").read_text()) == whole
  replays = replayed["replays"]
  assert replays["jitter_mm"] == 0.1 and len(replays["per_replay"]) == 2
  assert replays["per_replay"][0]["complete_pct"] == replayed["complete_pct"]
  assert replays["over_replays"]["complete_pct"]["mean"] == pytest.approx(
      np.mean([m["complete_pct"] for m in replays["per_replay"]]))
  other = json.loads((tmp_path / "replayed" / "replay_traces.json").read_text())
  assert len(other) == 1 and [e["scene"] for e in other[0]] == [e["scene"] for e in whole]
  # where the time went: compiling (said as soon as it ends), then every episode's pushes
  timing = replayed["timing"]
  assert (timing["episodes"], timing["pushes"]) == (4, sum(e["pushes"] for e in whole + other[0]))
  assert timing["compile_s"] >= 0 and timing["run_s"] >= 0
  # progress on stderr, after the announcement, as train.py's; the results on stdout
  assert (r.stderr.index("2 scenes x 2 replays") < r.stderr.index("compiled in ")
          < r.stderr.index(f"ran 4 episodes ({timing['pushes']} pushes) in "))
  assert re.search(r"Not completed: \d of 2: .*; over all 2 replays \d of 4: \d after more than 5 pushes", r.stdout)
  assert "Over 2 replays" in (tmp_path / "replayed" / "results.md").read_text()
  r = _evaluate(["--policy", "heuristic", "--scenes", str(scenes), "--out", str(tmp_path / "heuristic"),
                 *TINY_ENV_FLAGS])
  assert r.returncode == 2 and "exists" in r.stderr  # nothing is overwritten without --force


def _gl_available() -> bool:
  probe = ("import mujoco; m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom size=\".1\"/>"
           "</worldbody></mujoco>'); r = mujoco.Renderer(m, 8, 8); r.close()")
  env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
  return subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True).returncode == 0


def _check_video(out):
  """With an OpenGL backend: an animated GIF of the first episode, one frame per push; without
  one: a warning and no GIF, and the evaluation still succeeds."""
  if not _gl_available():
    assert not list(out.glob("*.gif"))
    return
  from PIL import Image
  frames = []
  for i, episode in enumerate(json.loads((out / "traces.json").read_text())):
    with Image.open(out / f"episode_{i:02d}.gif") as im:
      frames.append(im.n_frames)
      im.seek(im.n_frames - 1)
      assert np.asarray(im.convert("RGB")).std() > 5  # a rendered scene, not a blank frame
    # the scene before each push; the GIF encoder merges identical frames (no-change pushes)
    assert 1 <= frames[-1] <= len(episode["actions"]), (i, frames)
  assert max(frames) > 1, frames


def _backend_compiles(call):
  """(call(), the number of programs XLA compiled meanwhile), from JAX's compile events."""
  events = []
  listener = lambda name, seconds, **kw: events.append(name)  # noqa: E731
  jax.monitoring.register_event_duration_secs_listener(listener)
  try:
    result = call()
  finally:
    jax.monitoring.unregister_event_duration_listener(listener)
  return result, events.count("/jax/core/compile/backend_compile_duration")


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
  out = tmp_path_factory.mktemp("ckpt") / "run"
  # the training tests' flags: one set of compiled programs for both files (tests/small_run.py)
  r = subprocess.run([sys.executable, "train.py", *SMALL_FLAGS, "--iterations", "20", "--out-dir", str(out)],
                     cwd=ROOT, capture_output=True, text=True)
  assert r.returncode == 0, r.stderr
  return out


@SMALL_RUN_PROGRAMS
def test_adaptation_changes_scene_weights_not_the_checkpoint(tmp_path, tiny_checkpoint, capsys):
  digest = hashlib.sha256((tiny_checkpoint / "policy.npz").read_bytes()).hexdigest()
  run, q, mask = ev.load_run(str(tiny_checkpoint))
  scene_list = [sc.Scene(f"s{i}", (sc.SceneObject("cube", 0.02 * i, 0.05), sc.SceneObject("cuboid", 0.0, -0.05, 0.5)))
                for i in range(2)]  # nothing starts inside its goal region
  env = ev.env_for_scenes(run.env, scene_list)
  specs = sc.batch_specs(scene_list, env.config)
  # on a CPU an adapting evaluation steps one scene at a time (the tests run on a CPU)
  assert ev.scenes_at_once(EvalConfig(adapt=True), "checkpoint", 2) == 1
  assert ev.scenes_at_once(EvalConfig(adapt=False), "checkpoint", 2) == 2
  assert ev.scene_batch(EvalConfig(scenes_at_once=5), "heuristic", 3) == (1, 3)
  adapted = ev.run_episodes(env, specs, "checkpoint", EvalConfig(adapt=True), run, q, mask)
  frozen = ev.run_episodes(env, specs, "checkpoint", EvalConfig(adapt=False), run, q, mask)
  assert np.all(adapted["adapt_delta"] > 0)
  # both in one batch: every scene in its own place, so its first push is the one it makes alone;
  # later pushes may part after a float flip (padding a batch: tests/test_sharding.py)
  pairs = ev.run_episodes(env, specs, "checkpoint", EvalConfig(adapt=True, scenes_at_once=2), run, q, mask)
  assert pairs["valid"].shape == adapted["valid"].shape
  np.testing.assert_array_equal(pairs["action"][:, 0], adapted["action"][:, 0])
  np.testing.assert_allclose(pairs["q"][:, 0], adapted["q"][:, 0], rtol=1e-4, atol=1e-5)
  assert np.all(pairs["adapt_delta"] > 0)
  # ten times the step size (the thesis' 1e-4 is the default), the same compiled program
  larger, compiles = _backend_compiles(lambda: ev.run_episodes(
      env, specs, "checkpoint", EvalConfig(adapt=True, adapt_learning_rate=1e-3), run, q, mask))
  assert np.all(larger["adapt_delta"] > 3 * adapted["adapt_delta"]), (larger["adapt_delta"], adapted["adapt_delta"])
  assert compiles == 0
  # (the count sees a compile: a small new program, too quick for the persistent cache to keep)
  assert _backend_compiles(lambda: jax.jit(lambda x: x * 3 + 1).lower(1.0).compile())[1] == 1
  assert np.all(frozen["adapt_delta"] == 0)
  assert hashlib.sha256((tiny_checkpoint / "policy.npz").read_bytes()).hexdigest() == digest
  # and through the CLI, both steps as a sweep in one process: each the pushes of its own run above
  scene_file = tmp_path / "two.json"
  scene_file.write_text(json.dumps(sc.scenes_to_doc(scene_list)))
  out = tmp_path / "e"
  code, err = _evaluate_here(capsys, ["--policy", str(tiny_checkpoint), "--scenes", str(scene_file),
                                      "--out", str(out), "--adapt-lr-sweep", "1e-4", "1e-3"])
  assert code == 0, err
  assert "test step: training 0.0001, 1 scene at a time" in err
  for lr, direct in ((1e-4, adapted), (1e-3, larger)):
    step_dir = out / f"adapt-lr-{lr:g}"
    assert json.loads((step_dir / "results.json").read_text())["eval"]["adapt_learning_rate"] == lr
    for i, record in enumerate(json.loads((step_dir / "traces.json").read_text())):
      n = int(direct["valid"][i].sum())
      assert record["actions"] == direct["action"][i][:n].tolist(), (lr, i)
  sweep = json.loads((out / "results.json").read_text())["sweep"]
  assert [row["adapt_learning_rate"] for row in sweep] == [1e-4, 1e-3]
  assert "| 0.001 |" in (out / "results.md").read_text()
  assert hashlib.sha256((tiny_checkpoint / "policy.npz").read_bytes()).hexdigest() == digest


@SMALL_RUN_PROGRAMS
def test_step_sweep_flags_are_checked(tmp_path, tiny_checkpoint, capsys):
  from mjxsort import evaluate_cli
  base = ["--policy", str(tiny_checkpoint), "--out", str(tmp_path / "e")]
  for extra, message in (
      (["--adapt-lr-sweep", "1e-4", "--adapt-lr", "1e-3"], "either --adapt-lr or --adapt-lr-sweep"),
      (["--adapt-lr-sweep", "1e-4", "--no-adapt"], "cannot go with --no-adapt"),
      (["--adapt-lr-sweep", "1e-3", "0"], "every step must be positive"),
      (["--adapt-lr-sweep", "1e-3", "1e-3"], "values repeat")):
    assert evaluate_cli.main([*base, *extra]) == 2, extra
    assert message in capsys.readouterr().err, extra
  assert evaluate_cli.main(["--policy", "heuristic", "--adapt-lr-sweep", "1e-4", "--out", str(tmp_path / "h")]) == 2
  assert "do not adapt" in capsys.readouterr().err
  for extra, message in (
      (["--mask-threshold-sweep", "0.3", "--mask-threshold", "0.5"], "either --mask-threshold or --mask-threshold-sweep"),
      (["--mask-threshold-sweep", "0.3", "1"], "every threshold must be in [0, 1)"),
      (["--mask-threshold-sweep", "0.3", "--adapt-lr-sweep", "1e-4"], "one sweep at a time"),
      (["--mask-threshold", "-0.1"], "mask_threshold must be in [0, 1)")):
    assert evaluate_cli.main([*base, *extra]) == 2, extra
    assert message in capsys.readouterr().err, extra
  assert evaluate_cli.main(["--policy", "random", "--mask-threshold", "0.3", "--out", str(tmp_path / "h")]) == 2
  assert "have no mask net" in capsys.readouterr().err
  unmasked = tmp_path / "unmasked"  # the same weights, a run trained without the mask net
  unmasked.mkdir()
  cfg = json.loads((tiny_checkpoint / "config.json").read_text())
  cfg["agent"]["use_mask"] = False
  (unmasked / "config.json").write_text(json.dumps(cfg))
  (unmasked / "policy.npz").write_bytes((tiny_checkpoint / "policy.npz").read_bytes())
  assert evaluate_cli.main(["--policy", str(unmasked), "--mask-threshold", "0.3", "--out", str(tmp_path / "u")]) == 2
  assert "trained without a mask net" in capsys.readouterr().err
  assert not (tmp_path / "u").exists()
  assert not (tmp_path / "e").exists() and not (tmp_path / "h").exists()


def test_batch_gives_same_results_as_one_by_one(tmp_path):
  scene_list = sc.load_scenes(_tiny_protocol(tmp_path, 3))
  base = presets.tiny().env
  env = ev.env_for_scenes(base, scene_list)
  specs = sc.batch_specs(scene_list, env.config)
  cfg = EvalConfig()
  batch = ev.run_episodes(env, specs, "heuristic", cfg)
  flipped = 0
  for i in range(3):
    one = ev.run_episodes(env, jax.tree.map(lambda x: x[i:i + 1], specs), "heuristic", cfg, scene_ids=[i])
    # A batch of 3 and a batch of 1 compile to different float code: the heuristic's start pixel
    # (a floor of a computed position, e.g. an object's x for a sidestep) may flip by one pixel
    # when it lies on a pixel edge, and an object that ends a push on a goal line may be sorted in
    # one and not the other (with 24 physics steps per push, starts 0.1 mm apart end up to 6 mm
    # apart). After such a flip the episodes may part (on one 2-core machine two of the three
    # did); up to it everything must be the same, and without one, the whole episode. Every
    # scene's first push must be the same: a scene mixed up with another in the batch would not be.
    valid = batch["valid"][i] & one["valid"][0]  # after its end a scene's "actions" are not part of it
    diff = np.abs(one["action"][0] - batch["action"][i]) * valid[:, None]
    parts = diff.any(axis=1) | ((one["reward"][0] != batch["reward"][i]) & valid)
    same_end = (int(one["steps"][0]) == int(batch["steps"][i])
                and bool(one["terminal"][0]) == bool(batch["terminal"][i]))
    if not parts.any() and same_end:
      assert int(one["sorted"][0]) == int(batch["sorted"][i])
      np.testing.assert_array_equal(one["valid"][0], batch["valid"][i])
      np.testing.assert_array_equal(one["reward"][0], batch["reward"][i])
    else:
      flipped += 1
      first = int(np.argmax(parts)) if parts.any() else int(min(one["steps"][0], batch["steps"][i]))
      if parts.any() and diff[first].any():  # a pixel flip: same orientation, one pixel apart
        assert diff[first, 0] == 0 and diff[first].max() == 1, (first, diff[first])
      np.testing.assert_array_equal(one["reward"][0][:first], batch["reward"][i][:first])
      np.testing.assert_array_equal(one["action"][0][:first], batch["action"][i][:first])
    np.testing.assert_array_equal(one["action"][0][0], batch["action"][i][0])
  assert flipped < 3, flipped  # not every scene
  # every scene's trace spans the step limit: its pushes (the env's own count), then nothing
  limit = ev.max_episode_steps(env.config, env.config.n_objects)
  assert batch["valid"].shape == (3, limit) and batch["qpos"].shape[:2] == (3, limit)
  for i in range(3):
    pushes = int(batch["steps"][i])
    np.testing.assert_array_equal(batch["valid"][i], np.arange(limit) < pushes)
    assert not batch["reward"][i][pushes:].any() and not batch["changed"][i][pushes:].any()


@SMALL_RUN_PROGRAMS
def test_evaluate_errors(tmp_path, tiny_checkpoint):
  r = _evaluate(["--policy", str(tmp_path / "missing")])
  assert r.returncode == 2 and "does not exist" in r.stderr
  bad_scenes = tmp_path / "bad.json"
  bad_scenes.write_text('{"format": "mjxsort-scenes/1", "scenes": [{"name": "x", "objects": [{"type": "ball", "x": 0, "y": 0}]}]}')
  r = _evaluate(["--policy", "heuristic", "--scenes", str(bad_scenes), "--out", str(tmp_path / "o")])
  assert r.returncode == 2 and "scene 'x'" in r.stderr and "type" in r.stderr
  # a checkpoint whose config no longer matches its weights (other rotation count)
  broken = tmp_path / "broken"
  broken.mkdir()
  cfg = json.loads((tiny_checkpoint / "config.json").read_text())
  cfg["env"]["n_rotations"] = 8
  (broken / "config.json").write_text(json.dumps(cfg))
  (broken / "policy.npz").write_bytes((tiny_checkpoint / "policy.npz").read_bytes())
  r = _evaluate(["--policy", str(broken), "--out", str(tmp_path / "o2")])
  assert r.returncode == 2 and "shape" in r.stderr
  # an environment flag with a run directory would be ignored (its config.json decides): refused
  r = _evaluate(["--policy", str(tiny_checkpoint), "--out", str(tmp_path / "o3"),
                 "--env-solver-without-control-flow", "--env-heightmap-size", "32"])
  assert r.returncode == 2 and "--env-solver-without-control-flow, --env-heightmap-size" in r.stderr
  assert "config.json" in r.stderr and not (tmp_path / "o3").exists()


@SMALL_RUN_PROGRAMS
def test_a_run_of_several_seeds_is_evaluated_seed_by_seed_with_mean_and_std(tmp_path, tiny_checkpoint, capsys):
  run = tmp_path / "seeds"
  config = json.loads((tiny_checkpoint / "config.json").read_text())
  for seed in (5, 6):
    d = run / f"seed{seed}"
    d.mkdir(parents=True)
    config["train"].update(seed=seed, n_seeds=1)
    (d / "config.json").write_text(json.dumps(config))
    with np.load(tiny_checkpoint / "policy.npz") as f:
      params = {k: f[k] for k in f.files}
    if seed == 6:  # another policy: Q-maps that prefer other pushes
      params = {k: -v if k.startswith("q/") and "head" in k else v for k, v in params.items()}
    np.savez(d / "policy.npz", **params)
  config["train"].update(seed=5, n_seeds=2)
  (run / "config.json").write_text(json.dumps(config))
  # the scenes of the adaptation test above, without adaptation: its compiled "frozen" program
  scene_list = [sc.Scene(f"s{i}", (sc.SceneObject("cube", 0.02 * i, 0.05), sc.SceneObject("cuboid", 0.0, -0.05, 0.5)))
                for i in range(2)]
  scenes = tmp_path / "two.json"
  scenes.write_text(json.dumps(sc.scenes_to_doc(scene_list)))
  code, err = _evaluate_here(capsys, ["--policy", str(run), "--scenes", str(scenes), "--no-adapt"])
  assert code == 0, err
  out = run / "eval"
  per_seed = [json.loads((out / f"seed{s}" / "results.json").read_text()) for s in (5, 6)]
  summary = json.loads((out / "results.json").read_text())["over_seeds"]
  for k in ("complete_pct", "gmax_mean", "change_pct"):
    values = [p[k] for p in per_seed]
    assert summary[k]["mean"] == pytest.approx(np.mean(values)), k
    assert summary[k]["std"] == pytest.approx(np.std(values)), k
  text = (out / "results.md").read_text()
  assert "seed5" in text and "seed6" in text and "Over 2 seeds" in text
  # the same seeds as separate runs (one train.py process each): the same per-seed results
  seeds = [str(run / "seed5"), str(run / "seed6")]
  code, err = _evaluate_here(capsys, ["--policy", *seeds, "--scenes", str(scenes), "--no-adapt",
                                      "--out", str(tmp_path / "sep")])
  assert code == 0, err
  separate = json.loads((tmp_path / "sep" / "results.json").read_text())
  assert separate["per_seed"] == json.loads((out / "results.json").read_text())["per_seed"]
  # one scene and a jittered replay of it per seed (a batch of 2, the program above): each seed's
  # replay mean, then mean and std over the seeds
  one = tmp_path / "one.json"
  one.write_text(json.dumps(sc.scenes_to_doc(scene_list[:1])))
  code, err = _evaluate_here(capsys, ["--policy", *seeds, "--scenes", str(one), "--no-adapt", "--replays", "2",
                                      "--out", str(tmp_path / "rep")])
  assert code == 0, err
  rep = json.loads((tmp_path / "rep" / "results.json").read_text())
  means = [json.loads((tmp_path / "rep" / f"seed{s}" / "results.json").read_text())["replays"]["over_replays"]
           ["gmax_mean"]["mean"] for s in (5, 6)]
  assert rep["over_seeds_of_replay_means"]["gmax_mean"]["mean"] == pytest.approx(np.mean(means))
  assert rep["over_seeds_of_replay_means"]["gmax_mean"]["std"] == pytest.approx(np.std(means))
  assert "replays" in (tmp_path / "rep" / "results.md").read_text()
  r = _evaluate(["--policy", *seeds, "--scenes", str(scenes)])
  assert r.returncode == 2 and "several --policy run directories need --out" in r.stderr
  r = _evaluate(["--policy", seeds[0], "heuristic", "--out", str(tmp_path / "mixed")])
  assert r.returncode == 2 and "must all be run directories" in r.stderr
  # --select-on: each seed on the held-out pair above, then only the chosen one on two other
  # scenes of the same sizes (both the program above)
  from mjxsort.evaluate_cli import METRICS
  other = tmp_path / "other.json"
  other.write_text(json.dumps(sc.scenes_to_doc([
      sc.Scene(f"t{i}", (sc.SceneObject("cube", -0.03 - 0.02 * i, -0.05, 0.3), sc.SceneObject("cuboid", 0.02, 0.06, 1.0)))
      for i in range(2)])))
  sel = tmp_path / "sel"
  code, err = _evaluate_here(capsys, ["--policy", *seeds, "--select-on", str(scenes), "--scenes", str(other),
                                      "--no-adapt", "--out", str(sel)])
  assert code == 0, err
  assert sorted(p.name for p in sel.iterdir()) == ["chosen", "results.md", "select-on-two", "selection.json"]
  candidates = [json.loads((sel / "select-on-two" / f"seed{s}" / "results.json").read_text()) for s in (5, 6)]
  for c, s in zip(candidates, (5, 6)):  # the held-out scenes' figures: those of the evaluation above
    assert c["scenes"] == str(scenes)
    assert {k: c[k] for k in METRICS} == {k: separate["per_seed"][f"seed{s}"][k] for k in METRICS}
  # the rule written out: completion, then G_max, then fewer pushes, then the first given
  first = min(range(2), key=lambda i: (-candidates[i]["complete_pct"], -candidates[i]["gmax_mean"],
                                       candidates[i]["na_mean"] if candidates[i]["na_mean"] is not None else 1e9, i))
  selection = json.loads((sel / "selection.json").read_text())
  assert selection["chosen"] == seeds[first] and selection["select_on"] == str(scenes)
  chosen = json.loads((sel / "chosen" / "results.json").read_text())
  assert (chosen["policy"], chosen["scenes"], chosen["n_scenes"]) == (seeds[first], str(other), 2)
  assert f"seed{5 + first}** |" in (sel / "results.md").read_text()
  # refused before anything runs or is written
  for flags, message in (([seeds[0], "--select-on", str(scenes)], "give two or more"),
                         ([*seeds, "--select-on", str(other)], "names the scenes of --scenes"),
                         ([*seeds, "--select-on", str(scenes), "--adapt-lr-sweep", "1e-4", "3e-4"], "not both"),
                         ([*seeds, "--select-on", str(tmp_path / "none.json")], "does not exist")):
    code, err = _evaluate_here(capsys, ["--policy", *flags, "--scenes", str(other), "--out", str(tmp_path / "x")])
    assert code == 2 and message in err, (flags, err)
    assert not (tmp_path / "x").exists()


def test_several_runs_are_called_seeds_only_where_the_seed_alone_differs():
  from mjxsort.evaluate_cli import runs_are_seeds
  base = dict(agent=dict(gamma=0.99), train=dict(seed=0, n_seeds=1, iterations=100))
  seed = lambda s, **train: dict(base, train=dict(base["train"], seed=s, **train))  # noqa: E731
  assert runs_are_seeds([seed(0), seed(1), seed(2)])
  assert runs_are_seeds([seed(5, n_seeds=2), seed(6)])
  assert not runs_are_seeds([seed(0), seed(0)])  # a run's snapshots: one seed, "policies"
  assert not runs_are_seeds([seed(0), seed(1, iterations=200)])
  assert not runs_are_seeds([seed(0), dict(seed(1), agent=dict(gamma=0.0))])


def test_select_on_ranks_completion_then_gmax_then_fewer_pushes():
  from mjxsort.evaluate_cli import choose, selection_score
  figures = lambda c, g, n: dict(complete_pct=dict(mean=c), gmax_mean=dict(mean=g), na_mean=dict(mean=n))  # noqa: E731
  assert selection_score(dict(complete_pct=50.0, gmax_mean=3.0, na_mean=20.0)) == (50.0, 3.0, 20.0)
  # with replays the means over them, not the scenes as given
  replayed = dict(complete_pct=0.0, gmax_mean=1.0, na_mean=None, replays=dict(over_replays=figures(60.0, 4.0, 30.0)))
  assert selection_score(replayed) == (60.0, 4.0, 30.0)
  assert choose([(50.0, 3.0, 20.0), (60.0, 2.0, 40.0)]) == 1  # completion first
  assert choose([(50.0, 3.0, 20.0), (50.0, 3.5, 40.0)]) == 1  # then G_max
  assert choose([(50.0, 3.0, 30.0), (50.0, 3.0, 20.0), (50.0, 3.0, 25.0)]) == 1  # then fewer pushes
  assert choose([(0.0, 1.5, None), (0.0, 1.0, None), (0.0, 1.5, None)]) == 0  # then the first given
  assert choose([(0.0, 0.0, None), (10.0, 0.5, 80.0)]) == 1


def test_stuck_pushes_are_the_closing_no_change_run_and_their_share_near_the_walls():
  from mjxsort.env.config import EnvConfig
  config = EnvConfig(heightmap_size=40, max_no_change=2)  # 1 px = 1 cm: 3 cm is 3 px
  records = [
      dict(completed=False, ended_by="no_change", actions=[[0, 20, 20], [1, 0, 5], [2, 39, 10], [3, 20, 37]]),
      dict(completed=False, ended_by="push_limit", actions=[[0, 1, 1]] * 5),
      dict(completed=True, ended_by="goal", actions=[[0, 20, 20], [0, 2, 20], [0, 10, 10], [0, 30, 30]])]
  # the last max_no_change + 1 = 3 pushes of the truncated episode only
  assert ev.stuck_pushes(records, 2) == [[1, 0, 5], [2, 39, 10], [3, 20, 37]]
  s = ev.stuck_summary(records, config)
  # edge distances 0, 0, 2 px (all < 3); the completed episode's 20, 2, 10, 9 (one of four)
  assert s == dict(episodes=1, pushes=3, edge_m=0.03, near_edge_share=1.0, completed_near_edge_share=0.25)
  assert ev.stuck_summary(records[1:], config)["near_edge_share"] is None


def test_sweep_table_shows_the_spread_over_replays_or_seeds():
  from mjxsort.evaluate_cli import _sweep_table
  single = dict(complete_pct=87.5, gmax_mean=4.45, change_pct=88.0, na_mean=32.4)
  replayed = dict(single, replays=dict(over_replays={
      "complete_pct": dict(mean=93.75, std=2.165), "gmax_mean": dict(mean=4.625, std=0.053),
      "change_pct": dict(mean=92.85, std=1.92), "na_mean": dict(mean=37.14, std=1.33)}))
  seeds = dict(over_seeds={k: dict(mean=50.0, std=10.0) for k in ("complete_pct", "gmax_mean", "change_pct")}
               | {"na_mean": dict(mean=None, std=None)})
  lines = _sweep_table("mask threshold", [(0.14, "a", single), (0.5, "b", replayed), (0.3, "c", seeds)]).splitlines()
  assert lines[0] == "| mask threshold | Complete % | G_max | Change % | N_A |"
  assert lines[2] == "| 0.14 | 87.5 | 4.45 | 88.0 | 32.4 |"  # the scenes as given
  assert lines[3] == "| 0.5 | 93.8 +- 2.2 | 4.62 +- 0.05 | 92.8 +- 1.9 | 37.1 +- 1.3 |"  # the replays' mean
  assert lines[4] == "| 0.3 | 50.0 +- 10.0 | 50.00 +- 10.00 | 50.0 +- 10.0 | - |"  # over seeds


def test_several_policies_are_named_by_the_shortest_path_ending_that_tells_them_apart():
  from mjxsort import evaluate_cli
  # two seeds' snapshots of one stage share their last name: the seed directory tells them apart
  snap = lambda s: f"/r/run/seed{s}/snapshots/iteration-001000"
  assert evaluate_cli.output_names([snap(0), snap(1)]) == [
      "seed0-snapshots-iteration-001000", "seed1-snapshots-iteration-001000"]
  assert evaluate_cli.output_names(["/r/a/seed0", "/r/b/seed1/"]) == ["seed0", "seed1"]
  assert evaluate_cli.output_names(["/r/a/seed0", "/r/b/seed0"]) == ["a-seed0", "b-seed0"]
  # a path that is the ending of another keeps its own parts
  assert evaluate_cli.output_names(["/x/run", "/y/x/run"]) == ["x-run", "y-x-run"]
  with pytest.raises(ValueError, match="more than once"):
    evaluate_cli.output_names(["/r/a/seed0", "/r/a/./seed0"])


@SMALL_RUN_PROGRAMS
def test_policies_of_one_configuration_run_one_compiled_program(tiny_checkpoint):
  # the scenes and settings of the adaptation test's "frozen" evaluation: its program, if it ran
  run, q, mask = ev.load_run(str(tiny_checkpoint))
  scene_list = [sc.Scene(f"s{i}", (sc.SceneObject("cube", 0.02 * i, 0.05), sc.SceneObject("cuboid", 0.0, -0.05, 0.5)))
                for i in range(2)]
  env = ev.env_for_scenes(run.env, scene_list)
  specs = sc.batch_specs(scene_list, env.config)
  program = ev.episode_program(env.config, "checkpoint", EvalConfig(adapt=False), run)
  other_q = jax.tree.map(lambda x: -x, q)  # another policy of the same configuration
  # the program's layout: (batch, scene in batch); without adaptation both scenes in one batch
  specs_in, ids = jax.tree.map(lambda x: np.asarray(x)[None], specs), np.arange(2)[None]
  # the weights are arguments of the program, not constants baked into it
  lr, threshold = np.float32(1e-4), np.float32(0.14)
  assert (program.lower(specs_in, ids, (q, mask), lr, threshold).as_text()
          == program.lower(specs_in, ids, (other_q, mask), lr, np.float32(0.5)).as_text())
  a = ev.run_episodes(env, specs, "checkpoint", EvalConfig(adapt=False), run, q, mask)
  b, compiles = _backend_compiles(lambda: ev.run_episodes(
      env, specs, "checkpoint", EvalConfig(adapt=False), run, other_q, mask))
  assert ev.episode_program(env.config, "checkpoint", EvalConfig(adapt=False), run) is program
  assert compiles == 0  # compiled once for both policies
  assert not np.array_equal(a["action"], b["action"])  # and each ran with its own weights


@SMALL_RUN_PROGRAMS
def test_test_time_mask_threshold_picks_the_best_push_left_open(tmp_path, tiny_checkpoint, capsys):
  from mjxsort.dqn import Agent
  run, q, mask = ev.load_run(str(tiny_checkpoint))
  scene_list = [sc.Scene(f"s{i}", (sc.SceneObject("cube", 0.02 * i, 0.05), sc.SceneObject("cuboid", 0.0, -0.05, 0.5)))
                for i in range(2)]
  env = ev.env_for_scenes(run.env, scene_list)
  specs = sc.batch_specs(scene_list, env.config)
  agent = Agent(run.agent, run.net, env.config.n_rotations)
  # by hand: each scene's first observation, its Q-map and change probabilities (H, W, rotations)
  first = []
  for i in range(2):
    obs = env.reset_to(jax.tree.map(lambda x: x[i], specs)).obs[None]
    first.append((np.asarray(agent.q_net.apply(q, obs)[0]),
                  np.asarray(jax.nn.sigmoid(agent.mask_net.apply(mask, obs)[0]))))

  def best_open(q_map, prob, t):  # (rotation, row, column) of the best push with prob >= t
    y, x, r = np.unravel_index(np.argmax(np.where(prob >= t, q_map, -np.inf)), q_map.shape)
    return [int(r), int(y), int(x)]
  # a threshold just above the change probability of scene 0's unmasked best: that push is shut
  q0, p0 = first[0]
  shut = float(p0[np.unravel_index(np.argmax(q0), q0.shape)]) + 1e-4
  assert (p0 >= shut + 1e-4).any() and best_open(q0, p0, shut) != best_open(q0, p0, 0.0)
  thresholds = (0.0, shut, run.explore.mask_threshold)
  # the threshold is an argument of the program: one compiled program for every threshold
  ev.run_episodes(env, specs, "checkpoint", EvalConfig(adapt=False), run, q, mask)
  for t in thresholds:
    out, compiles = _backend_compiles(lambda: ev.run_episodes(
        env, specs, "checkpoint", EvalConfig(adapt=False, mask_threshold=t), run, q, mask))
    assert compiles == 0, t
    for i, (q_map, prob) in enumerate(first):
      margin = np.abs(prob - t) > 1e-5  # no push within rounding of the threshold
      if margin.all():
        assert out["action"][i, 0].tolist() == best_open(q_map, prob, t), (t, i)
  # the CLI's sweep: a directory per threshold, the threshold in its results, one table
  scene_file = tmp_path / "two.json"
  scene_file.write_text(json.dumps(sc.scenes_to_doc(scene_list)))
  code, err = _evaluate_here(capsys, ["--policy", str(tiny_checkpoint), "--scenes", str(scene_file), "--no-adapt",
                                      "--plot-episodes", "0", "--out", str(tmp_path / "e"),
                                      "--mask-threshold-sweep", "0", f"{shut:.6f}"])
  assert code == 0, err
  sweep = json.loads((tmp_path / "e" / "results.json").read_text())
  assert sweep["swept"] == "mask_threshold" and [row["mask_threshold"] for row in sweep["sweep"]] == [0.0, float(f"{shut:.6f}")]
  step = json.loads((tmp_path / "e" / f"mask-threshold-{float(f'{shut:.6f}'):g}" / "traces.json").read_text())
  assert step[0]["actions"][0] == best_open(q0, p0, float(f"{shut:.6f}"))
  assert "| mask threshold |" in (tmp_path / "e" / "results.md").read_text()
  # without one, the run's threshold is recorded
  code, err = _evaluate_here(capsys, ["--policy", str(tiny_checkpoint), "--scenes", str(scene_file), "--no-adapt",
                                      "--plot-episodes", "0", "--out", str(tmp_path / "d")])
  assert code == 0, err
  recorded = json.loads((tmp_path / "d" / "results.json").read_text())["eval"]["mask_threshold"]
  assert recorded == run.explore.mask_threshold


def test_shipped_checkpoint_loads_and_gives_q_maps():
  """checkpoints/best, the best trained policy so far (docs/RESULTS.md), loads into this code's
  architecture and gives finite Q-maps and a mask that leaves some pushes open: what
  `python evaluate.py --policy checkpoints/best` needs on a fresh clone."""
  from mjxsort.dqn import Agent
  run, q, mask = ev.load_run(os.path.join(ROOT, "checkpoints", "best"))
  agent = Agent(run.agent, run.net, run.env.n_rotations, run.explore.mask_threshold)
  n, k = run.env.heightmap_size, run.env.n_rotations
  obs = np.zeros((1, n, n), np.float32)
  obs[0, n // 2 - 3:n // 2 + 3, n // 2 - 3:n // 2 + 3] = 0.04  # one cube-sized block
  # one compiled program: op-by-op dispatch of the thesis-size nets takes 2-3 x longer on a CPU
  q_maps, logits = map(np.asarray, jax.jit(lambda q, m, o: (agent.q_maps(q, o), agent.mask_net.apply(m, o)))(
      q, mask, obs))
  assert q_maps.shape == logits.shape == (1, n, n, k)
  assert np.isfinite(q_maps).all() and np.isfinite(logits).all()
  open_share = np.mean(1 / (1 + np.exp(-logits)) >= run.explore.mask_threshold)
  assert 0.0 < open_share < 0.5, open_share


def _adapter_setup(optimizer, **agent_overrides):
  from mjxsort.adaptation import Adapter
  from mjxsort.dqn import Agent, AgentConfig
  from mjxsort.networks import tiny_net_config
  agent = Agent(AgentConfig(**agent_overrides), tiny_net_config(), 4)
  params = (lambda l: (l.q_params, l.mask_params))(agent.init(jax.random.PRNGKey(0), 16))
  obs = jax.random.uniform(jax.random.PRNGKey(1), (16, 16), maxval=0.04)
  adapter = Adapter(agent, 1e-4, optimizer, 0.99)
  # a push that changed nothing: the same map after it, -0.5
  push = (obs, np.array([1, 8, 8], np.int32), obs, np.float32(-0.5), np.bool_(False), np.bool_(False))
  return adapter, params, push


def _delta(a, b):
  return jax.tree.map(lambda x, y: np.asarray(x, np.float64) - np.asarray(y, np.float64), a, b)


def test_adaptation_keeps_the_thesis_optimizers_state_through_the_episode():
  """The thesis' test-time step uses its training optimisers: Q-net SGD with momentum 0.9 whose
  state lives through the episode, so the second step on a repeated push moves the weights by
  the plain SGD step plus 0.9 x the first step (weight decay off, clip out of reach, so that the
  formula is exact); the mask net's Adam moves a weight by lr |g| / (|g| + eps) on its first step
  (m / sqrt(v) = sign(g) after bias correction): the learning rate, whatever the gradient's size."""
  kw = dict(weight_decay=0.0, grad_clip=1e9)
  momentum, sgd = _adapter_setup("training", **kw), _adapter_setup("sgd", **kw)
  (adapter, p0, push), (plain, _, _) = momentum, sgd
  p1, s1 = adapter.step(p0, adapter.init(p0), *push)
  p1_plain, _ = plain.step(p0, plain.init(p0), *push)
  q1, q1_plain = _delta(p1[0], p0[0]), _delta(p1_plain[0], p0[0])
  for a, b in zip(jax.tree.leaves(q1), jax.tree.leaves(q1_plain)):  # first step: plain SGD
    np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-10)
  # second step from the same weights, on the same push: plain SGD step + momentum x first step
  p2, _ = adapter.step(p1, s1, *push)
  p2_plain, _ = plain.step(p1, plain.init(p1), *push)
  q2, q2_plain = _delta(p2[0], p1[0]), _delta(p2_plain[0], p1[0])
  flat = lambda tree: np.concatenate([x.ravel() for x in jax.tree.leaves(tree)])
  q1, q2, q2_plain = flat(q1), flat(q2), flat(q2_plain)
  # over all weights at once: the deltas are float32 weights' differences, rounded to ~1e-7 each
  residual = np.linalg.norm(q2 - (q2_plain + 0.9 * q1))
  assert residual < 0.02 * np.linalg.norm(0.9 * q1), (residual, np.linalg.norm(q1))
  assert np.linalg.norm(q2 - q2_plain) > 0.5 * np.linalg.norm(q2_plain)  # momentum is no detail
  # the mask net's first Adam step: |delta| = learning rate wherever the gradient is non-zero
  mask_step = np.concatenate([np.abs(x).ravel() for x in jax.tree.leaves(_delta(p1[1], p0[1]))])
  moving = mask_step > 1e-7
  assert moving.mean() > 0.5
  # lr |g| / (|g| + 1e-8): the learning rate, a little less where the gradient is near Adam's eps
  assert mask_step.max() <= 1e-4 * 1.001
  assert np.median(mask_step[moving]) == pytest.approx(1e-4, rel=0.01)
  plain_mask = np.concatenate([np.abs(x).ravel() for x in jax.tree.leaves(_delta(p1_plain[1], p0[1]))])
  assert plain_mask.max() > 1e-4 * 1.001  # plain SGD (lr |g|) fails the bound above: it can fail


def test_adaptation_optimizer_is_checked():
  with pytest.raises(ValueError, match="adapt_optimizer"):
    EvalConfig(adapt_optimizer="adam")


def test_a_config_field_of_the_wrong_type_is_named_in_the_error(tmp_path):
  from mjxsort import checkpoint
  run = tmp_path / "run"
  run.mkdir()
  for config, message in (({"env": {"heightmap_size": "x"}}, "EnvConfig.heightmap_size: expected an integer, got 'x'"),
                          ({"train": {"n_envs": True}}, "TrainConfig.n_envs: expected an integer, got True"),
                          ({"agent": {"gamma": "0.9"}}, "AgentConfig.gamma: expected a number, got '0.9'"),
                          ({"net": {"q_channels": [8, 16]}}, "NetConfig.q_channels: expected a list of 3 integers"),
                          ({"replay": 3}, "ReplayConfig: expected an object of fields, got 3"),
                          ({"env": {"solver_without_control_flow": "yes"}},
                           "EnvConfig.solver_without_control_flow: expected true, false or null, got 'yes'")):
    (run / "config.json").write_text(json.dumps(config))
    with pytest.raises(checkpoint.CheckpointError, match=re.escape(f"{run / 'config.json'}: {message}")):
      ev.load_run(str(run))
  assert RunConfig.from_dict({"agent": {"gamma": 0}}).agent.gamma == 0  # a whole number is a number
  for setting in (None, True, False):  # bool | None: null is the backend's default
    env = RunConfig.from_dict({"env": {"solver_without_control_flow": setting}}).env
    assert env.solver_without_control_flow is setting
  for setting in (None, True, False):
    assert RunConfig.from_dict({"agent": {"flatten_optimizer": setting}}).agent.flatten_optimizer is setting
  # a run from before the option trained (and resumes) with per-array optimiser states
  assert RunConfig.from_dict({"agent": {"gamma": 0.5}}).agent.flatten_optimizer is False
  assert RunConfig.from_dict({}).agent.flatten_optimizer is False
  # and ran lax's convolutions; a setting given is kept, "auto" too (decided when run)
  assert RunConfig.from_dict({"net": {"levels": 2}}).net.conv_as_matmul == "none"
  for setting in ("auto", "none", "pointwise", "all"):
    assert RunConfig.from_dict({"net": {"conv_as_matmul": setting}}).net.conv_as_matmul == setting


def test_a_malformed_run_config_is_named_in_the_error(tmp_path):
  from mjxsort import checkpoint
  run = tmp_path / "run"
  run.mkdir()
  for text, message in (("x", "not valid JSON"), ("[1]", "expected a run configuration"),
                        ('{"train": 3}', "expected a run configuration")):
    (run / "config.json").write_text(text)
    with pytest.raises(checkpoint.CheckpointError, match=f"{run / 'config.json'}: {message}"):
      checkpoint.side_by_side_seed_dirs(str(run))
    assert (run / "config.json").read_text() == text
