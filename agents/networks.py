"""Actor and critic MLPs (baselines' HER architecture)."""

from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax.numpy as jnp

from agents.fused_layer import dense_norm_relu

# the networks' matrix products: float32, or bfloat16 inputs (weights, outputs, losses and
# Adam stay float32; the products accumulate in float32 on GPUs)
MATMUL_DTYPES = {"float32": None, "bfloat16": jnp.bfloat16}
# how a hidden layer runs: XLA's product and fusions, or one Pallas kernel each way
HIDDEN_KERNELS = ("xla", "pallas")


class _DenseParams(nn.Module):
  """nn.Dense's parameters (same names, shapes and initialisers) without its product."""
  features: int

  @nn.compact
  def __call__(self, in_features: int):
    kernel = self.param("kernel", nn.initializers.lecun_normal(), (in_features, self.features))
    return kernel, self.param("bias", nn.initializers.zeros_init(), (self.features,))


class _NormParams(nn.Module):
  """nn.LayerNorm's parameters (same names, shapes and initialisers)."""
  features: int

  @nn.compact
  def __call__(self):
    return (self.param("scale", nn.initializers.ones_init(), (self.features,)),
            self.param("bias", nn.initializers.zeros_init(), (self.features,)))


def _hidden_layer(x, width: int, index: int, layer_norm: bool, dt, kernel: str):
  """relu(layer_norm?(Dense(x))); its modules named as flax names them in the xla form, so
  that both forms hold the same parameter tree (and draw the same initial weights)."""
  if kernel == "pallas":
    w, b = _DenseParams(width, name=f"Dense_{index}")(x.shape[-1])
    scale, shift = _NormParams(width, name=f"LayerNorm_{index}")() if layer_norm else (None, None)
    return dense_norm_relu(x, w, b, scale, shift, matmul_dtype=dt)
  x = nn.Dense(width, dtype=dt, name=f"Dense_{index}")(x)
  if layer_norm:
    # statistics in float32 whatever the dtype
    x = nn.LayerNorm(dtype=dt, name=f"LayerNorm_{index}")(x)
  return nn.relu(x)


class Actor(nn.Module):
  """pi(o, g) = max_u * tanh(MLP([o, g]))."""
  action_size: int
  hidden: Sequence[int] = (256, 256, 256)
  max_u: float = 1.0
  matmul_dtype: str = "float32"
  hidden_kernel: str = "xla"

  @nn.compact
  def __call__(self, o, g):
    dt = MATMUL_DTYPES[self.matmul_dtype]
    x = jnp.concatenate([o, g], -1)
    for i, h in enumerate(self.hidden):
      x = _hidden_layer(x, h, i, False, dt, self.hidden_kernel)
    out = nn.Dense(self.action_size, dtype=dt, name=f"Dense_{len(self.hidden)}")(x)
    return self.max_u * jnp.tanh(out.astype(jnp.float32))


class Critic(nn.Module):
  """Q(o, g, u) = MLP([o, g, u / max_u]); with layer_norm, each hidden layer is normalised
  before its ReLU (the critic regularisation of large-batch off-policy recipes)."""
  hidden: Sequence[int] = (256, 256, 256)
  max_u: float = 1.0
  layer_norm: bool = False
  matmul_dtype: str = "float32"
  hidden_kernel: str = "xla"

  @nn.compact
  def __call__(self, o, g, u):
    dt = MATMUL_DTYPES[self.matmul_dtype]
    x = jnp.concatenate([o, g, u / self.max_u], -1)
    for i, h in enumerate(self.hidden):
      x = _hidden_layer(x, h, i, self.layer_norm, dt, self.hidden_kernel)
    return nn.Dense(1, dtype=dt, name=f"Dense_{len(self.hidden)}")(x)[..., 0].astype(jnp.float32)
