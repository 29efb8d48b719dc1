"""Named physics readouts from sensordata, and the observation and info flags built on them.

Both backends fill the same sensordata (the scene's sensors), so this file is the one place
where observations, goals and contact flags are computed.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from flax import struct

from mjx_envs import rotations
from mjx_envs.scene import BOX_HALF, TABLE_TOP_Z, Scene


@struct.dataclass
class Readout:
  """Physics quantities of one env, all float32 (world frame, velocities not yet scaled)."""
  grip_pos: jnp.ndarray
  grip_velp: jnp.ndarray
  finger_qpos: jnp.ndarray  # (right, left), as Fetch orders them
  finger_qvel: jnp.ndarray
  box_pos: jnp.ndarray
  box_quat: jnp.ndarray
  box_velp: jnp.ndarray
  box_velr: jnp.ndarray
  gripper_box_contacts: jnp.ndarray  # (l_finger, r_finger, palm) contact counts
  table_contacts: jnp.ndarray        # per table slab
  barrier_contacts: jnp.ndarray      # wall or ditch floor


def _gather(sensordata, scene: Scene, names) -> jnp.ndarray:
  if not names:
    return jnp.zeros((0,), jnp.float32)
  return jnp.concatenate([sensordata[..., scene.sensors.slice(n)] for n in names], -1)


def read(sensordata, scene: Scene) -> Readout:
  s = scene.sensors
  get = lambda n: sensordata[..., s.slice(n)]
  if s.has("box_pos"):
    box = dict(box_pos=get("box_pos"), box_quat=get("box_quat"), box_velp=get("box_linvel"),
               box_velr=get("box_angvel"))
  else:
    z3 = jnp.zeros(sensordata.shape[:-1] + (3,), jnp.float32)
    box = dict(box_pos=z3, box_quat=jnp.concatenate([z3[..., :1] + 1, z3], -1), box_velp=z3,
               box_velr=z3)
  return Readout(
      grip_pos=get("grip_pos"),
      grip_velp=get("grip_linvel"),
      finger_qpos=jnp.concatenate([get("r_finger_pos"), get("l_finger_pos")], -1),
      finger_qvel=jnp.concatenate([get("r_finger_vel"), get("l_finger_vel")], -1),
      gripper_box_contacts=_gather(sensordata, scene, scene.gripper_contact_sensors),
      table_contacts=_gather(sensordata, scene, scene.table_contact_sensors),
      barrier_contacts=_gather(sensordata, scene, scene.barrier_contact_sensors),
      **box)


def observation(r: Readout, dt: float, has_object: bool, drop_box_rotation: bool):
  """The Fetch observation vector: 25 numbers with the box, 19 without its rotation, 10 without
  a box. Velocities are multiplied by dt, and the box velocity is taken relative to the grip."""
  grip_velp = r.grip_velp * dt
  if not has_object:
    parts = [r.grip_pos, r.finger_qpos, grip_velp, r.finger_qvel * dt]
  else:
    rel_velp = r.box_velp * dt - grip_velp
    parts = [r.grip_pos, r.box_pos, r.box_pos - r.grip_pos, r.finger_qpos]
    if not drop_box_rotation:
      parts.append(rotations.quat_to_euler(r.box_quat))
    parts.append(rel_velp)
    if not drop_box_rotation:
      parts.append(r.box_velr * dt)
    parts += [grip_velp, r.finger_qvel * dt]
  return jnp.concatenate(parts, -1)


def observation_layout(has_object: bool, drop_box_rotation: bool) -> dict[str, slice]:
  """Name -> slice of the vector `observation` builds (velocities are already x dt)."""
  if not has_object:
    parts = [("grip_pos", 3), ("finger_pos", 2), ("grip_velp", 3), ("finger_vel", 2)]
  else:
    parts = [("grip_pos", 3), ("box_pos", 3), ("box_rel_pos", 3), ("finger_pos", 2)]
    if not drop_box_rotation:
      parts.append(("box_euler", 3))
    parts.append(("box_rel_velp", 3))
    if not drop_box_rotation:
      parts.append(("box_velr", 3))
    parts += [("grip_velp", 3), ("finger_vel", 2)]
  layout, start = {}, 0
  for name, size in parts:
    layout[name] = slice(start, start + size)
    start += size
  return layout


def achieved_goal(r: Readout, has_object: bool):
  return r.box_pos if has_object else r.grip_pos


GRASP_MIN_OPENING = 0.03  # summed finger travel (m); holding the 5 cm box takes ~0.048

_CORNERS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)],
                    np.float32) * BOX_HALF


def box_lowest_z(r: Readout):
  """Height of the box's lowest corner."""
  corners = jnp.einsum("...ij,kj->...ki", rotations.quat_to_mat(r.box_quat), _CORNERS)
  return r.box_pos[..., 2] + corners[..., 2].min(-1)


def info_flags(r: Readout, scene: Scene, success):
  """Per-step behaviour flags from contacts and the box pose."""
  touching_parts = r.gripper_box_contacts > 0
  touching = touching_parts.any(-1) if touching_parts.shape[-1] else jnp.zeros((), bool)
  # Both fingers on the box with the box between them (closed fingers pressing on its top
  # touch it with both fingers too, but hold nothing).
  fingers_apart = r.finger_qpos.sum(-1) > GRASP_MIN_OPENING
  grasped = (touching_parts[..., 0] & touching_parts[..., 1] & fingers_apart) \
      if touching_parts.shape[-1] else jnp.zeros((), bool)
  on_table = (r.table_contacts > 0).any(-1) if r.table_contacts.shape[-1] else \
      jnp.zeros((), bool)
  on_barrier = (r.barrier_contacts > 0).any(-1) if r.barrier_contacts.shape[-1] else \
      jnp.zeros((), bool)
  box_x, box_z = r.box_pos[..., 0], r.box_pos[..., 2]
  airborne = ~touching & ~on_table & ~on_barrier & (box_z > TABLE_TOP_Z)
  if scene.ditch_x is not None:
    lo, hi = scene.ditch_x
    over_gap = (box_x > lo - BOX_HALF) & (box_x < hi + BOX_HALF)
    in_ditch = over_gap & (box_lowest_z(r) < TABLE_TOP_Z - 0.005) & (box_z > TABLE_TOP_Z - 0.1)
  else:
    in_ditch = jnp.zeros_like(touching)
  crossed = box_x > scene.barrier_far_x if np.isfinite(scene.barrier_far_x) else \
      jnp.zeros_like(touching)
  flags = {
      "is_success": success,
      "grasped": grasped,
      "touching": touching,
      "box_on_table": on_table,
      "box_airborne": airborne,
      "crossed_barrier": crossed,
      "in_ditch": in_ditch,
  }
  return flags


# The per-step flags of State.info: those of info_flags, and the env's physics_fault.
INFO_KEYS = ("is_success", "grasped", "touching", "box_on_table", "box_airborne",
             "crossed_barrier", "in_ditch", "physics_fault")
