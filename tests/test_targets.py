"""The critic target and the recipe options, on hand-made batches and networks whose values
can be computed by hand: the DDPG target, TD3's twin critics, target-policy smoothing and
delayed actor, n-step HER returns, gradient clipping and random replay retention."""

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from agents import her, losses, normalizer, replay
from agents.config import AgentConfig
from agents.her import Transitions
from agents.policy import Policy
from agents.training import DDPGHER, optimizer
from test_agent import ProbeEnv

GAMMA = 0.9
O, G, U = 2, 3, 2


class LinearQ(nn.Module):
  """Q(o, g, u) = w . [o, g, u]."""

  @nn.compact
  def __call__(self, o, g, u):
    w = self.param("w", nn.initializers.zeros, (o.shape[-1] + g.shape[-1] + u.shape[-1],))
    return jnp.concatenate([o, g, u], -1) @ w


class LinearActor(nn.Module):
  """pi(o, g) = max_u tanh(A [o, g])."""
  max_u: float = 1.0

  @nn.compact
  def __call__(self, o, g):
    a = self.param("a", nn.initializers.zeros, (O + G, U))
    return self.max_u * jnp.tanh(jnp.concatenate([o, g], -1) @ a)


def _policy(a):
  # identity normalizers (mean 0, std 1), so the networks see the raw values
  return Policy({"params": {"a": jnp.asarray(a, jnp.float32)}}, normalizer.init(O),
                normalizer.init(G), LinearActor(), 5.0)


def _q(w):
  return {"params": {"w": jnp.asarray(w, jnp.float32)}}


def _batch(r=(-1.0, 0.0, -1.0), discount=None):
  f = lambda x: jnp.asarray(x, jnp.float32)
  n = len(r)
  return Transitions(
      o=f([[0.1, -0.2], [0.3, 0.0], [-0.4, 0.2]][:n]),
      o2=f([[0.5, 0.1], [-0.3, 0.4], [0.2, -0.6]][:n]),
      ag=jnp.zeros((n, G)), ag2=jnp.zeros((n, G)),
      g=f([[0.2, 0.1, -0.1], [0.0, -0.3, 0.4], [0.1, 0.1, 0.1]][:n]),
      u=f([[0.7, -0.5], [0.1, 0.9], [-0.8, 0.3]][:n]), r=f(r), t=jnp.zeros(n, jnp.int32),
      relabelled=jnp.zeros(n, bool), goal_t=-jnp.ones(n, jnp.int32),
      discount=None if discount is None else f(discount))


A = np.array([[0.5, -1.0], [1.5, 0.3], [-0.7, 0.2], [0.4, 0.9], [-1.2, 0.6]], np.float32)
W_TARGET = np.array([2.0, -1.0, 3.0, 1.0, -2.0, 1.5, -0.5], np.float32)
W_MAIN = np.array([-1.0, 0.5, 0.2, -0.3, 1.0, 2.0, 1.0], np.float32)


def _pi(a, o, g):
  return np.tanh(np.concatenate([o, g], -1) @ a)


def _lin(w, o, g, u):
  return np.concatenate([o, g, u], -1) @ w


def _by_hand(batch, w_target, a=A, u2=None, discount=GAMMA):
  o2, g = np.asarray(batch.o2), np.asarray(batch.g)
  u2 = _pi(a, o2, g) if u2 is None else u2
  q = w_target(o2, g, u2) if callable(w_target) else _lin(w_target, o2, g, u2)
  return np.clip(np.asarray(batch.r) + discount * q, -1 / (1 - GAMMA), 0.0)


