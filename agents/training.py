"""DDPG + HER training state and the jitted cycle and epoch."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import optax
from flax import struct

from agents import fused_layer, her, losses, normalizer, replay, sharding
from agents.config import AgentConfig
from agents.metrics import reduce_cycles
from agents.networks import Actor, Critic
from agents.policy import Policy
from agents.rollout import rollout, strategy_sums


REPLAY_ALIGN = 8


@struct.dataclass
class TrainingState:
  actor_params: dict
  critic_params: dict
  target_actor_params: dict
  target_critic_params: dict
  actor_opt: optax.OptState
  critic_opt: optax.OptState
  norm_o: normalizer.NormalizerState
  norm_g: normalizer.NormalizerState
  replay: replay.ReplayState
  env_steps: jax.Array   # () int32: exploration env steps so far
  grad_steps: jax.Array  # () int32
  key: jax.Array

  def weights(self) -> Weights:
    return Weights(self.actor_params, self.critic_params, self.target_actor_params,
                   self.target_critic_params, self.norm_o, self.norm_g, self.env_steps)


@struct.dataclass
class Weights:
  """What of a TrainingState a policy or a warm start needs, without the replay and the
  optimizer states: a checkpoint saves it as an item of its own (agents/checkpoint.py), which
  eval, export and --init-from read alone."""
  actor_params: dict
  critic_params: dict
  target_actor_params: dict
  target_critic_params: dict
  norm_o: normalizer.NormalizerState
  norm_g: normalizer.NormalizerState
  env_steps: jax.Array  # () int32: exploration env steps of the state


# A run with policy_average keeps the actor's average over cycles. Its states and weights are
# these subclasses, so that every other run's checkpoints keep the structure they always had.
@struct.dataclass
class AveragedWeights(Weights):
  avg_actor_params: dict  # the actor's weights averaged over cycles


@struct.dataclass
class AveragedTrainingState(TrainingState):
  avg_actor_params: dict

  def weights(self) -> AveragedWeights:
    return AveragedWeights(**_fields(super().weights()), avg_actor_params=self.avg_actor_params)


def _fields(x) -> dict:
  return {f.name: getattr(x, f.name) for f in dataclasses.fields(x)}


def averaged_actor(ts: TrainingState | Weights) -> dict | None:
  """The actor's average a state (or its weights) keeps, None where it keeps none."""
  return getattr(ts, "avg_actor_params", None)


def optimizer(lr: float, max_grad_norm: float) -> optax.GradientTransformation:
  """Adam, after clipping the gradient to max_grad_norm (global norm) where it is > 0."""
  adam = optax.adam(lr)
  return optax.chain(optax.clip_by_global_norm(max_grad_norm), adam) if max_grad_norm else adam


