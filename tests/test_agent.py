"""DDPG + HER pieces: relabelling, replay, normalizer, targets, learning, and train.py."""


import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from agents import her, losses, normalizer, replay
from agents.config import AgentConfig
from agents.training import DDPGHER, TrainingState, Weights, averaged_actor
from mjx_envs.scripted import native_env
from tiny_runs import metric_rows, tiny_args

T = 10


def _episodes(n, T=T, obs_size=3, seed=0):
  rng = np.random.default_rng(seed)
  return replay.Episodes(
      obs=jnp.asarray(rng.normal(size=(n, T + 1, obs_size)), jnp.float32),
      ag=jnp.asarray(rng.uniform(-0.2, 0.2, size=(n, T + 1, 3)), jnp.float32),
      g=jnp.asarray(rng.uniform(-0.2, 0.2, size=(n, 3)), jnp.float32),
      u=jnp.asarray(rng.uniform(-1, 1, size=(n, T, 4)), jnp.float32))


def test_her_future_goals_come_from_later_in_the_same_episode():
  env = native_env("push")
  eps = _episodes(6)
  n = 20000
  b = her.sample(jax.random.PRNGKey(0), eps, 6, n, env.compute_reward, "future", 4)
  t, gt, rel = np.asarray(b.t), np.asarray(b.goal_t), np.asarray(b.relabelled)
  assert (gt[rel] >= t[rel] + 1).all() and (gt[rel] <= T).all()
  assert set(np.unique(gt[rel])) == set(range(1, T + 1))
  assert abs(rel.mean() - (1 - 1 / 5)) < 0.015
  # the relabelled goal is the achieved goal of the same episode at goal_t
  ag = np.asarray(eps.ag)
  matches = [any(np.allclose(g, ag[e, gi]) for e in range(6)) for g, gi in
             zip(np.asarray(b.g)[rel][:200], gt[rel][:200])]
  assert all(matches)
  np.testing.assert_array_equal(b.r, env.compute_reward(b.ag2, b.g))
  assert (np.asarray(b.r)[rel & (gt == t + 1)] == 0).all()  # the next achieved goal: success


def test_her_final_and_none():
  env = native_env("push")
  eps = _episodes(3)
  fin = her.sample(jax.random.PRNGKey(1), eps, 3, 2000, env.compute_reward, "final", 4)
  assert (np.asarray(fin.goal_t)[np.asarray(fin.relabelled)] == T).all()
  none = her.sample(jax.random.PRNGKey(1), eps, 3, 2000, env.compute_reward, "none", 4)
  assert not np.asarray(none.relabelled).any()
  with pytest.raises(ValueError, match="unknown HER strategy"):
    her.sample(jax.random.PRNGKey(1), eps, 3, 10, env.compute_reward, "past", 4)


def test_her_samples_only_filled_episodes():
  env = native_env("push")
  eps = _episodes(8)
  b = her.sample(jax.random.PRNGKey(2), eps, 3, 5000, env.compute_reward, "none", 4)
  o = np.asarray(b.o)
  allowed = np.asarray(eps.obs)[:3].reshape(-1, 3)
  assert all(np.isclose(allowed, row).all(1).any() for row in o[:300])


def test_replay_ring_wraps_in_order():
  state = replay.init(5, 2, 1, 3, 4)
  for start in (0, 3, 6):  # episodes numbered start..start+2
    ids = jnp.arange(start, start + 3, dtype=jnp.float32)
    eps = replay.Episodes(obs=jnp.broadcast_to(ids[:, None, None], (3, 3, 1)),
                          ag=jnp.zeros((3, 3, 3)), g=jnp.zeros((3, 3)), u=jnp.zeros((3, 2, 4)))
    state = replay.insert(state, eps)
  # 9 episodes into 5 slots: 0,1,2 -> slots 0-2; 3,4,5 -> slots 3,4,0; 6,7,8 -> slots 1-3
  np.testing.assert_array_equal(np.asarray(state.data.obs[:, 0, 0]), [5, 6, 7, 8, 4])
  assert int(state.size) == 5 and int(state.insert_at) == 4
  with pytest.raises(ValueError, match="does not fit"):
    replay.insert(replay.init(2, 2, 1, 3, 4), _episodes(3, T=2, obs_size=1))


