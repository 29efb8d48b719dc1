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


RETENTIONS = ("fifo", "random")


def capacity_episodes(buffer_transitions: int, episode_length: int) -> int:
  return max(1, buffer_transitions // episode_length)


def init(n_episodes: int, episode_length: int, obs_size: int, goal_size: int,
         action_size: int) -> ReplayState:
  z = lambda *s: jnp.zeros(s, jnp.float32)
  data = Episodes(z(n_episodes, episode_length + 1, obs_size),
                  z(n_episodes, episode_length + 1, goal_size), z(n_episodes, goal_size),
                  z(n_episodes, episode_length, action_size))
  return ReplayState(data, jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32))


def keep_first(episodes: Episodes, keep):
  """(episodes reordered so that those with keep come first, in order; their count)."""
  order = jnp.argsort(~keep, stable=True)
  return jax.tree.map(lambda x: x[order], episodes), keep.sum().astype(jnp.int32)


def insert(state: ReplayState, episodes: Episodes, count=None, retention: str = "fifo",
           key=None) -> ReplayState:
  """Write the first `count` episodes of a batch (all if None). fifo: at the ring position,
  wrapping around (the oldest go). random: into the empty slots while there are any, then
  each into a distinct, uniformly drawn filled slot (baselines' buffer; needs `key`). With
  keep_first, the episodes of physics faults never enter the replay."""
  capacity = state.data.g.shape[0]
  n = episodes.g.shape[0]
  if n > capacity:
    raise ValueError(f"a batch of {n} episodes does not fit a replay of {capacity} episodes")
  if retention not in RETENTIONS:
    raise ValueError(f"unknown retention {retention!r}; valid: {', '.join(RETENTIONS)}")
  n_new = jnp.asarray(n if count is None else count, jnp.int32)
  rows = jnp.arange(n)
  if retention == "fifo":
    slots = (state.insert_at + rows) % capacity
  else:
    # the empty slots lead (in order: their scores tie at -1 and the sort is stable), then
    # the filled ones in a uniformly random order
    scores = jnp.where(jnp.arange(capacity) < state.size,
                       jax.random.uniform(key, (capacity,)), -1.0)
    slots = jnp.argsort(scores, stable=True)[:n]
  # rows past n_new go to an index past the end, which the scatter drops
  idx = jnp.where(rows < n_new, slots, capacity)
  data = jax.tree.map(lambda buf, new: buf.at[idx].set(new, mode="drop"), state.data, episodes)
  return ReplayState(data, (state.insert_at + n_new) % capacity,
                     jnp.minimum(state.size + n_new, capacity))
