"""Data parallelism on 4 simulated CPU devices (in a subprocess: the device count is fixed
when JAX starts)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
  env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4",
             JAX_PLATFORMS="cpu", PYTHONPATH=f"{ROOT}{os.pathsep}{ROOT / 'tests'}")
  out = subprocess.run([sys.executable, str(ROOT / "tests" / "multidevice_run.py"),
                        str(tmp_path_factory.mktemp("md"))], capture_output=True, text=True,
                       env=env, cwd=ROOT, timeout=900)
  assert out.returncode == 0, out.stderr[-3000:]
  return json.loads(out.stdout.strip().splitlines()[-1])


def _close(a, b, tol=1e-3):
  assert len(a) == len(b)
  for ra, rb in zip(a, b):
    for k in ra:
      assert ra[k] == pytest.approx(rb[k], rel=tol, abs=tol), (k, ra[k], rb[k])


def test_four_devices_give_the_metrics_of_one(runs):
  assert runs["codes"] == [0] * 5
  assert len(runs["four"]) == 2 and len(runs["one"]) == 3
  _close(runs["four"], runs["one"][:2])


def test_a_four_device_checkpoint_resumes_on_one(runs):
  _close(runs["cut"], runs["one"])  # its first two epochs the 4-device run's, the third resumed


def test_an_eval_sweep_sharded_over_four_devices_equals_one(runs):
  for k, v in runs["eval1"].items():
    assert len(v) == 40
    assert v == pytest.approx(runs["eval4"][k], abs=1e-4), k


def test_the_update_profile_runs_on_the_four_device_mesh(runs):
  p = runs["profile"]
  assert p["devices"] == 4 and p["batch_size"] == 32
  assert [r["stage"] for r in p["stages"]] == ["sample", "adam"] and p["grad_steps_per_s"] > 0