def test_normalizer_matches_numpy():
  rng = np.random.default_rng(3)
  a = rng.normal(3.0, 2.0, size=(500, 4)).astype(np.float32)
  a[:, 3] = 1.5  # constant column: std floored at eps
  b = rng.normal(-1.0, 0.5, size=(300, 4)).astype(np.float32)
  b[:, 3] = 1.5
  s = normalizer.update(normalizer.update(normalizer.init(4), a), b)
  both = np.concatenate([a, b])
  np.testing.assert_allclose(s.mean, both.mean(0), rtol=1e-4, atol=1e-4)
  np.testing.assert_allclose(s.std[:3], both.std(0)[:3], rtol=1e-3)
  assert float(s.std[3]) == pytest.approx(0.01)
  x = normalizer.normalize(s, jnp.asarray([[1e6, -1e6, 3.0, 1.5]]))
  assert float(x.max()) <= 5.0 and float(x.min()) >= -5.0
  big = normalizer.update(normalizer.init(1), jnp.asarray([[1e6], [1e6]]))
  assert float(big.mean[0]) == pytest.approx(200.0)  # raw values clipped to +-200


def test_critic_target_is_clipped():
  gamma = 1 - 1 / 60
  y = losses.critic_target(jnp.array([0.0, -1.0, -1.0, 0.0]),
                           jnp.array([5.0, -1e4, -30.0, -10.0]), gamma)
  assert float(y.max()) <= 0.0 and float(y.min()) >= -1 / (1 - gamma) - 1e-4
  assert float(y[0]) == 0.0 and float(y[1]) == pytest.approx(-60.0, rel=1e-5)
  assert float(y[2]) == pytest.approx(-1 + gamma * -30.0, rel=1e-5)


@struct.dataclass
class _ProbeState:
  obs: dict
  reward: jax.Array
  info: dict
  steps: jax.Array


class ProbeEnv:
  """One-step episodes with a reward of -1 whatever happens: with gamma = 0.5 and
  bootstrapping through the end, Q = -1 / (1 - 0.5) = -2 everywhere."""
  observation_size, goal_size, action_size, episode_length = 2, 3, 4, 1

  def compute_reward(self, ag, g):
    return -jnp.ones(jnp.broadcast_shapes(ag.shape, g.shape)[:-1], jnp.float32)

  def _state(self, key, steps):
    obs = {"observation": jax.random.normal(key, (2,)), "achieved_goal": jnp.zeros(3),
           "desired_goal": jax.random.normal(key, (3,)) * 0.1}
    return _ProbeState(obs, jnp.float32(-1.0), {"is_success": jnp.zeros((), bool)}, steps)

  def reset(self, key, progress=0.0):
    return self._state(key, jnp.int32(0))

  def step(self, state, action):
    return self._state(jax.random.PRNGKey(0) + state.steps.astype(jnp.uint32), state.steps + 1)


def test_probe_q_value_is_learned():
  cfg = AgentConfig(num_envs=32, num_test_envs=4, n_cycles=25, n_batches=20, batch_size=64,
                    buffer_size=2000, gamma=0.5, hidden=(32, 32), polyak=0.5)
  agent = DDPGHER(ProbeEnv(), cfg)
  ts = agent.init(jax.random.PRNGKey(0))
  epoch = agent.jit_epoch()
  for _ in range(4):
    ts, m = epoch(ts)
  assert float(m["q_mean"]) == pytest.approx(-2.0, abs=0.1)
  assert float(m["critic_loss"]) < 0.01


def test_agent_rejects_bad_sizes():
  env = native_env("reach")
  with pytest.raises(ValueError, match="larger than buffer_size"):
    DDPGHER(env, AgentConfig(batch_size=512, buffer_size=100, num_envs=1))
  with pytest.raises(ValueError, match="exceed the replay"):
    DDPGHER(env, AgentConfig(num_envs=100, buffer_size=500, batch_size=10))
  with pytest.raises(ValueError, match="num_test_envs must be >= 0"):
    DDPGHER(env, AgentConfig(num_test_envs=-1, buffer_size=1000, batch_size=10))


