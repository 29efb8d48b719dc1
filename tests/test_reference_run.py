"""A seeded tiny Push run gives exactly the metrics recorded in tests/data (made with the code
before the structural refactor that introduced agents/policy.py). Any change to what training
computes shows here; a deliberate one regenerates the file (the command is below)."""

import csv
from pathlib import Path
from tiny_runs import train_args

REFERENCE = Path(__file__).parent / "data" / "reference_push_metrics.csv"
# python train.py --env push --backend native --num-envs 2 --num-test-envs 2 --n-cycles 2
#   --n-batches 3 --batch-size 32 --buffer-size 1000 --total-steps 400 --seed 7
#   --no-critic-layer-norm --out RUN
ARGS = dict(env="push", backend="native", num_envs=2, num_test_envs=2, n_cycles=2, n_batches=3,
            batch_size=32, buffer_size=1000, total_steps=400, seed=7, critic_layer_norm=False)


def test_a_seeded_tiny_run_reproduces_the_reference_metrics(tmp_path):
  import train
  assert train.main(train_args(**ARGS, out=str(tmp_path / "run"))) == 0
  with (tmp_path / "run" / "metrics.csv").open() as f:
    got = list(csv.DictReader(f))
  with REFERENCE.open() as f:
    want = list(csv.DictReader(f))
  assert len(got) == len(want) == 2
  for g, w in zip(got, want):
    assert {k: g[k] for k in w} == w  # bit for bit: the CSV holds each float's repr
