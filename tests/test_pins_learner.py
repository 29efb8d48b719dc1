"""Pins on the learner's data paths: HER alignment, the replay ring, the rollout's
episode layout, the polyak mix and its cadence, the normaliser's wiring, checkpoints, and
train.py's --init-from and --resume.

The data are numbered so that every array says where it came from: obs[e, t] holds episode e
and step t, the achieved goal and the action likewise. A sampled or stored value then either
carries the index it claims or it does not; no expected value below was copied from a run.
"""

import functools
import inspect
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mjx_envs
from agents import checkpoint, her, normalizer, replay
from agents.config import AgentConfig
from agents.rollout import rollout
from agents.training import DDPGHER
from mjx_envs.reward import sparse_reward
from tiny_runs import metric_rows, tiny_args


def _leaves(tree):
  return [np.asarray(x) for x in jax.tree.leaves(tree)]


def _trees_equal(a, b, what):
  assert jax.tree.structure(a) == jax.tree.structure(b), what
  for i, (x, y) in enumerate(zip(_leaves(a), _leaves(b))):
    assert x.dtype == y.dtype and x.shape == y.shape, f"{what}: leaf {i}"
    np.testing.assert_array_equal(x, y, err_msg=f"{what}: leaf {i}")


def _trees_close(a, b, what):
  """Equal up to the drift of a learning rate of FROZEN_LR (Adam moves a weight by about
  the learning rate per step)."""
  assert jax.tree.structure(a) == jax.tree.structure(b), what
  for i, (x, y) in enumerate(zip(_leaves(a), _leaves(b))):
    np.testing.assert_allclose(x, y, rtol=1e-6, atol=1e-15, err_msg=f"{what}: leaf {i}")


# Learning rates must be > 0; at this one Adam's steps (about the rate) vanish next to the
# weights, so the online networks stay put and the targets' distance to them shrinks by
# exactly the polyak factor per update.
FROZEN_LR = 1e-20


def _trees_differ(a, b):
  return any(x.shape != y.shape or not np.array_equal(x, y)
             for x, y in zip(_leaves(a), _leaves(b)))


# Step-numbered episodes -----------------------------------------------------------------------

G_STEP = -7.0  # second component of every desired goal: far from every achieved goal


def numbered_episodes(n, T, first_id=0):
  """obs[e, t] = (id, t, 1000 id + t, -t); ag[e, t] = (id, t, 0); u[e, t] = (id, t, .5, -.5);
  g[e] = (id, G_STEP, 3): no desired goal is within reach of an achieved goal, and achieved
  goals of different steps are 1 m apart."""
  ids = np.arange(first_id, first_id + n, dtype=np.float32)[:, None]
  t = np.arange(T + 1, dtype=np.float32)[None, :]
  e1, t1 = np.broadcast_arrays(ids, t)
  obs = np.stack([e1, t1, 1000 * e1 + t1, -t1], -1)
  ag = np.stack([e1, t1, np.zeros_like(t1)], -1)
  eu, tu = np.broadcast_arrays(ids, t[:, :T])
  u = np.stack([eu, tu, np.full_like(tu, 0.5), np.full_like(tu, -0.5)], -1)
  g = np.concatenate([ids, np.full_like(ids, G_STEP), np.full_like(ids, 3.0)], -1)
  return replay.Episodes(obs=jnp.asarray(obs), ag=jnp.asarray(ag), g=jnp.asarray(g),
                         u=jnp.asarray(u))


def _insert(state, episodes):
  """replay.insert, passing an all-true mask to any further required argument (the insert
  may gain a mask of the episodes to keep)."""
  params = list(inspect.signature(replay.insert).parameters.values())[2:]
  extra = [jnp.ones(episodes.g.shape[0], bool) for p in params
           if p.default is inspect.Parameter.empty and p.kind in (p.POSITIONAL_ONLY,
                                                                  p.POSITIONAL_OR_KEYWORD)]
  return replay.insert(state, episodes, *extra)


HER_T = 8
HER_VALID = 7


@pytest.fixture(scope="module")
def her_batch():
  """A replay of 10 slots: 7 numbered episodes (ids 0-6) then 3 others (ids 50-52) that
  must never be sampled, since only 7 are valid."""
  eps = numbered_episodes(HER_VALID, HER_T)
  junk = numbered_episodes(3, HER_T, first_id=50)
  both = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), eps, junk)
  n = 40_000
  key = jax.random.PRNGKey(11)
  b = her.sample(key, both, HER_VALID, n, sparse_reward, "future", 4)
  # the same draw with a continuous reward: r must be f(ag[t + 1], g) of each row
  dist = lambda ag2, g: -jnp.linalg.norm(ag2 - g, axis=-1)
  b_dist = her.sample(key, both, HER_VALID, n, dist, "future", 4)
  return both, jax.tree.map(np.asarray, b), np.asarray(b_dist.r)


