"""The tiny train.py runs of the tests: Reach on the native backend, a few hundred env steps."""

import csv

TINY = dict(env="reach", backend="native", num_envs=2, total_steps=200, n_cycles=1,
            n_batches=2, batch_size=32, buffer_size=1000, num_test_envs=2, checkpoint_every=1,
            seed=3)


def tiny_args(out, **overrides):
  """train.TrainArgs of a tiny run into `out` (TINY with `overrides`)."""
  import train
  return train.TrainArgs(**{**TINY, "out": str(out), **overrides})


def metric_rows(run_dir):
  """metrics.csv rows without the columns that depend on timing."""
  with (run_dir / "metrics.csv").open() as f:
    rows = list(csv.DictReader(f))
  for r in rows:
    r.pop("wall_time"), r.pop("steps_per_s")
  return rows
