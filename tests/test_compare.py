"""`python -m mjxsort.compare`: several runs' learning curves in one figure, seeds as mean and range."""

import json
import os

import numpy as np
import pytest

from mjxsort import compare, plots


def _write_run(path, rows):
  os.makedirs(path, exist_ok=True)
  with open(os.path.join(path, "metrics.jsonl"), "w") as f:
    f.writelines(json.dumps(r) + "\n" for r in rows)


def test_compare_draws_the_seed_mean_and_range(tmp_path):
  # a 2-seed run (seed dirs) and a single run; seed 1 logged one iteration fewer
  _write_run(tmp_path / "a" / "seed0", [{"iteration": 50, "mean_q": 1.0}, {"iteration": 100, "mean_q": 4.0},
                                        {"iteration": 150, "mean_q": 9.0}])
  _write_run(tmp_path / "a" / "seed1", [{"iteration": 50, "mean_q": 3.0}, {"iteration": 100, "mean_q": -2.0}])
  _write_run(tmp_path / "b", [{"iteration": 50, "mean_q": None}, {"iteration": 100, "mean_q": 0.5}])
  (tmp_path / "a" / "config.json").write_text(json.dumps({"train": {"seed": 0, "n_seeds": 2}}))
  groups = {"a": compare.load_seeds(str(tmp_path / "a")), "b": compare.load_seeds(str(tmp_path / "b"))}
  assert [len(groups["a"]), len(groups["b"])] == [2, 1]
  drawn = plots.save_run_comparison(str(tmp_path / "cmp.png"), groups, keys=("mean_q", "not_logged"))
  assert set(drawn) == {"mean_q"}
  xs, mean, lo, hi = drawn["mean_q"]["a"]
  assert xs == [50, 100]  # only where every seed has a value
  np.testing.assert_allclose(mean, [2.0, 1.0])
  np.testing.assert_allclose(lo, [1.0, -2.0])
  np.testing.assert_allclose(hi, [3.0, 4.0])
  assert drawn["mean_q"]["b"][0] == [100]  # a None (no updates yet) is not a value
  assert os.path.getsize(tmp_path / "cmp.png") > 1000


def test_compare_cli_errors_and_keeps_existing_files(tmp_path, capsys):
  _write_run(tmp_path / "run", [{"iteration": 50, "mean_q": 1.0}])
  out = tmp_path / "cmp.png"
  with pytest.raises(SystemExit):
    compare.main([str(out), f"x={tmp_path / 'missing'}"])
  assert "no metrics.jsonl" in capsys.readouterr().err
  with pytest.raises(SystemExit):
    compare.main([str(out), str(tmp_path / "run")])
  assert "expected LABEL=RUN_DIR" in capsys.readouterr().err
  compare.main([str(out), f"run={tmp_path / 'run'}"])
  before = out.read_bytes()
  with pytest.raises(SystemExit):
    compare.main([str(out), f"run={tmp_path / 'run'}"])
  assert "exists" in capsys.readouterr().err and out.read_bytes() == before


def test_compare_cli_labels_and_run_dirs_may_hold_equals_signs(tmp_path):
  _write_run(tmp_path / "lr=0.1", [{"iteration": 50, "mean_q": 1.0}])
  _write_run(tmp_path / "plain", [{"iteration": 50, "mean_q": 2.0}])
  assert compare._split_label(f"c=0={tmp_path / 'plain'}") == ("c=0", "=", str(tmp_path / "plain"))
  assert compare._split_label(f"a={tmp_path / 'lr=0.1'}") == ("a", "=", str(tmp_path / "lr=0.1"))
  compare.main([str(tmp_path / "cmp.png"), f"gamma=0.99={tmp_path / 'plain'}", f"a={tmp_path / 'lr=0.1'}"])
  assert os.path.getsize(tmp_path / "cmp.png") > 1000


def test_compare_puts_runs_on_updates_pushes_or_seconds(tmp_path):
  # run a: 8 scenes, chunks of 50 iterations with 100 updates each; two seeds run apart (their
  # chunk seconds differ); run b: 32 scenes, chunks of 25 with 200 updates, the first none yet
  for seed, seconds in ((0, 10.0), (1, 14.0)):
    _write_run(tmp_path / "a" / f"seed{seed}",
               [{"iteration": 50, "updates": 100, "wall_s": seconds, "mean_q": 1.0 + seed},
                {"iteration": 100, "updates": 100, "wall_s": seconds, "mean_q": 2.0 + seed}])
    (tmp_path / "a" / f"seed{seed}" / "config.json").write_text(json.dumps({"train": {"n_envs": 8}}))
  (tmp_path / "a" / "config.json").write_text(json.dumps({"train": {"seed": 0, "n_seeds": 2, "n_envs": 8}}))
  _write_run(tmp_path / "b", [{"iteration": 25, "updates": 0, "wall_s": 5.0, "mean_q": None},
                              {"iteration": 50, "updates": 200, "wall_s": 5.0, "mean_q": 3.0}])
  (tmp_path / "b" / "config.json").write_text(json.dumps({"train": {"n_envs": 32}}))
  expected = {"updates": ([100, 200], [200]), "pushes": ([400, 800], [1600]), "train_s": ([12, 24], [10])}
  for axis, (xs_a, xs_b) in expected.items():
    groups = {name: compare.load_seeds(str(tmp_path / name), axis) for name in ("a", "b")}
    drawn = plots.save_run_comparison(str(tmp_path / f"{axis}.png"), groups, keys=("mean_q",),
                                      x=compare.X_AXES[axis])
    assert drawn["mean_q"]["a"][0] == xs_a, axis
    np.testing.assert_allclose(drawn["mean_q"]["a"][1], [1.5, 2.5])
    assert drawn["mean_q"]["b"][0] == xs_b, axis
  # pushes need the scenes per iteration; a run without them is named
  _write_run(tmp_path / "c", [{"iteration": 50, "updates": 10, "mean_q": 1.0}])
  with pytest.raises(ValueError, match="n_envs"):
    compare.load_seeds(str(tmp_path / "c"), "pushes")
  with pytest.raises(ValueError, match="unknown x axis 'time'"):
    compare.load_seeds(str(tmp_path / "c"), "time")
  compare.main([str(tmp_path / "cli.png"), f"a={tmp_path / 'a'}", f"b={tmp_path / 'b'}", "--x", "pushes"])
  assert os.path.getsize(tmp_path / "cli.png") > 1000


def test_compare_pools_the_seeds_of_runs_given_one_label(tmp_path, monkeypatch):
  _write_run(tmp_path / "s0", [{"iteration": 50, "mean_q": 1.0}])
  _write_run(tmp_path / "s1", [{"iteration": 50, "mean_q": 5.0}])
  seen = {}
  monkeypatch.setattr(plots, "save_run_comparison", lambda out, groups, keys, x: seen.update(groups))
  compare.main([str(tmp_path / "cmp.png"), f"a={tmp_path / 's0'}", f"b={tmp_path / 's1'}", f"a={tmp_path / 's1'}"])
  assert [[r["mean_q"] for rows in seen[k] for r in rows] for k in ("a", "b")] == [[1.0, 5.0], [5.0]]
