"""The README's set-up commands and CI stay in step."""

import os

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _readme_commands():
  lines = open(os.path.join(ROOT, "README.md")).read().splitlines()
  return [line.strip() for line in lines if line.startswith("    python3 -m venv")]


def test_ci_runs_the_readme_test_command():
  commands = _readme_commands()
  assert len(commands) >= 2
  assert "train.py --gamma 0.99" in commands[0]
  assert "pytest" in commands[1]
  ci = open(os.path.join(ROOT, ".ci", "run")).read()
  assert commands[1] in ci.splitlines()
