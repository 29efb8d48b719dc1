"""Behaviour labels on scripted episodes, the table, every figure, and a rendered frame."""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from evaluation import figures, tables
from mjx_envs import behaviour
from tiny_runs import train_args
from mjx_envs.scripted import (episode_records, grab_plan, native_env, punch_plan, push_plan,
                               reset_with_box, run_script_fingers)

ROOT = Path(__file__).resolve().parents[1]
STRATEGY = {name: code for code, name in enumerate(behaviour.BEHAVIOURS)}


def _summary(env, plan, box_xy=(0.10, 0.0)):
  state = reset_with_box(env, jax.random.PRNGKey(0), box_xy)
  flags, box_pos, reward = episode_records(run_script_fingers(env, state, plan))
  s = behaviour.episode_summary(flags, box_pos, reward, env.scene.box_rest_z)
  return {k: np.asarray(v) for k, v in s.items()}, flags


def test_grasp_lift_throw_is_a_grab():
  env = native_env("wall")
  s, flags = _summary(env, grab_plan(env.scene.box_rest_z))
  assert flags["grasped"].any()
  assert int(s["strategy"]) == STRATEGY["grab"] and int(s["attempts"]) == 1
  assert float(s["box_peak_height"]) > 0.1


def test_press_and_release_strike_over_the_wall_is_a_punch():
  env = native_env("wall")
  s, flags = _summary(env, punch_plan())
  assert not flags["grasped"].any()
  assert int(s["strategy"]) == STRATEGY["punch"] and bool(s["crossed_barrier"])
  assert int(s["attempts"]) >= 1


def test_slow_push_along_the_table_is_a_push():
  env = native_env("wall")
  s, flags = _summary(env, push_plan(env.scene.box_rest_z))
  assert flags["touching"].any() and not flags["grasped"].any()
  assert float(s["box_peak_height"]) < behaviour.LAUNCH_HEIGHT  # hops, no launch
  assert int(s["strategy"]) == STRATEGY["push"]
  assert not bool(s["crossed_barrier"])


def test_no_contact_is_none_and_success_bookkeeping():
  T = 6
  flags = {k: np.zeros(T, bool) for k in ("touching", "grasped", "box_on_table", "box_airborne",
                                          "crossed_barrier", "in_ditch", "is_success")}
  flags["is_success"][3:] = True
  box = np.zeros((T + 1, 3), np.float32)
  s = behaviour.episode_summary(flags, box, -(~flags["is_success"]).astype(np.float32), 0.0)
  assert int(s["strategy"]) == STRATEGY["none"] and int(s["attempts"]) == 0
  assert int(s["first_success_step"]) == 3 and int(s["steps_left"]) == 2
  assert float(s["return"]) == -3.0 and bool(s["success"])
  flags["touching"][[0, 1, 4]] = True  # two contact runs
  assert int(behaviour.episode_summary(flags, box, np.zeros(T), 0.0)["attempts"]) == 2


def _tiny_table(n=40, seed=0):
  rng = np.random.default_rng(seed)
  cols = {
      "episode": np.arange(n), "target_x": rng.uniform(0.25, 0.55, n),
      "target_y": rng.uniform(-0.15, 0.15, n), "box_x0": rng.uniform(-0.1, 0.1, n),
      "box_y0": rng.uniform(-0.1, 0.1, n), "return": -rng.integers(5, 60, n).astype(float),
      "success": rng.random(n) < 0.6, "first_success_step": rng.integers(-1, 60, n),
      "steps_left": rng.integers(0, 50, n), "attempts": rng.integers(0, 4, n),
      "strategy": rng.integers(0, 4, n), "box_peak_height": rng.uniform(0, 0.2, n),
      "crossed_barrier": rng.random(n) < 0.5, "fell_in_ditch": np.zeros(n, bool),
      "physics_fault": np.zeros(n, bool)}
  cols["target_distance"] = np.hypot(cols["target_x"], cols["target_y"])
  cols["target_height"] = np.zeros(n)  # Wall's targets: on the table
  return cols


def test_a_table_of_an_older_sweep_without_target_height_is_rewritten_without_it(tmp_path):
  cols = {k: v for k, v in _tiny_table().items() if k != "target_height"}
  tables.write_parquet(cols, tmp_path / "old.parquet")
  back = tables.read_parquet(tmp_path / "old.parquet")
  assert tuple(back) == tuple(c for c in tables.COLUMNS if c != "target_height")
  assert not tables.varies_in_height(back)
  with pytest.raises(KeyError):  # every other column is required
    tables.to_table({k: v for k, v in cols.items() if k != "success"})


