"""The envs through brax (its Env, wrappers and PPO), gymnasium (vector and single-env views,
check_env) and Stable-Baselines3 (check_env, the side-by-side bench), on the native backend."""

import json

import gymnasium  # a test dependency (the test extra): never skipped
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mjx_envs
from mjx_envs import reward as reward_lib
from mjx_envs.brax_env import RESET_KEY, BraxGoalEnv, wrap_for_training
from mjx_envs.gym_env import GoalEnv, VectorGoalEnv

N = 3


@pytest.fixture(scope="module")
def reach():
  return mjx_envs.make("reach", backend="native")


def run_steps(wrapped, n_steps, key=0):
  """States after each of n_steps zero-action steps of N slots."""
  state = jax.jit(wrapped.reset)(jax.random.split(jax.random.PRNGKey(key), N))
  step = jax.jit(wrapped.step)
  states = []
  for _ in range(n_steps):
    state = step(state, jnp.zeros((N, 4)))
    states.append(state)
  return states


# brax -------------------------------------------------------------------------------------

def test_brax_env_observation_metrics_and_time_limit_as_truncation(reach):
  env = BraxGoalEnv(reach)
  assert env.observation_size == reach.observation_size + 3 and env.action_size == 4
  states = run_steps(wrap_for_training(env, episode_length=reach.episode_length), 101)
  T = reach.episode_length
  for t, s in enumerate(states[:T], 1):
    inner = s.pipeline_state
    if t < T:  # the last one holds the next episode's first state (auto-reset)
      np.testing.assert_array_equal(s.obs, jnp.concatenate(
          [inner.obs["observation"], inner.obs["desired_goal"]], -1))
      np.testing.assert_array_equal(s.metrics["is_success"], inner.info["is_success"])
    assert set(s.metrics) == {"is_success", "physics_fault"}
    assert not s.metrics["physics_fault"].any()
    # the env's own done (steps >= T) is brax's time limit: truncated, not terminated
    assert (s.done == (t == T)).all() and (s.info["truncation"] == (t == T)).all()
  assert (states[T - 1].info["episode_metrics"]["length"] == T).all()
  # goals: constant within an episode, new in every episode of a slot
  goals = np.stack([np.asarray(s.obs[:, -3:]) for s in states])  # goals[t-1]: after step t
  first, second, third = goals[0], goals[T], goals[2 * T]
  assert (goals[:T - 1] == first).all() and (goals[T - 1:2 * T - 1] == second).all()
  for a, b in ((first, second), (second, third), (first, third)):
    assert (np.abs(a - b).max(-1) > 1e-3).all()
  assert len({k.tobytes() for k in np.asarray(states[-1].info[RESET_KEY])}) == N


def test_brax_own_auto_reset_repeats_the_first_goal(reach):
  """Why wrap_for_training exists: brax's AutoResetWrapper restores the first state."""
  from brax.envs.wrappers import training as brax_training
  T = reach.episode_length
  states = run_steps(brax_training.wrap(BraxGoalEnv(reach), episode_length=T), T + 1)
  np.testing.assert_array_equal(states[0].obs[:, -3:], states[T].obs[:, -3:])


def test_brax_metrics_report_physics_faults_and_reset_clears_them():
  env = mjx_envs.make("reach", backend="native", fault_injection_prob=1.0)
  T = env.episode_length
  states = run_steps(wrap_for_training(BraxGoalEnv(env), episode_length=T), T)
  last = states[-1]
  assert (last.metrics["physics_fault"] == 1).all()  # every episode faulted at some step
  assert (last.info["episode_metrics"]["physics_fault"] >= 1).all()
  assert not last.pipeline_state.info["physics_fault"].any()  # the next episode is clean
  assert np.isfinite(np.asarray(last.obs)).all()


def test_brax_running_statistics_agree_with_our_normalizer_to_rounding():
  """brax's Welford statistics and agents/normalizer.py's float32 sums agree to rounding on
  in-range data, but not bit for bit, and ours clips inputs to +-OBS_CLIP: not adopted."""
  from brax.training.acme import running_statistics, specs
  from agents import normalizer
  x = jax.random.normal(jax.random.PRNGKey(0), (4, 500, 5)) * 3 + 10
  theirs = running_statistics.init_state(specs.Array((5,), jnp.float32))
  ours = normalizer.init(5)
  for batch in x:
    theirs = running_statistics.update(theirs, batch, std_min_value=0.01)
    ours = normalizer.update(ours, batch, 0.01)
  np.testing.assert_allclose(theirs.mean, ours.mean, rtol=1e-5)
  np.testing.assert_allclose(theirs.std, ours.std, rtol=1e-5)
  big = jnp.full((1, 5), 1e4)
  assert float(normalizer.update(normalizer.init(5), big).mean[0]) == normalizer.OBS_CLIP
  assert float(running_statistics.update(
      running_statistics.init_state(specs.Array((5,), jnp.float32)), big).mean[0]) == 1e4


