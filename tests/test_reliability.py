"""A blown-up simulation, a damaged checkpoint or a bad flag never passes as a result: fault
isolation on the native backend (the mjx one is in tests/test_mjx.py), divergence, checkpoint
checksums, scene validation and the one-line errors of the CLIs (tiny native runs)."""

import json
import os
import subprocess
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from agents import checkpoint, her, replay
from agents.config import AgentConfig
from agents.rollout import rollout
from agents.training import DDPGHER, averaged_actor
from mjx_envs.scripted import native_env
from mjx_envs import reward
from tiny_runs import tiny_args


_tiny = tiny_args


def _errors(capsys, prefix):
  lines = capsys.readouterr().err.strip().splitlines()
  errors = [line for line in lines if line.startswith(prefix)]
  return errors


# Physics faults ---------------------------------------------------------------------------------

def test_a_non_finite_goal_is_never_reached():
  g = jnp.zeros((3, 3))
  ag = jnp.array([[0.0, 0.0, 0.0], [jnp.nan, 0.0, 0.0], [jnp.inf, 0.0, 0.0]])
  np.testing.assert_array_equal(reward.sparse_reward(ag, g), [0.0, -1.0, -1.0])
  env = native_env("reach")
  np.testing.assert_array_equal(env.compute_reward(ag, g), [0.0, -1.0, -1.0])
  # HER relabelling to a NaN achieved goal gives -1, not "reached"
  eps = replay.Episodes(obs=jnp.zeros((1, 3, 2)), ag=jnp.full((1, 3, 3), jnp.nan),
                            g=jnp.zeros((1, 3)), u=jnp.zeros((1, 2, 4)))
  batch = her.sample(jax.random.PRNGKey(0), eps, 1, 64, env.compute_reward, "future", 4)
  assert bool(batch.relabelled.any()) and (np.asarray(batch.r) == -1).all()


@pytest.fixture(scope="module")
def injected_rollouts():
  """The same rollout (same key) of 6 envs, without and with fault injection at p = 0.5."""
  cfg = AgentConfig(num_envs=6, num_test_envs=2, n_cycles=1, n_batches=2, batch_size=32,
                    buffer_size=2000)
  out = {}
  for p in (0.0, 0.5):
    env = native_env("push", fault_injection_prob=p)
    agent = DDPGHER(env, cfg)
    ts = agent.init(jax.random.PRNGKey(1))
    run = jax.jit(lambda ts, key: rollout(env, agent.policy(ts), key, cfg.num_envs, 2, 0.0, cfg))
    out[p] = (agent, ts, run(ts, jax.random.PRNGKey(7)))
  return out


def test_an_injected_fault_is_flagged_never_a_success_and_spares_the_other_envs(
    injected_rollouts):
  _, _, (clean_eps, clean_stats, _) = injected_rollouts[0.0]
  _, _, (eps, stats, test_stats) = injected_rollouts[0.5]
  fault = np.asarray(stats.fault)
  assert not np.asarray(clean_stats.fault).any()
  assert 0 < fault.sum() < len(fault)  # this key faults some envs, not all
  assert not np.asarray(stats.success)[fault].any()
  for name in ("obs", "ag", "u"):
    got, want = np.asarray(getattr(eps, name)), np.asarray(getattr(clean_eps, name))
    assert np.isfinite(got).all()  # a faulty env's observations are zeroed, not NaN
    np.testing.assert_array_equal(got[~fault], want[~fault])


def test_faulty_episodes_never_reach_the_replay_or_the_normalizer(injected_rollouts):
  agent, ts, (clean_eps, _, _) = injected_rollouts[0.0]
  _, _, (eps, stats, _) = injected_rollouts[0.5]
  keep = ~stats.fault
  key = jax.random.PRNGKey(3)
  with_faults = jax.jit(agent.store_and_update_normalizers)(ts, eps, keep, key)
  # the same store of the clean run's episodes, masked alike: what a run without them holds
  without = jax.jit(agent.store_and_update_normalizers)(ts, clean_eps, keep, key)
  n_kept = int(keep.sum())
  assert int(with_faults.replay.size) == n_kept == int(with_faults.replay.insert_at)
  for a, b in zip(jax.tree.leaves((with_faults.replay, with_faults.norm_o, with_faults.norm_g)),
                  jax.tree.leaves((without.replay, without.norm_o, without.norm_g))):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
  assert np.isfinite(np.asarray(with_faults.norm_o.mean)).all()
  # the kept episodes are the clean ones, in order
  np.testing.assert_array_equal(np.asarray(with_faults.replay.data.g[:n_kept]),
                                np.asarray(clean_eps.g)[np.asarray(keep)])
  ts2, m = jax.jit(agent.update)(with_faults, jax.random.PRNGKey(4))
  assert all(np.isfinite(float(v)) for v in m.values())


def test_a_nan_action_never_reaches_the_physics():
  env = native_env("push")
  state = jax.jit(env.reset)(jax.random.PRNGKey(0))
  step = jax.jit(env.step)
  nxt = step(state, jnp.array([jnp.nan, 0.0, 0.0, 0.0]))
  assert bool(nxt.info["physics_fault"]) and float(nxt.reward) == -1.0
  assert not bool(nxt.info["is_success"])
  qpos = np.asarray(nxt.data.qpos_bits).view(np.float64)
  assert np.isfinite(qpos).all()
  # the fault stays with the episode
  assert bool(step(nxt, jnp.zeros(4)).info["physics_fault"])
  assert not bool(step(state, jnp.zeros(4)).info["physics_fault"])


