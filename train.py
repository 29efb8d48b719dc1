"""Train DDPG + HER on an env of the registry: collect -> store -> update, all jitted.

  python train.py --env wall                       # defaults of the backend found
  python train.py --env reach --total-steps 200000 --out runs/reach
  python train.py --resume --out runs/reach        # continue a run
"""

from __future__ import annotations

import sys

from agents.train_run import TrainArgs, main, parse_args  # noqa: F401  (TrainArgs: the arguments)

if __name__ == "__main__":
  sys.exit(main(parse_args(sys.argv[1:])))
