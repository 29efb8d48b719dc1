"""Ctrl-C and SIGTERM as a stop request, from a process's first instruction to its end, and the
wait on work in a worker thread that keeps the request prompt. No heavy imports: train.py
installs it before JAX starts."""

from __future__ import annotations

import os
import signal
import sys


class Interrupted(Exception):
  """Ctrl-C (or SIGTERM) before the first epoch; reported as one line."""


class StopRequest:
  """Ctrl-C and SIGTERM (batch schedulers send it) as a request. Before the first epoch it
  ends the run at the next check (`check`, or the wait for the compile); during training the
  epoch finishes and is checkpointed; a second one aborts at once."""

  def __init__(self):
    self.asked, self.training, self.previous = False, False, None

  def __call__(self, signum, frame):
    if self.asked:  # the second: abort now, even inside a running epoch
      print("\naborted; the last checkpoint is kept", file=sys.stderr)
      os._exit(130)
    self.asked = True
    if self.training:
      print("\ninterrupt: finishing this epoch, then checkpointing (Ctrl-C again to abort)",
            file=sys.stderr)

  def check(self) -> None:
    if self.asked and not self.training:
      raise Interrupted("interrupted before training started; nothing of this run was "
                        "written")

  def uninstall(self) -> None:
    if self.previous is not None:
      signal.signal(signal.SIGINT, self.previous[0])
      signal.signal(signal.SIGTERM, self.previous[1])
      self.previous = None


def install_stop() -> StopRequest:
  """The process's StopRequest, installed as the SIGINT and SIGTERM handler (once: a later
  call returns the one in place)."""
  current = signal.getsignal(signal.SIGINT)
  if isinstance(current, StopRequest):
    return current
  stop = StopRequest()
  stop.previous = (current, signal.getsignal(signal.SIGTERM))
  signal.signal(signal.SIGINT, stop)
  signal.signal(signal.SIGTERM, stop)
  return stop


def in_worker(fn, *fn_args, stop: StopRequest | None = None, poll_s: float = 0.05):
  """fn(*fn_args) run in a worker thread: Python runs signal handlers in the main thread
  only, and not while it blocks inside XLA, so the main thread waits here in short joins and a
  Ctrl-C is seen at once. Before training (stop.training false) a Ctrl-C leaves the worker
  and raises Interrupted."""
  import threading
  out = {}

  def work():
    try:
      out["result"] = fn(*fn_args)
    except BaseException as e:  # re-raised in the main thread
      out["error"] = e

  worker = threading.Thread(target=work, daemon=True)
  worker.start()
  while worker.is_alive():
    worker.join(poll_s)
    if stop is not None:
      stop.check()
  if "error" in out:
    raise out["error"]
  return out["result"]
