"""Orbax checkpoints of the TrainingState (with the replay, so a resume is exact), each
verified by the SHA-256 of its files.

A checkpoint holds two items: STATE_ITEM, the whole state, which a resume restores, and
WEIGHTS_ITEM, its Weights alone (agents/training.py: networks, normalizers, env steps; a few
MB where the replay takes GBs), which eval, export and --init-from restore without reading the
replay. A checkpoint written before the weights item has the state alone; its weights come
from a restore of the whole state.

After orbax has written a checkpoint, `sha256sums.json` beside its files records the size and
digest of each. A restore checks them first: a damaged or truncated checkpoint is reported in
one line naming the file, and the previous checkpoint is tried instead. A checkpoint without
readable sums is unverified and passed over too, unless the caller allows unverified weights.
A restore of the weights checks only the files it reads: the weights item's and the step's own.
Entries of checkpoints/ that are not complete checkpoints (no orbax metadata) are ignored.
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from pathlib import Path

import jax
import orbax.checkpoint as ocp

SUMS_FILE = "sha256sums.json"
# written by orbax once a checkpoint's files are complete (the step folder is renamed into
# place with it)
METADATA_FILE = "_CHECKPOINT_METADATA"
# the name CheckpointManager gives a single StandardSave: the whole state is found alike in
# checkpoints written before the weights item and after
STATE_ITEM = "default"
WEIGHTS_ITEM = "weights"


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


def unverified_reason(step_dir: Path) -> str | None:
  """Why the checkpoint cannot be verified (its sums are absent, unreadable or malformed: written
  before checksums, cut off between orbax's commit and the sums, or edited), None if it can."""
  sums_path = step_dir / SUMS_FILE
  try:
    sums = json.loads(sums_path.read_text())
  except FileNotFoundError:
    return f"it has no {SUMS_FILE}"
  except (OSError, ValueError) as e:
    return f"its {SUMS_FILE} is unreadable ({type(e).__name__})"
  well_formed = isinstance(sums, dict) and sums and all(
      isinstance(v, dict) and isinstance(v.get("size"), int) and isinstance(v.get("sha256"), str)
      for v in sums.values())
  return None if well_formed else f"its {SUMS_FILE} is malformed"


def verify(step_dir: Path, item: str | None = None) -> str | None:
  """None if every file of the checkpoint (with `item`: of that item, and the step's own
  files beside the items) matches its recorded size and digest (sums that unverified_reason
  accepts), else what is wrong (one line)."""
  sums = json.loads((step_dir / SUMS_FILE).read_text())
  if item is not None:
    sums = {rel: want for rel, want in sums.items()
            if "/" not in rel or rel.startswith(item + "/")}
    if not any(rel.startswith(item + "/") for rel in sums):
      return f"its {SUMS_FILE} records no file of its {item} item"
  for rel, want in sums.items():
    p = step_dir / rel
    if not p.exists():
      return f"{p} is missing"
    if p.stat().st_size != want["size"]:
      return f"{p} is truncated or grown ({p.stat().st_size} bytes, saved {want['size']})"
    if _digest(p) != want["sha256"]:
      return f"{p} is damaged (its SHA-256 differs from the one saved with it)"
  return None


class SaveError(Exception):
  """A checkpoint could not be written (full disk, permissions); the message is one line."""


def save(mgr: ocp.CheckpointManager, epoch: int, ts) -> None:
  """Save the TrainingState `ts` and its weights as the checkpoint of `epoch` and write its
  sums; SaveError (one line) where the disk lacks its space (checked first: orbax's writer
  threads report a full disk in hundreds of lines) or the write fails."""
  import shutil
  weights = ts.weights()
  need = sum(x.nbytes for x in jax.tree.leaves((ts, weights)))
  free = shutil.disk_usage(mgr.directory).free
  if free < need:
    raise SaveError(f"no space for the checkpoint of epoch {epoch} in {mgr.directory} (it needs "
                    f"{need / 2**20:,.0f} MiB, {free / 2**20:,.0f} MiB are free); the previous "
                    "checkpoints are kept")
  try:
    mgr.save(epoch, args=ocp.args.Composite(**{STATE_ITEM: ocp.args.StandardSave(ts),
                                                WEIGHTS_ITEM: ocp.args.StandardSave(weights)}),
             force=True)
    mgr.wait_until_finished()
    if jax.process_index() == 0:
      write_sums(Path(mgr.directory) / str(epoch))
  except Exception as e:  # orbax and TensorStore wrap OS errors in many forms
    raise SaveError(f"could not save the checkpoint of epoch {epoch} in {mgr.directory} "
                    f"({type(e).__name__}: {_first_line(e)}); the previous checkpoints are "
                    "kept") from None


def _first_line(e: Exception) -> str:
  lines = str(e).strip().splitlines()
  return lines[0][:200] if lines else ""


def steps(run_dir: Path) -> list[int]:
  """Epochs of the complete checkpoints under RUN_DIR/checkpoints, in ascending order."""
  path = Path(run_dir) / "checkpoints"
  if not path.is_dir():
    return []
  return sorted(int(p.name) for p in path.iterdir()
                if p.name.isdigit() and (p / METADATA_FILE).is_file())


def strays(run_dir: Path) -> list[Path]:
  """Entries of RUN_DIR/checkpoints that look like steps but are not complete checkpoints."""
  path = Path(run_dir) / "checkpoints"
  if not path.is_dir():
    return []
  return sorted(p for p in path.iterdir()
                if p.name.isdigit() and not (p / METADATA_FILE).is_file())


def latest_epoch(run_dir: Path) -> int | None:
  found = steps(run_dir)
  return found[-1] if found else None


def restore(run_dir: Path, like, epoch: int | None = None, warn=None,
            allow_unverified: bool = False):
  """(epoch, TrainingState shaped like `like`) of the latest checkpoint that verifies and
  restores (or of `epoch` alone); see restore_checked."""
  found, ts, _ = restore_checked(run_dir, like, epoch, warn, allow_unverified)
  return found, ts


def restore_checked(run_dir: Path, like, epoch: int | None = None, warn=None,
                    allow_unverified: bool = False, attempts: int = 3):
  """(epoch, TrainingState shaped like `like`, verified) of the latest checkpoint that
  verifies and restores (or of `epoch` alone); one without readable sums only where
  allow_unverified. Each one passed over is reported through `warn` (default: a line on
  stderr); none left raises CheckpointError. A checkpoint that vanishes while it is read (a
  training rotating its checkpoints) falls back to the previous one, and the listing is read
  again up to `attempts` times."""
  abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, like)
  found, ts, verified, _ = _restore_latest(run_dir, lambda step_dir: (STATE_ITEM, abstract),
                                           epoch, warn, allow_unverified, attempts)
  return found, ts, verified


