"""The sparse goal reward: the one function both the env and HER relabelling call."""

import jax.numpy as jnp


def goal_distance(achieved_goal, desired_goal):
  """Euclidean distance over the last axis; broadcasts over leading axes."""
  return jnp.linalg.norm(jnp.asarray(achieved_goal) - jnp.asarray(desired_goal), axis=-1)


def sparse_reward(achieved_goal, desired_goal, threshold: float = 0.05):
  """0 where the goal is within `threshold`, else -1 (float32), vectorised. A non-finite
  distance is never within it (NaN compares False), so a blown-up simulation earns -1."""
  near = goal_distance(achieved_goal, desired_goal) <= threshold
  return near.astype(jnp.float32) - 1.0
