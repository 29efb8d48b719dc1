"""Hindsight relabelling: the one sampler of training transitions from whole episodes."""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
from flax import struct

from agents.replay import Episodes

STRATEGIES = ("future", "final", "none")


@struct.dataclass
class Transitions:
  o: jax.Array
  o2: jax.Array
  ag: jax.Array
  ag2: jax.Array
  g: jax.Array
  u: jax.Array
  r: jax.Array
  t: jax.Array         # step index within the episode
  relabelled: jax.Array  # bool
  goal_t: jax.Array    # index of the achieved goal used as g (-1: the original goal)
  # n-step returns: o2 and ag2 are at the bootstrap step t + m (m = min(n, T - t) steps
  # taken), r the discounted sum of the m relabelled rewards, discount gamma^m; None for
  # one-step transitions (o2 at t + 1, discount gamma)
  discount: jax.Array | None = None


def relabel_probability(strategy: str, k: int) -> float:
  if strategy not in STRATEGIES:
    raise ValueError(f"unknown HER strategy {strategy!r}; valid: {', '.join(STRATEGIES)}")
  return 0.0 if strategy == "none" else 1.0 - 1.0 / (1.0 + k)


def sample(key, episodes: Episodes, n_valid, batch_size: int, reward_fn: Callable,
           strategy: str = "future", k: int = 4, n_step: int = 1,
           gamma: float | None = None) -> Transitions:
  """batch_size transitions from the first n_valid episodes, relabelled with HER.

  future: with probability 1 - 1/(1+k) the goal becomes the achieved goal at a uniform index
  in [t+1, T] of the same episode; final: at index T; none: never. Rewards are recomputed
  with reward_fn(achieved_goal_next, goal). With n_step > 1 (gamma needed), each transition
  carries the n-step return of the relabelled rewards, truncated at the episode end.
  """
  if n_step > 1 and gamma is None:
    raise ValueError("n-step returns need gamma")
  p = relabel_probability(strategy, k)
  T = episodes.u.shape[1]
  k_ep, k_t, k_her, k_future = jax.random.split(key, 4)
  ep = jax.random.randint(k_ep, (batch_size,), 0, jnp.maximum(n_valid, 1))
  t = jax.random.randint(k_t, (batch_size,), 0, T)
  relabel = jax.random.uniform(k_her, (batch_size,)) < p
  if strategy == "final":
    goal_t = jnp.full((batch_size,), T)
  else:
    offset = jnp.floor(jax.random.uniform(k_future, (batch_size,)) * (T - t)).astype(jnp.int32)
    # a draw within float32 rounding of 1 would give T - t: keep the index in [t + 1, T]
    goal_t = t + 1 + jnp.minimum(offset, T - t - 1)
  g = jnp.where(relabel[:, None], episodes.ag[ep, goal_t], episodes.g[ep])
  goal_t = jnp.where(relabel, goal_t, -1)
  if n_step == 1:
    ag2 = episodes.ag[ep, t + 1]
    return Transitions(
        o=episodes.obs[ep, t], o2=episodes.obs[ep, t + 1], ag=episodes.ag[ep, t], ag2=ag2,
        g=g, u=episodes.u[ep, t], r=reward_fn(ag2, g), t=t, relabelled=relabel, goal_t=goal_t)
  steps = jnp.minimum(n_step, T - t)  # >= 1: truncated at the episode end
  i = jnp.arange(n_step)
  r_i = reward_fn(episodes.ag[ep[:, None], jnp.minimum(t[:, None] + 1 + i, T)], g[:, None])
  r = jnp.sum(jnp.where(i < steps[:, None], jnp.float32(gamma) ** i * r_i, 0.0), -1)
  boot = t + steps
  return Transitions(
      o=episodes.obs[ep, t], o2=episodes.obs[ep, boot], ag=episodes.ag[ep, t],
      ag2=episodes.ag[ep, boot], g=g, u=episodes.u[ep, t], r=r, t=t, relabelled=relabel,
      goal_t=goal_t, discount=jnp.float32(gamma) ** steps)