def test_ddpg_target_reads_r_o2_g_through_the_target_networks():
  batch = _batch(r=(-1.0, 0.0, -1.0))
  rule = losses.TargetRule(GAMMA)
  y = losses.td_target(batch, _policy(A), _q(W_TARGET), LinearQ(), rule)
  np.testing.assert_allclose(y, _by_hand(batch, W_TARGET), rtol=1e-5, atol=1e-6)
  # the values span the clip's interior and both of its ends
  raw = np.asarray(batch.r) + GAMMA * _lin(W_TARGET, batch.o2, batch.g,
                                           _pi(A, np.asarray(batch.o2), np.asarray(batch.g)))
  assert (raw > 0).any() and ((raw < 0) & (raw > -10)).any()
  big = _batch(r=(-20.0, -20.0, -20.0))
  y_big = losses.td_target(big, _policy(A), _q(W_TARGET * 0), LinearQ(), rule)
  np.testing.assert_allclose(y_big, -1 / (1 - GAMMA))
  # o and u are not read by the target; the loss regresses Q(o, g, u) of the main critic on it
  moved = batch.replace(o=batch.o + 1.0, u=-batch.u)
  np.testing.assert_array_equal(losses.td_target(moved, _policy(A), _q(W_TARGET), LinearQ(),
                                                 rule), y)
  loss, q = losses.critic_loss(_q(W_MAIN), _policy(A), _q(W_TARGET), LinearQ(), batch, rule)
  q_hand = _lin(W_MAIN, np.asarray(batch.o), np.asarray(batch.g), np.asarray(batch.u))
  np.testing.assert_allclose(q, q_hand, rtol=1e-5, atol=1e-6)
  np.testing.assert_allclose(loss, np.mean((_by_hand(batch, W_TARGET) - q_hand) ** 2),
                             rtol=1e-5)


def test_twin_target_takes_the_smaller_target_critic_and_both_critics_learn():
  batch = _batch(r=(-1.0, -1.0, -1.0))
  w2 = W_TARGET[::-1].copy()
  twins = _q(np.stack([W_TARGET, w2]))
  rule = losses.TargetRule(GAMMA, twin=True)
  y = losses.td_target(batch, _policy(A), twins, LinearQ(), rule)
  smaller = lambda o2, g, u2: np.minimum(_lin(W_TARGET, o2, g, u2), _lin(w2, o2, g, u2))
  np.testing.assert_allclose(y, _by_hand(batch, smaller), rtol=1e-5, atol=1e-6)
  picks = _lin(W_TARGET, batch.o2, batch.g, _pi(A, np.asarray(batch.o2), np.asarray(batch.g))) \
      < _lin(w2, batch.o2, batch.g, _pi(A, np.asarray(batch.o2), np.asarray(batch.g)))
  assert picks.any() and not picks.all()  # each target critic is the smaller somewhere
  main = _q(np.stack([W_MAIN, -W_MAIN]))
  loss, q = losses.critic_loss(main, _policy(A), twins, LinearQ(), batch, rule)
  o, g, u = (np.asarray(x) for x in (batch.o, batch.g, batch.u))
  y_hand = _by_hand(batch, smaller)
  expected = np.mean((y_hand - _lin(W_MAIN, o, g, u)) ** 2 + (y_hand - _lin(-W_MAIN, o, g, u)) ** 2)
  np.testing.assert_allclose(loss, expected, rtol=1e-5)
  np.testing.assert_allclose(q, _lin(W_MAIN, o, g, u), rtol=1e-5, atol=1e-6)  # the first
  first = losses.first_critic(main, True)
  np.testing.assert_array_equal(first["params"]["w"], W_MAIN)


def test_target_policy_smoothing_adds_clipped_noise_to_the_target_action():
  batch = _batch()
  key = jax.random.PRNGKey(7)
  rule = losses.TargetRule(GAMMA, noise=0.2, noise_clip=0.5, max_u=1.0)
  y = losses.td_target(batch, _policy(A), _q(W_TARGET), LinearQ(), rule, key)
  eps = np.clip(0.2 * np.asarray(jax.random.normal(key, (3, U))), -0.5, 0.5)
  u2 = np.clip(_pi(A, np.asarray(batch.o2), np.asarray(batch.g)) + eps, -1.0, 1.0)
  np.testing.assert_allclose(y, _by_hand(batch, W_TARGET, u2=u2), rtol=1e-5, atol=1e-6)
  assert not np.allclose(y, _by_hand(batch, W_TARGET))
  # a large std: the noise is clipped to +-noise_clip and the action to +-max_u
  wide = losses.TargetRule(GAMMA, noise=100.0, noise_clip=0.5, max_u=1.0)
  y_wide = losses.td_target(batch, _policy(A * 0), _q(W_TARGET), LinearQ(), wide, key)
  u2_wide = np.clip(np.clip(100 * np.asarray(jax.random.normal(key, (3, U))), -0.5, 0.5), -1, 1)
  assert set(np.abs(u2_wide).ravel()) == {0.5}
  np.testing.assert_allclose(y_wide, _by_hand(batch, W_TARGET, a=A * 0, u2=u2_wide), rtol=1e-5,
                             atol=1e-6)