def test_her_every_field_matches_the_episode_step_and_goal_it_claims(her_batch):
  data, b, r_dist = her_batch
  obs, ag, g, u = (np.asarray(x) for x in (data.obs, data.ag, data.g, data.u))
  e = b.o[:, 0].astype(int)
  t = b.t
  assert set(np.unique(e)) == set(range(HER_VALID))  # all valid episodes, none of the others
  assert t.min() == 0 and t.max() == HER_T - 1
  np.testing.assert_array_equal(b.o, obs[e, t])
  np.testing.assert_array_equal(b.o2, obs[e, t + 1])
  np.testing.assert_array_equal(b.ag, ag[e, t])
  np.testing.assert_array_equal(b.ag2, ag[e, t + 1])
  np.testing.assert_array_equal(b.u, u[e, t])
  rel = b.relabelled.astype(bool)
  # relabelled rows: the achieved goal at goal_t; the others: the episode's own goal
  assert (b.goal_t[~rel] == -1).all()
  assert (b.goal_t[rel] >= t[rel] + 1).all() and (b.goal_t[rel] <= HER_T).all()
  expected_g = np.where(rel[:, None], ag[e, np.where(rel, b.goal_t, 0)], g[e])
  np.testing.assert_array_equal(b.g, expected_g)
  # rewards: the env's function of (ag at t + 1, the goal given)
  far = np.linalg.norm(ag[e, t + 1] - expected_g, axis=-1) > 0.05
  np.testing.assert_array_equal(b.r, -far.astype(np.float32))
  np.testing.assert_allclose(r_dist, -np.linalg.norm(ag[e, t + 1] - expected_g, axis=-1),
                             rtol=1e-6)
  # with 1 m between the steps' achieved goals, success is exactly a goal at t + 1
  np.testing.assert_array_equal(b.r == 0, rel & (b.goal_t == t + 1))
  assert abs(rel.mean() - 0.8) < 0.01


def test_her_future_index_is_uniform_on_the_later_steps(her_batch):
  _, b, _ = her_batch
  rel = b.relabelled.astype(bool)
  t, gt = b.t[rel], b.goal_t[rel]
  chi2, dof = 0.0, 0
  for s in range(HER_T):
    later = gt[t == s]
    cells = HER_T - s  # goal_t in s + 1 .. T
    counts = np.bincount(later - (s + 1), minlength=cells)
    assert len(counts) == cells and (counts > 0).all(), f"t={s}: {counts}"
    expected = len(later) / cells
    chi2 += float(((counts - expected) ** 2 / expected).sum())
    dof += cells - 1
  # dof = 28; the 1e-6 tail of chi-square(28) is near 75
  assert chi2 < dof + 8 * np.sqrt(2 * dof), (chi2, dof)
  assert (gt[t == HER_T - 1] == HER_T).all()  # the last step's future is the final state
  # the step index itself is uniform over the T transitions
  counts = np.bincount(b.t, minlength=HER_T)
  expected = len(b.t) / HER_T
  assert float(((counts - expected) ** 2 / expected).sum()) < 7 + 8 * np.sqrt(14)


def test_her_final_and_none_goals():
  eps = numbered_episodes(4, 5)
  ag, g = np.asarray(eps.ag), np.asarray(eps.g)
  fin = jax.tree.map(np.asarray, her.sample(jax.random.PRNGKey(3), eps, 4, 4000, sparse_reward,
                                            "final", 4))
  e, rel = fin.o[:, 0].astype(int), fin.relabelled.astype(bool)
  np.testing.assert_array_equal(fin.g[rel], ag[e[rel], 5])
  np.testing.assert_array_equal(fin.g[~rel], g[e[~rel]])
  none = jax.tree.map(np.asarray, her.sample(jax.random.PRNGKey(3), eps, 4, 4000,
                                             sparse_reward, "none", 4))
  assert not none.relabelled.any() and (none.goal_t == -1).all()
  np.testing.assert_array_equal(none.g, g[none.o[:, 0].astype(int)])
  assert (none.r == -1).all()