# gymnasium --------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def vec_reach(reach):
  return VectorGoalEnv(reach, N)


def test_vector_env_next_step_autoreset_truncation_and_reward(vec_reach, reach):
  envs = vec_reach
  assert envs.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.NEXT_STEP
  assert envs.observation_space["observation"].shape == (N, reach.observation_size)
  obs0, info = envs.reset(seed=5)
  assert set(obs0) == {"observation", "achieved_goal", "desired_goal"}
  assert obs0["observation"].dtype == np.float32 and info["is_success"].shape == (N,)
  envs.action_space.seed(0)
  T = envs.episode_length
  for t in range(1, T + 2):
    obs, rew, term, trunc, info = envs.step(envs.action_space.sample())
    assert obs in envs.observation_space and not term.any()
    if t <= T:  # the env's reward is compute_reward of its goals
      np.testing.assert_array_equal(rew, envs.compute_reward(
          obs["achieved_goal"], obs["desired_goal"], info))
      np.testing.assert_array_equal(info["is_success"], rew == 0)
      np.testing.assert_array_equal(obs["desired_goal"], obs0["desired_goal"])
    assert trunc.all() == (t == T) and trunc.any() == (t == T)
  # step T + 1 started new episodes: reward 0, new goals, first observation
  assert (rew == 0).all() and not trunc.any()
  assert (np.abs(obs["desired_goal"] - obs0["desired_goal"]).max(-1) > 1e-3).all()
  again, _ = envs.reset(seed=5)
  for k in obs0:
    np.testing.assert_array_equal(again[k], obs0[k])


def test_vector_env_same_step_autoreset_keeps_the_final_obs(reach):
  envs = VectorGoalEnv(reach, 2, autoreset_mode="SameStep")
  obs0, _ = envs.reset(seed=1)
  for t in range(1, envs.episode_length + 1):
    obs, rew, term, trunc, info = envs.step(np.zeros((2, 4), np.float32))
  assert trunc.all() and info["_final_obs"].all()
  np.testing.assert_array_equal(info["final_obs"]["desired_goal"], obs0["desired_goal"])
  assert (np.abs(obs["desired_goal"] - obs0["desired_goal"]).max(-1) > 1e-3).all()
  np.testing.assert_array_equal(rew, envs.compute_reward(
      info["final_obs"]["achieved_goal"], info["final_obs"]["desired_goal"], None))


def test_vector_env_truncates_at_a_physics_fault_and_resets_that_env_alone():
  env = mjx_envs.make("reach", backend="native", fault_injection_prob=1.0)
  envs = VectorGoalEnv(env, 2)
  envs.reset(seed=3)
  T = env.episode_length
  steps, restart, early_ends = np.zeros(2, int), np.zeros(2, bool), 0
  for _ in range(80):  # faults fall on different steps, so the envs restart apart
    obs, rew, term, trunc, info = envs.step(np.zeros((2, 4), np.float32))
    steps = np.where(restart, 0, steps + 1)
    assert (rew[restart] == 0).all() and not info["physics_fault"][restart].any()
    early = trunc & (steps < T)
    assert info["physics_fault"][early].all() and (rew[early] == -1).all()
    assert (obs["observation"][early] == 0).all()
    early_ends += early.sum()
    restart = trunc
  assert early_ends >= 2


def test_compute_reward_is_the_env_reward_vectorised(vec_reach):
  rng = np.random.default_rng(0)
  ag = rng.normal(0, 0.05, (2, 7, 3)).astype(np.float32)
  dg = np.zeros_like(ag)
  r = vec_reach.compute_reward(ag, dg, None)
  assert r.shape == (2, 7) and set(np.unique(r)) <= {-1.0, 0.0}
  np.testing.assert_array_equal(r, reward_lib.sparse_reward(ag, dg, 0.05))
  ag[0, 0] = np.nan  # a blown-up achieved goal is never a success
  assert vec_reach.compute_reward(ag, dg, None)[0, 0] == -1


