"""Scripted gripper episodes with known outcomes: the reference behaviours of the label tests
and of `bench/backend_agreement.py` (one env, or a vmapped batch where said). Stepped from
Python, one env step per call: for tests and benches, not for training."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

import mjx_envs
from mjx_envs import behaviour


@functools.lru_cache(maxsize=None)
def native_env(name: str, **overrides) -> mjx_envs.Env:
  return mjx_envs.make(name, backend="native", **overrides)


@functools.lru_cache(maxsize=None)
def _jitted(env):
  return jax.jit(env.reset), jax.jit(env.step)


def _reset_with_box(env, key, box_xy):
  goal = env.reset(key).obs["desired_goal"]
  return env.reset_to(jnp.asarray(box_xy, jnp.float32), goal)


@functools.lru_cache(maxsize=None)
def _jitted_reset_with_box(env):
  return jax.jit(lambda key, box_xy: _reset_with_box(env, key, box_xy))


def reset_with_box(env, key, box_xy):
  """An episode of `key`'s target with the box resting at box_xy."""
  return _jitted_reset_with_box(env)(key, jnp.asarray(box_xy, jnp.float32))


def goto_action(grip, target, finger=0.0, gain=1.0):
  """Action moving the grip toward target (clipped to the 5 cm per step the env allows); grip,
  target (..., 3) and finger (...) may carry a batch axis."""
  delta = np.clip(gain * (np.asarray(target) - np.asarray(grip)) / 0.05, -1, 1)
  finger = np.broadcast_to(np.asarray(finger, delta.dtype), delta.shape[:-1])
  return np.concatenate([delta, finger[..., None]], -1).astype(np.float32)


def run_script(env, state, targets, finger=-1.0):
  """Step toward each target of the list in turn (one env step each), the fingers driven by
  the one action `finger`; returns the states."""
  return run_script_fingers(env, state, [(target, finger) for target in targets])


def box_positions(states):
  """(T + 1, 3), or (B, T + 1, 3) for a vmapped batch."""
  return np.stack([np.asarray(s.obs["achieved_goal"]) for s in states], -2)


def grip_positions(states):
  return np.stack([np.asarray(s.obs["observation"][..., :3]) for s in states], -2)


def run_script_fingers(env, state, plan):
  """plan: list of (target, finger action); one env step each. Returns the states."""
  _, step = _jitted(env)
  states = [state]
  for target, finger in plan:
    grip = np.asarray(state.obs["observation"][:3])
    state = step(state, jnp.asarray(goto_action(grip, target, finger)))
    states.append(state)
  return states


def episode_records(states):
  """(flags (T,) each, box positions (T + 1, 3), rewards (T,)) of a list of states; with a
  leading batch axis B for a vmapped batch."""
  after = states[1:]
  flags = {k: np.stack([np.asarray(s.info[k], bool) for s in after], -1) for k in after[0].info}
  reward = np.stack([np.asarray(s.reward, np.float32) for s in after], -1)
  return flags, box_positions(states), reward


def reset_batch_with_box(env, keys, box_xy):
  """reset_with_box for a vmapped batch (one key per env, the same box place)."""
  return jax.jit(jax.vmap(lambda k: _reset_with_box(env, k, box_xy)))(keys)


def pad_plan(plan, n_steps):
  """The plan held at its last (target, finger) up to n_steps, so that plans of different
  lengths share one vmapped batch."""
  return list(plan) + [plan[-1]] * (n_steps - len(plan))


def run_plans(env, state, plans):
  """A vmapped batch: env i follows plans[i] (all of one length). Returns the states."""
  step = jax.jit(jax.vmap(env.step))
  targets = np.array([[t for t, _ in p] for p in plans], np.float32)  # (B, T, 3)
  fingers = np.array([[f for _, f in p] for p in plans], np.float32)  # (B, T)
  states = [state]
  for t in range(targets.shape[1]):
    grip = np.asarray(state.obs["observation"][:, :3])
    state = step(state, jnp.asarray(goto_action(grip, targets[:, t], fingers[:, t])))
    states.append(state)
  return states


def batch_summaries(env, plans, box_xy):
  """behaviour.episode_summary of each env of one vmapped batch, env i following plans[i]
  (padded to the longest) from the box resting at box_xy; arrays over the batch, plus the box's
  final x."""
  n_steps = max(len(p) for p in plans)
  keys = jax.random.split(jax.random.PRNGKey(0), len(plans))
  state = reset_batch_with_box(env, keys, box_xy)
  states = run_plans(env, state, [pad_plan(p, n_steps) for p in plans])
  flags, box_pos, reward = episode_records(states)
  s = jax.vmap(behaviour.episode_summary, in_axes=(0, 0, 0, None))(
      flags, box_pos, reward, env.scene.box_rest_z)
  return {**{k: np.asarray(v) for k, v in s.items()}, "box_final_x": box_pos[:, -1, 0]}


