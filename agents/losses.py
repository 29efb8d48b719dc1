"""DDPG losses on a batch of (relabelled) transitions."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from agents.her import Transitions
from agents.policy import Policy


def critic_target(r, q_next, gamma: float):
  """y = clip(r + gamma Q'(o', g, pi'(o', g)), -1/(1-gamma), 0); no done mask, since the
  episodes have a fixed length and bootstrapping through the last step is intended."""
  return jnp.clip(r + gamma * q_next, -1.0 / (1.0 - gamma), 0.0)


def critic_loss(critic_params, target_policy: Policy, target_critic_params, critic,
                batch: Transitions, gamma: float):
  """Mean squared TD error of Q(o, g, u) against the target networks' bootstrap; the policy
  argument is the target actor with the current normalizers."""
  o, g = target_policy.inputs(batch.o, batch.g)
  o2, _ = target_policy.inputs(batch.o2, batch.g)
  u2 = target_policy.act(batch.o2, batch.g)
  q_next = critic.apply(target_critic_params, o2, g, u2)
  y = jax.lax.stop_gradient(critic_target(batch.r, q_next, gamma))
  q = critic.apply(critic_params, o, g, batch.u)
  return jnp.mean(jnp.square(y - q)), q


def actor_loss(actor_params, policy: Policy, critic_params, critic, batch: Transitions,
               action_l2: float, max_u: float):
  """-Q(o, g, pi(o, g)) plus the L2 penalty on pi / max_u, for the actor weights given."""
  policy = policy.with_params(actor_params)
  o, g = policy.inputs(batch.o, batch.g)
  pi = policy.act(batch.o, batch.g)
  q = critic.apply(critic_params, o, g, pi)
  return -jnp.mean(q) + action_l2 * jnp.mean(jnp.square(pi / max_u))