def test_injected_faults_are_counted_in_the_metrics(tmp_path):
  import csv
  import train
  run = tmp_path / "faulty"
  assert train.main(_tiny(run, num_envs=4, num_test_envs=4, total_steps=400,
                          env_set=("fault_injection_prob=0.5",), max_fault_share=1.0)) == 0
  rows = list(csv.DictReader((run / "metrics.csv").open()))
  assert sum(float(r["physics_faults"]) for r in rows) > 0
  assert all(np.isfinite(float(r["critic_loss"])) for r in rows)


# Training faults ------------------------------------------------------------------------------

def test_divergence_stops_the_run_and_saves_no_nan_checkpoint(tmp_path, capsys):
  import train
  run = tmp_path / "diverged"
  code = train.main(_tiny(run, critic_lr=1e12, actor_lr=1e12, n_batches=20, total_steps=500))
  errors = _errors(capsys, "train.py: error:")
  assert code == 3 and len(errors) == 1 and "diverged" in errors[0]
  last = checkpoint.latest_epoch(run)
  if last is not None:  # what was saved before the divergence is finite
    agent = DDPGHER(native_env("reach"), AgentConfig(num_envs=2, num_test_envs=2, n_cycles=1,
                                                       n_batches=20, batch_size=32,
                                                       buffer_size=1000))
    _, ts = checkpoint.restore(run, agent.init(jax.random.PRNGKey(0)))
    assert bool(agent.params_finite(ts))


# Checkpoints ----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def two_epoch_run(tmp_path_factory):
  import train
  run = tmp_path_factory.mktemp("ck") / "run"
  # checkpoints of epochs 1 and 2; a batch larger than one cycle's 100 transitions
  assert train.main(_tiny(run, total_steps=200, batch_size=128)) == 0
  return run


def _copy(run, tmp_path, name):
  import shutil
  dst = tmp_path / name
  shutil.copytree(run, dst)
  return dst


def _largest_file(step_dir):
  files = [p for p in step_dir.rglob("*") if p.is_file() and p.name != checkpoint.SUMS_FILE]
  return max(files, key=lambda p: p.stat().st_size)


def test_a_damaged_checkpoint_is_named_and_the_previous_one_is_used(two_epoch_run, tmp_path,
                                                                      capsys):
  import eval as evaluate
  run = _copy(two_epoch_run, tmp_path, "damaged")
  target = _largest_file(run / "checkpoints" / "2" / checkpoint.STATE_ITEM)  # the whole state's
  data = bytearray(target.read_bytes())
  data[: min(4096, len(data))] = bytes(min(4096, len(data)))  # overwritten, size unchanged
  target.write_bytes(bytes(data))
  _, _, _, epoch = evaluate.load_run(run, "native")
  err = capsys.readouterr().err
  assert epoch == 1 and str(target) in err and "falling back to epoch 1" in err
  # the policy is read from the weights item alone, whose files are intact
  assert evaluate.load_policy(run, "native")[2] == 2
  # the weights damaged too, in both checkpoints: no checkpoint left, one line
  for step in ("2", "1"):
    weights = _largest_file(run / "checkpoints" / step / checkpoint.WEIGHTS_ITEM)
    weights.write_bytes(weights.read_bytes()[:10])
  assert evaluate.main([str(run), "--episodes", "2", "--backend", "native"]) == 2
  errors = _errors(capsys, "eval.py: error:")
  assert len(errors) == 1 and "no good checkpoint" in errors[0]


def _trees_equal(a, b) -> bool:
  return jax.tree.structure(a) == jax.tree.structure(b) and all(
      np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))


def _assert_trained_policy(loaded, trained):
  """load_policy's (env, Policy, epoch, env steps, verified) hold the trained weights: the
  policy the run tests (the actor's average, which the native default keeps)."""
  _, policy, _, env_steps, verified = loaded
  assert verified and env_steps == int(trained.env_steps)
  assert averaged_actor(trained) is not None
  assert _trees_equal(policy.actor_params, averaged_actor(trained))
  assert _trees_equal((policy.norm_o, policy.norm_g), (trained.norm_o, trained.norm_g))


def test_eval_export_and_init_from_read_the_weights_item_alone(two_epoch_run, tmp_path,
                                                              capsys):
  """Without the whole state (the replay) in any checkpoint, its sums written anew, a run still
  evaluates, exports and starts another with the weights it trained; a resume needs it."""
  import shutil
  import eval as evaluate
  import train
  from agents import run_dir as runs
  from agents.train_run import load_init_source
  run = _copy(two_epoch_run, tmp_path, "weights_only")
  env, agent, ts, epoch = runs.load_run(run, "native")
  trained = ts.weights()
  assert not _trees_equal(trained.actor_params, agent.init(jax.random.PRNGKey(0)).actor_params)
  for step in checkpoint.steps(run):
    step_dir = run / "checkpoints" / str(step)
    shutil.rmtree(step_dir / checkpoint.STATE_ITEM)
    checkpoint.write_sums(step_dir)
  loaded = runs.load_policy(run, "native")
  assert loaded[2] == epoch
  _assert_trained_policy(loaded, trained)
  assert evaluate.main([str(run), "--episodes", "4", "--record-steps", "0", "--chunk", "4",
                        "--backend", "native", "--out", str(tmp_path / "eval")]) == 0
  assert evaluate.main(["export", str(run), "--out", str(tmp_path / "policy")]) == 0
  _assert_trained_policy(runs.load_policy(tmp_path / "policy", "native"), trained)
  src = load_init_source(run, agent, env)
  assert _trees_equal(src, trained)  # critics and targets too
  capsys.readouterr()
  assert train.main(_tiny(run, total_steps=300, batch_size=128, resume=True)) == 2
  errors = _errors(capsys, "train.py: error:")
  assert len(errors) == 1 and "no good checkpoint" in errors[0]
  assert f"{checkpoint.STATE_ITEM} is missing" in errors[0]


