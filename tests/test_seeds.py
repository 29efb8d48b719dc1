"""train.py --seeds: one ordinary run directory per seed, trained side by side."""

import csv
import json

from tiny_runs import train_args


def _rows(run_dir):
  with (run_dir / "metrics.csv").open() as f:
    return [{k: v for k, v in r.items() if k not in ("wall_time", "steps_per_s")}
            for r in csv.DictReader(f)]


def test_seeds_train_side_by_side_into_their_own_runs_and_resume_each(tmp_path):
  import train
  base = dict(env="reach", backend="native", num_envs=2, n_cycles=1, n_batches=2,
              batch_size=32, buffer_size=1000, num_test_envs=2, checkpoint_every=1)
  out = tmp_path / "reach"
  assert train.main(train_args(**base, total_steps=100, out=str(out), seeds=(4, 5))) == 0
  dirs = [tmp_path / "reach-s4", tmp_path / "reach-s5"]
  for seed, d in zip((4, 5), dirs):
    assert json.loads((d / "config.json").read_text())["seed"] == seed
    assert len(_rows(d)) == 1 and (d / "train.log").exists()
  assert _rows(dirs[0]) != _rows(dirs[1])  # different seeds, different runs
  # --resume continues every seed
  assert train.main(train_args(**base, total_steps=200, out=str(out), seeds=(4, 5),
                                    resume=True)) == 0
  assert [len(_rows(d)) for d in dirs] == [2, 2]
  assert train.main(train_args(**base, out=str(out), seeds=(4, 4))) == 2
