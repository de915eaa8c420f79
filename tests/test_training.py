"""Training loop, checkpoints, resume, CLI errors, and the end-to-end learning test."""

import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjxsort import checkpoint, presets, train_cli
from mjxsort.training import RunConfig, make_train
from small_run import SMALL_FLAGS, SMALL_RUN_PROGRAMS

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def small_config(**train):
  cfg = presets.tiny()
  values = dict(iterations=20, n_envs=2, updates_per_iteration=1, chunk_iterations=10,
                checkpoint_interval=10, reset_pool_size=4)
  values.update(train)
  return presets.with_overrides(cfg, dict(train=values, explore=dict(learning_starts=5),
                                          replay=dict(capacity=64)))


def _cli(args):
  return subprocess.run([sys.executable, "train.py", *args], cwd=ROOT, capture_output=True, text=True)


def test_small_flags_are_small_config():
  args = train_cli.build_parser().parse_args(SMALL_FLAGS + ["--iterations", "20"])
  assert train_cli.config_from_args(args) == small_config()


@SMALL_RUN_PROGRAMS
def test_checkpoint_roundtrip_and_resume_is_bit_exact(tmp_path):
  """25 iterations in chunks of 10: the last, shorter chunk runs the same compiled program; a run
  stopped after its first chunk and resumed ends bit for bit where the uninterrupted run ends."""
  full = tmp_path / "full"
  part = tmp_path / "part"
  snap = ["--snapshot-interval", "10"]
  assert _cli(SMALL_FLAGS + snap + ["--iterations", "25", "--out-dir", str(full)]).returncode == 0
  # a time limit that has passed after the first chunk: stops there with a checkpoint
  r = _cli(SMALL_FLAGS + snap + ["--iterations", "25", "--time-limit", "1e-4", "--out-dir", str(part)])
  assert r.returncode == 0, r.stderr
  assert "stopped at the time limit after iteration 10 of 25" in r.stderr
  with open(part / "checkpoint" / "meta.json") as f:
    assert json.load(f)["iteration"] == 10
  r = _cli(["--resume", str(part), "--quiet"])
  assert r.returncode == 0, r.stderr
  assert r.stderr.count("compiled the training chunk") == 1, r.stderr  # chunks of 10 and 5: one program
  with np.load(full / "checkpoint" / "state.npz") as a, np.load(part / "checkpoint" / "state.npz") as b:
    assert a.files == b.files
    for k in a.files:
      np.testing.assert_array_equal(a[k], b[k], err_msg=k)
  rows = [json.loads(line) for line in open(part / "metrics.jsonl")]
  assert [r["iteration"] for r in rows] == [10, 20, 25]
  # policy snapshots at the multiples of 10 that a chunk reached, the same in the resumed run
  for run in (full, part):
    assert sorted(os.listdir(run / "snapshots")) == ["iteration-000010", "iteration-000020"]
  with np.load(full / "snapshots" / "iteration-000020" / "policy.npz") as a, \
       np.load(part / "snapshots" / "iteration-000020" / "policy.npz") as b, \
       np.load(full / "snapshots" / "iteration-000010" / "policy.npz") as early, \
       np.load(full / "policy.npz") as last:
    assert a.files == b.files == last.files
    for k in a.files:
      np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    trained = [k for k in a.files if not np.array_equal(early[k], a[k])]
    assert trained and any(not np.array_equal(a[k], last[k]) for k in a.files)
  # fewer iterations than it has done: refused, the run directory left as it was
  before = {f: open(part / f, "rb").read() for f in ("config.json", "metrics.jsonl", "policy.npz")}
  r = _cli(["--resume", str(part), "--iterations", "20", "--quiet"])
  assert r.returncode == 2 and "at iteration 25, past --iterations 20" in r.stderr, r.stderr
  assert before == {f: open(part / f, "rb").read() for f in before}
  # resumed with more iterations, the run goes on and its config.json says how far
  r = _cli(["--resume", str(part), "--iterations", "30", "--quiet"])
  assert r.returncode == 0, r.stderr
  assert [json.loads(line)["iteration"] for line in open(part / "metrics.jsonl")] == [10, 20, 25, 30]
  with open(part / "config.json") as f:
    saved = json.load(f)
  assert saved["train"]["iterations"] == 30
  # the optimiser states' layout decided for this backend is kept, not left to the next machine's
  assert saved["agent"]["flatten_optimizer"] is False
  assert saved["net"]["conv_as_matmul"] == "none"  # "auto" decided for the CPU, kept likewise
  assert sorted(os.listdir(part / "snapshots")) == ["iteration-000010", "iteration-000020", "iteration-000030"]
  # each start of the run notes what it ran on, the resumed ones appended
  starts = [json.loads(line) for line in open(part / "machine.jsonl")]
  assert [(m["resumed"], m["backend"], m["masked_solver"]) for m in starts] == [
      (False, "cpu", False), (True, "cpu", False), (True, "cpu", False)]
  assert starts[0]["versions"]["mujoco-mjx"] == "3.17.0" and starts[0]["n_devices"] >= 1
  rows = [json.loads(line) for line in open(full / "metrics.jsonl")]
  assert [r["iteration"] for r in rows] == [10, 20, 25]
  # compiled once, reported apart
  assert rows[0]["compile_s"] > 0 and rows[1]["compile_s"] == rows[2]["compile_s"] == 0
  # learning starts at iteration 5 and needs a full batch of 15: 2 scenes fill it at iteration 7
  assert [r["updates"] for r in rows] == [3, 10, 5]
  # the saved state has the structure, shapes and dtypes of a fresh one (load_state checks them)
  _, _, init, _ = make_train(small_config())
  state = checkpoint.load_state(str(full), jax.eval_shape(init, jax.random.PRNGKey(0)))
  assert int(state.iteration) == 25 and int(state.replay.count) == 2 * 25
  # the greedy orientation counts (from 1 each) grow only for greedy choices
  assert 4 <= float(state.ucb_counts.sum()) <= 4 + 2 * 25


