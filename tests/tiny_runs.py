"""The tiny train.py runs of the tests: Reach on the native backend, a few hundred env steps."""

import csv

TINY = dict(env="reach", backend="native", num_envs=2, total_steps=200, n_cycles=1,
            n_batches=2, batch_size=32, buffer_size=1000, num_test_envs=2, checkpoint_every=1,
            seed=3, critic_layer_norm=False)  # the loop's mechanics; layer norm costs CPU time


def train_args(**settings):
  """train.TrainArgs from flat settings as train.py's flags give them: the agent's fields over
  the backend's preset (as the CLI does), the rest the run's."""
  import dataclasses
  from agents.config import AgentConfig, preset
  import train
  agent_names = {f.name for f in dataclasses.fields(AgentConfig)}
  agent = {k: v for k, v in settings.items() if k in agent_names}
  run = {k: v for k, v in settings.items() if k not in agent_names}
  base = preset(run.get("preset", "default"), run["backend"])
  return train.TrainArgs(**run, agent=base.replace(**agent))


def tiny_args(out, **overrides):
  """train.TrainArgs of a tiny run into `out` (TINY with `overrides`)."""
  return train_args(**{**TINY, "out": str(out), **overrides})


def metric_rows(run_dir):
  """metrics.csv rows without the columns that depend on timing."""
  with (run_dir / "metrics.csv").open() as f:
    rows = list(csv.DictReader(f))
  for r in rows:
    r.pop("wall_time"), r.pop("steps_per_s")
  return rows
