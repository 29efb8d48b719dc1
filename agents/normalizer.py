"""Running mean/std normalizer (float32 sums; std floored, output clipped)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

OBS_CLIP = 200.0


@struct.dataclass
class NormalizerState:
  count: jax.Array   # () float32
  total: jax.Array   # (n,) sum of x
  total_sq: jax.Array  # (n,) sum of x^2
  mean: jax.Array
  std: jax.Array


def init(size: int) -> NormalizerState:
  z = lambda: jnp.zeros(size, jnp.float32)  # distinct buffers, so they can be donated
  return NormalizerState(jnp.zeros((), jnp.float32), z(), z(), z(), jnp.ones(size, jnp.float32))


def update(state: NormalizerState, x, eps: float = 0.01) -> NormalizerState:
  """Add the rows of x (..., n), clipped to +-OBS_CLIP, and recompute mean and std."""
  x = jnp.clip(x, -OBS_CLIP, OBS_CLIP).reshape(-1, state.mean.shape[0])
  count = state.count + x.shape[0]
  total = state.total + x.sum(0)
  total_sq = state.total_sq + jnp.square(x).sum(0)
  mean = total / count
  var = jnp.maximum(total_sq / count - jnp.square(mean), 0.0)
  std = jnp.sqrt(jnp.maximum(var, eps ** 2))
  return NormalizerState(count, total, total_sq, mean, std)


def normalize(state: NormalizerState, x, clip: float = 5.0):
  x = jnp.clip(x, -OBS_CLIP, OBS_CLIP)
  return jnp.clip((x - state.mean) / state.std, -clip, clip)
