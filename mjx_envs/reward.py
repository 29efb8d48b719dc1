"""The sparse goal reward: the one function both the env and HER relabelling call."""

import jax.numpy as jnp


def goal_distance(achieved_goal, desired_goal):
  """Euclidean distance over the last axis; broadcasts over leading axes."""
  return jnp.linalg.norm(jnp.asarray(achieved_goal) - jnp.asarray(desired_goal), axis=-1)


def sparse_reward(achieved_goal, desired_goal, threshold: float = 0.05):
  """-1 where the goal is farther than `threshold`, else 0 (float32), vectorised."""
  far = goal_distance(achieved_goal, desired_goal) > threshold
  return -far.astype(jnp.float32)
