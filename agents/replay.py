"""Episode replay on the device: whole episodes in a ring, overwritten oldest first."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Episodes:
  """A batch of whole episodes (leading axis: episode)."""
  obs: jax.Array  # (n, T + 1, obs_size)
  ag: jax.Array   # (n, T + 1, goal_size) achieved goals
  g: jax.Array    # (n, goal_size) desired goal (fixed within an episode)
  u: jax.Array    # (n, T, action_size)


@struct.dataclass
class ReplayState:
  data: Episodes   # capacity episodes
  insert_at: jax.Array  # () int32: next slot to write
  size: jax.Array       # () int32: slots filled


def capacity_episodes(buffer_transitions: int, episode_length: int) -> int:
  return max(1, buffer_transitions // episode_length)


def init(n_episodes: int, episode_length: int, obs_size: int, goal_size: int,
         action_size: int) -> ReplayState:
  z = lambda *s: jnp.zeros(s, jnp.float32)
  data = Episodes(z(n_episodes, episode_length + 1, obs_size),
                  z(n_episodes, episode_length + 1, goal_size), z(n_episodes, goal_size),
                  z(n_episodes, episode_length, action_size))
  return ReplayState(data, jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32))


def insert(state: ReplayState, episodes: Episodes) -> ReplayState:
  """Write a batch of episodes at the ring position (wrapping around)."""
  capacity = state.data.g.shape[0]
  n = episodes.g.shape[0]
  if n > capacity:
    raise ValueError(f"a batch of {n} episodes does not fit a replay of {capacity} episodes")
  idx = (state.insert_at + jnp.arange(n)) % capacity
  data = jax.tree.map(lambda buf, new: buf.at[idx].set(new), state.data, episodes)
  return ReplayState(data, (state.insert_at + n) % capacity,
                     jnp.minimum(state.size + n, capacity))