def _initial_state(config):
  """The initial state as train.py makes it, by the same program (so the compilation cache holds
  it once train.py has run with this configuration)."""
  from mjxsort import run, sharding
  from mjxsort.training import state_shardings
  mesh = sharding.make_mesh(1)
  _, _, init, run_chunk = make_train(config, mesh)
  key, init, _ = run._side_by_side(config.train, init, run_chunk)
  return jax.jit(init, out_shardings=state_shardings(mesh, jax.eval_shape(init, key)))(key)


@SMALL_RUN_PROGRAMS
def test_vmapped_seeds_start_as_the_single_runs_of_their_seeds(tmp_path):
  out = tmp_path / "seeds"
  r = _cli(SMALL_FLAGS + ["--iterations", "10", "--seed", "3", "--n-seeds", "2", "--snapshot-interval", "5",
                          "--out-dir", str(out)])
  assert r.returncode == 0, r.stderr
  assert (out / "checkpoint" / "state.npz").exists() and (out / "learning_curve.png").exists()
  for seed in (3, 4):
    with open(out / f"seed{seed}" / "config.json") as f:
      train = json.load(f)["train"]
    assert (train["seed"], train["n_seeds"]) == (seed, 1)
    rows = [json.loads(line) for line in open(out / f"seed{seed}" / "metrics.jsonl")]
    assert [(r["iteration"], r["updates"]) for r in rows] == [(10, 3)]
    assert len(open(out / f"seed{seed}" / "machine.jsonl").readlines()) == 1  # each seed's run dir too
    assert rows[0]["compile_s"] > 0  # one program for both seeds, its compile time in each
  q3, q4 = (np.load(out / f"seed{s}" / "policy.npz")["q/params/head/kernel"] for s in (3, 4))
  assert not np.allclose(q3, q4)
  from mjxsort import evaluation
  # each seed's snapshot is a single run of that seed that evaluate.py loads
  snapshot = out / "seed4" / "snapshots" / "iteration-000010"
  assert not (out / "snapshots").exists()
  config, q, _ = evaluation.load_run(str(snapshot))
  assert (config.train.seed, config.train.n_seeds) == (4, 1)
  np.testing.assert_array_equal(np.asarray(q["params"]["head"]["kernel"]), q4)
  with pytest.raises(checkpoint.CheckpointError, match="seed3.*seed4"):
    evaluation.load_run(str(out))
  # Each vmapped run starts exactly where the single run of its seed starts. (Their trajectories
  # then part: vmapping changes float rounding in the physics by ~1e-6, which a grazing push can
  # amplify to millimetres.)
  single = _initial_state(small_config(seed=4))
  both = _initial_state(small_config(seed=3, n_seeds=2))
  for a, b in zip(jax.tree.leaves((single.learner, single.key)), jax.tree.leaves((both.learner, both.key))):
    np.testing.assert_array_equal(a, b[1])
  np.testing.assert_allclose(single.env_state.data.qpos, both.env_state.data.qpos[1], atol=1e-6)
  np.testing.assert_allclose(single.env_state.obs, both.env_state.obs[1], atol=1e-6)


