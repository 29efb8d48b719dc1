"""What the robot did in an episode, from its per-step records: the one place of definitions.

Per step t (after the step's action) the records hold the info flags of the env and the box
position. Definitions:

- An attempt is a maximal run of consecutive steps with gripper-box contact (`touching`).
  Its window runs from its first step up to the next attempt's first step (or the episode's
  end), so the flight after a release belongs to the attempt that caused it.
- A launch is a step in the window with the box airborne more than LAUNCH_HEIGHT above its
  resting height, or the box beyond the barrier.
- grab: in the window both fingers held the box (`grasped`) and the box was launched or
  lifted off the table more than LAUNCH_HEIGHT.
- punch: no grasp in the window, and the box was launched.
- push: neither, and the box moved more than PUSH_DISTANCE in the table plane in the window.
- none: no attempt, or an attempt after which nothing of the above happened.
- The episode's strategy is that of its decisive attempt: the last one starting at or before
  the first successful step, or, for an unsuccessful episode, the last attempt.
- An episode with a physics fault (`physics_fault` at any step) is never a success; the
  tables leave it out of every share and rate and count it apart.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

# the labels, code = index (file columns call the label "strategy", as the paper does)
BEHAVIOURS = ("none", "push", "punch", "grab")
LAUNCH_HEIGHT = 0.01
PUSH_DISTANCE = 0.01


def episode_summary(flags: dict, box_pos, reward, box_rest_z: float):
  """Per-episode numbers of one episode; flags[k] (T,) bool, box_pos (T + 1, 3) with the
  reset position first, reward (T,)."""
  T = reward.shape[0]
  touching = flags["touching"]
  starts = touching & ~jnp.concatenate([jnp.zeros(1, bool), touching[:-1]])
  attempt_id = jnp.cumsum(starts)  # 0 before the first attempt
  attempts = attempt_id[-1]
  pos = box_pos[1:]
  lifted = pos[:, 2] > box_rest_z + LAUNCH_HEIGHT
  launched = (flags["box_airborne"] & lifted) | flags["crossed_barrier"]
  grab_lift = flags["grasped"] | (lifted & ~flags["box_on_table"])

  seg = lambda x: jax.ops.segment_max(x.astype(jnp.int32), attempt_id, num_segments=T + 1)
  grasped_w, launched_w, lifted_w = seg(flags["grasped"]), seg(launched), seg(grab_lift & lifted)
  xy = pos[:, :2]
  # travel of the box in the plane within each window: max distance from its position at the
  # window's start (the position before that step)
  window_start = jax.lax.cummax(jnp.where(starts, jnp.arange(T), 0))
  moved = jnp.linalg.norm(xy - box_pos[window_start, :2], axis=-1)
  moved_w = jax.ops.segment_max(moved, attempt_id, num_segments=T + 1)
  grab_w = (grasped_w > 0) & ((launched_w > 0) | (lifted_w > 0))
  punch_w = (grasped_w == 0) & (launched_w > 0)
  push_w = ~grab_w & ~punch_w & (moved_w > PUSH_DISTANCE)
  code_w = jnp.where(grab_w, 3, jnp.where(punch_w, 2, jnp.where(push_w, 1, 0)))

  success = flags["is_success"]
  any_success = success.any()
  first_success = jnp.where(any_success, jnp.argmax(success), -1)
  decisive = jnp.where(any_success, attempt_id[jnp.maximum(first_success, 0)], attempts)
  strategy = jnp.where(decisive > 0, code_w[decisive], 0)
  return {
      "return": reward.sum(),
      "success": success[-1],
      "first_success_step": first_success,
      "steps_left": jnp.where(any_success, T - 1 - first_success, 0),
      "attempts": attempts,
      "strategy": strategy,
      "box_peak_height": pos[:, 2].max() - box_rest_z,
      "crossed_barrier": flags["crossed_barrier"].any(),
      "fell_in_ditch": flags["in_ditch"].any(),
      "physics_fault": flags.get("physics_fault", jnp.zeros(T, bool)).any(),
  }