# Scripted episodes of the wall scene, box at x = 0.10: (grip target, finger action) per step.
def grab_plan(box_rest_z):
  """Grasp, lift, carry over the wall and let go: a grab."""
  z = box_rest_z
  return ([((0.10, 0, 0.50), 1.0)] * 4 + [((0.10, 0, z + 0.005), 1.0)] * 4
          + [((0.10, 0, z + 0.005), -1.0)] * 3 + [((0.10, 0, 0.60), -1.0)] * 5
          + [((0.20, 0, 0.65), -1.0)] * 2 + [((0.20, 0, 0.65), 1.0)] * 6)


def punch_plan(press_x=0.08, press_y=0.0):
  """Press the soft box (centre x = 0.10) down with closed fingers at (press_x, press_y) and
  pull away: pressed 2 cm on the robot's side of its centre, it springs over the wall (pressed
  at its centre, it stays on the table)."""
  x, y = press_x, press_y
  return ([((x, y, 0.50), -1.0)] * 4 + [((x, y, 0.40), -1.0)] * 4
          + [((x, y, 0.70), -1.0)] * 14)


def push_plan(box_rest_z):
  """Down beside the box (at x = 0.03), then slowly along +x: a push."""
  z = box_rest_z
  return ([((0.03, 0, 0.50), -1.0)] * 2 + [((0.03, 0, z), -1.0)] * 3
          + [((0.03 + 0.012 * i, 0, z), -1.0) for i in range(1, 12)])


def approach_and_push(reset, step, keys, n_steps):
  """Over the box, down beside it, then a slow push along +x, for a vmapped batch: the states
  (n_steps + 1) and the actions, which depend on the observations."""
  state = reset(keys)
  states, actions = [state], []
  for t in range(n_steps):
    obs = np.asarray(state.obs["observation"])
    grip, box = obs[:, :3], obs[:, 3:6]
    aim = box + np.array([-0.06, 0.0, 0.06 if t < 5 else 0.0])
    gain = 1.0
    if t >= 8:  # a slow push: fast impacts on the soft box are chaotic in every backend
      aim, gain = box + np.array([0.05, 0.0, 0.0]), 0.3
    a = np.stack([goto_action(g, p, finger=-1.0, gain=gain) for g, p in zip(grip, aim)])
    actions.append(a)
    state = step(state, jnp.asarray(a))
    states.append(state)
  return states, actions


# A scripted pick and place for a vmapped batch of the Fetch tasks with a box: the task's
# ceiling under the physics (what a policy that grasps every time reaches).
PICK_ABOVE, PICK_DOWN, PICK_CLOSE, PICK_CARRY = range(4)


def pick_and_place_actions(obs, goal, phase, closed_for, gain=1.0, lift=0.03, close_steps=3):
  """One step of the scripted pick and place: above the box with open fingers, down, close for
  close_steps, then carry lift above the target and down onto it. obs (B, 25), goal (B, 3),
  phase and closed_for (B,) ints, updated in place; returns the actions (B, 4)."""
  grip, box = obs[:, :3], obs[:, 3:6]
  above_box = box + np.array([0.0, 0.0, 0.05])
  phase[(phase == PICK_ABOVE) & (np.linalg.norm(grip - above_box, axis=1) < 0.01)] = PICK_DOWN
  phase[(phase == PICK_DOWN) & (np.linalg.norm(grip - box, axis=1) < 0.008)] = PICK_CLOSE
  closed_for[phase == PICK_CLOSE] += 1
  phase[(phase == PICK_CLOSE) & (closed_for > close_steps)] = PICK_CARRY
  carry_z = np.maximum(goal[:, 2], box[:, 2]) + lift
  over_goal = np.linalg.norm(grip[:, :2] - goal[:, :2], axis=1) < 0.01
  carry = np.where(over_goal[:, None], goal + np.array([0.0, 0.0, 0.01]),
                   np.concatenate([goal[:, :2], carry_z[:, None]], 1))
  target = np.select([(phase == PICK_ABOVE)[:, None], (phase == PICK_CARRY)[:, None]],
                     [above_box, carry], box)
  finger = np.where((phase == PICK_ABOVE) | (phase == PICK_DOWN), 1.0, -1.0)
  carry_gain = np.where(phase == PICK_CARRY, gain, 1.0)
  return goto_action(grip, target, finger, gain=carry_gain[:, None])


def scripted_pick_and_place(env, keys, gain=1.0, lift=0.03):
  """Episodes of the scripted pick and place, one per key (vmapped): per episode the final
  step's success, whether the box was ever grasped, and the goal (B, 3)."""
  reset, step = jax.jit(jax.vmap(env.reset)), jax.jit(jax.vmap(env.step))
  state = reset(keys)
  goal = np.asarray(state.obs["desired_goal"])
  phase = np.zeros(len(keys), int)
  closed_for = np.zeros(len(keys), int)
  grasped = np.zeros(len(keys), bool)
  for _ in range(env.episode_length):
    obs = np.asarray(state.obs["observation"])
    action = pick_and_place_actions(obs, goal, phase, closed_for, gain, lift)
    state = step(state, jnp.asarray(action))
    grasped |= np.asarray(state.info["grasped"], bool)
  return {"success": np.asarray(state.info["is_success"], bool), "grasped": grasped,
          "goal": goal}