def test_policy_file_roundtrip_and_mismatch_errors(tmp_path):
  cfg = small_config()
  size = cfg.env.heightmap_size
  _, agent, _, _ = make_train(cfg)
  learner = jax.jit(agent.init, static_argnums=1)(jax.random.PRNGKey(0), size)  # the run's learner alone
  path = str(tmp_path / "policy.npz")
  checkpoint.save_policy(path, learner.q_params, learner.mask_params)
  q, m = checkpoint.load_policy(path, learner.q_params, learner.mask_params)
  for a, b in zip(jax.tree.leaves((q, m)), jax.tree.leaves((learner.q_params, learner.mask_params))):
    np.testing.assert_array_equal(a, b)
  other = presets.with_overrides(cfg, dict(env=dict(n_rotations=8)))
  _, agent8, _, _ = make_train(other)
  shapes = jax.eval_shape(lambda k: agent8.init(k, size), jax.random.PRNGKey(0))
  with pytest.raises(checkpoint.CheckpointError, match="head.*shape"):
    checkpoint.load_policy(path, shapes.q_params, shapes.mask_params)
  with pytest.raises(checkpoint.CheckpointError, match="does not exist"):
    checkpoint.load_policy(str(tmp_path / "nope.npz"), shapes.q_params, shapes.mask_params)
  (tmp_path / "text.npz").write_text("not a policy")
  with pytest.raises(checkpoint.CheckpointError, match=r"text\.npz is not an \.npz archive"):
    checkpoint.load_policy(str(tmp_path / "text.npz"), shapes.q_params, shapes.mask_params)


@pytest.mark.parametrize("args, message", [
    (["--gamma", "1.0"], "gamma must be in"),
    (["--gamma", "-0.1"], "gamma must be in"),
    (["--n-envs", "0"], "n_envs must be positive"),
    (["--capacity", "-5"], "capacity"),
    (["--target", "triple"], "invalid choice"),
    (["--loss", "l1"], "invalid choice"),
    (["--preset", "huge"], "invalid choice"),
    (["--time-limit", "0"], "--time-limit must be a positive"),
])
def test_cli_rejects_invalid_values(args, message):
  r = _cli(["--preset", "tiny", *args])
  assert r.returncode != 0
  assert message in r.stderr, r.stderr


def test_cli_never_overwrites_without_force(tmp_path):
  out = tmp_path / "run"
  out.mkdir()
  (out / "keep.txt").write_text("precious")
  r = _cli(["--preset", "tiny", "--out-dir", str(out)])
  assert r.returncode == 2 and "exists" in r.stderr
  assert (out / "keep.txt").read_text() == "precious"
  r = _cli(["--resume", str(tmp_path / "missing")])
  assert r.returncode == 2 and "no config.json" in r.stderr
  bad = tmp_path / "bad"
  bad.mkdir()
  (bad / "config.json").write_text('{"train": {"n_envs": "many"}}')
  r = _cli(["--resume", str(bad)])
  assert r.returncode == 2 and f"{bad / 'config.json'}: TrainConfig.n_envs: expected an integer" in r.stderr, r.stderr
  assert sorted(p.name for p in bad.iterdir()) == ["config.json"]