def test_n_step_target_bootstraps_with_the_batch_discount():
  batch = _batch(r=(-1.9, -0.9, 0.0), discount=(GAMMA ** 2, GAMMA ** 2, GAMMA))
  y = losses.td_target(batch, _policy(A), _q(W_TARGET), LinearQ(), losses.TargetRule(GAMMA))
  np.testing.assert_allclose(
      y, _by_hand(batch, W_TARGET, discount=np.asarray([GAMMA ** 2, GAMMA ** 2, GAMMA])),
      rtol=1e-5, atol=1e-6)


def _hand_episodes():
  """Two 5-step episodes whose achieved goals reach the goal (0, 0, 0) at chosen steps."""
  T = 5
  ag = np.full((2, T + 1, 3), 1.0, np.float32)
  ag[0, [2, 3]] = 0.0   # episode 0: the goal is achieved after steps 1 and 2
  ag[1, [5]] = 0.0      # episode 1: after the last step
  obs = np.arange(2 * (T + 1) * 1, dtype=np.float32).reshape(2, T + 1, 1)
  return replay.Episodes(obs=jnp.asarray(obs), ag=jnp.asarray(ag), g=jnp.zeros((2, 3)),
                         u=jnp.zeros((2, T, 4))), ag, obs


def test_n_step_her_returns_are_truncated_at_the_episode_end():
  episodes, ag, obs = _hand_episodes()
  reward = lambda a, g: (np.linalg.norm(a - g, axis=-1) <= 0.05).astype(np.float32) - 1.0
  n, T = 3, 5
  b = her.sample(jax.random.PRNGKey(0), episodes, 2, 4000, lambda a, g: jnp.asarray(
      reward(np.asarray(a), np.asarray(g))), "future", 4, n_step=n, gamma=GAMMA)
  t, goal_t = np.asarray(b.t), np.asarray(b.goal_t)
  ep = np.asarray(b.o)[:, 0] // (T + 1)  # the hand-made observations name their episode
  assert set(np.unique(t)) == set(range(T)) and set(np.unique(ep)) == {0, 1}
  for i in range(len(t)):
    e, ti = int(ep[i]), int(t[i])
    g = ag[e, goal_t[i]] if goal_t[i] >= 0 else np.zeros(3)
    np.testing.assert_array_equal(b.g[i], g)
    m = min(n, T - ti)
    r = sum(GAMMA ** k * reward(ag[e, ti + 1 + k], g) for k in range(m))
    assert float(b.r[i]) == pytest.approx(r, rel=1e-6, abs=1e-6)
    assert float(b.discount[i]) == pytest.approx(GAMMA ** m, rel=1e-6)
    assert float(b.o2[i, 0]) == obs[e, ti + m, 0]
  assert {min(n, T - ti) for ti in t} == {1, 2, 3}  # truncation at the end was exercised
  one = her.sample(jax.random.PRNGKey(0), episodes, 2, 100, lambda a, g: jnp.asarray(
      reward(np.asarray(a), np.asarray(g))), "future", 4)
  assert one.discount is None
  np.testing.assert_array_equal(np.asarray(one.o2[:, 0]), np.asarray(one.o[:, 0]) + 1)
  with pytest.raises(ValueError, match="need gamma"):
    her.sample(jax.random.PRNGKey(0), episodes, 2, 10, reward, "future", 4, n_step=2)