# train.py end to end ---------------------------------------------------------------------------

_tiny_args, _rows = tiny_args, metric_rows


def test_train_bad_arguments_give_one_line(tmp_path, capsys):
  import train
  assert train.main(_tiny_args(tmp_path / "taken", total_steps=100)) == 0
  capsys.readouterr()  # its progress lines
  assert train.main(_tiny_args(tmp_path / "a", env="wal")) == 2
  with pytest.raises(SystemExit) as exit_:  # AgentConfig refuses it as the CLI parses it
    train.parse_args(["--env", "reach", "--backend", "native", "--out", str(tmp_path / "b"),
                      "--batch-size", "5000", "--buffer-size", "1000"])
  assert exit_.value.code == 2
  assert train.main(_tiny_args(tmp_path / "nothing", resume=True)) == 2
  assert train.main(_tiny_args(tmp_path / "taken")) == 2  # it holds a checkpoint
  assert train.main(_tiny_args(tmp_path / "c", env_set=("box_softness=1",))) == 2
  assert train.main(_tiny_args(tmp_path / "d", num_test_envs=0)) == 2
  assert train.main(_tiny_args(tmp_path / "e", init_from=str(tmp_path / "none"))) == 2
  err = capsys.readouterr().err.strip().splitlines()
  assert len(err) == 7 and all(line.startswith("train.py: error:") for line in err)
  assert "unknown env 'wal'" in err[0] and "larger than --buffer-size" in err[1]
  assert "not a run directory" in err[2] and "already holds a run" in err[3]
  assert "--env-set" in err[4] and "unknown config key" in err[4]
  assert "--num-test-envs must be at least 1" in err[5]
  assert "--init-from: no checkpoints in" in err[6]


def test_time_limit_stops_with_a_checkpoint_and_env_set_is_kept(tmp_path, capsys):
  import json
  import train
  from agents import checkpoint
  run = tmp_path / "limited"
  # 50 epochs would run for long; a time limit of ~0 s stops after the first
  args = _tiny_args(run, total_steps=5000, time_limit_s=1e-6,
                    env_set=("n_substeps=8", "integrator=implicitfast"))
  assert train.main(args) == 0
  assert len(_rows(run)) == 1 and checkpoint.latest_epoch(run) == 1
  # the stop names its checkpoint also where the epoch's scheduled save wrote it
  assert f"checkpointed epoch 1 in {run}; continue with --resume" in capsys.readouterr().err
  saved = json.loads((run / "config.json").read_text())
  assert saved["env_set"] == ["n_substeps=8", "integrator=implicitfast"]


def test_a_signal_during_the_time_limits_checkpoint_does_not_abort_it(tmp_path, monkeypatch):
  """A batch scheduler's SIGINT arriving while the checkpoint of a reached time limit is
  written: the first stop request, so the checkpoint is finished, not aborted."""
  import os
  import signal
  import train
  from agents import checkpoint
  save = checkpoint.save

  def save_after_a_signal(mgr, epoch, ts):
    os.kill(os.getpid(), signal.SIGINT)  # handled by train's stop request before the save
    save(mgr, epoch, ts)

  def no_exit(code):
    raise AssertionError(f"the run aborted (exit {code}) during its last checkpoint")

  monkeypatch.setattr(checkpoint, "save", save_after_a_signal)
  monkeypatch.setattr(os, "_exit", no_exit)
  run = tmp_path / "signalled"
  # no periodic checkpoint: the time limit's is the run's only one
  assert train.main(_tiny_args(run, total_steps=5000, time_limit_s=1e-6,
                               checkpoint_every=1000)) == 0
  assert checkpoint.latest_epoch(run) == 1


