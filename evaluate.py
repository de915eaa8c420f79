"""Evaluate a policy on the thesis test protocol: `python evaluate.py --policy RUN_DIR`."""

import sys

from mjxsort.evaluate_cli import main

if __name__ == "__main__":
  sys.exit(main())