def test_a_checkpoint_of_the_whole_state_alone_still_loads(two_epoch_run, tmp_path):
  """A checkpoint written before the weights item (orbax's single item, the whole state)
  evaluates and exports with its weights, and resumes whole."""
  import shutil
  import orbax.checkpoint as ocp
  import eval as evaluate
  from agents import run_dir as runs
  _, agent, ts, epoch = runs.load_run(two_epoch_run, "native")
  old = tmp_path / "old"
  old.mkdir()
  shutil.copy(runs.config_path(two_epoch_run), runs.config_path(old))
  mgr = checkpoint.manager(old)
  mgr.save(epoch, args=ocp.args.StandardSave(ts), force=True)  # as checkpoints were saved
  mgr.wait_until_finished()
  step_dir = old / "checkpoints" / str(epoch)
  checkpoint.write_sums(step_dir)
  assert [p.name for p in step_dir.iterdir() if p.is_dir()] == [checkpoint.STATE_ITEM]
  _assert_trained_policy(runs.load_policy(old, "native"), ts.weights())
  assert evaluate.main([str(old), "--episodes", "4", "--record-steps", "0", "--chunk", "4",
                        "--backend", "native", "--out", str(tmp_path / "eval")]) == 0
  assert evaluate.main(["export", str(old), "--out", str(tmp_path / "policy")]) == 0
  _assert_trained_policy(runs.load_policy(tmp_path / "policy", "native"), ts.weights())
  found, back = checkpoint.restore(old, agent.init(jax.random.PRNGKey(0)))
  assert found == epoch and _trees_equal(back, ts)


def test_resume_falls_back_to_the_previous_good_checkpoint(two_epoch_run, tmp_path, capsys):
  import train
  run = _copy(two_epoch_run, tmp_path, "resumed")
  target = _largest_file(run / "checkpoints" / "2")
  target.write_bytes(target.read_bytes()[:-7])
  assert train.main(_tiny(run, total_steps=300, batch_size=128, resume=True)) == 0
  assert "falling back to epoch 1" in capsys.readouterr().err
  import csv
  rows = list(csv.DictReader((run / "metrics.csv").open()))
  assert [int(r["epoch"]) for r in rows] == [1, 2, 3]
  assert json.loads((run / "config.json").read_text())["total_steps"] == 300


# Bad input: one line each ---------------------------------------------------------------------

@pytest.mark.parametrize("setting, says", [
    ("box_mass=-1", "box_mass must be > 0"),
    ("box_solref=(0.0001,0.01)", "damping ratio"),
    ("physics_timestep=1.0", "physics_timestep must be <="),
    ("box_solref=0.02", "box_solref must be tuple"),
    ("n_substeps=2.5", "n_substeps must be int"),
    ("box_mass=heavy", "box_mass must be float"),
    ("box_solimp=(0.9,0.95,0.001)", "box_solimp must be tuple"),
])
def test_absurd_scene_settings_are_refused_in_one_line(tmp_path, capsys, setting, says):
  import train
  out = tmp_path / "bad"
  assert train.main(_tiny(out, env_set=(setting,))) == 2
  errors = _errors(capsys, "train.py: error:")
  assert len(errors) == 1 and says in errors[0]
  assert not out.exists()  # nothing left behind


def test_bad_counts_name_their_flag(tmp_path, capsys):
  import train
  assert train.main(_tiny(tmp_path / "a", total_steps=0)) == 2
  assert train.main(_tiny(tmp_path / "b", total_steps=-5)) == 2
  # the agent's settings are refused as the CLI parses them (AgentConfig checks its fields)
  for flags in (["--num-envs", "0"], ["--polyak", "1.5"]):
    with pytest.raises(SystemExit) as exit_:
      train.parse_args(["--env", "reach", "--backend", "native", "--out", str(tmp_path / "c"),
                        *flags])
    assert exit_.value.code == 2
  errors = _errors(capsys, "train.py: error:")
  assert len(errors) == 4
  assert "--total-steps" in errors[0] and "--total-steps" in errors[1]
  assert "--num-envs must be at least 1" in errors[2] and "--polyak" in errors[3]


def test_run_directories_never_get_stuck(two_epoch_run, tmp_path, capsys):
  import shutil
  import train
  # a start cut off after config.json: a new run takes the directory over...
  cut = _copy(two_epoch_run, tmp_path, "cut")
  shutil.rmtree(cut / "checkpoints")
  assert train.main(_tiny(cut, total_steps=100, batch_size=128)) == 0
  assert checkpoint.latest_epoch(cut) == 1
  # ...and --resume starts it from epoch 0
  shutil.rmtree(cut / "checkpoints")
  assert train.main(_tiny(cut, total_steps=100, batch_size=128, resume=True)) == 0
  assert "no checkpoint yet" in capsys.readouterr().err
  # a resume refuses settings the checkpoint was made with, naming them
  assert train.main(_tiny(cut, resume=True, num_envs=4, batch_size=64)) == 2
  errors = _errors(capsys, "train.py: error:")
  assert len(errors) == 1 and "--num-envs" in errors[0] and "--batch-size" in errors[0]
  # --init-from a run of another env: one line, and no --out left behind
  warm = tmp_path / "warm"
  assert train.main(_tiny(warm, env="push", init_from=str(two_epoch_run))) == 2
  errors = _errors(capsys, "train.py: error:")
  assert len(errors) == 1 and "--init-from" in errors[0] and "reach run" in errors[0]
  assert not warm.exists()