def restore_weights(run_dir: Path, like, epoch: int | None = None, warn=None,
                    allow_unverified: bool = False, attempts: int = 3):
  """(epoch, Weights, verified) as restore_checked, from the weights item alone (`like`: a
  TrainingState or its shapes, agents/training.py); from the whole state where a checkpoint
  has no weights item (one written before it)."""
  abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, like)
  item_of = lambda step_dir: ((WEIGHTS_ITEM, abstract.weights())
                              if (step_dir / WEIGHTS_ITEM).is_dir() else (STATE_ITEM, abstract))
  found, restored, verified, item = _restore_latest(run_dir, item_of, epoch, warn,
                                                    allow_unverified, attempts)
  return found, (restored if item == WEIGHTS_ITEM else restored.weights()), verified


def _restore_latest(run_dir: Path, item_of, epoch, warn, allow_unverified: bool,
                    attempts: int):
  """(epoch, restored, verified, item) of the latest checkpoint that verifies and restores;
  item_of(step_dir) -> (the item to read, its abstract tree). A restore of the whole state
  checks every file of the checkpoint, one of another item that item's."""
  warn = warn or (lambda msg: print(msg, file=sys.stderr))
  path = (Path(run_dir) / "checkpoints").absolute()
  for attempt in range(attempts):
    candidates = sorted(steps(run_dir), reverse=True)
    if epoch is not None:
      candidates = [s for s in candidates if s == epoch]
    if not candidates:
      raise CheckpointError(f"no checkpoint under {path}" +
                            (f" for epoch {epoch}" if epoch is not None else ""))
    problems, vanished = [], False
    for i, step in enumerate(candidates):
      step_dir = path / str(step)
      try:
        item, abstract = item_of(step_dir)
        problem, verified = _check(step_dir, allow_unverified, step, warn,
                                   None if item == STATE_ITEM else item)
        if problem is None and not (step_dir / item).is_dir():
          if not step_dir.is_dir():
            raise FileNotFoundError(step_dir)
          problem = f"{step_dir / item} is missing"
        if problem is None:
          try:
            with ocp.StandardCheckpointer() as reader:
              restored = reader.restore(step_dir / item, abstract)
            return step, restored, verified, item
          except FileNotFoundError:
            raise
          except Exception as e:  # orbax and TensorStore report bad files in many forms
            problem = f"orbax could not restore it ({type(e).__name__}: {_first_line(e)})"
      except FileNotFoundError:  # rotated away under us
        problem, vanished = "it was removed while being read", True
      problems.append(f"epoch {step}: {problem}")
      nxt = f"; falling back to epoch {candidates[i + 1]}" if i + 1 < len(candidates) else ""
      warn(f"checkpoint of epoch {step} skipped: {problem}{nxt}")
    if not vanished:
      break
    time.sleep(0.1 * (attempt + 1))
  raise CheckpointError(f"no good checkpoint under {path} ({'; '.join(problems)})")


def _check(step_dir: Path, allow_unverified: bool, step: int, warn, item: str | None = None):
  """(problem or None, verified) of one checkpoint (with `item`: of that item) before its
  restore; FileNotFoundError where the checkpoint itself is gone (a missing file of one still
  there is damage)."""
  reason = unverified_reason(step_dir)
  if reason is None:
    problem = verify(step_dir, item)
    if problem is not None and not step_dir.is_dir():
      raise FileNotFoundError(step_dir)
    return problem, True
  if not step_dir.is_dir():
    raise FileNotFoundError(step_dir)
  if allow_unverified:
    warn(f"checkpoint of epoch {step} is unverified ({reason}): restoring it as "
         "--allow-unverified asks")
    return None, False
  return f"unverified, {reason} (--allow-unverified loads it anyway)", False


def set_aside_after(run_dir: Path, epoch: int, warn=None) -> None:
  """Move the checkpoints later than `epoch` (those a restore passed over) and the entries of
  checkpoints/ that are not complete checkpoints to RUN_DIR/damaged_checkpoints/, so that the
  resumed run can save those epochs anew and orbax never sees the strays."""
  import shutil
  warn = warn or (lambda msg: print(msg, file=sys.stderr))
  path = (Path(run_dir) / "checkpoints").absolute()
  later = [path / str(s) for s in steps(run_dir) if s > epoch]
  for step_dir in later + strays(run_dir):
    aside = Path(run_dir) / "damaged_checkpoints" / step_dir.name
    shutil.rmtree(aside, ignore_errors=True)
    aside.parent.mkdir(exist_ok=True)
    shutil.move(str(step_dir), str(aside))
    what = "the checkpoint of epoch" if step_dir in later else "the incomplete checkpoint entry"
    warn(f"moved {what} {step_dir.name} to {aside}")