def _probe_agent(**settings):
  cfg = AgentConfig(num_envs=4, num_test_envs=0, n_cycles=1, n_batches=4, batch_size=16,
                    buffer_size=200, gamma=0.5, hidden=(8,), **settings)
  agent = DDPGHER(ProbeEnv(), cfg)
  ts = agent.init(jax.random.PRNGKey(0))
  rng = np.random.default_rng(0)
  eps = replay.Episodes(obs=jnp.asarray(rng.normal(size=(50, 2, 2)), jnp.float32),
                        ag=jnp.zeros((50, 2, 3)),
                        g=jnp.asarray(rng.normal(size=(50, 3)), jnp.float32),
                        u=jnp.asarray(rng.uniform(-1, 1, size=(50, 1, 4)), jnp.float32))
  return agent, ts.replace(replay=replay.insert(ts.replay, eps))


def test_delayed_actor_moves_every_d_critic_steps():
  agent, ts = _probe_agent(actor_update_every=3)
  update = jax.jit(agent.update)
  moved = []
  for i in range(7):
    new, m = update(ts, jax.random.PRNGKey(i))
    diff = lambda a, b: float(sum(jnp.abs(x - y).sum() for x, y in
                                  zip(jax.tree.leaves(a), jax.tree.leaves(b))))
    moved.append(diff(new.actor_params, ts.actor_params) > 0)
    assert diff(new.critic_params, ts.critic_params) > 0  # the critic, every step
    assert np.isfinite(float(m["actor_loss"]))
    ts = new
  assert moved == [True, False, False, True, False, False, True]


def test_twin_critics_agent_stacks_two_different_critics():
  agent, ts = _probe_agent(twin_critics=True, target_noise=0.2)
  leaves = jax.tree.leaves(ts.critic_params)
  assert all(x.shape[0] == 2 for x in leaves)
  assert any(not np.allclose(x[0], x[1]) for x in leaves)
  new, m = jax.jit(agent.update)(ts, jax.random.PRNGKey(1))
  assert all(np.isfinite(float(v)) for v in m.values())


def test_gradient_clipping_clips_the_global_norm_before_adam():
  params = {"w": jnp.zeros(3)}
  grads = [{"w": jnp.asarray([30.0, -40.0, 0.0])}, {"w": jnp.asarray([0.3, 0.4, 0.0])}]
  clipped, plain, by_hand = optimizer(0.1, 1.0), optimizer(0.1, 0.0), optax.adam(0.1)
  s_c, s_p, s_h = clipped.init(params), plain.init(params), by_hand.init(params)
  for g in grads:
    norm = float(jnp.linalg.norm(g["w"]))
    u_c, s_c = clipped.update(g, s_c, params)
    u_p, s_p = plain.update(g, s_p, params)
    u_h, s_h = by_hand.update({"w": g["w"] * min(1.0, 1.0 / norm)}, s_h, params)
  np.testing.assert_allclose(u_c["w"], u_h["w"], rtol=1e-6)
  assert not np.allclose(u_c["w"], u_p["w"])  # the second step differs once clipped


def test_random_retention_fills_empty_slots_then_replaces_random_ones():
  def batch(start, n):
    ids = jnp.arange(start, start + n, dtype=jnp.float32)
    return replay.Episodes(obs=jnp.broadcast_to(ids[:, None, None], (n, 3, 1)),
                           ag=jnp.zeros((n, 3, 3)), g=jnp.zeros((n, 3)), u=jnp.zeros((n, 2, 4)))
  state = replay.init(10, 2, 1, 3, 4)
  state = replay.insert(state, batch(0, 6), None, "random", jax.random.PRNGKey(0))
  # while there is room: in order, as FIFO
  np.testing.assert_array_equal(np.asarray(state.data.obs[:6, 0, 0]), np.arange(6))
  state = replay.insert(state, batch(6, 6), None, "random", jax.random.PRNGKey(1))
  ids = np.asarray(state.data.obs[:, 0, 0])
  np.testing.assert_array_equal(ids[6:], [6, 7, 8, 9])  # the empty slots first
  assert sorted(set(ids[:6]) & {10.0, 11.0}) == [10.0, 11.0]  # the rest into filled slots
  assert int(state.size) == 10
  # once full: every batch replaces distinct, uniformly drawn slots (FIFO would take 0-3)
  hits = np.zeros(10)
  for i in range(300):
    s = replay.insert(state, batch(100, 4), None, "random", jax.random.PRNGKey(10 + i))
    new = np.asarray(s.data.obs[:, 0, 0]) >= 100
    assert new.sum() == 4
    hits += new
  assert hits.min() > 60 and hits.max() < 180  # about 120 each
  kept = replay.insert(state, batch(100, 4), 2, "random", jax.random.PRNGKey(3))
  assert (np.asarray(kept.data.obs[:, 0, 0]) >= 100).sum() == 2  # only the first `count`
  with pytest.raises(ValueError, match="unknown retention"):
    replay.insert(state, batch(0, 1), None, "lifo")