def test_eval_slim_and_compare_refuse_bad_input_in_one_line(two_epoch_run, tmp_path, capsys):
  import eval as evaluate
  # num_envs x T = 100 transitions < batch 128: the slim replay still holds one batch
  small = tmp_path / "small"
  assert evaluate.main(["slim", str(two_epoch_run), "--out", str(small)]) == 0
  assert json.loads((small / "config.json").read_text())["buffer_size"] == 128
  busy = tmp_path / "busy"
  busy.mkdir()
  (busy / "old").write_text("x")
  assert evaluate.main(["slim", str(two_epoch_run), "--out", str(busy)]) == 2
  assert evaluate.main(["compare", str(two_epoch_run), "--column", "nope", "--out",
                        str(tmp_path / "cmp")]) == 2
  errors = _errors(capsys, "eval.py: error:")
  assert len(errors) == 2 and "not empty" in errors[0] and "'nope'" in errors[1]


def test_an_exported_policy_is_small_evaluates_as_its_run_and_is_verified(two_epoch_run,
                                                                          tmp_path, capsys):
  import eval as evaluate
  from agents import run_dir as runs
  from evaluation import tables
  small = tmp_path / "policy"
  assert evaluate.main(["export", str(two_epoch_run), "--out", str(small)]) == 0
  assert (small / runs.POLICY_FILE).stat().st_size < 1_000_000
  assert not (small / "checkpoints").exists()
  for d in (two_epoch_run, small):
    assert evaluate.main([str(d), "--episodes", "4", "--record-steps", "0", "--chunk", "4",
                          "--backend", "native", "--out", str(tmp_path / d.name / "eval")]) == 0
  a = tables.read_parquet(tmp_path / two_epoch_run.name / "eval" / "episodes.parquet")
  b = tables.read_parquet(tmp_path / small.name / "eval" / "episodes.parquet")
  for k in a:
    np.testing.assert_array_equal(a[k], b[k])
  blob = bytearray((small / runs.POLICY_FILE).read_bytes())
  blob[len(blob) // 2] ^= 0xFF
  (small / runs.POLICY_FILE).write_bytes(bytes(blob))
  capsys.readouterr()
  assert evaluate.main([str(small), "--episodes", "4", "--backend", "native"]) == 2
  errors = _errors(capsys, "eval.py: error:")
  assert len(errors) == 1 and "damaged" in errors[0]


def test_a_kill_while_a_kept_policy_is_replaced_leaves_the_old_one_whole(tmp_path, monkeypatch):
  """keep_policy replacing an epoch's policy (a resume passing it again) sets the old one aside
  before the new one is renamed in: killed between the two renames, the old policy is still
  found whole (kept_policy_dirs, and the kept sweep's listing); the next keep of that epoch
  leaves the new policy alone, with nothing set aside or unfinished."""
  import types
  from agents import run_dir as runs
  import bench.kept_policy_sweep as kept_sweep
  policy = lambda v: types.SimpleNamespace(actor_params={"w": np.full(3, v, np.float32)},
                                           norm_o={"mean": np.zeros(2)}, norm_g={})
  blob = lambda d: (d / runs.POLICY_FILE).read_bytes()
  first = runs.keep_policy(tmp_path, {"env": "reach"}, policy(1.0), 3, 100)
  old = blob(first)
  real_rename, renames = Path.rename, []

  def killed_on_the_second(self, target):
    renames.append(Path(target).name)
    if len(renames) == 2:  # .3.tmp -> 3, after 3 -> .3.old
      raise KeyboardInterrupt
    return real_rename(self, target)
  runs.keep_policy(tmp_path, {"env": "reach"}, policy(2.0), 4, 200)
  monkeypatch.setattr(Path, "rename", killed_on_the_second)
  with pytest.raises(KeyboardInterrupt):
    runs.keep_policy(tmp_path, {"env": "reach"}, policy(5.0), 3, 100)
  monkeypatch.undo()
  assert renames == [".3.old", "3"]
  kept = tmp_path / runs.POLICIES_DIR
  assert not (kept / "3").exists() and (kept / ".3.old").is_dir() and (kept / ".3.tmp").is_dir()
  dirs = runs.kept_policy_dirs(tmp_path)
  assert sorted(dirs) == [3, 4] and dirs[3].name == ".3.old" and blob(dirs[3]) == old
  assert list(kept_sweep.kept_epochs(tmp_path)) == [4, 3]
  runs.keep_policy(tmp_path, {"env": "reach"}, policy(5.0), 3, 100)
  assert sorted(p.name for p in kept.iterdir()) == ["3", "4"]
  assert blob(kept / "3") != old and runs.kept_policy_dirs(tmp_path)[3] == kept / "3"


def test_policy_every_keeps_each_epochs_test_policy_whole(tmp_path, capsys):
  """--policy-every 1 keeps every epoch's test policy in RUN/policies/EPOCH (no partial
  folder left): each is the policy of that epoch's checkpoint and sweeps as the run does; a
  resume may change the count, a slim copy takes them along, and a negative count is refused
  before anything is written."""
  import eval as evaluate
  import train
  from agents import run_dir as runs
  from evaluation import tables
  run = tmp_path / "kept"
  assert train.main(_tiny(run, total_steps=200, batch_size=128, policy_every=1)) == 0
  kept = run / runs.POLICIES_DIR
  assert sorted(p.name for p in kept.iterdir()) == ["1", "2"]
  _, agent, _, _ = runs.load_run(run, "native")
  policies = {}
  for epoch in (1, 2):
    found, weights, _ = checkpoint.restore_weights(run, agent.state_shapes(), epoch=epoch)
    loaded = runs.load_policy(kept / str(epoch), "native")
    assert found == epoch and loaded[2] == epoch
    _assert_trained_policy(loaded, weights)
    policies[epoch] = loaded[1].actor_params
  assert not _trees_equal(policies[1], policies[2])
  for d in (run, kept / "2"):
    assert evaluate.main([str(d), "--episodes", "4", "--record-steps", "0", "--chunk", "4",
                          "--backend", "native", "--out", str(tmp_path / f"eval_{d.name}")]) == 0
  a = tables.read_parquet(tmp_path / "eval_kept" / "episodes.parquet")
  b = tables.read_parquet(tmp_path / "eval_2" / "episodes.parquet")
  for k in a:
    np.testing.assert_array_equal(a[k], b[k])
  assert train.main(_tiny(run, total_steps=400, batch_size=128, resume=True,
                          policy_every=2)) == 0
  assert sorted(p.name for p in kept.iterdir()) == ["1", "2", "4"]
  assert json.loads((run / "config.json").read_text())["policy_every"] == 2
  assert evaluate.main(["slim", str(run), "--out", str(tmp_path / "slim")]) == 0
  for epoch in ("1", "2", "4"):
    for name in (runs.POLICY_FILE, runs.POLICY_FILE + ".sha256", runs.CONFIG_FILE):
      assert (tmp_path / "slim" / runs.POLICIES_DIR / epoch / name).read_bytes() == \
          (kept / epoch / name).read_bytes()
  capsys.readouterr()
  assert train.main(_tiny(tmp_path / "negative", policy_every=-1)) == 2
  errors = _errors(capsys, "train.py: error:")
  assert len(errors) == 1 and "--policy-every must be >= 0" in errors[0]
  assert not (tmp_path / "negative").exists()


def test_a_second_ctrl_c_aborts_a_running_epoch(tmp_path):
  """The first SIGINT asks for a checkpoint after the epoch; a second one ends the process at
  once (exit 130), even inside a long epoch."""
  import os
  import signal
  import sys
  import time
  root = Path(__file__).resolve().parents[1]
  cmd = [sys.executable, str(root / "train.py"), "--env", "reach", "--backend", "native",
         "--num-envs", "2", "--num-test-envs", "2", "--n-cycles", "200", "--n-batches", "2",
         "--batch-size", "32", "--buffer-size", "1000", "--total-steps", "100000000",
         "--out", str(tmp_path / "run")]
  proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True,
                          env={**os.environ, "PYTHONUNBUFFERED": "1"})
  for line in proc.stderr:  # wait for the epoch program to start
    if "compiled the epoch program" in line:
      break
  time.sleep(1.0)
  proc.send_signal(signal.SIGINT)
  time.sleep(0.5)
  t0 = time.perf_counter()
  proc.send_signal(signal.SIGINT)
  rest = proc.communicate(timeout=60)[1]
  assert proc.returncode == 130 and "aborted" in rest
  assert time.perf_counter() - t0 < 30  # not after the 200-cycle epoch