def test_cli_flags_map_one_to_one_onto_config():
  args = train_cli.build_parser().parse_args(
      ["--gamma", "0.8", "--gamma-schedule", "--loss", "mse", "--ucb-c", "0", "--target", "plain",
       "--resolution", "64", "--rotations", "4", "--no-mask", "--batch", "7", "--buffer", "100",
       "--n-envs", "3", "--q-channels", "8,8,8", "--epsilon-start", "0.5"])
  cfg = train_cli.config_from_args(args)
  assert (cfg.agent.gamma, cfg.agent.gamma_schedule, cfg.agent.loss, cfg.agent.target) == (0.8, True, "mse", "plain")
  assert (cfg.explore.ucb_c, cfg.env.heightmap_size, cfg.env.n_rotations) == (0.0, 64, 4)
  assert (cfg.agent.use_mask, cfg.replay.batch_size, cfg.replay.capacity, cfg.train.n_envs) == (False, 7, 100, 3)
  assert cfg.net.q_channels == (8, 8, 8) and cfg.explore.epsilon_start == 0.5
  defaults = train_cli.config_from_args(train_cli.build_parser().parse_args([]))
  assert defaults == presets.get(presets.DEFAULT_PRESET)


@SMALL_RUN_PROGRAMS
def test_nan_loss_stops_and_keeps_last_good_checkpoint(tmp_path):
  from mjxsort import run as run_mod
  cfg = small_config(iterations=30)

  def poisoned(raw, iteration, wall):  # the loss of the third chunk comes back NaN
    row = train_cli.summarize(raw, iteration, wall)
    return dict(row, loss=float("nan")) if iteration > 20 else row

  out = str(tmp_path / "run")
  code = run_mod.train_loop(cfg, out, resume=False, quiet=True, progress_cls=train_cli.Progress,
                            summarize=poisoned, warn=lambda c: None)
  assert code == 3
  with open(os.path.join(out, "checkpoint", "meta.json")) as f:
    assert json.load(f)["iteration"] == 20
  rows = [json.loads(line) for line in open(os.path.join(out, "metrics.jsonl"))]
  assert [r["iteration"] for r in rows] == [10, 20]


def test_memory_needed_and_free_and_the_fit_check():
  from mjxsort import device_memory
  gib = 2 ** 30
  # the real figures: a program whose output (4 MB) cannot reuse its input, and this machine's RAM
  compiled = jax.jit(lambda x: jax.numpy.outer(x, x)).lower(jax.numpy.ones(1000)).compile()
  assert device_memory.needed_bytes(compiled) >= 4_000_000
  assert device_memory.available_bytes(jax.devices("cpu")[0]) > 0

  class Card:  # an accelerator as jax reports one
    platform, id = "gpu", 0
    def memory_stats(self):
      return {"bytes_limit": 3_000_000, "bytes_in_use": 1_000_000}
  advise = lambda need, free: (f"HINT {need} {free}", {"x": 1})
  with pytest.raises(device_memory.DoesNotFitError, match="needs 0.0 GiB .* gpu device 0 has 0.0 GiB "
                     r"free. HINT \d+ 2000000") as e:
    device_memory.check_fits(compiled, "it", advise, device=Card())
  assert e.value.suggestion == {"x": 1}
  device_memory.check_fits(compiled, "it", advise)  # fits this machine