def test_height_rows_band_the_targets_and_leave_out_faulty_episodes():
  h = np.array([-0.02, 0.0, 0.005, 0.05, 0.149, 0.15, 0.2, 0.31, 0.45, 0.4])
  success = np.array([1, 1, 0, 1, 1, 0, 1, 0, 0, 1], bool)
  first = np.array([3, 0, -1, 9, 20, 30, 12, 25, -1, 14])  # >= 0: reached at some step
  fault = np.zeros(10, bool)
  fault[9] = True  # a faulty success at 0.40 m: left out
  table = {"target_height": h, "success": success, "first_success_step": first,
           "physics_fault": fault}
  rows = tables.height_rows(table)
  assert [(r["height_low"], r["height_high"]) for r in rows] == \
      [(-np.inf, 0.01), (0.01, 0.15), (0.15, 0.30), (0.30, np.inf)]
  assert [r["episodes"] for r in rows] == [3, 2, 2, 2]
  assert [r["success_rate"] for r in rows] == [pytest.approx(2 / 3, abs=1e-4), 1.0, 0.5, 0.0]
  assert [r["reached_rate"] for r in rows] == [pytest.approx(2 / 3, abs=1e-4), 1.0, 1.0, 0.5]
  assert [tables.height_label(r) for r in rows] == \
      ["below 0.01 m", "0.01-0.15 m", "0.15-0.30 m", "0.30 m and up"]
  assert tables.varies_in_height(table)
  assert not tables.varies_in_height({**table, "target_height": np.full(10, 0.2)})
  assert not tables.varies_in_height({k: v for k, v in table.items() if k != "target_height"})
  empty = tables.height_rows({**table, "target_height": np.zeros(10)})
  assert [r["episodes"] for r in empty] == [9, 0, 0, 0] and np.isnan(empty[1]["success_rate"])


def test_table_roundtrip_and_summary(tmp_path):
  cols = _tiny_table()
  tables.write_parquet(cols, tmp_path / "e.parquet")
  t = tables.read_parquet(tmp_path / "e.parquet")
  assert tuple(t) == tables.COLUMNS
  assert set(t["strategy"]) <= set(behaviour.BEHAVIOURS)
  rows = {r["strategy"]: r for r in tables.write_summary(t, tmp_path / "s.csv")}
  assert rows["all"]["episodes"] == 40 and rows["physics_fault"]["episodes"] == 0
  assert sum(rows[s]["episodes"] for s in behaviour.BEHAVIOURS) == 40
  assert rows["all"]["success_rate"] == pytest.approx(np.mean(cols["success"]), abs=1e-4)


def test_every_figure_is_drawn_from_a_tiny_table(tmp_path):
  cols = _tiny_table()
  tables.write_parquet(cols, tmp_path / "e.parquet")
  t = tables.read_parquet(tmp_path / "e.parquet")
  figures.return_vs_distance(t, tmp_path / "a.png")
  figures.attempts_vs_steps_left(t, tmp_path / "b.png")
  figures.success_density({"wall": t, "ditch": tables.read_parquet(tmp_path / "e.parquet")},
                          tmp_path / "d.png")
  T, n = 8, 3
  rng = np.random.default_rng(1)
  records = {"observation": rng.normal(size=(n, T + 1, 25)), "action": rng.normal(size=(n, T, 4)),
             "desired_goal": rng.normal(size=(n, 3)), "box_pos": rng.normal(size=(n, T + 1, 3))}
  for k in ("touching", "grasped", "box_airborne", "is_success"):
    records[k] = rng.random((n, T)) < 0.5
  from mjx_envs.readout import observation_layout
  figures.episode_panels(records, [(0, "grab"), (2, "punch")], 0.046, tmp_path / "c.png",
                         observation_layout(True, False))
  run = tmp_path / "run"
  run.mkdir()
  (run / "metrics.csv").write_text("epoch,env_steps,test_return\n1,100,-50\n2,200,-30\n")
  figures.training_curves([run, run], tmp_path / "e.png")
  for name in "abcde":
    assert (tmp_path / f"{name}.png").stat().st_size > 5000


