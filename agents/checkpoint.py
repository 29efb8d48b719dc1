"""Orbax checkpoints of the TrainingState (with the replay, so a resume is exact)."""

from __future__ import annotations

from pathlib import Path

import jax
import orbax.checkpoint as ocp


def manager(run_dir: Path, max_to_keep: int = 2) -> ocp.CheckpointManager:
  return ocp.CheckpointManager(
      (Path(run_dir) / "checkpoints").absolute(),
      options=ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=True))


def save(mgr: ocp.CheckpointManager, epoch: int, ts) -> None:
  mgr.save(epoch, args=ocp.args.StandardSave(ts), force=True)
  mgr.wait_until_finished()


def latest_epoch(run_dir: Path) -> int | None:
  path = (Path(run_dir) / "checkpoints").absolute()
  if not path.exists():
    return None
  mgr = ocp.CheckpointManager(path)
  return mgr.latest_step()


def restore(run_dir: Path, like, epoch: int | None = None):
  """The TrainingState saved at `epoch` (default: latest), shaped like `like`."""
  path = (Path(run_dir) / "checkpoints").absolute()
  mgr = ocp.CheckpointManager(path)
  epoch = mgr.latest_step() if epoch is None else epoch
  if epoch is None:
    raise FileNotFoundError(f"no checkpoint under {path}")
  abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, like)
  return epoch, mgr.restore(epoch, args=ocp.args.StandardRestore(abstract))