@pytest.fixture(scope="module")
def push_goal_env():
  return GoalEnv("push", backend="native")


def test_goal_env_passes_gymnasium_check_env(push_goal_env):
  from gymnasium.utils.env_checker import check_env
  check_env(push_goal_env, skip_render_check=True)
  env = push_goal_env
  obs, info = env.reset(seed=0)
  for t in range(1, env.episode_length + 1):
    obs, rew, term, trunc, info = env.step(env.action_space.sample())
    assert rew == env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
    assert trunc == (t == env.episode_length) and term is False
  batch = np.stack([obs["achieved_goal"]] * 4)
  assert env.compute_reward(batch, batch, np.array([info] * 4)).tolist() == [0.0] * 4
  assert not env.compute_terminated(batch, batch, None).any()


def test_goal_env_passes_sb3_check_env(push_goal_env):
  sb3_checker = pytest.importorskip(
      "stable_baselines3.common.env_checker",
      reason="Stable-Baselines3 is not installed (optional extra: pip install -e '.[sb3]')")
  sb3_checker.check_env(push_goal_env, warn=True)


def test_sb3_baseline_bench_runs_sb3_and_writes_json(tmp_path):
  pytest.importorskip("stable_baselines3",
                      reason="Stable-Baselines3 is not installed (optional extra: "
                             "pip install -e '.[sb3]')")
  sb3_baseline = sb3_bench()
  out = tmp_path / "sb3.json"
  sb3_baseline.main(sb3_baseline.Args(env="reach", run_ours=False, sb3_steps=110,
                                      test_every=60, learning_starts=55, test_episodes=2,
                                      sb3_buffer_size=5000, out=str(out)))
  res = json.loads(out.read_text())["sb3"]
  assert res["env_steps"] == 110 and [r["env_steps"] for r in res["curve"]] == [60, 110]
  assert res["settings"]["gamma"] == 1 - 1 / 50 and res["settings"]["buffer_size"] == 5000
  assert res["env_steps_per_s"] > 0
  assert all(0 <= r["test_success"] <= 1 for r in res["curve"])


def sb3_bench():
  import sb3_baseline  # bench/ is on pytest's pythonpath (pyproject.toml)
  return sb3_baseline


def test_sb3_baseline_bench_writes_each_test_and_keeps_them_on_ctrl_c(tmp_path, monkeypatch):
  """The JSON holds the curve after every test (a killed long run keeps its tests), and Ctrl-C
  ends SB3's learning with the tests made."""
  pytest.importorskip("stable_baselines3",
                      reason="Stable-Baselines3 is not installed (optional extra: "
                             "pip install -e '.[sb3]')")
  sb3_baseline = sb3_bench()
  out = tmp_path / "sb3.json"
  seen_on_disk = []
  real_test = sb3_baseline.sb3_test

  def test_then_interrupt(model, test_env, seed):
    if seen_on_disk or out.exists():  # the second test: read what the first one wrote
      seen_on_disk.append(json.loads(out.read_text()))
      raise KeyboardInterrupt
    return real_test(model, test_env, seed)

  monkeypatch.setattr(sb3_baseline, "sb3_test", test_then_interrupt)
  sb3_baseline.main(sb3_baseline.Args(env="reach", run_ours=False, sb3_steps=500,
                                      test_every=60, learning_starts=55, test_episodes=2,
                                      sb3_buffer_size=5000, out=str(out)))
  partial = seen_on_disk[0]
  assert partial["partial"] and [r["env_steps"] for r in partial["sb3"]["curve"]] == [60]
  final = json.loads(out.read_text())
  assert "partial" not in final and final["sb3"]["env_steps"] == 60
  assert [r["env_steps"] for r in final["sb3"]["curve"]] == [60]


def test_sb3_baseline_bench_passes_train_flags_to_ours(tmp_path):
  sb3_baseline = sb3_bench()
  out = sb3_baseline.main(sb3_baseline.Args(
      env="reach", steps=100, run_sb3=False, out=str(tmp_path / "ours.json"),
      ours_flags="--num-envs 2 --n-cycles 1 --n-batches 3 --batch-size 8 --buffer-size 1000 "
                 "--num-test-envs 2"))["ours"]
  assert out["settings"]["num_envs"] == 2 and out["settings"]["n_batches"] == 3
  assert out["settings"]["batch_size"] == 8 and out["settings"]["n_cycles"] == 1
  # whole epochs of 2 envs x 1 cycle x 50 steps
  assert out["env_steps"] == 100 and len(out["curve"]) == 1
