"""metrics.csv and TensorBoard events of a run directory, written row by row, made to agree
with a checkpoint on a resume; and the progress line. What the rows hold is agents/metrics.py's."""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path

from agents.metrics import COLUMNS, csv_row, read_rows
from mjx_envs.behaviour import BEHAVIOURS


def span(epochs: list[int]) -> str:
  """[1, 2, 3, 7] -> "1-3, 7"."""
  parts, start = [], None
  for i, e in enumerate(epochs):
    if start is None:
      start = e
    if i + 1 == len(epochs) or epochs[i + 1] != e + 1:
      parts.append(str(start) if start == e else f"{start}-{e}")
      start = None
  return ", ".join(parts)


class MetricsLog:
  def __init__(self, run_dir: Path):
    self.path = Path(run_dir) / "metrics.csv"
    self.tb_dir = Path(run_dir) / "tb"
    self._writer = None

  def start(self) -> None:
    with self.path.open("w", newline="") as f:
      csv.writer(f).writerow(COLUMNS)

  def resume(self, epoch: int, say) -> float:
    """Make metrics.csv agree with the checkpoint of `epoch` before a resumed run appends to
    it: lines that are not whole rows and rows after `epoch` (the resumed run redoes those
    epochs) are dropped, epochs without a row are named, each through `say` in one line.
    Returns the wall time of the rows kept."""
    rows = []
    if not self.path.exists():
      if epoch:
        say(f"{self.path} is missing: epochs 1-{epoch} of the checkpoint have no rows (it "
            f"starts anew at epoch {epoch + 1})")
    else:
      rows, faults, _ = read_rows(self.path)
      for fault in faults:
        say(f"{self.path}: {fault}: dropped")
    by_epoch = {}
    for r in rows:
      if int(r["epoch"]) in by_epoch:
        say(f"{self.path}: epoch {r['epoch']} has two rows: the later is kept")
      by_epoch[int(r["epoch"])] = r
    later = sorted(e for e in by_epoch if e > epoch)
    if later:
      say(f"{self.path}: dropped the rows of epochs {span(later)}, after the checkpoint of "
          f"epoch {epoch}")
    missing = [e for e in range(1, epoch + 1) if e not in by_epoch]
    if missing and self.path.exists():
      plural = "s" if len(missing) > 1 else ""
      say(f"{self.path} has no rows for epoch{plural} {span(missing)} (the checkpoint is at "
          f"epoch {epoch})")
    kept = [by_epoch[e] for e in sorted(by_epoch) if e <= epoch]
    tmp = self.path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="") as f:
      w = csv.DictWriter(f, COLUMNS, extrasaction="ignore")
      w.writeheader()
      w.writerows(kept)
    os.replace(tmp, self.path)  # whole or not at all
    return float(kept[-1]["wall_time"]) if kept else 0.0

  def append(self, epoch: int, env_steps: int, wall_time: float, metrics: dict,
             steps_per_s: float) -> dict:
    row = csv_row(epoch, env_steps, wall_time, steps_per_s, metrics)  # an unknown key: error
    with self.path.open("a", newline="") as f:
      csv.DictWriter(f, COLUMNS).writerow(row)
    self._tensorboard(row)
    return row

  def _tensorboard(self, row: dict) -> None:
    try:
      from tensorboardX import SummaryWriter
    except ImportError:  # TensorBoard events are optional
      return
    if self._writer is None:
      self._writer = SummaryWriter(str(self.tb_dir))
    for k, v in row.items():
      # NaN: nothing was measured (every episode faulted), so no point
      if k not in ("epoch", "env_steps") and math.isfinite(v):
        self._writer.add_scalar(k, v, row["env_steps"])
    self._writer.flush()

  def close(self) -> None:
    if self._writer is not None:
      self._writer.close()


def progress_line(row: dict, n_epochs: int, total_steps: int) -> str:
  done = row["env_steps"] / max(total_steps, 1)
  rate = row["env_steps"] / max(row["wall_time"], 1e-9)
  eta = (total_steps - row["env_steps"]) / max(rate, 1e-9)
  bar = "#" * int(20 * done) + "." * (20 - int(20 * done))
  shares = ""
  if f"share_{BEHAVIOURS[-1]}" in row:  # an env with a box: its test episodes' labels
    shares = " | " + " ".join(f"{b} {row['share_' + b]:.2f}" for b in BEHAVIOURS if b != "none")
  test = (f"test success {row['test_success']:.3f} return {row['test_return']:.1f}"
          if math.isfinite(row.get("test_success", math.nan)) else
          "test success - (no episode without a physics fault)")
  return (f"[{bar}] epoch {row['epoch']}/{n_epochs} {row['env_steps']:,} steps "
          f"{row['steps_per_s']:,.0f} steps/s | {test}{shares} | physics faults "
          f"{int(row.get('physics_faults', 0))} | ETA {eta / 60:.1f} min")