# Replay ----------------------------------------------------------------------------------------

def test_replay_keeps_each_episode_whole_in_its_slot():
  T, cap = 4, 5
  state = replay.init(cap, T, 4, 3, 4)
  expected_slots = {}
  for batch, start in enumerate((0, 3, 6)):  # ids 0-2, 3-5, 6-8: the ring wraps twice
    state = _insert(state, numbered_episodes(3, T, first_id=start))
    for i in range(3):
      expected_slots[(batch * 3 + i) % cap] = start + i
    d = jax.tree.map(np.asarray, state.data)
    for slot, ep in expected_slots.items():
      ref = jax.tree.map(np.asarray, numbered_episodes(1, T, first_id=ep))
      for name in ("obs", "ag", "g", "u"):
        np.testing.assert_array_equal(getattr(d, name)[slot], getattr(ref, name)[0],
                                      err_msg=f"slot {slot} field {name}")
    assert int(state.insert_at) == (3 * (batch + 1)) % cap
    assert int(state.size) == min(3 * (batch + 1), cap)
  # the last batch (ids 6-8) went to slots 1-3; slot 4 still holds id 4, slot 0 id 5
  assert [expected_slots[s] for s in range(cap)] == [5, 6, 7, 8, 4]


# A tiny env whose observation is its step number -----------------------------------------------

STEP_T = 6


@functools.lru_cache(maxsize=None)
def _info_template():
  """Every info flag the real envs carry (so rollouts that read more flags than is_success,
  such as a fault flag, find them), all False."""
  env = mjx_envs.make("reach", backend="native")
  shapes = jax.eval_shape(env.reset, jax.random.PRNGKey(0)).info
  return tuple((k, v.dtype) for k, v in shapes.items())


class StepEnv:
  """observation = (step, (-1)^step, action[0] of the step that led here, goal[0]);
  achieved goal = (step, 0, 0); desired goal = (U(0,1), 1, U(0,1)) per episode; reward = -step;
  is_success at step T - 1, and at step T where goal[0] > 0.5; done at T."""
  observation_size, goal_size, action_size = 4, 3, 4

  def __init__(self, T=STEP_T):
    self.episode_length = T
    self._info = _info_template()

  def compute_reward(self, ag, g):
    return sparse_reward(ag, g)

  def _state(self, steps, goal, last_u0):
    s = steps.astype(jnp.float32)
    obs = {"observation": jnp.stack([s, 1.0 - 2.0 * (steps % 2), last_u0, goal[0]]),
           "achieved_goal": jnp.stack([s, 0.0 * s, 0.0 * s]),
           "desired_goal": goal}
    info = {k: jnp.zeros((), dt) for k, dt in self._info}
    T = self.episode_length
    info["is_success"] = (steps == T - 1) | ((steps == T) & (goal[0] > 0.5))
    return mjx_envs.State(data=jnp.zeros(()), obs=obs, reward=-s, done=steps >= T, info=info,
                          steps=steps)

  def reset(self, key, progress=0.0):
    u = jax.random.uniform(key, (2,))
    goal = jnp.stack([u[0], jnp.float32(1.0), u[1]])
    return self._state(jnp.zeros((), jnp.int32), goal, jnp.float32(0.0))

  def step(self, state, action):
    return self._state(state.steps + 1, state.obs["desired_goal"], action[0])


def _tiny_cfg(**kw):
  base = dict(num_envs=16, num_test_envs=2, n_cycles=1, n_batches=4, batch_size=16,
              buffer_size=800, hidden=(16, 16))
  base.update(kw)
  return AgentConfig(**base)


