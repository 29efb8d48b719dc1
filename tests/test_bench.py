"""The benchmark scripts run and print the figures their users read (tiny sizes; no timing
is asserted)."""

import csv
import dataclasses
import json
from pathlib import Path

import jax
import pytest

# the bench scripts import as modules: pyproject.toml puts bench/ on pytest's pythonpath
import compile_epoch
import env_throughput
import train_throughput
import warp_kernel_build
from agents.config import AgentConfig


TINY_AGENT = AgentConfig(num_envs=2, num_test_envs=1, batch_size=16, n_batches=2, buffer_size=500)


def test_env_throughput_json_rows(capsys):
  env_throughput.main(env_throughput.Args(env="push", backend="native", batch=(2, 4), steps=3,
                                          seconds=0.05, json=True, env_set=("n_substeps=5",)))
  rows = json.loads(capsys.readouterr().out)
  assert [r["batch"] for r in rows] == [2, 4]
  for r in rows:
    assert r["env_steps_per_s"] > 0 and r["compile_s"] >= 0 and r["backend"] == "native"
    assert r["overrides"] == {"n_substeps": 5}


def test_train_throughput_json_object(capsys):
  train_throughput.main(train_throughput.Args(
      env="reach", backend="native", seconds=0.05, json=True, agent=TINY_AGENT))
  out = json.loads(capsys.readouterr().out)
  for k in ("compile_s", "collect_env_steps_per_s", "grad_steps_per_s",
            "end_to_end_env_steps_per_s", "peak_memory_bytes"):
    assert k in out
  assert out["grad_steps_per_s"] > 0 and out["end_to_end_env_steps_per_s"] > 0
  assert abs(sum(out["share"].values()) - 1.0) < 0.01


def test_train_throughput_update_only_times_the_gradient_steps(capsys):
  train_throughput.main(train_throughput.Args(
      env="reach", backend="native", seconds=0.05, json=True, update_only=True, agent=TINY_AGENT,
      env_set=("n_substeps=5",)))
  out = json.loads(capsys.readouterr().out)
  assert out["grad_steps_per_s"] > 0
  assert out["samples_per_s"] == pytest.approx(out["grad_steps_per_s"] * 16, rel=0.01)
  assert out["collect_env_steps_per_s"] is None and out["end_to_end_env_steps_per_s"] is None
  assert out["flop_share"] is None  # no known peak for a CPU
  train_throughput.main(train_throughput.Args(
      env="reach", backend="native", seconds=0.05, json=True, update_only=True, agent=TINY_AGENT,
      env_set=("n_substeps=5",), peak_tflops=0.5))
  out = json.loads(capsys.readouterr().out)
  # both rounded to 4 decimals: the share's error up to 0.5e-4 + 0.5e-4 / 0.5
  assert out["flop_share"] == pytest.approx(out["matmul_tflops"] / 0.5, rel=0.01, abs=1.6e-4)


def test_update_profile_times_each_stage_against_the_matmul_yardstick(capsys):
  import update_profile
  from agents.training import DDPGHER
  from mjx_envs.scripted import native_env
  env = native_env("reach")
  # reach: observation 10, goal 3, action 4; hidden 256 x 3 (the default)
  agent = DDPGHER(env, TINY_AGENT)
  mlp = lambda n_in, n_out: n_in * 256 + 2 * 256 * 256 + 256 * n_out
  actor, critic = mlp(13, 4), mlp(17, 1)
  assert update_profile.matmul_macs_per_sample(agent) == 4 * actor + 6 * critic
  out = update_profile.main(update_profile.Args(env="reach", backend="native", agent=TINY_AGENT,
                                                seconds=0.05, json=True))
  printed = json.loads(capsys.readouterr().out)
  assert [r["stage"] for r in printed["stages"]] == list(update_profile.STAGES)
  assert printed["samples_per_s"] == pytest.approx(printed["grad_steps_per_s"] * 16, rel=0.01)
  assert out["replay_episodes"] == agent.capacity
  ops = printed["step_ops"]
  assert ops["total"] == sum(ops["by_op"].values()) and ops["by_op"]["fusion"] > 0
  assert not set(ops["by_op"]) & update_profile.NOT_KERNELS
  # the critic's layer norm adds its statistics' and backward's operations to the step
  ln = dataclasses.replace(TINY_AGENT, critic_layer_norm=True)
  ln_agent = DDPGHER(env, ln)
  ln_ops = update_profile.step_ops(ln_agent, ln_agent.init(jax.random.PRNGKey(0)))
  assert ln_ops["total"] > ops["total"]
  # a subset of the stages: tests/test_multidevice.py (sample and adam on four devices)
  with pytest.raises(SystemExit, match="must include adam"):
    update_profile.main(update_profile.Args(env="reach", agent=TINY_AGENT, stages=("sample",)))
  assert out["devices"] == 1
  with pytest.raises(SystemExit, match="--devices 2: this process sees 1 device"):
    update_profile.main(update_profile.Args(env="reach", agent=TINY_AGENT, devices=2))


