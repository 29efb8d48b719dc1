"""DDPG losses on a batch of (relabelled) transitions."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from agents import normalizer
from agents.her import Transitions


def normalized_inputs(norm_o, norm_g, o, g, clip: float):
  return normalizer.normalize(norm_o, o, clip), normalizer.normalize(norm_g, g, clip)


def critic_target(r, q_next, gamma: float):
  """y = clip(r + gamma Q'(o', g, pi'(o', g)), -1/(1-gamma), 0); no done mask, since the
  episodes have a fixed length and bootstrapping through the last step is intended."""
  return jnp.clip(r + gamma * q_next, -1.0 / (1.0 - gamma), 0.0)


def critic_loss(critic_params, target_actor_params, target_critic_params, actor, critic,
                batch: Transitions, norm_o, norm_g, gamma: float, clip: float):
  o, g = normalized_inputs(norm_o, norm_g, batch.o, batch.g, clip)
  o2, _ = normalized_inputs(norm_o, norm_g, batch.o2, batch.g, clip)
  u2 = actor.apply(target_actor_params, o2, g)
  q_next = critic.apply(target_critic_params, o2, g, u2)
  y = jax.lax.stop_gradient(critic_target(batch.r, q_next, gamma))
  q = critic.apply(critic_params, o, g, batch.u)
  return jnp.mean(jnp.square(y - q)), q


def actor_loss(actor_params, critic_params, actor, critic, batch: Transitions, norm_o, norm_g,
               clip: float, action_l2: float, max_u: float):
  o, g = normalized_inputs(norm_o, norm_g, batch.o, batch.g, clip)
  pi = actor.apply(actor_params, o, g)
  q = critic.apply(critic_params, o, g, pi)
  return -jnp.mean(q) + action_l2 * jnp.mean(jnp.square(pi / max_u))
