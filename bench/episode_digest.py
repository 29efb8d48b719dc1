"""A small digest of an eval sweep's episodes.parquet, to carry back from a GPU machine:
success and strategy shares in bins of target x (CSV) and a random subset of the episodes
(Parquet, the columns `eval.py claims` reads).

  python bench/episode_digest.py RUN/eval/episodes.parquet OUT_PREFIX [--bins 10] [--keep 50000]
"""

from __future__ import annotations

import csv
import dataclasses
import sys
from pathlib import Path
from typing import Annotated

import numpy as np
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from evaluation import tables  # noqa: E402
from mjx_envs.behaviour import BEHAVIOURS  # noqa: E402


@dataclasses.dataclass
class Args:
  episodes: Annotated[str, tyro.conf.Positional]
  """An episodes.parquet written by eval.py."""
  out_prefix: Annotated[str, tyro.conf.Positional]
  """Writes OUT_PREFIX_by_x.csv and OUT_PREFIX_episodes.parquet."""
  bins: int = 10
  """Equal-width bins of target x."""
  keep: int = 50_000
  """Episodes in the random subset (all if fewer)."""
  seed: int = 0
  """Seed of the subset."""


def x_bins(x: np.ndarray, bins: int) -> tuple[np.ndarray, np.ndarray]:
  """Equal-width bins over the range of x: (the bins + 1 edges, each value's bin index; the
  largest value falls in the last bin)."""
  edges = np.linspace(x.min(), x.max(), bins + 1)
  return edges, np.clip(np.searchsorted(edges, x, side="right") - 1, 0, bins - 1)


def by_x_rows(table: dict, bins: int) -> list[dict]:
  """Per bin of target x over the clean episodes: count, success rate (at the last step), the
  share that reached the target at some step (a gap to the success rate is boxes that left
  it again), the share whose box crossed the barrier, and per strategy its share of the
  bin's episodes and of its successes."""
  clean = ~np.asarray(table["physics_fault"], bool)
  x = np.asarray(table["target_x"], np.float64)[clean]
  success = np.asarray(table["success"], bool)[clean]
  strategy = np.asarray(table["strategy"])[clean]
  reached = np.asarray(table["first_success_step"], np.int64)[clean] >= 0
  crossed = np.asarray(table["crossed_barrier"], bool)[clean]
  if not len(x):
    raise SystemExit("episode_digest: no episode without a physics fault")
  edges, which = x_bins(x, bins)
  rows = []
  for b in range(bins):
    m = which == b
    n, wins = int(m.sum()), int((m & success).sum())
    of_bin = lambda mask: round(int(mask.sum()) / n, 4) if n else float("nan")
    of_wins = lambda mask: round(int(mask.sum()) / wins, 4) if wins else float("nan")
    row = {"x_low": round(edges[b], 4), "x_high": round(edges[b + 1], 4), "episodes": n,
           "success_rate": of_bin(m & success), "reached_rate": of_bin(m & reached),
           "crossed_rate": of_bin(m & crossed)}
    for s in BEHAVIOURS:
      row[f"share_{s}"] = of_bin(m & (strategy == s))
      row[f"success_share_{s}"] = of_wins(m & success & (strategy == s))
    rows.append(row)
  return rows


def main(args: Args) -> None:
  path = Path(args.episodes)
  if not path.exists():
    raise SystemExit(f"episode_digest: {path} does not exist")
  table = tables.read_parquet(path)
  rows = by_x_rows(table, args.bins)
  with open(f"{args.out_prefix}_by_x.csv", "w", newline="") as f:
    w = csv.DictWriter(f, list(rows[0]))
    w.writeheader()
    w.writerows(rows)
  n = len(table["episode"])
  pick = np.sort(np.random.default_rng(args.seed).permutation(n)[:args.keep])
  tables.write_parquet({k: np.asarray(v)[pick] if k != "strategy" else
                        np.array([BEHAVIOURS.index(s) for s in np.asarray(v)[pick]])
                        for k, v in table.items()}, Path(f"{args.out_prefix}_episodes.parquet"))


if __name__ == "__main__":
  main(tyro.cli(Args))