def test_entry_ops_counts_the_entry_computations_launching_instructions():
  import update_profile
  hlo = """HloModule m

%fused_add (p0: f32[4], p1: f32[4]) -> f32[4] {
  %p0 = f32[4]{0} parameter(0)
  %p1 = f32[4]{0} parameter(1)
  ROOT %add = f32[4]{0} add(%p0, %p1)
}

ENTRY %main (a: f32[4], b: f32[4,4]) -> (f32[4], s32[]) {
  %a = f32[4]{0} parameter(0)
  %b = f32[4,4]{1,0} parameter(1)
  %c = s32[] constant(1)
  %gemm = (f32[4]{0}, s8[64]{0}) custom-call(%b, %a), custom_call_target="__cublas$gemm"
  %g = f32[4]{0} get-tuple-element(%gemm), index=0
  %f = f32[4]{0} fusion(%g, %a), kind=kLoop, calls=%fused_add
  %f2 = f32[4]{0} fusion(%f, %a), kind=kLoop, calls=%fused_add
  %cp = f32[4]{0} copy(%f2)
  ROOT %t = (f32[4]{0}, s32[]) tuple(%cp, %c)
}
"""
  # the fused computation's own instructions and what launches nothing are not counted
  assert update_profile.entry_ops(hlo) == {"custom-call": 1, "fusion": 2, "copy": 1}


def test_physics_phases_times_only_what_a_stage_computes():
  import jax.numpy as jnp
  import physics_phases
  d = {"kept": jnp.ones((3, 2)), "changed": jnp.arange(6.0).reshape(3, 2)}
  fn = lambda m, d: {"kept": d["kept"], "changed": d["changed"] * m}
  out = physics_phases.changed_leaves(fn, 2.0)(d)
  assert len(out) == 1 and (out[0] == d["changed"] * 2.0).all()


def test_compile_epoch_compiles_both_forms_of_the_epoch(capsys):
  out = compile_epoch.main(compile_epoch.Args(env="reach", backend="native", json=True))
  assert json.loads(capsys.readouterr().out) == out
  for form in compile_epoch.FORMS:
    t = out[form]
    assert t["compile_s"] > 0 and t["total_s"] >= t["trace_s"] + t["compile_s"] - 0.02
  # the test rollout after the cycles is a second copy of the env step in the program
  assert out["after_cycles"]["hlo_lines"] > out["in_cycles"]["hlo_lines"]
  assert out["ratio"] == pytest.approx(
      out["in_cycles"]["total_s"] / out["after_cycles"]["total_s"], abs=0.01)
  with pytest.raises(SystemExit, match="unknown form"):
    compile_epoch.main(compile_epoch.Args(env="reach", backend="native", forms=("both",)))