# One writer per run directory -----------------------------------------------------------------

def test_a_second_writer_is_refused_before_the_compile_and_a_dead_ones_lock_is_free(
    tmp_path, capsys):
  import sys
  import train
  from agents import run_lock
  run = tmp_path / "run"
  held = run_lock.acquire(run)
  try:
    assert train.main(_tiny(run)) == 2
  finally:
    held.release()
  err = capsys.readouterr().err
  errors = [line for line in err.splitlines() if line.startswith("train.py: error:")]
  assert len(errors) == 1 and f"pid {os.getpid()}" in errors[0] and "compiled" not in err
  assert not run.exists()  # the refused writer left nothing; the holder's release removed it
  # a writer killed while holding the lock: its lock file stays, its lock does not
  code = ("import os, sys; from agents import run_lock; run_lock.acquire(sys.argv[1]); "
          "os._exit(9)")
  root = Path(__file__).resolve().parents[1]
  assert subprocess.run([sys.executable, "-c", code, str(run)], cwd=root).returncode == 9
  assert (run / run_lock.LOCK_FILE).exists()
  run_lock.acquire(run).release()


# Metrics of faulty epochs -----------------------------------------------------------------------

def test_a_fully_faulty_run_reports_no_metrics_and_stops_on_its_fault_share(tmp_path, capsys):
  import csv
  import train
  run = tmp_path / "faulty"
  assert train.main(_tiny(run, env_set=("fault_injection_prob=1.0",))) == 3
  err = capsys.readouterr().err
  errors = [line for line in err.splitlines() if line.startswith("train.py: error:")]
  # every episode faulted: no success, return or loss to report, and that is no divergence
  assert len(errors) == 1 and "4 of the 4 episodes of epoch 1" in errors[0]
  assert "--max-fault-share 0.5" in errors[0] and "diverged" not in err
  (row,) = list(csv.DictReader((run / "metrics.csv").open()))
  for k in ("test_success", "test_return", "train_success", "train_return", "critic_loss",
            "test_success_cycle_min", "test_success_cycle_max"):
    assert np.isnan(float(row[k])), k
  assert float(row["physics_faults"]) == 4 and "no episode without a physics fault" in err
  assert checkpoint.latest_epoch(run) is None


def test_epoch_means_weigh_every_clean_episode_alike():
  from agents.metrics import mean_over
  # cycles with 2 and 1 clean episodes (successes 2 and 0): 2/3, not the cycles' mean 1/2
  sums, counts = jnp.array([2.0, 0.0]), jnp.array([2, 1])
  assert float(mean_over(sums, counts.sum())) == pytest.approx(2 / 3)
  assert np.isnan(float(mean_over(jnp.zeros(2), jnp.array(0))))