def test_epoch_is_traced_once_across_cycles_and_epochs():
  env = native_env("reach")
  agent = DDPGHER(env, AgentConfig(num_envs=2, num_test_envs=2, n_cycles=3, n_batches=2,
                                   batch_size=16, buffer_size=500))
  ts = agent.init(jax.random.PRNGKey(0))
  epoch = agent.jit_epoch()
  for _ in range(3):
    ts, m = epoch(ts)
  assert agent.trace_count == 1
  assert {"test_success", "test_return", "critic_loss", "train_success"} <= set(m)
  assert int(ts.env_steps) == 3 * 3 * 2 * env.episode_length
  assert int(ts.grad_steps) == 3 * 3 * 2


def test_exploration_noise_random_actions_and_per_env_scales():
  from agents.rollout import exploration_actions, noise_scales
  cfg = AgentConfig(random_eps=0.0, noise_eps_range=(0.05, 0.5))
  std = noise_scales(jax.random.PRNGKey(0), 64, cfg)
  assert float(std.min()) >= 0.05 and float(std.max()) <= 0.5 and float(std.std()) > 0.05
  u = jnp.zeros((64, 4000))
  noisy = exploration_actions(jax.random.PRNGKey(1), u, std, cfg.random_eps, cfg)
  np.testing.assert_allclose(np.asarray(noisy).std(1), np.asarray(std), rtol=0.1)
  cfg = AgentConfig(random_eps=0.3, noise_eps=0.0)
  a = exploration_actions(jax.random.PRNGKey(2), jnp.zeros((20000, 4)),
                          noise_scales(jax.random.PRNGKey(3), 20000, cfg), cfg.random_eps, cfg)
  replaced = np.abs(np.asarray(a)).sum(1) > 0
  assert abs(replaced.mean() - 0.3) < 0.02 and float(jnp.abs(a).max()) <= 1.0
  # no noise and no random actions: the policy's own action, bit for bit
  u = jax.random.uniform(jax.random.PRNGKey(4), (500, 4), minval=-1.0, maxval=1.0)
  same = exploration_actions(jax.random.PRNGKey(5), u, jnp.zeros(500), jnp.zeros(500), cfg)
  np.testing.assert_array_equal(np.asarray(same), np.asarray(u))


class ActionEchoEnv(ProbeEnv):
  """Five-step episodes whose reward is the sum of the action: a return records every action."""
  episode_length = 5

  def step(self, state, action):
    nxt = self._state(jax.random.PRNGKey(0) + state.steps.astype(jnp.uint32), state.steps + 1)
    return nxt.replace(reward=action.sum())


def test_test_episodes_in_a_rollout_follow_the_deterministic_policy():
  """Exploration and test episodes share one batch: the exploration settings change the
  exploration episodes and leave the test episodes as they are."""
  from agents.rollout import rollout
  env = ActionEchoEnv()
  agent = DDPGHER(env, AgentConfig(num_envs=4, num_test_envs=3, n_cycles=1, n_batches=1,
                                   batch_size=16, buffer_size=500))
  ts = agent.init(jax.random.PRNGKey(0))
  out = {}
  for name, noise in {"mild": dict(noise_eps=0.05, random_eps=0.0),
                      "wild": dict(noise_eps=0.9, random_eps=1.0)}.items():
    out[name] = jax.jit(lambda ts, cfg=agent.cfg.replace(**noise): rollout(
        env, agent.policy(ts), jax.random.PRNGKey(7), 4, 3, 0.0, cfg))(ts)
  (ep_mild, train_mild, test_mild), (ep_wild, train_wild, test_wild) = out["mild"], out["wild"]
  assert ep_mild.u.shape == (4, env.episode_length, env.action_size)
  assert ep_mild.obs.shape == (4, env.episode_length + 1, env.observation_size)
  assert train_mild.ret.shape == (4,) and test_mild.ret.shape == (3,)
  np.testing.assert_array_equal(np.asarray(test_mild.ret), np.asarray(test_wild.ret))
  assert np.abs(np.asarray(train_mild.ret) - np.asarray(train_wild.ret)).min() > 0.01
  assert np.abs(np.asarray(ep_mild.u) - np.asarray(ep_wild.u)).max() > 0.1
  # the cycle reports the test episodes it ran
  assert agent.test_envs_per_cycle == 3
  _, m = jax.jit(agent.cycle)(ts)
  assert {"test_success", "test_return"} <= set(m)


