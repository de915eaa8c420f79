"""The small training run that several test files share, and the mark that keeps its tests together.

The tests that compile the training programs of SMALL_FLAGS (train.py) or of its in-process twin
`small_config()` in test_training.py, and the evaluation tests' checkpoint trained with the same
flags, run in one test process one after the other (pytest-xdist's --dist loadgroup, passed by the
README's test command; not in pyproject.toml's addopts, so that plain `pytest` also runs without
pytest-xdist): only the first compiles the programs, the others load them from the compilation
cache. Apart, on two workers at once, each compiled them for itself (a 20-iteration train.py run of
these flags: 139 s with an empty cache, 37 s from a warm one, on a 2-core CPU).
"""

import pytest

SMALL_FLAGS = ["--preset", "tiny", "--n-envs", "2", "--updates-per-iteration", "1",
               "--chunk-iterations", "10", "--checkpoint-interval", "10", "--reset-pool-size", "4",
               "--learning-starts", "5", "--capacity", "64", "--quiet"]

SMALL_RUN_PROGRAMS = pytest.mark.xdist_group("small_run_programs")