def test_brax_ppo_trains_on_reach_native_and_the_bench_measures_final_step_success():
  """brax's own PPO through mjx_envs/brax_env.py (one training for the adapter and the
  bench): brax's metrics are finite and whole-episode, the bench's curve a share of its test
  episodes at each evaluation."""
  import brax_ppo
  import numpy as np
  import mjx_envs
  result = brax_ppo.main(brax_ppo.Args(env="reach", backend="native", steps=2000, num_envs=8,
                                       num_evals=2, test_episodes=4, hidden=(16, 16)))
  assert result["backend"] == "native" and result["env_steps_per_s"] > 0
  steps = [p["env_steps"] for p in result["curve"]]
  assert steps[0] == 0 and steps[-1] >= 2000 and steps == sorted(steps)
  # success is a share of 4 episodes
  assert all(p["success"] in (0.0, 0.25, 0.5, 0.75, 1.0) for p in result["curve"])
  m = result["brax_metrics"]
  for k in ("training/policy_loss", "training/v_loss", "eval/episode_reward",
            "eval/episode_is_success", "eval/episode_physics_fault"):
    assert np.isfinite(m[k]), k
  T = mjx_envs.make("reach", backend="native").episode_length
  assert m["eval/avg_episode_length"] == T and -T <= m["eval/episode_reward"] <= 0
  assert m["eval/episode_physics_fault"] == 0
  assert result["params_finite"] is True  # the normaliser's, policy's and value's final weights
  with pytest.raises(SystemExit, match="--hidden must be one or more layer widths >= 1"):
    brax_ppo.main(brax_ppo.Args(hidden=(16, 0)))


def test_compile_epoch_takes_the_agent_settings_test_envs_resolved(capsys):
  """num_test_envs None (min(num_envs, 1000)) sizes the env and the after-cycles rollout."""
  agent = AgentConfig(num_envs=2, num_test_envs=None, n_cycles=1, n_batches=1, batch_size=8,
                      buffer_size=1000)
  out = compile_epoch.main(compile_epoch.Args(env="reach", backend="native", agent=agent,
                                              forms=("after_cycles",), json=True))
  assert out["num_envs"] == 2 and out["after_cycles"]["hlo_lines"] > 0


def test_push_side_by_side_plot_draws_the_committed_curves(tmp_path):
  import plot_push_side_by_side as plot
  docs = Path(__file__).resolve().parents[1] / "docs"
  out = tmp_path / "push.png"
  plot.main(plot.Args(sb3=str(docs / "sb3_push_long.json"),
                      ours=str(docs / "push_cpu_4env_metrics.csv"),
                      ours_other_seed=str(docs / "push_cpu_4env_s1_metrics.csv"),
                      ours_defaults=str(docs / "push_cpu_defaults_metrics.csv"),
                      ppo=str(docs / "brax_ppo_push_cpu.json"), out=str(out)))
  assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000


def test_push_side_by_side_plot_names_a_missing_curve_file(tmp_path):
  import plot_push_side_by_side as plot
  with pytest.raises(SystemExit, match="no such curve file: .*nope.json"):
    plot.main(plot.Args(sb3=str(tmp_path / "nope.json"), out=str(tmp_path / "p.png")))
  assert not (tmp_path / "p.png").exists()


def test_episode_digest_bins_target_x_and_keeps_a_subset(tmp_path):
  import numpy as np
  import episode_digest
  from evaluation import tables
  from mjx_envs.behaviour import BEHAVIOURS
  n = 400
  far = np.arange(n) >= n // 2
  x = np.where(far, 0.50, 0.26) + np.linspace(0, 0.04, n)  # two clusters, one per bin
  # near targets: grabs that all succeed; far ones: punches, half of them succeed; one fault
  strategy = np.where(far, BEHAVIOURS.index("punch"), BEHAVIOURS.index("grab"))
  success = ~far | (np.arange(n) % 2 == 0)
  # far punches all reach the target at some step, but only the successes stay there; a
  # quarter of the far boxes cross the barrier
  first_success_step = np.where(far | success, 10, -1)
  crossed = far & (np.arange(n) % 4 == 1)
  fault = np.zeros(n, bool)
  fault[0] = True
  cols = {c: np.zeros(n) for c in tables.COLUMNS}
  cols.update(episode=np.arange(n), target_x=x, strategy=strategy, success=success,
              first_success_step=first_success_step, crossed_barrier=crossed,
              physics_fault=fault)
  tables.write_parquet(cols, tmp_path / "episodes.parquet")
  episode_digest.main(episode_digest.Args(str(tmp_path / "episodes.parquet"),
                                          str(tmp_path / "d"), bins=2, keep=50))
  rows = list(csv.DictReader(open(tmp_path / "d_by_x.csv")))
  assert [int(r["episodes"]) for r in rows] == [199, 200]  # the faulty episode left out
  near, far_row = rows
  assert float(near["success_rate"]) == 1.0 and float(near["share_grab"]) == 1.0
  assert float(far_row["success_rate"]) == 0.5 and float(far_row["success_share_punch"]) == 1.0
  assert float(near["reached_rate"]) == 1.0 and float(far_row["reached_rate"]) == 1.0
  assert float(near["crossed_rate"]) == 0.0 and float(far_row["crossed_rate"]) == 0.25
  sub = tables.read_parquet(tmp_path / "d_episodes.parquet")
  assert len(sub["episode"]) == 50 and len(set(sub["episode"])) == 50
  assert set(sub["strategy"]) <= {"grab", "punch"}
  with pytest.raises(SystemExit, match="does not exist"):
    episode_digest.main(episode_digest.Args(str(tmp_path / "none.parquet"), str(tmp_path / "e")))


