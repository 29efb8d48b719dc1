"""Train DDPG + HER on an env of the registry: collect -> store -> update, all jitted.

  python train.py --env wall                       # defaults of the backend found
  python train.py --env reach --total-steps 200000 --out runs/reach
  python train.py --resume --out runs/reach        # continue a run
"""

from __future__ import annotations

import sys

if __name__ == "__main__":  # a Ctrl-C during JAX's start-up below is a stop request too
  from agents.stop import install_stop
  install_stop()

from agents.train_run import cli, main  # noqa: E402, F401
from agents.train_settings import TrainArgs, parse_args  # noqa: E402, F401

if __name__ == "__main__":
  sys.exit(cli(sys.argv[1:]))
