"""The per-episode table (Parquet) and its summary by strategy (CSV)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from mjx_envs.behaviour import BEHAVIOURS

COLUMNS = ("episode", "target_x", "target_y", "target_distance", "target_height", "box_x0",
           "box_y0", "return", "success", "first_success_step", "steps_left", "attempts",
           "strategy", "box_peak_height", "crossed_barrier", "fell_in_ditch", "physics_fault")
# columns that sweeps written before them lack (target_height: 2026-12-24); a table that
# lacks one is written without it, so older sweeps can still be subset and rewritten
LATER_COLUMNS = ("target_height",)


def to_table(columns: dict):
  import pyarrow as pa
  data = {}
  for name in COLUMNS:
    if name in LATER_COLUMNS and name not in columns:
      continue
    v = np.asarray(columns[name])
    if name == "strategy":
      data[name] = pa.array([BEHAVIOURS[int(c)] for c in v], pa.string())
    elif name in ("success", "crossed_barrier", "fell_in_ditch", "physics_fault"):
      data[name] = pa.array(v.astype(bool))
    elif name in ("episode", "first_success_step", "steps_left", "attempts"):
      data[name] = pa.array(v.astype(np.int32))
    else:
      data[name] = pa.array(v.astype(np.float32))
  return pa.table(data)


def write_parquet(columns: dict, path: Path) -> None:
  import pyarrow.parquet as pq
  pq.write_table(to_table(columns), str(path))


def read_parquet(path: Path) -> dict:
  import pyarrow.parquet as pq
  t = pq.read_table(str(path))
  return {name: t.column(name).to_numpy(zero_copy_only=False) for name in t.column_names}


def summary_rows(table: dict) -> list[dict]:
  """Count, share, success rate and mean return per strategy, and all episodes, over the
  episodes without a physics fault (rates NaN where a row has no episode); then a row
  counting those with one."""
  strategy = np.asarray(table["strategy"])
  success = np.asarray(table["success"]).astype(bool)
  ret = np.asarray(table["return"], np.float64)
  fault = np.asarray(table.get("physics_fault", np.zeros_like(success))).astype(bool)
  clean = ~fault
  n_clean = int(clean.sum())
  rows = []
  for name in BEHAVIOURS + ("all",):
    m = clean if name == "all" else clean & (strategy == name)
    n = int(m.sum())
    rows.append({"strategy": name, "episodes": n,
                 "share": round(n / n_clean, 4) if n_clean else np.nan,
                 "success_rate": round(float(success[m].mean()), 4) if n else np.nan,
                 "mean_return": round(float(ret[m].mean()), 3) if n else np.nan})
  n_fault = int(fault.sum())
  rows.append({"strategy": "physics_fault", "episodes": n_fault,
               "share": round(n_fault / len(fault), 4) if len(fault) else np.nan,
               "success_rate": np.nan, "mean_return": np.nan})
  return rows


def write_rows(rows: list[dict], path: Path) -> list[dict]:
  """rows (dicts of the same keys) as a CSV file; returns them."""
  with Path(path).open("w", newline="") as f:
    w = csv.DictWriter(f, list(rows[0]))
    w.writeheader()
    w.writerows(rows)
  return rows


def write_summary(table: dict, path: Path) -> list[dict]:
  return write_rows(summary_rows(table), path)


# Bands of the target's height above the box's start (m): on the table, then three bands of
# PickAndPlace's air targets (up to 0.45 m), whose highest the policies miss most.
HEIGHT_EDGES = (0.01, 0.15, 0.30)


def varies_in_height(table: dict) -> bool:
  """Whether the episodes' targets lie at more than one height (air targets), so that a
  table by height says something; False for tables written before the column existed."""
  h = table.get("target_height")
  return h is not None and len(h) > 0 and float(np.ptp(np.asarray(h, np.float64))) > 0.02


def height_rows(table: dict, edges=HEIGHT_EDGES, shares: dict | None = None) -> list[dict]:
  """Episodes, success rate and the rate of reaching the target at some step, per band of
  target height (below edges[0], then between the edges, then from the last one up), over
  the episodes without a physics fault; and, for each NAME: per-episode flags of `shares`,
  the share of the band's episodes flagged, as column NAME."""
  h = np.asarray(table["target_height"], np.float64)
  success = np.asarray(table["success"]).astype(bool)
  reached = np.asarray(table["first_success_step"]) >= 0
  clean = ~np.asarray(table.get("physics_fault", np.zeros_like(success))).astype(bool)
  bounds = (-np.inf,) + tuple(edges) + (np.inf,)
  rows = []
  for lo, hi in zip(bounds, bounds[1:]):
    m = clean & (h >= lo) & (h < hi)
    n = int(m.sum())
    rate = lambda flags: round(float(np.asarray(flags, bool)[m].mean()), 4) if n else np.nan
    rows.append({"height_low": lo, "height_high": hi, "episodes": n,
                 "success_rate": rate(success), "reached_rate": rate(reached),
                 **{name: rate(flags) for name, flags in (shares or {}).items()}})
  return rows


def write_height_rows(table: dict, path: Path) -> list[dict]:
  return write_rows(height_rows(table), path)


def height_label(row: dict) -> str:
  lo, hi = row["height_low"], row["height_high"]
  if lo == -np.inf:
    return f"below {hi:.2f} m"
  return f"{lo:.2f} m and up" if hi == np.inf else f"{lo:.2f}-{hi:.2f} m"


def height_line(row: dict, extra: str = "") -> str:
  """A printed line of a height_rows row: the band, its episodes and rates, then `extra`."""
  rates = (f"success {row['success_rate']:.3f}  reached {row['reached_rate']:.3f}{extra}"
           if row["episodes"] else "")
  return f"{height_label(row):<16} {row['episodes']:>8} episodes  {rates}"
