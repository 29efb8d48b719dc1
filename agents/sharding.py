"""Data parallelism over a 1-D device mesh: env and replay axes sharded, weights replicated.

With the batch axes sharded and the weights replicated, the one jitted program is partitioned
by XLA: each device steps its envs and holds its part of the replay; batch means (losses,
normaliser sums) become cross-device reductions, so gradients and statistics are averaged
and every device keeps the same weights.
"""

from __future__ import annotations

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

AXIS = "data"


def make_mesh(n_devices: int | None) -> Mesh | None:
  """A mesh over the first n_devices devices (None: all); None when that is one device."""
  devices = jax.devices()
  n = len(devices) if n_devices is None else n_devices
  if n < 1 or n > len(devices):
    raise ValueError(f"--devices {n}: this process sees {len(devices)} device(s)")
  return None if n == 1 else Mesh(np.array(devices[:n]), (AXIS,))


def n_shards(mesh: Mesh | None) -> int:
  return 1 if mesh is None else mesh.devices.size


def constrain_batch(tree, mesh: Mesh | None):
  """Shard the leading axis of every array leaf of `tree` (inside jit)."""
  if mesh is None:
    return tree
  spec = NamedSharding(mesh, P(AXIS))
  return jax.tree.map(
      lambda x: jax.lax.with_sharding_constraint(x, spec) if getattr(x, "ndim", 0) else x, tree)


def place_training_state(ts, mesh: Mesh | None):
  """Replay episodes sharded over the mesh, everything else replicated."""
  if mesh is None:
    return ts
  batch, full = NamedSharding(mesh, P(AXIS)), NamedSharding(mesh, P())
  data = jax.device_put(ts.replay.data, batch)
  rest = jax.device_put(ts.replace(replay=ts.replay.replace(data=None)), full)
  return rest.replace(replay=rest.replay.replace(data=data))