def test_rollout_stores_obs_before_the_action_and_the_final_obs_last():
  env = StepEnv()
  T = env.episode_length
  agent = DDPGHER(env, _tiny_cfg())
  ts = agent.init(jax.random.PRNGKey(0))
  # a normaliser that is not the identity, to see the policy read normalised inputs
  rng = np.random.default_rng(0)
  norm_o = normalizer.update(normalizer.init(4), jnp.asarray(rng.normal(2, 3, (50, 4))))
  norm_g = normalizer.update(normalizer.init(3), jnp.asarray(rng.normal(-1, 2, (50, 3))))
  n_explore, n_test = 6, 2

  def run(cfg):
    policy = agent.policy(ts).replace(norm_o=norm_o, norm_g=norm_g)
    return jax.jit(lambda pol: rollout(env, pol, jax.random.PRNGKey(5), n_explore, n_test, 0.0,
                                       cfg))(policy)

  for cfg in (agent.cfg, agent.cfg.replace(random_eps=0.0, noise_eps=0.0)):
    out = run(cfg)
    eps, train_stats, test_stats = (jax.tree.map(np.asarray, x) for x in out[:3])
    assert eps.obs.shape == (n_explore, T + 1, 4) and eps.u.shape == (n_explore, T, 4)
    assert eps.ag.shape == (n_explore, T + 1, 3) and eps.g.shape == (n_explore, 3)
    steps = np.broadcast_to(np.arange(T + 1, dtype=np.float32), (n_explore, T + 1))
    np.testing.assert_array_equal(eps.obs[..., 0], steps)  # obs[:, t] is the state at step t
    np.testing.assert_array_equal(eps.ag[..., 0], steps)   # ... and obs[:, T] the final one
    # the action stored at t is the one applied to obs[t]: it shows up in obs[t + 1]
    np.testing.assert_array_equal(eps.obs[:, 1:, 2], eps.u[..., 0])
    assert np.abs(eps.u).max() > 1e-3
    # the desired goal is the episode's own
    np.testing.assert_array_equal(eps.obs[..., 3], np.broadcast_to(eps.g[:, :1], (n_explore,
                                                                                   T + 1)))
    np.testing.assert_array_equal(eps.g[:, 1], 1.0)
    # success is that of the final step, the return the sum of the T rewards
    np.testing.assert_array_equal(train_stats.success, (eps.g[:, 0] > 0.5).astype(np.float32))
    np.testing.assert_array_equal(train_stats.ret, -T * (T + 1) / 2)
    assert test_stats.ret.shape == (n_test,) and (test_stats.ret == -T * (T + 1) / 2).all()
  # without noise, u[t] is the policy's action on the normalised obs[t] and goal
  o = normalizer.normalize(norm_o, eps.obs[:, :T], 5.0)
  g = normalizer.normalize(norm_g, np.broadcast_to(eps.g[:, None], (n_explore, T, 3)), 5.0)
  np.testing.assert_allclose(eps.u, agent.actor.apply(ts.actor_params, o, g), rtol=1e-5,
                             atol=1e-6)


# Polyak and its cadence, the normaliser's wiring (cycles with frozen learning rates) ------------------------------

POLYAK = 0.9


def _with_other_targets(agent, ts):
  other = agent.init(jax.random.PRNGKey(99))
  return ts.replace(target_actor_params=other.actor_params,
                    target_critic_params=other.critic_params)


def test_one_target_update_is_polyak_target_plus_the_rest_online():
  agent = DDPGHER(StepEnv(), _tiny_cfg(polyak=POLYAK))
  ts = _with_other_targets(agent, agent.init(jax.random.PRNGKey(0)))
  new = agent.update_targets(ts)
  for name, online in (("target_actor_params", ts.actor_params),
                       ("target_critic_params", ts.critic_params)):
    before, after = getattr(ts, name), getattr(new, name)
    for b, a, o in zip(_leaves(before), _leaves(after), _leaves(online)):
      np.testing.assert_allclose(a, POLYAK * b + (1 - POLYAK) * o, rtol=1e-6, atol=1e-7)
    assert _trees_differ(before, online)
  _trees_equal(new.actor_params, ts.actor_params, "online actor")
  _trees_equal(new.critic_params, ts.critic_params, "online critic")


@pytest.fixture(scope="module")
def frozen_cycles():
  """Two cycles for each target cadence, with the learning rates FROZEN_LR."""
  out = {}
  for every in (0, 2, 3):
    agent = DDPGHER(StepEnv(), _tiny_cfg(polyak=POLYAK, actor_lr=FROZEN_LR,
                                         critic_lr=FROZEN_LR, target_update_every=every))
    ts0 = _with_other_targets(agent, agent.init(jax.random.PRNGKey(0)))
    cycle = jax.jit(agent.cycle)
    ts1, _ = cycle(ts0)
    ts2, _ = cycle(ts1)
    out[every] = (agent, ts0, ts1, ts2)
  return out


