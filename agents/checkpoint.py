"""Orbax checkpoints of the TrainingState (with the replay, so a resume is exact), each
verified by the SHA-256 of its files.

After orbax has written a checkpoint, `sha256sums.json` beside its files records the size and
digest of each. A restore checks them first: a damaged or truncated checkpoint is reported in
one line naming the file, and the previous checkpoint is tried instead.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import jax
import orbax.checkpoint as ocp

SUMS_FILE = "sha256sums.json"


class CheckpointError(Exception):
  """No checkpoint could be restored; the message is one line."""


def manager(run_dir: Path, max_to_keep: int = 2) -> ocp.CheckpointManager:
  return ocp.CheckpointManager(
      (Path(run_dir) / "checkpoints").absolute(),
      options=ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=True))


def _digest(path: Path) -> str:
  h = hashlib.sha256()
  with path.open("rb") as f:
    for block in iter(lambda: f.read(1 << 22), b""):
      h.update(block)
  return h.hexdigest()


def _files(step_dir: Path) -> list[Path]:
  return sorted(p for p in step_dir.rglob("*") if p.is_file() and p.name != SUMS_FILE)


def write_sums(step_dir: Path) -> None:
  sums = {str(p.relative_to(step_dir)): {"size": p.stat().st_size, "sha256": _digest(p)}
          for p in _files(step_dir)}
  tmp = step_dir / (SUMS_FILE + ".tmp")
  tmp.write_text(json.dumps(sums, indent=0))
  tmp.replace(step_dir / SUMS_FILE)  # atomic: a sums file is whole or absent


UNVERIFIED = "unverified"


def verify(step_dir: Path) -> str | None:
  """None if every file of the checkpoint matches its recorded size and digest, UNVERIFIED if
  it has no sums (written before checksums, or cut off between orbax's commit and the sums),
  else what is wrong (one line)."""
  sums_path = step_dir / SUMS_FILE
  if not sums_path.exists():
    return UNVERIFIED
  try:
    sums = json.loads(sums_path.read_text())
  except json.JSONDecodeError:
    return f"{sums_path} is unreadable"
  for rel, want in sums.items():
    p = step_dir / rel
    if not p.exists():
      return f"{p} is missing"
    if p.stat().st_size != want["size"]:
      return f"{p} is truncated or grown ({p.stat().st_size} bytes, saved {want['size']})"
    if _digest(p) != want["sha256"]:
      return f"{p} is damaged (its SHA-256 differs from the one saved with it)"
  return None


def save(mgr: ocp.CheckpointManager, epoch: int, ts) -> None:
  mgr.save(epoch, args=ocp.args.StandardSave(ts), force=True)
  mgr.wait_until_finished()
  if jax.process_index() == 0:
    write_sums(Path(mgr.directory) / str(epoch))


def latest_epoch(run_dir: Path) -> int | None:
  path = (Path(run_dir) / "checkpoints").absolute()
  if not path.exists():
    return None
  mgr = ocp.CheckpointManager(path)
  return mgr.latest_step()


def restore(run_dir: Path, like, epoch: int | None = None, warn=None):
  """(epoch, TrainingState shaped like `like`) of the latest checkpoint that verifies and
  restores (or of `epoch` alone). Each one passed over is reported through `warn` (default:
  a line on stderr); none left raises CheckpointError."""
  warn = warn or (lambda msg: print(msg, file=sys.stderr))
  path = (Path(run_dir) / "checkpoints").absolute()
  mgr = ocp.CheckpointManager(path) if path.exists() else None
  steps = sorted(mgr.all_steps(), reverse=True) if mgr is not None else []
  if epoch is not None:
    steps = [s for s in steps if s == epoch]
  if not steps:
    raise CheckpointError(f"no checkpoint under {path}" +
                          (f" for epoch {epoch}" if epoch is not None else ""))
  abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, like)
  problems = []
  for i, step in enumerate(steps):
    problem = verify(path / str(step))
    if problem == UNVERIFIED:
      warn(f"checkpoint of epoch {step} has no {SUMS_FILE}: restoring it unverified")
      problem = None
    if problem is None:
      try:
        return step, mgr.restore(step, args=ocp.args.StandardRestore(abstract))
      except Exception as e:  # orbax and TensorStore report bad files in many forms
        problem = f"orbax could not restore it ({type(e).__name__}: {str(e).splitlines()[0][:200]})"
    problems.append(f"epoch {step}: {problem}")
    nxt = f"; falling back to epoch {steps[i + 1]}" if i + 1 < len(steps) else ""
    warn(f"checkpoint of epoch {step} skipped: {problem}{nxt}")
  raise CheckpointError(f"no good checkpoint under {path} ({'; '.join(problems)})")


def set_aside_after(run_dir: Path, epoch: int, warn=None) -> None:
  """Move the checkpoints later than `epoch` (those a restore passed over) to
  RUN_DIR/damaged_checkpoints/, so that the resumed run can save those epochs anew."""
  import shutil
  warn = warn or (lambda msg: print(msg, file=sys.stderr))
  path = (Path(run_dir) / "checkpoints").absolute()
  for step in sorted(ocp.CheckpointManager(path).all_steps()):
    if step > epoch:
      aside = Path(run_dir) / "damaged_checkpoints" / str(step)
      shutil.rmtree(aside, ignore_errors=True)
      aside.parent.mkdir(exist_ok=True)
      shutil.move(str(path / str(step)), str(aside))
      warn(f"moved the checkpoint of epoch {step} to {aside}")
