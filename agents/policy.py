"""The deterministic policy: the actor's weights with the normalizers of its inputs, as one
value, and the one function that turns raw observations and goals into actions. The rollout
(before its exploration noise), the eval sweep and the losses all act through it."""

from __future__ import annotations

from typing import Any

import flax.linen as nn
from flax import struct

from agents import normalizer


@struct.dataclass
class Policy:
  actor_params: Any
  norm_o: normalizer.NormalizerState
  norm_g: normalizer.NormalizerState
  actor: nn.Module = struct.field(pytree_node=False)
  norm_clip: float = struct.field(pytree_node=False, default=5.0)

  def inputs(self, o, g):
    """The actor's and critic's view of raw o and g: normalized and clipped."""
    return (normalizer.normalize(self.norm_o, o, self.norm_clip),
            normalizer.normalize(self.norm_g, g, self.norm_clip))

  def act(self, o, g):
    """pi(o, g) for raw observations and goals (leading axes broadcast)."""
    return self.actor.apply(self.actor_params, *self.inputs(o, g))

  def with_params(self, actor_params) -> "Policy":
    """The same normalizers with other actor weights (the target actor, or the weights a
    gradient is taken for)."""
    return self.replace(actor_params=actor_params)