def test_random_eps_range_gives_each_exploration_env_its_own_random_action_rate():
  from agents.rollout import random_action_rates, rollout
  cfg = AgentConfig(random_eps=0.3, random_eps_range=(0.05, 0.4))
  rates = np.asarray(random_action_rates(jax.random.PRNGKey(0), 256, cfg))
  assert rates.min() >= 0.05 and rates.max() <= 0.4 and rates.std() > 0.05
  assert np.all(np.asarray(random_action_rates(jax.random.PRNGKey(0), 8, cfg.replace(
      random_eps_range=None))) == np.float32(0.3))
  for bad in ((0.2, 1.5), (0.5, 0.2), (-0.1, 0.2)):
    with pytest.raises(ValueError, match="random_eps_range must be"):
      cfg.replace(random_eps_range=bad)
  # in a rollout: a range pinned at 0 keeps the policy's actions, pinned at 1 replaces them
  # all; the test episodes never take random actions
  env = ActionEchoEnv()
  agent = DDPGHER(env, AgentConfig(num_envs=6, num_test_envs=3, n_cycles=1, n_batches=1,
                                   batch_size=16, buffer_size=500, noise_eps=0.0))
  ts = agent.init(jax.random.PRNGKey(0))
  run = lambda **kw: jax.jit(lambda ts: rollout(env, agent.policy(ts), jax.random.PRNGKey(7),
                                                6, 3, 0.0, agent.cfg.replace(**kw)))(ts)
  ep_none, _, test_none = run(random_eps=0.0)
  ep_low, _, test_low = run(random_eps=0.9, random_eps_range=(0.0, 0.0))
  ep_high, _, test_high = run(random_eps=0.0, random_eps_range=(1.0, 1.0))
  np.testing.assert_array_equal(np.asarray(ep_low.u), np.asarray(ep_none.u))
  assert np.abs(np.asarray(ep_high.u) - np.asarray(ep_none.u)).min() > 0
  np.testing.assert_array_equal(np.asarray(test_high.ret), np.asarray(test_none.ret))


def test_a_rollouts_test_episodes_run_their_own_policy_where_one_is_given():
  """With test_policy, the exploration episodes run the first policy as before and the test
  episodes the second, in the same batch."""
  from agents.rollout import rollout
  env = ActionEchoEnv()
  agent = DDPGHER(env, AgentConfig(num_envs=4, num_test_envs=3, n_cycles=1, n_batches=1,
                                   batch_size=16, buffer_size=500))
  ts, other = agent.init(jax.random.PRNGKey(0)), agent.init(jax.random.PRNGKey(1))
  run = jax.jit(lambda a, b, two: rollout(
      env, agent.policy(a), jax.random.PRNGKey(7), 4, 3, 0.0, agent.cfg,
      test_policy=agent.policy(b) if two else None), static_argnums=2)
  ep_a, train_a, test_a = run(ts, ts, False)
  _, _, test_b = run(other, other, False)
  ep_ab, train_ab, test_ab = run(ts, other, True)
  np.testing.assert_array_equal(np.asarray(ep_ab.u), np.asarray(ep_a.u))
  np.testing.assert_array_equal(np.asarray(train_ab.ret), np.asarray(train_a.ret))
  np.testing.assert_array_equal(np.asarray(test_ab.ret), np.asarray(test_b.ret))
  assert np.abs(np.asarray(test_a.ret) - np.asarray(test_b.ret)).min() > 1e-3


