"""Two policies swept on the same episodes (eval.py with one --seed and --episodes): each
one's success rate, their paired difference with its standard error, and the difference in
bins of target x. The episodes must match (same targets and boxes), else it stops.

  python bench/paired_success.py A/episodes.parquet B/episodes.parquet [--bins 10] [--csv OUT]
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
from episode_digest import x_bins  # noqa: E402  (beside this file)


@dataclasses.dataclass
class Args:
  a: Annotated[str, tyro.conf.Positional]
  """episodes.parquet of policy A."""
  b: Annotated[str, tyro.conf.Positional]
  """episodes.parquet of policy B, on the same episodes."""
  bins: int = 10
  """Equal-width bins of target x."""
  csv: str | None = None
  """Also write the rows (all episodes, then each bin) to this CSV."""


def paired_rows(a: dict, b: dict, bins: int) -> list[dict]:
  """Success of A and B, B - A and its standard error, over the episodes clean in both, then
  per bin of target x."""
  for key in ("target_x", "target_y", "box_x0", "box_y0"):
    if len(a[key]) != len(b[key]) or not np.array_equal(a[key], b[key]):
      raise SystemExit(f"paired_success: the sweeps ran other episodes ({key} differs)")
  clean = ~(np.asarray(a["physics_fault"], bool) | np.asarray(b["physics_fault"], bool))
  x = np.asarray(a["target_x"], np.float64)[clean]
  sa = np.asarray(a["success"], np.float64)[clean]
  sb = np.asarray(b["success"], np.float64)[clean]
  if not len(x):
    raise SystemExit("paired_success: no episode without a physics fault in both")

  def row(label, m):
    n, d = int(m.sum()), sb[m] - sa[m]
    se = float(d.std(ddof=1) / np.sqrt(n)) if n > 1 else float("nan")
    return {"episodes": label, "n": n, "success_a": round(float(sa[m].mean()), 4),
            "success_b": round(float(sb[m].mean()), 4), "b_minus_a": round(float(d.mean()), 4),
            "se": round(se, 4)}

  rows = [row("all", np.ones_like(x, bool))]
  edges, which = x_bins(x, bins)
  rows += [row(f"x {edges[i]:.3f}-{edges[i + 1]:.3f}", which == i) for i in range(bins)
           if (which == i).any()]
  return rows


def main(args: Args) -> None:
  for p in (args.a, args.b):
    if not Path(p).exists():
      raise SystemExit(f"paired_success: {p} does not exist")
  rows = paired_rows(tables.read_parquet(Path(args.a)), tables.read_parquet(Path(args.b)),
                     args.bins)
  for r in rows:
    print(f"{r['episodes']:<16} n {r['n']:>7}  A {r['success_a']:.4f}  B {r['success_b']:.4f}"
          f"  B-A {r['b_minus_a']:+.4f} (se {r['se']:.4f})")
  if args.csv:
    with open(args.csv, "w", newline="") as f:
      w = csv.DictWriter(f, list(rows[0]))
      w.writeheader()
      w.writerows(rows)


if __name__ == "__main__":
  main(tyro.cli(Args))