def test_the_epoch_reports_the_lowest_and_highest_test_success_of_its_cycles():
  from agents.metrics import reduce_cycles
  # three cycles: 1 of 4, none tested (every test episode faulted), 3 of 4
  cycles = {"test_success": jnp.array([1.0, 0.0, 3.0]), "test_episodes": jnp.array([4, 0, 4]),
            "learned_cycles": jnp.array([1, 1, 1])}
  out = reduce_cycles(cycles)
  assert float(out["test_success"]) == pytest.approx(0.5)
  # the untested cycle is no 0
  assert float(out["test_success_cycle_min"]) == pytest.approx(0.25)
  assert float(out["test_success_cycle_max"]) == pytest.approx(0.75)
  none = reduce_cycles({**cycles, "test_episodes": jnp.zeros(3, jnp.int32)})
  assert np.isnan(float(none["test_success_cycle_min"]))
  assert np.isnan(float(none["test_success_cycle_max"]))


def test_metrics_csv_holds_the_cycles_extremes_of_test_success(two_epoch_run):
  import csv
  rows = list(csv.DictReader((two_epoch_run / "metrics.csv").open()))
  assert len(rows) == 2
  for r in rows:  # one cycle an epoch: its rate is the epoch's
    assert float(r["test_success_cycle_min"]) == float(r["test_success"])
    assert float(r["test_success_cycle_max"]) == float(r["test_success"])



def test_a_metric_the_registry_does_not_name_is_an_error(tmp_path):
  """A misspelt or new metric fails loudly in the epoch program and in the log, never dropped."""
  from agents.metrics import COLUMNS, METRICS, reduce_cycles
  from agents.metrics_log import MetricsLog
  assert len({m.name for m in METRICS}) == len(METRICS)
  log = MetricsLog(tmp_path)
  log.start()
  with pytest.raises(KeyError, match="test_sucess"):
    log.append(1, 10, 1.0, {"test_sucess": 0.5}, 1.0)
  with pytest.raises(KeyError, match="wall_time"):  # the loop's, not the epoch's
    reduce_cycles({"wall_time": jnp.zeros(2)})
  row = log.append(1, 10, 1.0, {"test_success": 0.5, "test_episodes": 4.0}, 1.0)
  assert "test_episodes" not in row and set(row) <= set(COLUMNS)
  log.close()

# Resume: the flags given -------------------------------------------------------------------------

def test_resume_applies_every_flag_given_even_a_default_valued_one(two_epoch_run, tmp_path,
                                                                   capsys):
  import csv
  import train
  run = _copy(two_epoch_run, tmp_path, "resumed")
  cli = lambda *flags: train.main(train.parse_args(["--resume", "--out", str(run), *flags]))
  # an env other than the run's, given with the CLI's default value: refused, naming it
  assert cli("--env", "wall") == 2
  errors = _errors(capsys, "train.py: error:")
  assert len(errors) == 1 and "--env (run: 'reach', given: 'wall')" in errors[0]
  # a run already past --total-steps: said in one line, nothing rewritten
  before = (run / "config.json").read_bytes(), (run / "metrics.csv").read_bytes()
  assert cli("--total-steps", "100") == 0
  assert "nothing to train" in capsys.readouterr().err
  assert ((run / "config.json").read_bytes(), (run / "metrics.csv").read_bytes()) == before
  # --total-steps and --checkpoint-every at the CLI's defaults extend the run and apply
  assert cli("--total-steps", "100000000", "--checkpoint-every", "5", "--time-limit-s",
             "1e-6") == 0
  cfg = json.loads((run / "config.json").read_text())
  assert (cfg["total_steps"], cfg["checkpoint_every"]) == (100_000_000, 5)
  assert [r["epoch"] for r in csv.DictReader((run / "metrics.csv").open())] == ["1", "2", "3"]
  assert checkpoint.latest_epoch(run) == 3  # the time limit's checkpoint


# Checkpoint folder and metrics.csv ------------------------------------------------------------------

def test_a_stray_checkpoint_folder_is_skipped_and_a_cut_metrics_csv_is_mended(two_epoch_run,
                                                                              tmp_path, capsys):
  import csv
  import eval as evaluate
  import train
  from agents.metrics import read_metrics
  run = _copy(two_epoch_run, tmp_path, "stray")
  (run / "checkpoints" / "7").mkdir()  # an empty step folder, later than the real ones
  assert evaluate.load_run(run, "native")[3] == 2
  text = (run / "metrics.csv").read_text()
  (run / "metrics.csv").write_text(text[:-30])  # cut mid-line
  # a reader leaves the cut line out, with a note; the resume drops it and names the gap
  assert list(read_metrics(run / "metrics.csv")["epoch"]) == [1.0]
  assert "cut short" in capsys.readouterr().err
  assert train.main(_tiny(run, total_steps=300, batch_size=128, resume=True)) == 0
  err = capsys.readouterr().err
  assert "line 3:" in err and "no rows for epoch 2 " in err
  assert "moved the incomplete checkpoint entry 7" in err
  assert [r["epoch"] for r in csv.DictReader((run / "metrics.csv").open())] == ["1", "3"]
  assert checkpoint.latest_epoch(run) == 3


