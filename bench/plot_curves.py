"""Test success of several runs against env steps and against training wall time, side by
side in one PNG (rolling means over a few epochs).

  python bench/plot_curves.py "defaults=docs/a_metrics.csv" "16 envs x 64=docs/b_metrics.csv" \
      --out docs/curves.png --title "Wall, native, seed 0"
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path
from typing import Annotated

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import tyro  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from agents.metrics import read_metrics  # noqa: E402


@dataclasses.dataclass
class Args:
  curves: Annotated[tuple[str, ...], tyro.conf.Positional]
  """LABEL=PATH of a metrics.csv, one per run."""
  out: str = "curves.png"
  """The PNG to write."""
  column: str = "test_success"
  """metrics.csv column to draw."""
  smooth: int = 5
  """Epochs in each rolling mean (1: none)."""
  title: str = ""
  """Figure title."""


def rolling(x: np.ndarray, k: int) -> np.ndarray:
  """Mean of each value with up to k - 1 before it."""
  c = np.cumsum(np.insert(np.nan_to_num(x), 0, 0.0))
  n = np.minimum(np.arange(1, len(x) + 1), k)
  return (c[1:] - c[np.maximum(np.arange(1, len(x) + 1) - k, 0)]) / n


def main(args: Args) -> None:
  pairs = []
  for spec in args.curves:
    label, sep, path = spec.partition("=")
    if not sep or not label:
      raise SystemExit(f"plot_curves.py: {spec!r} is not LABEL=PATH")
    if not Path(path).is_file():
      raise SystemExit(f"plot_curves.py: no such metrics file: {path}")
    cols = read_metrics(Path(path))
    for need in ("env_steps", "wall_time", args.column):
      if need not in cols:
        raise SystemExit(f"plot_curves.py: {path} has no column {need!r}")
    pairs.append((label, cols))
  fig, (by_steps, by_time) = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
  for label, cols in pairs:
    y = rolling(cols[args.column], args.smooth)
    line, = by_steps.plot(cols["env_steps"] / 1e6, y, label=label)
    by_time.plot(cols["wall_time"] / 60, y, color=line.get_color(), label=label)
  by_steps.set_xlabel("env steps (millions)")
  by_time.set_xlabel("training wall time (minutes)")
  by_steps.set_ylabel(f"{args.column} ({args.smooth}-epoch mean)")
  for ax in (by_steps, by_time):
    ax.grid(alpha=0.3)
  by_steps.legend(fontsize=8)
  if args.title:
    fig.suptitle(args.title)
  fig.tight_layout()
  fig.savefig(args.out, dpi=90)
  print(f"wrote {args.out}")


if __name__ == "__main__":
  main(tyro.cli(Args))
