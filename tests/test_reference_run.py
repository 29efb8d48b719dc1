"""A seeded tiny Push run gives exactly the metrics recorded in tests/data (made with the code
before the structural refactor that introduced agents/policy.py). Any change to what training
computes shows here; a deliberate one regenerates the files (the command is below).

XLA:CPU compiles for the machine's vector instructions, so the losses' last bits depend on
them (the episodes do not): one reference per kind of CPU the suite runs on, and the run must
match one of them bit for bit."""

import csv
from pathlib import Path
from tiny_runs import train_args

DATA = Path(__file__).parent / "data"
REFERENCES = {  # file: the CPUs it was made on
    "reference_push_metrics.csv": "2026-12-14, the 2-core CPU of that day",
    "reference_push_metrics_avx2.csv": "2026-12-22, 2-core AMD EPYC with AVX2 and no AVX-512",
    "reference_push_metrics_avx512_amd.csv": "2026-12-25, 2-core AMD EPYC (CPU family 26) with "
                                             "AVX-512 and AVX512-BF16",
}
# python train.py --env push --backend native --num-envs 2 --num-test-envs 2 --n-cycles 2
#   --n-batches 3 --batch-size 32 --buffer-size 1000 --total-steps 400 --seed 7
#   --no-critic-layer-norm --policy-average 0 --out RUN   (the tests run the actor, as then)
ARGS = dict(env="push", backend="native", num_envs=2, num_test_envs=2, n_cycles=2, n_batches=3,
            batch_size=32, buffer_size=1000, total_steps=400, seed=7, critic_layer_norm=False,
            policy_average=0.0)


def test_a_seeded_tiny_run_reproduces_the_reference_metrics(tmp_path):
  import train
  assert train.main(train_args(**ARGS, out=str(tmp_path / "run"))) == 0
  with (tmp_path / "run" / "metrics.csv").open() as f:
    got = list(csv.DictReader(f))
  references = {}
  for name in REFERENCES:
    with (DATA / name).open() as f:
      references[name] = list(csv.DictReader(f))
  columns = list(next(iter(references.values()))[0])  # the references' columns are compared
  assert len(got) == 2 and all(len(rows) == 2 for rows in references.values())
  # bit for bit: the CSV holds each float's repr
  run = [{k: g[k] for k in columns} for g in got]
  matched = [name for name, rows in references.items() if run == rows]
  assert matched, f"the run matches none of {list(REFERENCES)}: {run}"
