"""Quaternion helpers for observations (JAX, batched over leading axes)."""

import jax.numpy as jnp


def quat_to_mat(quat):
  """Rotation matrix of unit quaternions (w, x, y, z): (..., 4) -> (..., 3, 3)."""
  w, x, y, z = (quat[..., i] for i in range(4))
  return jnp.stack([
      jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
      jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
      jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
  ], -2)


def mat_to_euler(mat):
  """Euler angles (..., 3) of rotation matrices, in the convention Fetch observations use.

  With R = [r_ij], the angles are (-atan2(r12, r22), -atan2(-r02, c), -atan2(r01, r00)),
  c = sqrt(r22^2 + r12^2); at gimbal lock (c ~ 0) the first angle is 0 and the third is taken
  from the other column.
  """
  r = mat
  c = jnp.sqrt(r[..., 2, 2] ** 2 + r[..., 1, 2] ** 2)
  regular = c > 1e-4
  e0 = jnp.where(regular, -jnp.arctan2(r[..., 1, 2], r[..., 2, 2]), 0.0)
  e1 = -jnp.arctan2(-r[..., 0, 2], c)
  e2 = jnp.where(regular, -jnp.arctan2(r[..., 0, 1], r[..., 0, 0]),
                 -jnp.arctan2(-r[..., 1, 0], r[..., 1, 1]))
  return jnp.stack([e0, e1, e2], -1)


def quat_to_euler(quat):
  return mat_to_euler(quat_to_mat(quat))
