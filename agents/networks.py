"""Actor and critic MLPs (baselines' HER architecture)."""

from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax.numpy as jnp

# the networks' matrix products: float32, or bfloat16 inputs (weights, outputs, losses and
# Adam stay float32; the products accumulate in float32 on GPUs)
MATMUL_DTYPES = {"float32": None, "bfloat16": jnp.bfloat16}


class Actor(nn.Module):
  """pi(o, g) = max_u * tanh(MLP([o, g]))."""
  action_size: int
  hidden: Sequence[int] = (256, 256, 256)
  max_u: float = 1.0
  matmul_dtype: str = "float32"

  @nn.compact
  def __call__(self, o, g):
    dt = MATMUL_DTYPES[self.matmul_dtype]
    x = jnp.concatenate([o, g], -1)
    for h in self.hidden:
      x = nn.relu(nn.Dense(h, dtype=dt)(x))
    out = nn.Dense(self.action_size, dtype=dt)(x).astype(jnp.float32)
    return self.max_u * jnp.tanh(out)


class Critic(nn.Module):
  """Q(o, g, u) = MLP([o, g, u / max_u]); with layer_norm, each hidden layer is normalised
  before its ReLU (the critic regularisation of large-batch off-policy recipes)."""
  hidden: Sequence[int] = (256, 256, 256)
  max_u: float = 1.0
  layer_norm: bool = False
  matmul_dtype: str = "float32"

  @nn.compact
  def __call__(self, o, g, u):
    dt = MATMUL_DTYPES[self.matmul_dtype]
    x = jnp.concatenate([o, g, u / self.max_u], -1)
    for h in self.hidden:
      x = nn.Dense(h, dtype=dt)(x)
      if self.layer_norm:
        x = nn.LayerNorm(dtype=dt)(x)  # statistics in float32 whatever the dtype
      x = nn.relu(x)
    return nn.Dense(1, dtype=dt)(x)[..., 0].astype(jnp.float32)