def test_paired_success_differences_two_sweeps_of_the_same_episodes(tmp_path):
  import numpy as np
  import paired_success
  from evaluation import tables
  n = 200
  x = np.where(np.arange(n) < n // 2, 0.26, 0.50)  # two bins of 100 episodes
  a_wins = np.arange(n) % 4 == 0                   # A: a quarter in both bins
  b_wins = a_wins | (x > 0.4) & (np.arange(n) % 4 == 1)  # B: and another quarter far off
  fault = np.zeros(n, bool)
  fault[1] = True                                  # a fault in one sweep drops it from both
  base = {c: np.zeros(n) for c in tables.COLUMNS}
  base.update(episode=np.arange(n), target_x=x, strategy=np.zeros(n, int))
  for name, wins, faults in (("a", a_wins, fault), ("b", b_wins, np.zeros(n, bool))):
    tables.write_parquet({**base, "success": wins, "physics_fault": faults},
                         tmp_path / f"{name}.parquet")
  out = tmp_path / "p.csv"
  paired_success.main(paired_success.Args(str(tmp_path / "a.parquet"),
                                          str(tmp_path / "b.parquet"), bins=2, csv=str(out)))
  whole, near, far = list(csv.DictReader(open(out)))
  assert [int(r["n"]) for r in (whole, near, far)] == [199, 99, 100]
  assert float(near["b_minus_a"]) == 0.0 and float(near["se"]) == 0.0
  assert float(far["success_a"]) == 0.25 and float(far["success_b"]) == 0.5
  d = np.r_[np.zeros(99), (np.arange(100) % 4 == 1).astype(float)]  # B - A, episode by episode
  assert float(whole["b_minus_a"]) == pytest.approx(d.mean(), abs=1e-4)
  assert float(whole["se"]) == pytest.approx(d.std(ddof=1) / np.sqrt(199), abs=1e-4)
  # sweeps of other episodes are refused
  tables.write_parquet({**base, "target_x": x + 0.01, "success": b_wins,
                        "physics_fault": np.zeros(n, bool)}, tmp_path / "c.parquet")
  with pytest.raises(SystemExit, match="other episodes"):
    paired_success.main(paired_success.Args(str(tmp_path / "a.parquet"),
                                            str(tmp_path / "c.parquet")))


def test_plot_curves_draws_each_run_and_refuses_bad_input(tmp_path):
  import numpy as np
  import plot_curves
  np.testing.assert_allclose(plot_curves.rolling(np.array([1.0, 3.0, 5.0, 7.0]), 2),
                             [1.0, 2.0, 4.0, 6.0])
  for name, scale in (("a", 1.0), ("b", 0.5)):
    with open(tmp_path / f"{name}.csv", "w") as f:
      f.write("epoch,env_steps,wall_time,test_success\n")
      f.writelines(f"{i},{i * 1000},{i * 2.0 / scale},{scale * i / 10}\n" for i in range(1, 11))
  out = tmp_path / "c.png"
  plot_curves.main(plot_curves.Args((f"fast={tmp_path / 'a.csv'}", f"slow={tmp_path / 'b.csv'}"),
                                    out=str(out), smooth=3, title="t"))
  assert out.stat().st_size > 5000
  with pytest.raises(SystemExit, match="not LABEL=PATH"):
    plot_curves.main(plot_curves.Args((str(tmp_path / "a.csv"),), out=str(out)))
  with pytest.raises(SystemExit, match="no such metrics file"):
    plot_curves.main(plot_curves.Args(("x=missing.csv",), out=str(out)))
  with pytest.raises(SystemExit, match="no column 'share_punch'"):
    plot_curves.main(plot_curves.Args((f"a={tmp_path / 'a.csv'}",), out=str(out),
                                      column="share_punch"))


def test_matmul_rate_counts_two_m_n_squared_per_product_and_refuses_bad_input(capsys):
  import jax.numpy as jnp
  import numpy as np
  import matmul_rate
  # the chain is n_products dependent products, each scaled by 0.01 and cast back to the dtype
  fn, k = matmul_rate.product_chain(jnp.float32, n_products=3)
  a, b = np.eye(4, dtype=np.float32) * 2, np.full((4, 4), 1.0, np.float32)
  expect = a
  for _ in range(3):
    expect = expect @ b * 0.01
  np.testing.assert_allclose(fn(a, b), expect, rtol=1e-6)
  rows = matmul_rate.main(matmul_rate.Args(sizes=(32,), dtypes=("float32", "bfloat16"), repeats=2,
                                           json=True))
  printed = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
  assert printed == rows and [r["dtype"] for r in rows] == ["float32", "bfloat16"]
  for r in rows:
    assert r["gflops"] == pytest.approx(2 * 32**3 / (r["us_per_product"] * 1e-6) / 1e9, rel=0.01)
  # --rows: m x n times n x n, counted as 2 m n^2
  (tall,) = matmul_rate.main(matmul_rate.Args(sizes=(32,), rows=(8,), dtypes=("float32",),
                                              repeats=2, json=True))
  assert (tall["m"], tall["n"]) == (8, 32)
  assert tall["gflops"] == pytest.approx(2 * 8 * 32**2 / (tall["us_per_product"] * 1e-6) / 1e9,
                                         rel=0.01)
  with pytest.raises(SystemExit, match="unknown dtype"):
    matmul_rate.main(matmul_rate.Args(dtypes=("float16",)))
  with pytest.raises(SystemExit, match="must be >= 1"):
    matmul_rate.main(matmul_rate.Args(rows=(0,)))


def test_scripted_pick_and_place_reaches_every_target_and_refuses_a_boxless_env(capsys):
  import scripted_pick_and_place as spp
  row = spp.main(spp.Args(episodes=16, seed=3, json=True))
  assert json.loads(capsys.readouterr().out) == row
  # the held box follows a full-speed carry: every table and air target is reached
  assert row["grasped"] == 1.0 and row["success"] == 1.0
  assert 0 < row["air_targets"] < 1
  with pytest.raises(ValueError, match="has no box"):
    spp.main(spp.Args(env="reach", episodes=2))
  with pytest.raises(ValueError, match="episodes must be"):
    spp.main(spp.Args(episodes=0))
  # from the command line, bad input is one line and exit status 1
  import subprocess
  import sys
  done = subprocess.run([sys.executable, spp.__file__, "--env", "reach"], capture_output=True,
                        text=True)
  assert done.returncode == 1
  assert done.stderr.strip().splitlines() == [
      "scripted_pick_and_place.py: error: env 'reach' has no box to pick"]


def test_warp_kernel_build_alternates_cold_builds_and_reports_the_ratio(monkeypatch, capsys):
  # the builds themselves take minutes each (a fresh kernel cache): replaced by their times
  times = iter([12.0, 4.0, 10.0, 6.0])
  calls = []
  monkeypatch.setattr(warp_kernel_build, "cold_build",
                      lambda env, mode: calls.append((env, mode)) or
                      {"mode": mode, "build_s": next(times)})
  warp_kernel_build.main(warp_kernel_build.Args(env="ditch", repeats=2, json=True))
  out = json.loads(capsys.readouterr().out)
  assert calls == [("ditch", "launch"), ("ditch", "preload")] * 2
  assert out["mean_s"] == {"launch": 11.0, "preload": 5.0} and out["launch_over_preload"] == 2.2
  with pytest.raises(SystemExit, match="--repeats must be >= 1"):
    warp_kernel_build.main(warp_kernel_build.Args(repeats=0))
  with pytest.raises(SystemExit, match="unknown mode 'fast'"):
    warp_kernel_build.main(warp_kernel_build.Args(one="fast"))
  with pytest.raises(SystemExit, match="unknown env 'wal'; valid: .*wall"):
    warp_kernel_build.main(warp_kernel_build.Args(env="wal"))


def test_replay_heights_bands_training_episodes_by_target_height():
  import numpy as np
  import replay_heights
  from mjx_envs.reward import sparse_reward
  T, z0 = 5, 0.425
  box = np.zeros((4, T + 1, 3))
  box[..., 2] = z0
  goal = np.zeros((4, 3))
  goal[:, 2] = z0 + np.array([0.0, 0.05, 0.20, 0.35])
  # 0: the target at the box's start: reached at once and kept
  # 1: lifted 5 cm at step 2 and kept there: reached at index 1, a success
  box[1, 2:, 2] = z0 + 0.05
  # 2: lifted through its 20 cm target to 31 cm and left there: reached, then lost
  box[2, 1:, 2] = z0 + np.array([0.10, 0.20, 0.31, 0.31, 0.31])
  # 3: never lifted: its 35 cm target is never reached
  rows = replay_heights.height_rows(box, goal, lambda a, b: np.asarray(sparse_reward(a, b)))
  assert [r["episodes"] for r in rows] == [1, 1, 1, 1]
  assert [r["success_rate"] for r in rows] == [1.0, 1.0, 0.0, 0.0]
  assert [r["reached_rate"] for r in rows] == [1.0, 1.0, 1.0, 0.0]
  assert [r["rose_0.15"] for r in rows] == [0.0, 0.0, 1.0, 0.0]
  assert [r["rose_0.30"] for r in rows] == [0.0, 0.0, 1.0, 0.0]


def test_replay_heights_refuses_a_folder_without_a_run(tmp_path, capsys):
  import replay_heights
  assert replay_heights.main([str(tmp_path)]) == 2
  assert "replay_heights: error:" in capsys.readouterr().err
  # exploration settings without fresh episodes would be ignored: refused before any load
  assert replay_heights.main([str(tmp_path), "--random-eps", "0.1"]) == 2
  assert "need --rollouts N" in capsys.readouterr().err


def test_replay_heights_tables_the_replay_and_fresh_exploration_of_a_run(tmp_path, capsys):
  import train
  import replay_heights
  from tiny_runs import tiny_args
  run = tmp_path / "reach"  # Reach's targets lie up to 15 cm above and below the gripper
  assert train.main(tiny_args(run, total_steps=100)) == 0
  capsys.readouterr()
  assert replay_heights.main([str(run), "--csv", str(tmp_path / "replay.csv")]) == 0
  assert "2 training episodes in the replay" in capsys.readouterr().out  # 2 envs, 1 cycle
  with (tmp_path / "replay.csv").open() as f:
    assert sum(int(r["episodes"]) for r in csv.DictReader(f)) == 2
  tables = {}
  for name, flags in {"greedy": ["--random-eps", "0", "--noise-eps", "0"],
                      "again": ["--random-eps", "0", "--noise-eps", "0"],
                      "random": ["--random-eps", "1"]}.items():
    out = tmp_path / f"{name}.csv"
    assert replay_heights.main([str(run), "--rollouts", "6", "--chunk", "3", "--csv", str(out),
                                *flags]) == 0
    with out.open() as f:
      tables[name] = list(csv.DictReader(f))
  printed = capsys.readouterr().out
  assert "6 fresh exploration episodes" in printed and "random_eps 1.0" in printed
  assert replay_heights.main([str(run), "--rollouts", "6", "--random-eps", "1.5"]) == 2
  assert "replay_heights: error: random_eps must be in [0, 1], got 1.5" in \
      capsys.readouterr().err
  assert sum(int(r["episodes"]) for r in tables["greedy"]) == 6
  assert tables["greedy"] == tables["again"]  # one seed: the same episodes and actions
  # the same targets either way (the seed draws them), other actions
  assert [r["episodes"] for r in tables["random"]] == [r["episodes"] for r in tables["greedy"]]


def test_kept_policy_sweep_sweeps_each_kept_policy_as_eval_does_then_tests_the_pick(
    tmp_path, capsys):
  """Every kept policy, newest first, on one compiled program, scores what eval.py scores
  for it on the same episodes; the pick by success and the newest are swept again on fresh
  episodes; --newest limits the sweeps; a run without kept policies is refused in one line;
  the CSV draws as a plot."""
  import eval as evaluate
  import kept_policy_sweep
  import numpy as np
  import train
  from evaluation import tables
  from tiny_runs import tiny_args
  run = tmp_path / "run"
  assert train.main(tiny_args(run, total_steps=300, batch_size=128, policy_every=1)) == 0
  out = tmp_path / "kept.csv"
  assert kept_policy_sweep.main(kept_policy_sweep.Args(
      str(run), episodes=6, chunk=4, backend="native", test_episodes=5, csv=str(out))) == 0
  rows = list(csv.DictReader(open(out)))
  selection = [r for r in rows if r["role"] == "selection"]
  assert [int(r["epoch"]) for r in selection] == [3, 2, 1]
  metrics = list(csv.DictReader(open(run / "metrics.csv")))
  peaks = set()
  for r in selection:  # the same figures as eval.py's own sweep of that policy
    e = r["epoch"]
    assert evaluate.main([str(run / "policies" / e), "--episodes", "6", "--chunk", "4",
                          "--record-steps", "0", "--backend", "native",
                          "--out", str(tmp_path / f"eval_{e}")]) == 0
    whole = {s["strategy"]: s for s in csv.DictReader(open(tmp_path / f"eval_{e}" /
                                                           "summary.csv"))}["all"]
    assert float(r["success"]) == float(whole["success_rate"])
    assert float(r["mean_return"]) == pytest.approx(float(whole["mean_return"]), abs=1e-3)
    assert float(r["test_success_of_epoch"]) == float(metrics[int(e) - 1]["test_success"])
    episodes = tables.read_parquet(tmp_path / f"eval_{e}" / "episodes.parquet")
    assert float(r["mean_box_peak_height"]) == pytest.approx(
        float(np.mean(episodes["box_peak_height"])), abs=1e-5)
    peaks.add(r["mean_box_peak_height"])
  assert len(peaks) == 3  # three policies, not one swept three times
  best = max(selection, key=lambda r: float(r["success"]))  # the first of ties: the newest
  tests = [r for r in rows if r["role"].startswith("test")]
  assert tests[0]["role"] == "test_best" and tests[0]["epoch"] == best["epoch"]
  assert [int(r["episodes"]) for r in tests] == [5] * len(tests)
  assert all(int(r["seed"]) == 54321 for r in tests)
  assert len(tests) == (1 if best["epoch"] == "3" else 2)
  assert kept_policy_sweep.main(kept_policy_sweep.Args(
      str(run), episodes=4, chunk=4, backend="native", newest=1, csv=str(out))) == 0
  assert [r["epoch"] for r in csv.DictReader(open(out))] == ["3"]
  capsys.readouterr()
  with pytest.raises(SystemExit, match="keeps no policies"):
    kept_policy_sweep.main(kept_policy_sweep.Args(str(tmp_path), backend="native"))
  blob = run / "policies" / "2" / "policy.msgpack"
  blob.write_bytes(blob.read_bytes()[:-8])  # a damaged kept policy ends the sweep in one line
  with pytest.raises(SystemExit, match="epoch 2: .*damaged"):
    kept_policy_sweep.main(kept_policy_sweep.Args(
        str(run), episodes=4, chunk=4, backend="native", csv=str(out)))
  assert [r["epoch"] for r in csv.DictReader(open(out))] == ["3"]  # the sweep before it kept
  png = tmp_path / "kept.png"
  assert kept_policy_sweep.plot(kept_policy_sweep.PlotArgs((f"tiny={out}",), str(png))) == 0
  assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
  with pytest.raises(SystemExit, match="LABEL=PATH"):
    kept_policy_sweep.plot(kept_policy_sweep.PlotArgs((str(out),), str(png)))
