"""metrics.csv, TensorBoard events and the progress line of a run directory."""

from __future__ import annotations

import csv
from pathlib import Path

from evaluation.behaviour import STRATEGIES

# strategy columns: shares of the epoch's test episodes by the labels of
# evaluation/behaviour.py, and the shares that succeeded with each (empty without a box)
STRATEGY_COLUMNS = [f"{kind}_{s}" for kind in ("share", "success") for s in STRATEGIES]
COLUMNS = (["epoch", "env_steps", "wall_time", "test_success", "test_return", "train_success",
            "train_return", "critic_loss", "actor_loss", "q_mean", "physics_faults",
            "steps_per_s"] + STRATEGY_COLUMNS)


class MetricsLog:
  def __init__(self, run_dir: Path):
    self.path = Path(run_dir) / "metrics.csv"
    self.tb_dir = Path(run_dir) / "tb"
    self._writer = None

  def start(self) -> None:
    with self.path.open("w", newline="") as f:
      csv.writer(f).writerow(COLUMNS)

  def truncate(self, epoch: int) -> float:
    """Keep the rows up to `epoch` (a resumed run redoes later ones); returns their wall time."""
    rows = []
    if self.path.exists():
      with self.path.open() as f:
        rows = [r for r in csv.DictReader(f) if int(r["epoch"]) <= epoch]
    with self.path.open("w", newline="") as f:
      w = csv.DictWriter(f, COLUMNS)
      w.writeheader()
      w.writerows(rows)
    return float(rows[-1]["wall_time"]) if rows else 0.0

  def append(self, epoch: int, env_steps: int, wall_time: float, metrics: dict,
             steps_per_s: float) -> dict:
    row = {"epoch": epoch, "env_steps": env_steps, "wall_time": round(wall_time, 3),
           "steps_per_s": round(steps_per_s, 1)}
    row.update({k: metrics[k] for k in COLUMNS if k in metrics})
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
      if k not in ("epoch", "env_steps"):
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
  if "share_punch" in row:
    shares = " | " + " ".join(f"{s} {row['share_' + s]:.2f}" for s in ("punch", "grab", "push"))
  return (f"[{bar}] epoch {row['epoch']}/{n_epochs} {row['env_steps']:,} steps "
          f"{row['steps_per_s']:,.0f} steps/s | test success {row['test_success']:.3f} "
          f"return {row['test_return']:.1f}{shares} | physics faults "
          f"{int(row.get('physics_faults', 0))} | ETA {eta / 60:.1f} min")