def test_recipe_settings_are_checked():
  with pytest.raises(ValueError, match="replay_retention"):
    AgentConfig(replay_retention="lifo")
  for name in ("noise_eps", "target_noise", "max_grad_norm", "actor_lr"):
    with pytest.raises(ValueError, match=f"{name} must be finite"):
      AgentConfig(**{name: float("nan")})
  for name in ("n_step", "actor_update_every"):
    with pytest.raises(ValueError, match=f"{name} must be at least 1"):
      AgentConfig(**{name: 0})
  with pytest.raises(ValueError, match="target_noise must be >= 0"):
    AgentConfig(target_noise=-0.1)


def test_train_with_every_recipe_option_runs_and_resumes(tmp_path):
  import json
  import train
  from tiny_runs import metric_rows, tiny_args
  options = dict(twin_critics=True, target_noise=0.2, actor_update_every=2, n_step=3,
                 max_grad_norm=1.0, replay_retention="random", critic_layer_norm=True,
                 matmul_dtype="bfloat16", buffer_size=300)  # 3 x 50-step episodes: full after two cycles
  run, cut = tmp_path / "all", tmp_path / "cut"
  assert train.main(tiny_args(run, total_steps=400, **options)) == 0
  saved = json.loads((run / "config.json").read_text())
  assert {k: saved[k] for k in options} == options
  rows = metric_rows(run)
  assert len(rows) == 4
  assert all(np.isfinite(float(r[k])) for r in rows for k in ("critic_loss", "actor_loss",
                                                                "q_mean"))
  assert train.main(tiny_args(cut, total_steps=200, **options)) == 0
  assert train.main(tiny_args(cut, total_steps=400, resume=True, **options)) == 0
  assert metric_rows(cut) == rows


def test_fused_update_takes_the_same_gradient_step():
  settings = {"target_noise": 0.2, "actor_update_every": 2, "critic_layer_norm": True}
  plain, ts = _probe_agent(**settings)
  fused, _ = _probe_agent(fused_update=True, **settings)
  a, b = ts, ts
  for i in range(3):
    a, m_a = jax.jit(plain.update)(a, jax.random.PRNGKey(i))
    b, m_b = jax.jit(fused.update)(b, jax.random.PRNGKey(i))
    for k in m_a:
      assert float(m_b[k]) == pytest.approx(float(m_a[k]), rel=1e-5, abs=1e-6), k
  for name in ("actor_params", "critic_params", "actor_opt", "critic_opt"):
    for x, y in zip(jax.tree.leaves(getattr(a, name)), jax.tree.leaves(getattr(b, name))):
      np.testing.assert_allclose(x, y, rtol=1e-4, atol=1e-6, err_msg=name)
  moved = [float(jnp.abs(x - y).sum()) for x, y in
           zip(jax.tree.leaves(b.actor_params), jax.tree.leaves(ts.actor_params))]
  assert sum(moved) > 0  # the fused step does move the actor


