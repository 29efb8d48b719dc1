"""One writer per run directory: RUN_DIR/.lock, held with flock by the training that writes it.

The lock file names its owner (pid and host) for the message a second writer gets. flock
locks die with their process, so the lock of a killed training is free at once (its file,
left behind, is taken over). Readers (eval.py) never take it.
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
from pathlib import Path

LOCK_FILE = ".lock"


class BusyError(Exception):
  """The run directory has a live writer; the message is one line."""


class RunLock:
  """The held lock of a run directory; release() gives it back (and removes a directory that
  acquire created and that holds nothing else)."""

  def __init__(self, run_dir: Path, fd: int, created: bool):
    self.run_dir, self.fd, self.created = Path(run_dir), fd, created

  def release(self) -> None:
    if self.fd is None:
      return
    path = self.run_dir / LOCK_FILE
    try:
      path.unlink()  # before the unlock: a waiting writer re-checks the inode it locked
    except FileNotFoundError:
      pass
    os.close(self.fd)
    self.fd = None
    if self.created:
      try:
        self.run_dir.rmdir()  # only where nothing else was written
      except OSError:
        pass


def owner(path: Path) -> str:
  """Who holds a lock file, as its owner wrote it."""
  try:
    info = json.loads(path.read_text())
    return f"pid {info['pid']} on {info['host']}"
  except (OSError, ValueError, KeyError, TypeError):
    return "another process"


def acquire(run_dir: Path) -> RunLock:
  """Take RUN_DIR's lock (creating the directory); BusyError where a live process holds it,
  OSError where the directory cannot be created or written."""
  run_dir = Path(run_dir)
  created = not run_dir.exists()
  run_dir.mkdir(parents=True, exist_ok=True)
  path = run_dir / LOCK_FILE
  while True:
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
      fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
      os.close(fd)
      raise BusyError(f"{run_dir} is being written by {owner(path)} (its {LOCK_FILE} is held); "
                      "wait for that training to end, or choose another --out") from None
    # a releasing owner unlinks the file before unlocking: a lock on an unlinked file is none
    try:
      same = os.fstat(fd).st_ino == os.stat(path).st_ino
    except FileNotFoundError:
      same = False
    if same:
      break
    os.close(fd)
  os.ftruncate(fd, 0)
  os.write(fd, json.dumps({"pid": os.getpid(), "host": socket.gethostname()}).encode())
  return RunLock(run_dir, fd, created)