# n_batches = 4: every=0 updates at the cycle's end (grad step 4, 8); every=2 at 2, 4, 6, 8;
# every=3 at 3 and 6 (counted over all gradient steps, not per cycle)
@pytest.mark.parametrize("every,updates", [(0, (1, 2)), (2, (2, 4)), (3, (1, 2))])
def test_targets_move_by_polyak_at_the_target_update_cadence(frozen_cycles, every, updates):
  agent, ts0, *after = frozen_cycles[every]
  for ts, m in zip(after, updates):
    for name, online in (("target_actor_params", ts0.actor_params),
                         ("target_critic_params", ts0.critic_params)):
      _trees_close(getattr(ts, name.replace("target_", "")), online, "online (frozen)")
      for t0, t, o in zip(_leaves(getattr(ts0, name)), _leaves(getattr(ts, name)),
                          _leaves(online)):
        np.testing.assert_allclose(t, o + POLYAK ** m * (t0 - o), rtol=1e-5, atol=1e-6)


def test_normaliser_sees_obs_and_next_obs_and_relabelled_goals(frozen_cycles):
  agent, ts0, ts1, ts2 = frozen_cycles[0]
  n, T = agent.cfg.num_envs, agent.T
  for c, ts in ((1, ts1), (2, ts2)):
    assert float(ts.norm_o.count) == c * 2 * n * T
    assert float(ts.norm_g.count) == c * n * T
    assert int(ts.replay.size) == c * n and int(ts.env_steps) == c * n * T
  no, ng = jax.tree.map(np.asarray, (ts1.norm_o, ts1.norm_g))
  # o and o2 in equal numbers, one step apart: the (-1)^step column sums to 0 exactly
  assert no.total[1] == 0.0 and no.total_sq[1] == 2 * n * T
  # step column: o holds t in [0, T - 1], o2 holds t + 1, so its mean is inside (0.5, T - .5)
  assert 0.5 < no.mean[0] < T - 0.5
  # goal column 1 is 1 in the desired goals and 0 in achieved goals: its mean is the share
  # of goals left unrelabelled (0.2), so the normaliser saw relabelled goals
  assert 0.05 < ng.mean[1] < 0.4, ng.mean
  np.testing.assert_allclose(ng.mean, ng.total / ng.count, rtol=1e-6)


def test_normalize_is_the_standard_score_clipped():
  rng = np.random.default_rng(1)
  x = rng.normal([1.0, -2.0, 0.0], [0.5, 3.0, 1e-4], size=(400, 3)).astype(np.float32)
  s = normalizer.update(normalizer.init(3), jnp.asarray(x), 0.01)
  mean, std = x.astype(np.float64).mean(0), x.astype(np.float64).std(0)
  std[2] = 0.01  # floored
  np.testing.assert_allclose(s.mean, mean, rtol=1e-4, atol=1e-5)
  np.testing.assert_allclose(s.std, std, rtol=1e-3)
  probe = np.array([[1.2, -3.0, 0.0], [1.0, 1e5, -0.04], [-1e5, -2.0, 0.2]], np.float32)
  for clip in (5.0, 2.0):
    want = np.clip((np.clip(probe, -200, 200) - np.asarray(s.mean)) / np.asarray(s.std),
                   -clip, clip)
    np.testing.assert_allclose(normalizer.normalize(s, jnp.asarray(probe), clip), want,
                               rtol=1e-5, atol=1e-5)
  assert float(normalizer.normalize(s, jnp.asarray(probe), 2.0)[0, 0]) == pytest.approx(
      (1.2 - float(s.mean[0])) / float(s.std[0]), rel=1e-5)


# Checkpoints -----------------------------------------------------------------------------------

def test_checkpoint_round_trip_keeps_every_field(frozen_cycles, tmp_path):
  agent, _, _, ts = frozen_cycles[3]
  # a state whose every part moved: optimiser moments and counts, replay, counters, key
  assert int(ts.grad_steps) == 8 and int(ts.replay.size) == 32 and int(ts.replay.insert_at) == 32
  mgr = checkpoint.manager(tmp_path)
  checkpoint.save(mgr, 7, ts)
  like = agent.init(jax.random.PRNGKey(123))
  assert checkpoint.latest_epoch(tmp_path) == 7
  epoch, back = checkpoint.restore(tmp_path, like)
  assert epoch == 7
  # the state restored into differs from the saved one in each of these, so that equality
  # below means a copy
  for f in ("actor_params", "critic_params", "target_actor_params", "target_critic_params",
            "actor_opt", "critic_opt", "norm_o", "norm_g", "replay", "env_steps", "grad_steps",
            "key"):
    assert _trees_differ(getattr(ts, f), getattr(like, f)), f
  for f in ts.__dataclass_fields__:  # every field, those added later included
    _trees_equal(getattr(back, f), getattr(ts, f), f)
  assert int(back.grad_steps) == 8 and int(back.env_steps) == 2 * 16 * STEP_T