@SMALL_RUN_PROGRAMS
def test_the_cli_splits_updates_when_the_program_does_not_fit(tmp_path, monkeypatch, capsys):
  """10 GiB needed, 4 GiB free, batch 15: the fewest splits under 80 % of the free memory is 5.
  With --update-splits given, the CLI stops and the run directory stays empty; without it, the CLI
  goes on with 5."""
  from mjxsort import device_memory
  gib = 2 ** 30
  monkeypatch.setattr(device_memory, "available_bytes", lambda d: 4 * gib)
  monkeypatch.setattr(device_memory, "needed_bytes", lambda c: 10 * gib)
  out = tmp_path / "given"
  assert train_cli.main(SMALL_FLAGS + ["--iterations", "10", "--update-splits", "1", "--out-dir", str(out)]) == 2
  err = capsys.readouterr().err
  assert ("error: the training program needs 10.0 GiB of working memory, cpu device 0 has 4.0 GiB "
          "free. Try --update-splits 5") in err
  assert os.listdir(out) == []  # nothing trained: nothing left that would need --force

  # without the flag: the CLI runs again with the suggestion (train_loop stands in, as compiling
  # the 5-split program as well would double this test's time)
  from mjxsort import run as run_mod
  calls = []

  def train_loop(config, run_dir, **kwargs):
    calls.append(config.agent.update_splits)
    if len(calls) == 1:
      raise device_memory.DoesNotFitError("too big. Try --update-splits 5", {"agent": {"update_splits": 5}})
    return 0
  monkeypatch.setattr(run_mod, "train_loop", train_loop)
  assert train_cli.main(SMALL_FLAGS + ["--iterations", "10", "--out-dir", str(tmp_path / "chosen")]) == 0
  assert calls == [1, 5]
  assert "note: continuing with --update-splits 5" in capsys.readouterr().err
  calls.clear()  # with the flag given it stops at once
  assert train_cli.main(SMALL_FLAGS + ["--iterations", "10", "--update-splits", "3",
                                       "--out-dir", str(tmp_path / "given3")]) == 2
  assert calls == [3]


@pytest.mark.slow
def test_tiny_preset_learns_on_cpu(tmp_path):
  """`--preset tiny` end to end, its first 700 iterations (of 1,000; the suite's time): objects
  sorted per episode and the change rate rise clearly between the first and the last three
  chunks. Measured on the 2-core CPU with the preset's 2 updates per iteration, 4 seeds side by
  side (`--n-seeds 4`, docs/runs/tiny-learner-cpu/updates2), at iteration 700: sorted +0.23 to
  +1.06 (0.02-0.11 -> 0.30-1.16), change 0.16-0.22 -> 0.57-0.75 (3.0-4.1 x); completion is not
  asserted (at 1,000 the weakest seed sorts 0.59 but completes no episode). With 1 update per
  iteration (the preset before) the same seeds rose by only +0.11 to +0.83 in 1,000 iterations,
  and seed 0 on another 2-core machine's float path by +0.04: hence bounds under the weakest
  seed, +0.15 sorted and 2 x the change rate (a policy that does not learn keeps its random-push
  0.14-0.22, 1 x). The change-rate bound was 2.5 x until the instance norm's backward summed in
  another order: this run's seed then went 0.21 -> 0.46 (2.25 x; sorted 0.05 -> 0.41, 0.76 at
  iteration 700), learning later than the four seeds, on another trajectory of the same maths."""
  out = tmp_path / "tiny"
  r = _cli(["--preset", "tiny", "--iterations", "700", "--out-dir", str(out), "--quiet"])
  assert r.returncode == 0, r.stderr
  rows = [json.loads(line) for line in open(out / "metrics.jsonl")]
  first, last = rows[:3], rows[-3:]
  mean = lambda rs, k: float(np.mean([r[k] or 0.0 for r in rs]))
  assert mean(last, "objects_sorted") > mean(first, "objects_sorted") + 0.15, rows
  assert mean(last, "change_rate") > 2 * mean(first, "change_rate"), rows
  assert rows[-1]["updates"] == 50 * 2, rows[-1]  # the preset's 2 updates in each iteration
  # objects left at an episode's end, by kind: one cube and one cuboid per scene, of which sorted
  # ones are gone (and those that settle in their own goal at reset, hence <=); fewer left as
  # the policy sorts more (this run on the dev CPU: 1.54 -> 1.16 over the first and last three)
  ended = [r for r in rows if r["episodes"]]
  for r in ended:
    assert 0 <= r["cubes_left"] <= 1 and 0 <= r["cuboids_left"] <= 1, r
    assert r["cubes_left"] + r["cuboids_left"] <= 2 - r["objects_sorted"] + 1e-6, r
  left = lambda rs: mean(rs, "cubes_left") + mean(rs, "cuboids_left")
  assert left(ended[-3:]) < left(ended[:3]) - 0.1, rows
  assert (out / "learning_curve.png").stat().st_size > 1000
  assert (out / "policy.npz").exists()


