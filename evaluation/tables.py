"""The per-episode table (Parquet) and its summary by strategy (CSV)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from mjx_envs.behaviour import BEHAVIOURS

COLUMNS = ("episode", "target_x", "target_y", "target_distance", "box_x0", "box_y0", "return",
           "success", "first_success_step", "steps_left", "attempts", "strategy",
           "box_peak_height", "crossed_barrier", "fell_in_ditch", "physics_fault")


def to_table(columns: dict):
  import pyarrow as pa
  data = {}
  for name in COLUMNS:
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


def write_summary(table: dict, path: Path) -> list[dict]:
  rows = summary_rows(table)
  with Path(path).open("w", newline="") as f:
    w = csv.DictWriter(f, list(rows[0]))
    w.writeheader()
    w.writerows(rows)
  return rows