def _gl_available():
  os.environ.setdefault("MUJOCO_GL", "egl")
  from evaluation import video
  try:
    video.make_renderer(native_env("wall").mj_model, 64, 64).close()
    return True, ""
  except video.NoGLError as e:
    return False, str(e)


def test_one_rendered_frame():
  ok, why = _gl_available()
  if not ok:
    pytest.skip(f"no offscreen GL here: {why}")
  from evaluation import video
  env = native_env("wall")
  renderer = video.make_renderer(env.mj_model, 96, 128)
  frames = video.replay_frames(env, (0.05, 0.1), np.array([0.4, 0.0, 0.425]),
                               np.zeros((2, 4), np.float32), renderer)
  renderer.close()
  assert len(frames) == 3 and frames[0].shape == (96, 128, 3)
  assert frames[0].std() > 5  # a scene, not a blank image


@pytest.fixture(scope="module")
def push_run(tmp_path_factory):
  """A one-epoch tiny Push run with a scene setting of its own (n_substeps=8)."""
  import train
  run = tmp_path_factory.mktemp("push") / "run"
  assert train.main(train_args(
      env="push", backend="native", num_envs=2, total_steps=100, n_cycles=1, n_batches=2,
      batch_size=32, buffer_size=1000, num_test_envs=2, out=str(run),
      env_set=("n_substeps=8",))) == 0
  return run


def test_eval_of_a_run_uses_its_env_settings_and_reports_the_sweep_time(push_run, tmp_path,
                                                                         capsys):
  import eval as evaluate
  run = push_run
  env, _, _, epoch = evaluate.load_run(run, "native")
  assert env.config.n_substeps == 8 and epoch == 1
  assert evaluate.main([str(run), "--episodes", "6", "--record-steps", "2", "--chunk", "4",
                        "--backend", "native"]) == 0
  full = tables.read_parquet(run / "eval" / "episodes.parquet")
  assert len(full["episode"]) == 6
  err = capsys.readouterr().err
  assert "episodes in" in err
  # Push's targets lie on the table, at the puck's height: no table by height
  np.testing.assert_allclose(full["target_height"], 0.0, atol=1e-3)
  assert not (run / "eval" / "by_height.csv").exists() and "by target height" not in err
  # the slim copy (no replay) evaluates to the same table
  small = tmp_path / "small"
  assert evaluate.main(["slim", str(run), "--out", str(small)]) == 0
  assert json.loads((small / "config.json").read_text())["buffer_size"] == 2 * env.episode_length
  assert evaluate.main([str(small), "--episodes", "6", "--record-steps", "2", "--chunk", "4",
                        "--backend", "native"]) == 0
  slimmed = tables.read_parquet(small / "eval" / "episodes.parquet")
  assert set(slimmed) == set(full)
  for k in full:
    np.testing.assert_array_equal(slimmed[k], full[k])
  assert evaluate.main(["slim", str(run), "--out", str(small)]) == 2


def test_eval_of_targets_at_several_heights_writes_success_by_height(tmp_path, capsys):
  import eval as evaluate
  import train
  from tiny_runs import tiny_args
  run = tmp_path / "reach"  # Reach's targets lie up to 15 cm above and below the gripper
  assert train.main(tiny_args(run, total_steps=100)) == 0
  assert evaluate.main([str(run), "--episodes", "24", "--record-steps", "0", "--chunk", "24",
                        "--backend", "native"]) == 0
  err = capsys.readouterr().err
  table = tables.read_parquet(run / "eval" / "episodes.parquet")
  h = np.asarray(table["target_height"])
  assert h.min() < 0.0 < h.max() and np.abs(h).max() <= 0.15 + 1e-3
  with (run / "eval" / "by_height.csv").open() as f:
    rows = list(csv.DictReader(f))
  assert [int(r["episodes"]) for r in rows] == \
      [int(np.sum(h < 0.01)), int(np.sum((h >= 0.01) & (h < 0.15))), int(np.sum(h >= 0.15)), 0]
  below = np.asarray(table["success"]).astype(bool)[h < 0.01]
  assert float(rows[0]["success_rate"]) == pytest.approx(below.mean(), abs=1e-4)
  assert "by target height" in err and "below 0.01 m" in err