def test_bfloat16_products_keep_float32_weights_and_outputs_near_float32():
  from agents.networks import Actor, Critic
  o, g, u = (jax.random.normal(jax.random.PRNGKey(i), (64, n)) for i, n in enumerate((10, 3, 4)))
  for make, args in ((lambda dt: Critic((32, 32), 1.0, True, dt), (o, g, u)),
                     (lambda dt: Actor(4, (32, 32), 1.0, dt), (o, g))):
    params = make("float32").init(jax.random.PRNGKey(5), *args)
    assert jax.tree.structure(make("bfloat16").init(jax.random.PRNGKey(5), *args)) == \
        jax.tree.structure(params)
    assert {x.dtype for x in jax.tree.leaves(params)} == {jnp.dtype(jnp.float32)}
    full = make("float32").apply(params, *args)
    half = make("bfloat16").apply(params, *args)
    assert half.dtype == jnp.float32 and half.shape == full.shape
    err = float(jnp.abs(half - full).max())
    assert 0 < err < 0.05 * float(jnp.abs(full).max()) + 0.02  # rounded, not another function
  with pytest.raises(ValueError, match="unknown matmul_dtype 'float16'"):
    AgentConfig(matmul_dtype="float16")


def test_fused_update_refuses_twin_critics():
  with pytest.raises(ValueError, match="fused_update does not batch twin critics"):
    AgentConfig(fused_update=True, twin_critics=True)


def test_presets_start_the_cli_and_a_flag_still_overrides_them(tmp_path):
  import train
  from agents.config import FETCH, GPU_DEFAULTS, SAMPLE_EFFICIENT, preset
  base = ["--env", "wall", "--backend", "native", "--out", str(tmp_path / "r")]
  args = train.parse_args(base + ["--preset", "sample_efficient", "--n-batches", "8"])
  assert args.agent == SAMPLE_EFFICIENT.replace(n_batches=8)
  args = train.parse_args(base + ["--preset", "fetch", "--n-step", "3"])
  assert args.agent == FETCH.replace(n_step=3)
  # the Fetch runs of RESULTS.md: 4 envs x 50 cycles x 40 gradient steps, averaged, baselines'
  # 30% random actions (10% was seed-fragile); --random-eps still overrides it
  assert (FETCH.num_envs, FETCH.n_cycles, FETCH.n_batches, FETCH.batch_size, FETCH.n_step,
          FETCH.policy_average, FETCH.critic_layer_norm, FETCH.random_eps) == \
      (4, 50, 40, 256, 1, 0.9, True, 0.3)
  assert train.parse_args(base + ["--preset", "fetch", "--random-eps", "0.1"]).agent == \
      FETCH.replace(random_eps=0.1)
  assert train.parse_args(base + ["--preset", "fetch", "--random-eps-range", "0", "0.3"]).agent \
      == FETCH.replace(random_eps_range=(0.0, 0.3))
  # the native default: sample_efficient with twice its gradient steps (RESULTS.md, "Twice the
  # gradient steps on the CPU")
  assert preset("default", "native") == SAMPLE_EFFICIENT.replace(n_batches=128)
  assert SAMPLE_EFFICIENT.n_batches == 64 and train.parse_args(base).agent.n_batches == 128
  assert preset("default", "warp") == GPU_DEFAULTS and GPU_DEFAULTS.critic_layer_norm
  assert (GPU_DEFAULTS.num_envs, GPU_DEFAULTS.n_batches, GPU_DEFAULTS.batch_size,
          GPU_DEFAULTS.policy_average) == (2048, 1000, 8192, 0.9)
  # the GPU default's wider networks (RESULTS.md, "3 x 512 networks on the GPU"); the paper's
  # preset and the native default keep baselines' 3 x 256, and --hidden still overrides
  gpu = ["--env", "wall", "--backend", "mjx", "--out", str(tmp_path / "g")]
  assert train.parse_args(gpu).agent.hidden == (512, 512, 512)
  assert train.parse_args(gpu + ["--hidden", "256", "256", "256"]).agent.hidden == (256, 256, 256)
  assert train.parse_args(gpu + ["--preset", "paper"]).agent.hidden == (256, 256, 256)
  assert train.parse_args(base).agent.hidden == (256, 256, 256)
  with pytest.raises(ValueError, match="unknown preset"):
    preset("fastest", "native")
