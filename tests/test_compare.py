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