def test_panel_picks_index_the_records_and_skip_faulty_episodes():
  import eval as evaluate
  table = {"strategy": np.array(["grab", "grab", "punch", "push", "grab", "push"]),
           "success": np.array([1, 1, 0, 1, 0, 1]),
           "crossed_barrier": np.array([1, 0, 0, 0, 0, 1]),
           "physics_fault": np.array([True, False, False, False, False, False])}
  picks = evaluate.pick_panel_episodes({}, table, 6)
  # episode 0 is a faulty "success": the successful grab shown is episode 1, at its own index;
  # of the successful pushes the one over the barrier (5) comes before the first (3)
  assert picks == [(1, "grab, success (ep 1)"), (5, "push, success, over the barrier (ep 5)"),
                   (4, "grab, miss (ep 4)"), (2, "punch, miss (ep 2)")]


def test_render_kinds_writes_one_gif_per_kind_named_by_it(push_run, tmp_path):
  ok, why = _gl_available()
  if not ok:
    pytest.skip(f"no offscreen GL here: {why}")
  import eval as evaluate
  out = tmp_path / "sweep"
  assert evaluate.main([str(push_run), "--episodes", "8", "--record-steps", "8", "--chunk", "8",
                        "--backend", "native", "--render", "3", "--render-kinds",
                        "--out", str(out)]) == 0
  table = tables.read_parquet(out / "episodes.parquet")
  want = []
  for ok in (True, False):  # the panel's order: successes first, then by strategy
    for name in ("grab", "punch", "push", "none"):
      idx = np.flatnonzero((table["strategy"] == name) & (table["success"].astype(bool) == ok))
      if idx.size:
        want.append(f"episode_{idx[0]:03d}_{name}_{'success' if ok else 'miss'}.gif")  # no barrier
  got = sorted(p.name for p in (out / "videos").iterdir())
  assert got == sorted(want[:3]) and got


def test_gl_is_asked_for_only_with_render():
  """Without --render eval.py leaves MUJOCO_GL alone (a host without libEGL can still run a
  sweep); with it a GL back end that cannot load is one clear EvalError (fresh process, since
  mujoco fixes its GL back end on first import)."""
  script = ("import os, eval\n"
            "eval.select_gl(0)\n"
            "print('unset' if 'MUJOCO_GL' not in os.environ else 'set')\n"
            "os.environ['MUJOCO_GL'] = 'no-such-gl'\n"
            "try:\n"
            "  eval.select_gl(1)\n"
            "except eval.EvalError as e:\n"
            "  print('error:', e)\n")
  env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
  out = subprocess.run([sys.executable, "-c", script], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=120)
  assert out.returncode == 0, out.stderr
  lines = out.stdout.splitlines()
  assert lines[0] == "unset"
  assert lines[1].startswith("error: --render needs offscreen GL") and "no-such-gl" in lines[1]


# each committed policy with a success rate well under its measured one (RESULTS.md, "The
# finger friction": Wall 0.58, Ditch 0.33, Wall-TargetNear 0.44 over 20,000 native episodes;
# 128 episodes put the thresholds 4-5 standard errors below); a fresh policy succeeded in 0
# (Wall, Ditch) and 0.002 (Wall-TargetNear) of 512 such episodes, two inits each
PRETRAINED = {"wall": 0.35, "ditch": 0.15, "wall_target_near": 0.22}


@pytest.mark.parametrize("name", sorted(PRETRAINED))
def test_a_pretrained_policy_evaluates_on_a_fresh_clone(tmp_path, name):
  """pretrained/NAME (committed, < 1 MB) loads, verifies its checksum and succeeds: a trained
  policy of its own env, not a fresh one."""
  import eval as evaluate
  root = Path(__file__).resolve().parents[1]
  policy = root / "pretrained" / name
  assert sum(p.stat().st_size for p in policy.iterdir()) < 1_000_000
  assert json.loads((policy / "config.json").read_text())["env"] == name
  assert evaluate.main([str(policy), "--episodes", "128", "--record-steps", "0", "--chunk", "128",
                        "--backend", "native", "--out", str(tmp_path / "eval")]) == 0
  rows = {r["strategy"]: r for r in csv.DictReader((tmp_path / "eval" / "summary.csv").open())}
  assert int(rows["all"]["episodes"]) == 128
  assert float(rows["all"]["success_rate"]) > PRETRAINED[name]