def test_metrics_csv_agrees_with_the_checkpoint_after_any_edit(tmp_path):
  import csv
  from agents.metrics import COLUMNS
  from agents.metrics_log import MetricsLog
  log = MetricsLog(tmp_path)
  said = []
  assert log.resume(2, said.append) == 0.0  # deleted: said, a new file started
  assert len(said) == 1 and "missing" in said[0] and "epochs 1-2" in said[0]
  row = lambda e: ",".join([str(e), str(100 * e), str(float(e))] + [""] * (len(COLUMNS) - 3))
  (tmp_path / "metrics.csv").write_text("\n".join(
      [",".join(COLUMNS), row(1), "garbage, line", row(2), row(3), row(4)]) + "\n")
  said.clear()
  assert log.resume(3, said.append) == 3.0
  assert len(said) == 2 and "line 3:" in said[0] and "epochs 4" in said[1]
  assert [r["epoch"] for r in csv.DictReader((tmp_path / "metrics.csv").open())] == \
      ["1", "2", "3"]


def test_metrics_readers_give_one_line_for_damaged_files(two_epoch_run, tmp_path, capsys):
  import eval as evaluate
  from agents.metrics import MetricsError, read_metrics
  run = _copy(two_epoch_run, tmp_path, "damaged")
  header = (run / "metrics.csv").read_text().splitlines()[0]
  for text, says in ((header + "\n", "holds no epochs"), ("", "it is empty"),
                     (header + "\n1,2,3\n", "line 2: 3 fields")):
    (run / "metrics.csv").write_text(text)
    with pytest.raises(MetricsError, match=says):
      read_metrics(run / "metrics.csv")
    for cmd in (["claims", str(run), "--out", str(tmp_path / "c.csv")],
                ["compare", str(run), "--out", str(tmp_path / "cmp")]):
      assert evaluate.main(cmd) == 2
      errors = _errors(capsys, "eval.py: error:")
      assert len(errors) == 1 and says in errors[0]
  # one run given twice would count as two seeds
  assert evaluate.main(["claims", str(two_epoch_run), str(two_epoch_run) + "/"]) == 2
  errors = _errors(capsys, "eval.py: error:")
  assert len(errors) == 1 and "given twice" in errors[0]


# Checkpoint trust -------------------------------------------------------------------------------

def test_unverified_weights_refuse_to_load_unless_allowed_and_eval_records_it(two_epoch_run,
                                                                             tmp_path, capsys):
  import eval as evaluate
  run = _copy(two_epoch_run, tmp_path, "unverified")
  (run / "checkpoints" / "2" / checkpoint.SUMS_FILE).unlink()
  target = _largest_file(run / "checkpoints" / "2")
  data = bytearray(target.read_bytes())
  data[-2048:] = bytes(b ^ 0xFF for b in data[-2048:])
  target.write_bytes(bytes(data))
  (run / "checkpoints" / "1" / checkpoint.SUMS_FILE).write_text('{"f": 5}')
  args = [str(run), "--episodes", "2", "--record-steps", "0", "--backend", "native", "--out",
          str(tmp_path / "eval")]
  assert evaluate.main(args) == 2
  errors = _errors(capsys, "eval.py: error:")
  assert len(errors) == 1 and "no sha256sums.json" in errors[0] and "malformed" in errors[0]
  assert evaluate.main(args + ["--allow-unverified"]) == 0
  settings = json.loads((tmp_path / "eval" / "eval_settings.json").read_text())
  assert settings["weights_verified"] is False and settings["epoch"] == 2
  (run / "checkpoints" / "1" / checkpoint.SUMS_FILE).write_text("[]")
  with pytest.raises(checkpoint.CheckpointError, match="malformed"):
    checkpoint.restore(run, _reach_agent().init(jax.random.PRNGKey(0)), epoch=1)


def _reach_agent():
  """The agent of two_epoch_run's settings (its state's structure, for restores)."""
  return DDPGHER(native_env("reach"), _tiny("unused", batch_size=128).agent)


def test_a_checkpoint_rotated_away_while_read_falls_back(two_epoch_run, monkeypatch, capsys):
  import orbax.checkpoint as ocp
  restore = ocp.StandardCheckpointer.restore
  calls = []

  def rotated_once(self, path, *args, **kwargs):
    calls.append(path)
    if len(calls) == 1:  # what a training's rotation does to a reader
      raise FileNotFoundError(path)
    return restore(self, path, *args, **kwargs)
  monkeypatch.setattr(ocp.StandardCheckpointer, "restore", rotated_once)
  epoch, _ = checkpoint.restore(two_epoch_run, _reach_agent().init(jax.random.PRNGKey(0)))
  assert epoch == 1 and "removed while being read" in capsys.readouterr().err


# Bad input, OS errors, interrupts: one line each ---------------------------------------------------

def test_non_finite_flags_and_bad_configs_are_refused_in_one_line(two_epoch_run, tmp_path,
                                                                 capsys):
  import train
  for kw, flag in ((dict(time_limit_s=float("nan")), "--time-limit-s"),
                   (dict(time_limit_s=float("inf")), "--time-limit-s"),
                   (dict(max_fault_share=float("nan")), "--max-fault-share")):
    assert train.main(_tiny(tmp_path / "a", **kw)) == 2
    errors = _errors(capsys, "train.py: error:")
    assert len(errors) == 1 and flag in errors[0]
  with pytest.raises(SystemExit) as exit_:
    train.parse_args(["--env", "reach", "--backend", "native", "--noise-eps", "nan"])
  assert exit_.value.code == 2
  assert "--noise-eps must be finite" in _errors(capsys, "train.py: error:")[0]
  assert not (tmp_path / "a").exists()
  run = _copy(two_epoch_run, tmp_path, "badcfg")
  cfg = json.loads((run / "config.json").read_text())
  cfg["num_envs"] = "4"
  del cfg["seed"]
  (run / "config.json").write_text(json.dumps(cfg))
  assert train.main(train.parse_args(["--resume", "--out", str(run)])) == 2
  errors = _errors(capsys, "train.py: error:")
  assert len(errors) == 1 and "seed is missing" in errors[0]
  assert "num_envs must be int, got '4'" in errors[0]


