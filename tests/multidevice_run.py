"""Run by tests/test_multidevice.py in a process that simulates 4 CPU devices: tiny training
runs on 4 and on 1 device, a 4-device checkpoint resumed on 1 for a third epoch, eval sweeps
on 4 and 1, and the learner's profile (bench/update_profile.py) on the 4-device mesh. Prints
JSON."""

import csv
import json
import shutil
import sys
from pathlib import Path

import jax

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import eval as evaluate  # noqa: E402
import train  # noqa: E402
import update_profile  # noqa: E402
from agents.config import AgentConfig  # noqa: E402
from evaluation import tables  # noqa: E402
from tiny_runs import train_args  # noqa: E402

assert jax.device_count() == 4, jax.devices()
root = Path(sys.argv[1])


def args(out, devices, total_steps=400, resume=False):
  return train_args(env="reach", backend="native", num_envs=4, total_steps=total_steps,
                         n_cycles=1, n_batches=3, batch_size=32, buffer_size=1000,
                         num_test_envs=4, out=str(root / out), checkpoint_every=1, seed=5,
                         devices=devices, resume=resume)


def rows(out):
  with (root / out / "metrics.csv").open() as f:
    # the strategy columns are empty for an env without a box
    return [{k: float(v) for k, v in r.items() if k not in ("wall_time", "steps_per_s") and v}
            for r in csv.DictReader(f)]


# "cut": a copy of the 4-device run, resumed on one device for a third epoch, against "one"
codes = [train.main(args("four", 4)), train.main(args("one", 1, total_steps=600))]
shutil.copytree(root / "four", root / "cut")
codes.append(train.main(args("cut", 1, total_steps=600, resume=True)))
sweeps = {}
for n in (4, 1):
  codes.append(evaluate.main([str(root / "one"), "--episodes", "40", "--record-steps", "8",
                              "--chunk", "16", "--devices", str(n), "--out",
                              str(root / f"eval{n}")]))
  t = tables.read_parquet(root / f"eval{n}" / "episodes.parquet")
  sweeps[n] = {k: [float(x) for x in t[k]] for k in ("return", "target_x", "box_x0")}
profile = update_profile.main(update_profile.Args(
    env="reach", backend="native", seconds=0.05, devices=4, stages=("sample", "adam"),
    agent=AgentConfig(num_envs=4, num_test_envs=4, n_cycles=1, n_batches=2, batch_size=32,
                      buffer_size=1000, hidden=(16, 16))))
print(json.dumps({"codes": codes, "four": rows("four"), "one": rows("one"), "cut": rows("cut"),
                  "eval4": sweeps[4], "eval1": sweeps[1], "profile": profile}))
