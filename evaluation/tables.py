"""The per-episode table (Parquet), its summary by strategy (CSV), and a run's metrics.csv read
back as columns."""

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


class MetricsError(ValueError):
  """A metrics.csv that cannot be read as a training curve; the message is one line."""


def read_metrics(path: Path, warn=None) -> dict:
  """A metrics.csv (train.py's per-epoch log) as {column: array}: numbers as floats (empty
  cells NaN), other columns as strings. A last line cut short (a training writing it) is left
  out with a note through `warn` (default: stderr); any other line that is not a whole row, an
  empty or header-only file is a MetricsError."""
  import sys
  from agents.metrics_log import read_rows
  path = Path(path)
  warn = warn or (lambda msg: print(msg, file=sys.stderr))
  try:
    rows, faults, cut = read_rows(path)
  except (OSError, UnicodeDecodeError) as e:
    raise MetricsError(f"{path} cannot be read ({type(e).__name__}: {e})") from None
  n_lines = len(path.read_text().splitlines())
  if cut and faults and faults[-1].startswith(f"line {n_lines}:"):
    warn(f"{path}: its last line is cut short (being written?): left out")
    faults = faults[:-1]
  if faults:
    raise MetricsError(f"{path} is damaged: {'; '.join(faults)}")
  if not rows:
    raise MetricsError(f"{path} holds no epochs (a header alone)")
  cols = {}
  for k in rows[0]:
    vals = [r[k] for r in rows]
    try:
      cols[k] = np.array([float(v) if v != "" else np.nan for v in vals])
    except ValueError:
      cols[k] = np.array(vals)
  return cols