# train.py: --resume over several cycles per epoch, --init-from ---------------------------------

def _tiny_args(out, **kw):  # three cycles per epoch
  return tiny_args(out, **{"total_steps": 300, "n_cycles": 3, "num_test_envs": 3, **kw})


_rows = metric_rows


def _restore(run_dir, epoch=None):
  cfg = json.loads((run_dir / "config.json").read_text())
  agent = DDPGHER(mjx_envs.make(cfg["env"], backend="native"), AgentConfig.from_dict(cfg))
  return checkpoint.restore(run_dir, agent.init(jax.random.PRNGKey(0)), epoch)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
  """Four tiny runs (3 cycles of 2 gradient steps an epoch): `full` (2 epochs), `cut`
  (1 epoch, then resumed to 2), and `warm` (1 epoch from `full` with FROZEN_LR)."""
  import train
  root = tmp_path_factory.mktemp("runs")
  paths = {name: root / name for name in ("full", "cut", "warm")}
  assert train.main(_tiny_args(paths["full"], total_steps=600)) == 0
  assert train.main(_tiny_args(paths["cut"], total_steps=300)) == 0
  paths["cut_rows_1"] = _rows(paths["cut"])
  assert train.main(_tiny_args(paths["cut"], total_steps=600, resume=True)) == 0
  assert train.main(_tiny_args(paths["warm"], total_steps=300, seed=5, actor_lr=FROZEN_LR,
                               critic_lr=FROZEN_LR, init_from=str(paths["full"]))) == 0
  return paths


STEPS_PER_EPOCH = 2 * 50 * 3  # num_envs x T x n_cycles
GRAD_PER_EPOCH = 3 * 2        # n_cycles x n_batches


def test_a_run_writes_its_files(runs):
  full = runs["full"]
  for name in ("config.json", "metrics.csv"):
    assert (full / name).is_file(), name
  assert any((full / "checkpoints").iterdir()) and any((full / "tb").iterdir())


def test_resume_over_several_cycles_continues_the_counters_and_equals_one_run(runs):
  assert len(runs["cut_rows_1"]) == 1
  assert _rows(runs["cut"]) == _rows(runs["full"])
  assert [int(r["env_steps"]) for r in _rows(runs["cut"])] == [STEPS_PER_EPOCH,
                                                               2 * STEPS_PER_EPOCH]
  e1, one = _restore(runs["cut"], 1)
  e2, cut = _restore(runs["cut"])
  _, full = _restore(runs["full"])
  assert (e1, e2) == (1, 2)
  assert int(one.grad_steps) == GRAD_PER_EPOCH and int(one.env_steps) == STEPS_PER_EPOCH
  assert int(cut.grad_steps) == 2 * GRAD_PER_EPOCH
  assert int(cut.env_steps) == 2 * STEPS_PER_EPOCH
  assert int(cut.replay.size) == 2 * 3 * 2
  for f in full.__dataclass_fields__:
    _trees_equal(getattr(cut, f), getattr(full, f), f)


def test_init_from_copies_the_networks_targets_and_normalisers(runs):
  _, src = _restore(runs["full"])
  _, warm = _restore(runs["warm"])
  # frozen learning rates: the copied networks stay as they came
  _trees_close(warm.actor_params, src.actor_params, "actor")
  _trees_close(warm.critic_params, src.critic_params, "critic")
  # the copied targets moved toward those networks by 3 polyak updates (one per cycle)
  p3 = AgentConfig().polyak ** 3
  for name, online in (("target_actor_params", src.actor_params),
                       ("target_critic_params", src.critic_params)):
    assert _trees_differ(getattr(src, name), online)
    for t0, t, o in zip(_leaves(getattr(src, name)), _leaves(getattr(warm, name)),
                        _leaves(online)):
      np.testing.assert_allclose(t, o + p3 * (t0 - o), rtol=1e-5, atol=1e-6)
  # the normalisers continue the source's: its counts plus this run's one epoch
  assert float(warm.norm_o.count) == float(src.norm_o.count) + 2 * STEPS_PER_EPOCH
  assert float(warm.norm_g.count) == float(src.norm_g.count) + STEPS_PER_EPOCH
  # the rest is this run's own: its counters and replay start from zero
  assert int(warm.env_steps) == STEPS_PER_EPOCH and int(warm.grad_steps) == GRAD_PER_EPOCH
  assert int(warm.replay.size) == 3 * 2