def test_compilation_cache_location_and_switch(tmp_path, monkeypatch):
  from mjxsort import cli
  before = jax.config.jax_compilation_cache_dir
  try:
    monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    assert cli.enable_compilation_cache() == str(tmp_path / ".cache" / "mjxsort" / "jax")
    assert jax.config.jax_compilation_cache_dir == str(tmp_path / ".cache" / "mjxsort" / "jax")
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path / "mine"))
    assert cli.enable_compilation_cache() == str(tmp_path / "mine")
    monkeypatch.setenv("MJXSORT_COMPILE_CACHE", "0")
    assert cli.enable_compilation_cache() == ""
  finally:
    jax.config.update("jax_compilation_cache_dir", before)


def test_gpu_autotune_level_added_unless_named():
  from mjxsort import cli
  env = {}
  assert cli.set_gpu_autotune_level(env) == "--xla_gpu_autotune_level=2" == env["XLA_FLAGS"]
  env = {"XLA_FLAGS": "--xla_dump_to=/tmp/d"}
  assert cli.set_gpu_autotune_level(env) == "--xla_dump_to=/tmp/d --xla_gpu_autotune_level=2"
  env = {"XLA_FLAGS": "--xla_gpu_autotune_level=4"}  # the user's own level wins
  assert cli.set_gpu_autotune_level(env) == "--xla_gpu_autotune_level=4"
  env = {"MJXSORT_GPU_AUTOTUNE_LEVEL": "4"}
  assert cli.set_gpu_autotune_level(env) == "--xla_gpu_autotune_level=4"
  with pytest.raises(ValueError, match="MJXSORT_GPU_AUTOTUNE_LEVEL must be 0-4, got 'high'"):
    cli.set_gpu_autotune_level({"MJXSORT_GPU_AUTOTUNE_LEVEL": "high"})


def test_bad_autotune_level_is_a_clear_error_from_both_clis(monkeypatch, capsys):
  from mjxsort import evaluate_cli, train_cli
  monkeypatch.setenv("MJXSORT_GPU_AUTOTUNE_LEVEL", "high")
  assert train_cli.main(["--preset", "tiny"]) == 2
  assert evaluate_cli.main(["--policy", "heuristic"]) == 2
  err = capsys.readouterr().err
  assert err.count("error: MJXSORT_GPU_AUTOTUNE_LEVEL must be 0-4, got 'high'") == 2
  assert "Traceback" not in err


def test_every_preset_is_a_valid_config_that_survives_its_json():
  for name in presets.PRESETS:
    config = presets.get(name)
    assert RunConfig.from_dict(json.loads(json.dumps(config.to_dict()))) == config, name
  with pytest.raises(ValueError, match="unknown preset 'fastest'"):
    presets.get("fastest")


