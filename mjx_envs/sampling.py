"""Start and target sampling, shared by every backend (JAX, vmappable)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mjx_envs.config import TaskConfig
from mjx_envs.scene import Scene


def sample_box_xy(key, cfg: TaskConfig, scene: Scene):
  """Gripper xy + U(-range, range)^2, redrawn until object_min_distance from the gripper."""
  origin = jnp.asarray(scene.init_grip_pos[:2], jnp.float32)

  def draw(k):
    return origin + jax.random.uniform(k, (2,), minval=-cfg.object_range,
                                       maxval=cfg.object_range)

  def too_close(carry):
    _, xy = carry
    return jnp.linalg.norm(xy - origin) < cfg.object_min_distance

  def redraw(carry):
    k, _ = carry
    k, sub = jax.random.split(k)
    return k, draw(sub)

  key, sub = jax.random.split(key)
  _, xy = jax.lax.while_loop(too_close, redraw, (key, draw(sub)))
  return xy


def target_bounds(cfg: TaskConfig, scene: Scene, progress):
  """Low and high corners (x, y) of the target region after `progress` global env steps."""
  progress = jnp.asarray(progress, jnp.float32)
  cx = scene.init_grip_pos[0] + cfg.target_center[0] + cfg.target_shift_per_step * progress
  cy = scene.init_grip_pos[1] + cfg.target_center[1]
  growth = cfg.target_growth_per_step * progress
  low = jnp.stack([cx - cfg.target_range[0], cy - cfg.target_range[1] - growth])
  high = jnp.stack([cx + cfg.target_range[0] + growth, cy + cfg.target_range[1] + growth])
  if cfg.has_object:  # keep the region on the table
    tlo = jnp.asarray(scene.table_low, jnp.float32) + cfg.target_clip_margin
    thi = jnp.asarray(scene.table_high, jnp.float32) - cfg.target_clip_margin
    low, high = jnp.clip(low, tlo, thi), jnp.clip(high, tlo, thi)
  return low, high


def sample_target(key, cfg: TaskConfig, scene: Scene, progress):
  k_xy, k_z, k_air, k_lift = jax.random.split(key, 4)
  low, high = target_bounds(cfg, scene, progress)
  xy = jax.random.uniform(k_xy, (2,), minval=low, maxval=high)
  base_z = scene.box_rest_z if cfg.has_object else float(scene.init_grip_pos[2])
  z = base_z + cfg.target_center[2] + jax.random.uniform(
      k_z, (), minval=-cfg.target_range[2], maxval=cfg.target_range[2])
  if cfg.target_in_air_prob > 0:
    lift = jax.random.uniform(k_lift, (), maxval=cfg.target_air_height)
    z = z + jnp.where(jax.random.uniform(k_air, ()) < cfg.target_in_air_prob, lift, 0.0)
  return jnp.concatenate([xy, z[None]]).astype(jnp.float32)
