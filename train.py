"""Train a push-sorting policy: `python train.py --gamma 0.99` (see --help for every knob)."""

import sys

from mjxsort.train_cli import main

if __name__ == "__main__":
  sys.exit(main())