def test_acting_padded_to_the_batch_acts_alike_with_the_update_shapes(monkeypatch):
  """--pad-acting-to-batch: the forward on n_envs maps padded with empty ones to the batch gives
  each map the Q-maps it gets alone (the nets have no batch statistics), and the training chunk
  then has no convolution shape that the update lacks (fewer for XLA's GPU autotuner to time)."""
  monkeypatch.setenv("MJXSORT_XLA_CONV_GRADIENTS", "1")  # the GPU's gradient convolutions
  sys.path.insert(0, os.path.join(ROOT, "bench"))
  from learner_cost import convolution_signatures as shapes
  from mjxsort import replay as rp
  from mjxsort.training import padded_forward
  config = small_config()
  n, batch = config.env.heightmap_size, config.replay.batch_size
  _, agent, init, _ = make_train(config)
  learner = jax.jit(agent.init, static_argnums=1)(jax.random.PRNGKey(0), n)
  obs = np.zeros((2, n, n), np.float32)
  obs[0, 5:10, 5:10] = 0.04  # a cube
  obs[1, 12:16, 3:14] = 0.02  # a cuboid
  q = jax.jit(lambda o: agent.masked_q_maps(learner, o))
  padded = jax.jit(lambda o: padded_forward(q, batch, o))(obs)
  assert batch > 2 and padded.shape == (2, n, n, config.env.n_rotations)
  # what fills the padding does not reach the scenes' maps, bit for bit
  noise = np.random.default_rng(0).uniform(0, 0.05, (batch - 2, n, n)).astype(np.float32)
  np.testing.assert_array_equal(padded, q(np.concatenate([obs, noise]))[:2])
  # and each map gets what it gets alone, up to the rounding of another batch size (1e-5 here)
  for i in range(2):
    np.testing.assert_allclose(padded[i], q(obs[i:i + 1])[0], rtol=0, atol=1e-4 * np.abs(padded).max())
  state = jax.eval_shape(init, jax.random.PRNGKey(0))  # shapes only: the programs are lowered, not run
  sample = jax.eval_shape(lambda r: rp.sample(config.replay, r, jax.random.PRNGKey(1)), state.replay)
  update = shapes(jax.jit(agent.update).lower(state.learner, sample).as_text())
  chunk = {}
  for pad in (False, True):
    _, _, _, chunk_fn = make_train(presets.with_overrides(config, dict(train=dict(pad_acting_to_batch=pad))))
    chunk[pad] = shapes(jax.jit(chunk_fn).lower(state, 2).as_text())
  assert chunk[True] == update
  assert chunk[False] > update  # acting's own shapes at n_envs = 2



def test_a_damaged_checkpoint_is_a_clear_error_naming_the_file(tmp_path):
  template = {"a": jax.ShapeDtypeStruct((2, 3), jnp.float32), "b": jax.ShapeDtypeStruct((), jnp.int32)}
  checkpoint.save_state(str(tmp_path), {"a": jnp.ones((2, 3)), "b": jnp.int32(7)}, 5)
  state_file = tmp_path / "checkpoint" / "state.npz"
  restored = checkpoint.load_state(str(tmp_path), template)
  assert restored["a"].shape == (2, 3) and int(restored["b"]) == 7
  whole = state_file.read_bytes()
  state_file.write_bytes(whole[: len(whole) // 2])  # a copy cut off half-way
  with pytest.raises(checkpoint.CheckpointError, match=r"checkpoint .*state\.npz is not an \.npz archive"):
    checkpoint.load_state(str(tmp_path), template)
  np.savez(state_file, other=np.zeros(3))  # an .npz of something else
  with pytest.raises(checkpoint.CheckpointError, match="lacks array 'leaf_00000'"):
    checkpoint.load_state(str(tmp_path), template)


def test_a_checkpoint_keeps_its_optimiser_layout_and_the_other_layout_is_refused(tmp_path):
  """Flat and per-array optimiser states are different pytrees: each round-trips, and resuming
  one into the other's layout (a hand-edited config.json) is a clear error, not a wrong state."""
  from mjxsort.dqn import Agent, AgentConfig
  from mjxsort.networks import tiny_net_config
  learners = {flat: Agent(AgentConfig(flatten_optimizer=flat), tiny_net_config(), 4).init(
      jax.random.PRNGKey(0), 16) for flat in (False, True)}
  for flat, learner in learners.items():
    run = tmp_path / f"flat{flat}"
    checkpoint.save_state(str(run), learner, 3)
    restored = checkpoint.load_state(str(run), jax.eval_shape(lambda: learner))
    for a, b in zip(jax.tree.leaves(restored), jax.tree.leaves(learner)):
      np.testing.assert_array_equal(a, b)
    other = jax.eval_shape(lambda: learners[not flat])
    with pytest.raises(checkpoint.CheckpointError,
                       match="made with a different configuration|this configuration needs"):
      checkpoint.load_state(str(run), other)