class DDPGHER:
  """Static description of the learner for one env; its methods are pure functions."""

  def __init__(self, env, cfg: AgentConfig, mesh=None):
    self.env, self.cfg, self.mesh = env, cfg, mesh
    self.T = env.episode_length
    self.gamma = cfg.discount(self.T)
    shards = sharding.n_shards(mesh)
    for name in ("num_envs", "batch_size"):
      if getattr(cfg, name) % shards:
        raise ValueError(f"{name}={getattr(cfg, name)} is not a multiple of the {shards} "
                         "devices")
    # The test episodes ride along in every cycle's rollout (one copy of the env step in the
    # epoch program instead of two): a whole number per cycle and per device.
    per_cycle = math.ceil(cfg.test_envs / cfg.n_cycles)
    self.test_envs_per_cycle = math.ceil(per_cycle / shards) * shards
    # whole episodes, a whole number per device, and the same count for 1, 2, 4 or 8 devices
    # so that a checkpoint restores on any of them
    align = math.lcm(REPLAY_ALIGN, shards)
    self.capacity = max(replay.capacity_episodes(cfg.buffer_size, self.T) // align, 1) * align
    if cfg.num_envs > self.capacity:
      raise ValueError(f"num_envs={cfg.num_envs} episodes per cycle exceed the replay "
                       f"({cfg.buffer_size} transitions = {self.capacity} episodes)")
    # the Pallas kernels only where they compile (elsewhere Pallas would interpret them)
    kernel = cfg.hidden_kernel if fused_layer.compiles_here() else "xla"
    self.actor = Actor(env.action_size, tuple(cfg.hidden), cfg.max_u, cfg.matmul_dtype, kernel)
    self.critic = Critic(tuple(cfg.hidden), cfg.max_u, cfg.critic_layer_norm, cfg.matmul_dtype,
                         kernel)
    self.actor_tx = optimizer(cfg.actor_lr, cfg.max_grad_norm)
    self.critic_tx = optimizer(cfg.critic_lr, cfg.max_grad_norm)
    self.target_rule = losses.TargetRule(self.gamma, cfg.twin_critics, cfg.target_noise,
                                         cfg.target_noise_clip, cfg.max_u)
    self.trace_count = 0  # times the cycles were traced (a Python side effect)

  def constrain(self, tree):
    return sharding.constrain_batch(tree, self.mesh)

  def init(self, key) -> TrainingState:
    """A fresh state, placed on the mesh (replay sharded, the rest replicated)."""
    return sharding.place_training_state(self._init(key), self.mesh)

  def state_shapes(self) -> TrainingState:
    """The shapes and dtypes of a state (jax.ShapeDtypeStruct leaves), nothing allocated."""
    return jax.eval_shape(self._init, jax.random.PRNGKey(0))

  def _init(self, key) -> TrainingState:
    k_a, k_c, key = jax.random.split(key, 3)
    o = jnp.zeros((1, self.env.observation_size))
    g = jnp.zeros((1, self.env.goal_size))
    u = jnp.zeros((1, self.env.action_size))
    actor_params = self.actor.init(k_a, o, g)
    if self.cfg.twin_critics:  # two critics' weights stacked on a leading axis
      critic_params = jax.vmap(lambda k: self.critic.init(k, o, g, u))(jax.random.split(k_c))
    else:
      critic_params = self.critic.init(k_c, o, g, u)
    ts = TrainingState(
        actor_params=actor_params, critic_params=critic_params,
        # copies: donated buffers must not alias
        target_actor_params=jax.tree.map(jnp.copy, actor_params),
        target_critic_params=jax.tree.map(jnp.copy, critic_params),
        actor_opt=self.actor_tx.init(actor_params), critic_opt=self.critic_tx.init(critic_params),
        norm_o=normalizer.init(self.env.observation_size),
        norm_g=normalizer.init(self.env.goal_size),
        replay=replay.init(self.capacity, self.T, self.env.observation_size,
                           self.env.goal_size, self.env.action_size),
        env_steps=jnp.zeros((), jnp.int32), grad_steps=jnp.zeros((), jnp.int32), key=key)
    if not self.cfg.policy_average:
      return ts
    return AveragedTrainingState(**_fields(ts),
                                 avg_actor_params=jax.tree.map(jnp.copy, actor_params))

  # One gradient step ---------------------------------------------------------------------

  def _sample(self, key, episodes, n_valid, batch_size):
    return self.constrain(her.sample(key, episodes, n_valid, batch_size, self.env.compute_reward,
                                     self.cfg.replay_strategy, self.cfg.replay_k,
                                     self.cfg.n_step, self.gamma))

  def policy(self, ts: TrainingState | Weights) -> Policy:
    """The deterministic policy of a state (or of its weights): its actor and normalizers."""
    return Policy(ts.actor_params, ts.norm_o, ts.norm_g, self.actor, self.cfg.norm_clip)

  def test_policy(self, ts: TrainingState | Weights) -> Policy:
    """The policy the test episodes, eval and export run: the averaged actor where one is kept
    (policy_average), else the actor."""
    avg = averaged_actor(ts)
    return self.policy(ts) if avg is None else self.policy(ts).with_params(avg)

  def average_actor(self, ts: TrainingState) -> TrainingState:
    """avg <- r * avg + (1 - r) * actor (r = policy_average), where an average is kept."""
    if averaged_actor(ts) is None:
      return ts
    r = self.cfg.policy_average
    return ts.replace(avg_actor_params=jax.tree.map(lambda a, b: r * a + (1 - r) * b,
                                                    ts.avg_actor_params, ts.actor_params))

  def sample(self, key, ts: TrainingState, batch_size: int | None = None):
    """A relabelled batch from the replay (batch_size default: the configured one)."""
    return self._sample(key, ts.replay.data, ts.replay.size, batch_size or self.cfg.batch_size)

  def update(self, ts: TrainingState, key):
    """One gradient step of the critic and (every actor_update_every steps) the actor on a
    fresh batch."""
    cfg = self.cfg
    if cfg.target_noise > 0:  # a key of its own only where the target is smoothed
      key, k_noise = jax.random.split(key)
    else:
      k_noise = None
    batch = self.sample(key, ts)
    policy = self.policy(ts)
    if cfg.fused_update:
      return self._fused_update(ts, batch, policy, k_noise)
    (c_loss, q), c_grads = jax.value_and_grad(losses.critic_loss, has_aux=True)(
        ts.critic_params, policy.with_params(ts.target_actor_params), ts.target_critic_params,
        self.critic, batch, self.target_rule, k_noise)
    critic = losses.first_critic(ts.critic_params, cfg.twin_critics)

    def actor_step(ts):
      a_loss, a_grads = jax.value_and_grad(losses.actor_loss)(
          ts.actor_params, policy, critic, self.critic, batch, cfg.action_l2, cfg.max_u)
      a_upd, actor_opt = self.actor_tx.update(a_grads, ts.actor_opt, ts.actor_params)
      return optax.apply_updates(ts.actor_params, a_upd), actor_opt, a_loss

    def actor_held(ts):  # TD3's delay: the loss is reported, the actor kept
      a_loss = losses.actor_loss(ts.actor_params, policy, critic, self.critic, batch,
                                 cfg.action_l2, cfg.max_u)
      return ts.actor_params, ts.actor_opt, a_loss

    return self._apply(ts, c_grads, actor_step, actor_held, c_loss, q)

  def _fused_update(self, ts: TrainingState, batch, policy, k_noise):
    """update() with the networks' passes batched (losses.fused_losses)."""
    cfg = self.cfg
    (_, (c_loss, a_loss, q)), (a_grads, c_grads) = jax.value_and_grad(
        losses.fused_losses, argnums=(0, 1), has_aux=True)(
            ts.actor_params, ts.critic_params, policy, ts.target_actor_params,
            ts.target_critic_params, self.critic, batch, self.target_rule, cfg.action_l2, k_noise)

    def actor_step(ts):
      a_upd, actor_opt = self.actor_tx.update(a_grads, ts.actor_opt, ts.actor_params)
      return optax.apply_updates(ts.actor_params, a_upd), actor_opt, a_loss

    return self._apply(ts, c_grads, actor_step,
                       lambda ts: (ts.actor_params, ts.actor_opt, a_loss), c_loss, q)

  def _apply(self, ts: TrainingState, c_grads, actor_step, actor_held, c_loss, q):
    """The critic's Adam step, and actor_step (every actor_update_every steps; actor_held
    otherwise), each giving (actor weights, actor optimizer state, actor loss)."""
    every = self.cfg.actor_update_every
    if every == 1:
      actor_params, actor_opt, a_loss = actor_step(ts)
    else:
      actor_params, actor_opt, a_loss = jax.lax.cond(ts.grad_steps % every == 0, actor_step,
                                                     actor_held, ts)
    c_upd, critic_opt = self.critic_tx.update(c_grads, ts.critic_opt, ts.critic_params)
    ts = ts.replace(critic_params=optax.apply_updates(ts.critic_params, c_upd),
                    actor_params=actor_params, critic_opt=critic_opt, actor_opt=actor_opt,
                    grad_steps=ts.grad_steps + 1)
    return ts, {"critic_loss": c_loss, "actor_loss": a_loss, "q_mean": q.mean()}

  def update_targets(self, ts: TrainingState) -> TrainingState:
    p = self.cfg.polyak
    mix = lambda t, m: jax.tree.map(lambda a, b: p * a + (1 - p) * b, t, m)
    return ts.replace(target_actor_params=mix(ts.target_actor_params, ts.actor_params),
                      target_critic_params=mix(ts.target_critic_params, ts.critic_params))

  # Cycle and epoch -------------------------------------------------------------------------

  def store_and_update_normalizers(self, ts: TrainingState, episodes, keep,
                                   key) -> TrainingState:
    """Insert the episodes with `keep` (those without a physics fault) into the replay and
    update the normalizer from them alone; the others leave no trace."""
    cfg = self.cfg
    kept, n_kept = replay.keep_first(episodes, keep)
    if cfg.replay_retention == "random":  # a key of its own only where slots are drawn
      key, k_slots = jax.random.split(key)
    else:
      k_slots = None
    rep = replay.insert(ts.replay, kept, n_kept, cfg.replay_retention, k_slots)
    rep = rep.replace(data=self.constrain(rep.data))
    # as baselines: the normalizer sees relabelled transitions of the new episodes
    fresh = self._sample(key, kept, n_kept, cfg.num_envs * self.T)
    norm_o = normalizer.update(ts.norm_o, jnp.concatenate([fresh.o, fresh.o2]), cfg.norm_eps)
    norm_g = normalizer.update(ts.norm_g, fresh.g, cfg.norm_eps)
    unchanged = lambda new, old: jax.tree.map(lambda a, b: jnp.where(n_kept > 0, a, b), new, old)
    return ts.replace(replay=rep, norm_o=unchanged(norm_o, ts.norm_o),
                      norm_g=unchanged(norm_g, ts.norm_g))

  def cycle(self, ts: TrainingState):
    """Collect num_envs exploration episodes (and this cycle's share of the test episodes of
    the deterministic policy), store those without a physics fault, update the normalizer,
    n_batches gradient steps, with the target networks updated as configured."""
    cfg = self.cfg
    key, k_roll, k_norm, k_upd = jax.random.split(ts.key, 4)
    test_policy = None if averaged_actor(ts) is None else self.test_policy(ts)
    episodes, stats, test_stats = rollout(
        self.env, self.policy(ts), k_roll, cfg.num_envs, self.test_envs_per_cycle,
        ts.env_steps.astype(jnp.float32), cfg, self.constrain, test_policy)
    ts = self.store_and_update_normalizers(ts, episodes, ~stats.fault, k_norm)
    ts = ts.replace(key=key, env_steps=ts.env_steps + cfg.num_envs * self.T)
    # 0 means once per cycle: grad_steps advances n_batches a cycle, so the last step of
    # each cycle is the one where grad_steps % n_batches == 0
    every = cfg.target_update_every or cfg.n_batches

    def step(ts, key):
      ts, m = self.update(ts, key)
      ts = jax.lax.cond(ts.grad_steps % every == 0, self.update_targets, lambda s: s, ts)
      return ts, m

    ts, upd_metrics = jax.lax.scan(step, ts, jax.random.split(k_upd, cfg.n_batches),
                                   unroll=cfg.update_unroll)
    ts = self.average_actor(ts)
    metrics = {k: v.mean() for k, v in upd_metrics.items()}
    # sums and counts (agents/metrics.py): the epoch divides once, so that every clean
    # episode weighs the same
    metrics["learned_cycles"] = (ts.replay.size > 0).astype(jnp.int32)
    metrics["train_success"] = stats.clean_sum(stats.success)
    metrics["train_return"] = stats.clean_sum(stats.ret)
    metrics["train_episodes"] = stats.n_clean()
    metrics["physics_faults"] = stats.fault.sum() + test_stats.fault.sum()
    if self.test_envs_per_cycle:
      metrics["test_success"] = test_stats.clean_sum(test_stats.success)
      metrics["test_return"] = test_stats.clean_sum(test_stats.ret)
      metrics["test_episodes"] = test_stats.n_clean()
      if getattr(getattr(self.env, "config", None), "has_object", False):
        metrics.update(strategy_sums(test_stats))
    return ts, metrics

  def params_finite(self, ts: TrainingState | Weights):
    """Whether every weight of the networks and their targets is finite."""
    nets = (ts.actor_params, ts.critic_params, ts.target_actor_params, ts.target_critic_params,
            averaged_actor(ts))  # None where no average is kept: no leaves
    return jnp.all(jnp.stack([jnp.isfinite(x).all() for x in jax.tree.leaves(nets)]))

  def epoch(self, ts: TrainingState):
    """n_cycles cycles as one scan. Success, return and strategy shares are means over the
    epoch's episodes without a physics fault (test_*: the num_test_envs deterministic
    episodes spread over the cycles, each with the policy at the start of its cycle), NaN
    where there is none; the losses are the means of the cycles that had episodes to learn
    from (NaN where none had); physics_faults counts the faulty episodes."""
    self.trace_count += 1
    ts, cycle_metrics = jax.lax.scan(lambda s, _: self.cycle(s), ts, None,
                                     length=self.cfg.n_cycles)
    metrics = reduce_cycles(cycle_metrics)  # by each metric's reduction (agents/metrics.py)
    metrics["params_finite"] = self.params_finite(ts)
    return ts, metrics

  def jit_epoch(self, like: TrainingState | None = None):
    """The jitted epoch (one program), with the state's buffers donated. On a mesh, pass a
    placed state as `like` so that every epoch returns the state with the shardings it came
    in with."""
    if self.mesh is None or like is None:
      return jax.jit(self.epoch, donate_argnums=0)
    shardings = jax.tree.map(lambda x: x.sharding, like)
    replicated = jax.sharding.NamedSharding(self.mesh, jax.sharding.PartitionSpec())
    return jax.jit(self.epoch, donate_argnums=0, out_shardings=(shardings, replicated))
