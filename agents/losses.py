"""DDPG losses on a batch of (relabelled) transitions, and the critic target they regress on
(baselines' one-step target, or with TD3's twin critics and target-policy smoothing, and
n-step returns where the batch carries them)."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from agents.her import Transitions
from agents.policy import Policy


@dataclasses.dataclass(frozen=True)
class TargetRule:
  """The static settings of the critic target."""
  gamma: float
  twin: bool = False
  """Two critics: the target takes the smaller of the two target critics' values."""
  noise: float = 0.0
  """Std (times max_u) of the Gaussian noise on the target actor's action (0: none)."""
  noise_clip: float = 0.5
  """Bound (times max_u) of that noise."""
  max_u: float = 1.0


def critic_target(r, q_next, gamma: float, discount=None):
  """y = clip(r + discount Q'(o', g, pi'(o', g)), -1/(1-gamma), 0), discount = gamma unless
  given (gamma^n of n-step returns); no done mask, since the episodes have a fixed length and
  bootstrapping through the last step is intended."""
  return jnp.clip(r + (gamma if discount is None else discount) * q_next,
                  -1.0 / (1.0 - gamma), 0.0)


def critic_values(critic, params, o, g, u, twin: bool):
  """Q(o, g, u) for normalised inputs: (batch,), or (2, batch) for twin critics (their
  weights stacked on a leading axis)."""
  if twin:
    return jax.vmap(critic.apply, in_axes=(0, None, None, None))(params, o, g, u)
  return critic.apply(params, o, g, u)


def first_critic(params, twin: bool):
  """The critic the actor follows: the first of twin critics."""
  return jax.tree.map(lambda x: x[0], params) if twin else params


def smoothed(u2, rule: TargetRule, key):
  """The target action with TD3's smoothing noise where rule.noise > 0 (clipped to
  +-noise_clip, the action to +-max_u); unchanged otherwise."""
  if rule.noise <= 0:
    return u2
  bound = rule.noise_clip * rule.max_u
  eps = jnp.clip(rule.noise * rule.max_u * jax.random.normal(key, u2.shape), -bound, bound)
  return jnp.clip(u2 + eps, -rule.max_u, rule.max_u)


def td_target(batch: Transitions, target_policy: Policy, target_critic_params, critic,
              rule: TargetRule, key=None):
  """The critic's regression target from the batch's reward, bootstrap observation o2, goal g
  and discount, through the target actor (with the current normalizers) and target critics;
  `key` draws the smoothing noise where rule.noise > 0."""
  o2, g = target_policy.inputs(batch.o2, batch.g)
  u2 = target_policy.act(batch.o2, batch.g)
  u2 = smoothed(u2, rule, key)
  q_next = critic_values(critic, target_critic_params, o2, g, u2, rule.twin)
  if rule.twin:
    q_next = q_next.min(0)
  return jax.lax.stop_gradient(critic_target(batch.r, q_next, rule.gamma, batch.discount))


def critic_loss(critic_params, target_policy: Policy, target_critic_params, critic,
                batch: Transitions, rule: TargetRule, key=None):
  """Mean squared TD error of Q(o, g, u) (summed over twin critics) against td_target; the
  policy argument is the target actor with the current normalizers. Returns (loss, Q of the
  first critic)."""
  y = td_target(batch, target_policy, target_critic_params, critic, rule, key)
  o, g = target_policy.inputs(batch.o, batch.g)
  q = critic_values(critic, critic_params, o, g, batch.u, rule.twin)
  if rule.twin:
    return jnp.mean(jnp.sum(jnp.square(y[None] - q), 0)), q[0]
  return jnp.mean(jnp.square(y - q)), q


def actor_loss(actor_params, policy: Policy, critic_params, critic, batch: Transitions,
               action_l2: float, max_u: float):
  """-Q(o, g, pi(o, g)) plus the L2 penalty on pi / max_u, for the actor weights given (one
  critic's weights: first_critic of twins)."""
  policy = policy.with_params(actor_params)
  o, g = policy.inputs(batch.o, batch.g)
  pi = policy.act(batch.o, batch.g)
  q = critic.apply(critic_params, o, g, pi)
  return -jnp.mean(q) + action_l2 * jnp.mean(jnp.square(pi / max_u))


def _stack(*trees):
  return jax.tree.map(lambda *xs: jnp.stack(xs), *trees)


def fused_losses(actor_params, critic_params, policy: Policy, target_actor_params,
                 target_critic_params, critic, batch: Transitions, rule: TargetRule,
                 action_l2: float, key=None):
  """critic_loss + actor_loss of one critic with their network passes batched: the target
  actor on o' and the actor on o as one stacked pass; the target critic on (o', u'), the
  critic on (o, u) and, with its weights held, on (o, pi) as another. The gradient of the sum
  is critic_loss's for the critic weights and actor_loss's for the actor weights. Returns
  (sum, (critic loss, actor loss, Q(o, g, u)))."""
  o, g = policy.inputs(batch.o, batch.g)
  o2, _ = policy.inputs(batch.o2, batch.g)
  u = jax.vmap(policy.actor.apply)(_stack(target_actor_params, actor_params),
                                   jnp.stack([o2, o]), jnp.stack([g, g]))
  u2, pi = jax.lax.stop_gradient(u[0]), u[1]
  u2 = smoothed(u2, rule, key)
  held = jax.lax.stop_gradient(critic_params)
  q_next, q, q_pi = jax.vmap(critic.apply)(
      _stack(target_critic_params, critic_params, held), jnp.stack([o2, o, o]),
      jnp.stack([g, g, g]), jnp.stack([u2, batch.u, pi]))
  y = jax.lax.stop_gradient(critic_target(batch.r, q_next, rule.gamma, batch.discount))
  c_loss = jnp.mean(jnp.square(y - q))
  a_loss = -jnp.mean(q_pi) + action_l2 * jnp.mean(jnp.square(pi / rule.max_u))
  return c_loss + a_loss, (c_loss, a_loss, q)
