"""Several seeds of one training setting: one train.py process per seed, sharing the device.

Each seed is an ordinary run directory (BASE-sSEED) with its own config, metrics, checkpoints
and log (train.log), so --resume and eval.py work on it alone. The processes share one GPU
(memory is allocated on demand, not preallocated); on a CPU they share its cores.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import multiprocessing.connection
import os
import signal
import sys
from pathlib import Path

POLL_S = 10.0


def seed_dirs(base: str, seeds) -> list[Path]:
  return [Path(f"{base}-s{s}") for s in seeds]


def _child(main, args, log_path: str) -> None:
  """One seed's run, its stdout and stderr in its log."""
  Path(log_path).parent.mkdir(parents=True, exist_ok=True)
  fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
  os.dup2(fd, 1)
  os.dup2(fd, 2)
  sys.exit(main(args))


def _last_row(run_dir: Path) -> dict | None:
  """The last whole row of a seed's metrics.csv (a line being written is none)."""
  from agents.metrics import read_rows
  try:
    rows = read_rows(run_dir / "metrics.csv")[0]
  except (OSError, UnicodeDecodeError):
    return None
  return rows[-1] if rows else None


def _status(dirs, seeds) -> str:
  cells = []
  for s, d in zip(seeds, dirs):
    row = _last_row(d)
    cells.append(f"s{s}: " + ("compiling" if row is None else
                              f"{int(float(row['env_steps'])):,} steps, test success "
                              f"{float(row['test_success']):.3f}"))
  return " | ".join(cells)


def run_seeds(main, args, seeds, base: str) -> int:
  """main(args) for every seed side by side (args with seed, out and seeds replaced); returns
  the largest exit code. Prints every POLL_S seconds where each seed stands."""
  os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")  # several on one GPU
  ctx = multiprocessing.get_context("spawn")  # no JAX state is forked
  dirs = seed_dirs(base, seeds)
  procs = []
  for s, d in zip(seeds, dirs):
    child_args = dataclasses.replace(args, seed=s, out=str(d), seeds=())
    p = ctx.Process(target=_child, args=(main, child_args, str(d / "train.log")))
    p.start()
    procs.append(p)
  print(f"{len(seeds)} seeds side by side: {', '.join(map(str, dirs))} (logs: train.log in "
        "each)", file=sys.stderr)
  # Ctrl-C reaches the children too (one process group): each checkpoints; here we wait
  previous = signal.signal(signal.SIGINT, lambda *_: print(
      "\ninterrupt: the seeds finish their epochs and checkpoint", file=sys.stderr))
  try:
    while alive := [p.sentinel for p in procs if p.is_alive()]:
      # wakes when a seed ends, not a whole poll later
      multiprocessing.connection.wait(alive, timeout=POLL_S)
      print(_status(dirs, seeds), file=sys.stderr)
  finally:
    signal.signal(signal.SIGINT, previous)
  for p in procs:
    p.join()
  codes = [p.exitcode for p in procs]
  for s, d, c in zip(seeds, dirs, codes):
    if c:
      print(f"seed {s} exited with {c}; see {d / 'train.log'}", file=sys.stderr)
  return max(abs(c) for c in codes)