def test_policy_average_keeps_the_actors_average_and_the_test_episodes_run_it():
  """policy_average r: after each cycle avg = r * avg + (1 - r) * actor, the cycle's test
  episodes run the average its state holds, and off (0) no average is kept at all."""
  from agents.rollout import rollout
  env = ActionEchoEnv()
  cfg = AgentConfig(num_envs=4, num_test_envs=3, n_cycles=1, n_batches=3, batch_size=16,
                    buffer_size=500)
  plain = DDPGHER(env, cfg).init(jax.random.PRNGKey(0))
  assert type(plain) is TrainingState and averaged_actor(plain) is None  # the old structure
  assert type(plain.weights()) is Weights
  agent = DDPGHER(env, cfg.replace(policy_average=0.75))
  ts = agent.init(jax.random.PRNGKey(0))
  leaves = lambda tree: [np.asarray(x) for x in jax.tree.leaves(tree)]
  for a, b in zip(leaves(ts.avg_actor_params), leaves(ts.actor_params)):
    np.testing.assert_array_equal(a, b)
  # an average unlike the actor, to tell which one the test episodes run
  ts = ts.replace(avg_actor_params=agent.init(jax.random.PRNGKey(1)).actor_params)
  after, m = jax.jit(agent.cycle)(ts)
  moved = [np.abs(a - b).max() for a, b in zip(leaves(after.actor_params), leaves(ts.actor_params))]
  assert max(moved) > 0  # the cycle's gradient steps changed the actor
  for avg, old, actor in zip(leaves(after.avg_actor_params), leaves(ts.avg_actor_params),
                             leaves(after.actor_params)):
    np.testing.assert_allclose(avg, 0.75 * old + 0.25 * actor, rtol=1e-6, atol=1e-7)
  assert agent.test_policy(after).actor_params is after.avg_actor_params
  assert agent.test_policy(after.weights()).actor_params is after.avg_actor_params
  # the test episodes of the cycle: the rollout's with the average as their policy
  k_roll = jax.random.split(ts.key, 4)[1]
  roll = lambda test_params: jax.jit(lambda s, p: rollout(
      env, agent.policy(s), k_roll, 4, 3, 0.0, agent.cfg,
      test_policy=agent.policy(s).with_params(p)))(ts, test_params)[2].ret
  by_avg, by_actor = roll(ts.avg_actor_params), roll(ts.actor_params)
  np.testing.assert_allclose(float(m["test_return"]), float(by_avg.sum()), rtol=1e-6)
  assert abs(float(by_avg.sum()) - float(by_actor.sum())) > 1e-3
  with pytest.raises(ValueError, match="policy_average"):
    AgentConfig(policy_average=1.0)


def test_eval_and_export_read_the_averaged_policy(tmp_path):
  """A run with --policy-average: eval's policy and the exported one hold the average of its
  checkpoint, not its actor; with --raw-actor both hold the actor."""
  import train
  import eval as evaluate
  from agents import checkpoint
  from agents import run_dir as runs
  run = tmp_path / "averaged"
  assert train.main(_tiny_args(run, policy_average=0.5)) == 0
  _, agent, weights, _, _ = runs.load_weights_checked(run, "native")
  leaves = lambda tree: [np.asarray(x) for x in jax.tree.leaves(tree)]
  avg, actor = leaves(weights.avg_actor_params), leaves(weights.actor_params)
  assert max(np.abs(a - b).max() for a, b in zip(avg, actor)) > 0
  assert evaluate.main(["export", str(run), "--out", str(tmp_path / "policy")]) == 0
  exported = runs.load_policy(tmp_path / "policy", "native")[1]
  for policy in (runs.load_policy(run, "native")[1], exported):
    for a, b in zip(leaves(policy.actor_params), avg):
      np.testing.assert_array_equal(a, b)
  # --raw-actor: the actor as learned, in eval and in export
  assert evaluate.main(["export", str(run), "--out", str(tmp_path / "actor"), "--raw-actor"]) == 0
  for policy in (runs.load_policy(run, "native", raw_actor=True)[1],
                 runs.load_policy(tmp_path / "actor", "native")[1]):
    for a, b in zip(leaves(policy.actor_params), actor):
      np.testing.assert_array_equal(a, b)
  with pytest.raises(runs.RunError, match="exported policy"):
    runs.load_policy(tmp_path / "policy", "native", raw_actor=True)
  # a resume restores the average with the rest of the state
  epoch = checkpoint.latest_epoch(run)
  assert train.main(_tiny_args(run, policy_average=0.5, total_steps=300, resume=True)) == 0
  assert checkpoint.latest_epoch(run) == epoch + 1