def test_unwritable_outputs_and_absurd_sizes_are_one_line_before_the_compile(tmp_path, capsys):
  import train
  (tmp_path / "file").write_text("x")
  busy = tmp_path / "ck_file"
  busy.mkdir()
  (busy / "checkpoints").write_text("x")
  cases = [(tmp_path / "file" / "run", {}, "Not a directory"),
           (busy, {}, "checkpoints is not a directory"),
           (tmp_path / "big", dict(buffer_size=10**12), "lower --buffer-size")]
  for out, kw, says in cases:
    assert train.main(_tiny(out, **kw)) == 2
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if line.startswith("train.py: error:")]
    assert len(errors) == 1 and says in errors[0] and "compiled" not in err, (out, err)
  assert not (tmp_path / "big").exists()


def test_a_read_only_output_directory_is_one_line_before_the_compile(tmp_path, capsys):
  import train
  ro = tmp_path / "ro"
  ro.mkdir(mode=0o555)
  as_root = os.geteuid() == 0
  # root writes into a mode-555 directory; an immutable one refuses root too
  if as_root and subprocess.run(["chattr", "+i", str(ro)], capture_output=True).returncode:
    pytest.skip("running as root where chattr +i fails: no directory here refuses root")
  try:
    assert train.main(_tiny(ro / "run")) == 2
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if line.startswith("train.py: error:")]
    assert len(errors) == 1 and "compiled" not in err, err
    assert "Operation not permitted" in errors[0] or "Permission denied" in errors[0], err
  finally:
    if as_root:
      subprocess.run(["chattr", "-i", str(ro)], check=True)


def test_errors_of_the_machine_are_told_apart_from_those_of_the_code():
  from agents.train_run import system_error
  oom = RuntimeError("RESOURCE_EXHAUSTED: Out of memory while trying to allocate 8.0TiB.\n...")
  assert "out of memory" in system_error(oom) and "--buffer-size" in system_error(oom)
  assert system_error(OSError(28, "No space left on device", "/r/m.csv")) == \
      "No space left on device: /r/m.csv"
  assert system_error(ValueError("a bug")) is None  # a traceback, as it should


def test_a_full_disk_is_one_line_before_the_compile_and_at_a_checkpoint(tmp_path, capsys,
                                                                        monkeypatch):
  import collections
  import shutil
  import train
  usage = collections.namedtuple("usage", "total used free")
  monkeypatch.setattr(shutil, "disk_usage", lambda path: usage(10**6, 10**6 - 1000, 1000))
  assert train.main(_tiny(tmp_path / "full")) == 2
  err = capsys.readouterr().err
  errors = [line for line in err.splitlines() if line.startswith("train.py: error:")]
  assert len(errors) == 1 and "less than the" in errors[0] and "compiled" not in err
  # a disk that fills during the run: the save is refused whole, the earlier ones kept
  mgr = checkpoint.manager(tmp_path / "later")
  with pytest.raises(checkpoint.SaveError, match="no space for the checkpoint of epoch 3"):
    checkpoint.save(mgr, 3, _reach_agent().init(jax.random.PRNGKey(0)))
  assert checkpoint.latest_epoch(tmp_path / "later") is None


def test_ctrl_c_during_start_up_or_the_compile_is_one_line(tmp_path):
  import signal
  import sys
  import time
  root = Path(__file__).resolve().parents[1]
  cmd = [sys.executable, str(root / "train.py"), "--env", "reach", "--backend", "native",
         "--num-envs", "2", "--num-test-envs", "2", "--n-cycles", "1", "--n-batches", "2",
         "--batch-size", "32", "--buffer-size", "1000", "--total-steps", "100000000"]
  for when in ("start", "compile"):
    out = tmp_path / when
    proc = subprocess.Popen(cmd + ["--out", str(out)], stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    if when == "start":  # JAX is still starting
      time.sleep(0.5)
    else:
      for line in proc.stderr:  # printed just before the compile
        if "epochs of" in line:
          break
    proc.send_signal(signal.SIGINT)
    rest = proc.communicate(timeout=120)[1]
    lines = [line for line in rest.splitlines() if line.strip()]
    assert proc.returncode == 130, rest
    assert lines[-1].startswith("train.py: interrupted before training started"), rest
    assert "Traceback" not in rest and not out.exists()


def test_a_summary_where_every_episode_faulted_says_so(two_epoch_run, tmp_path, capsys):
  import eval as evaluate
  from evaluation import tables
  (tmp_path / "file").write_text("x")  # an output that cannot be written: one line, no sweep
  assert evaluate.main([str(two_epoch_run), "--episodes", "4", "--backend", "native",
                        "--out", str(tmp_path / "file" / "eval")]) == 2
  errors = _errors(capsys, "eval.py: error:")
  assert len(errors) == 1 and "cannot write the eval output" in errors[0]
  assert evaluate.main([str(two_epoch_run), "--episodes", "4", "--record-steps", "0",
                        "--backend", "native", "--out", str(tmp_path / "eval"),
                        "--env-set", "fault_injection_prob=1.0"]) == 0
  assert "every one of the 4 episodes had a physics fault" in capsys.readouterr().err
  rows = {r["strategy"]: r for r in tables.summary_rows(
      tables.read_parquet(tmp_path / "eval" / "episodes.parquet"))}
  assert rows["all"]["episodes"] == 0 and np.isnan(rows["all"]["success_rate"])
  assert np.isnan(rows["all"]["mean_return"]) and rows["physics_fault"]["episodes"] == 4
