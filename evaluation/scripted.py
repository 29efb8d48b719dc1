"""Scripted gripper episodes with known outcomes: the reference behaviours of the label tests
and of `bench/backend_agreement.py` (one env, or a vmapped batch where said)."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

import mjx_envs


@functools.lru_cache(maxsize=None)
def native_env(name: str, **overrides) -> mjx_envs.Env:
  return mjx_envs.make(name, backend="native", **overrides)


@functools.lru_cache(maxsize=None)
def _jitted(env):
  return jax.jit(env.reset), jax.jit(env.step)


def reset_with_box(env, key, box_xy):
  """Reset, then put the box at box_xy (resting) by rebuilding the physics state."""
  reset, _ = _jitted(env)
  state = reset(key)
  adr = env.scene.box_qpos_adr
  qpos = jnp.asarray(env.scene.init_qpos, jnp.float32).at[adr:adr + 7].set(
      jnp.array([box_xy[0], box_xy[1], env.scene.box_rest_z, 1, 0, 0, 0], jnp.float32))
  data = env.physics.reset(qpos, jnp.asarray(env.scene.init_grip_pos, jnp.float32),
                           jnp.zeros(env.mj_model.nu, jnp.float32))
  return env._state(data, state.obs["desired_goal"], state.steps)


def goto_action(grip, target, finger=0.0, gain=1.0):
  """Action moving the grip toward target (clipped to the 5 cm per step the env allows)."""
  delta = np.clip(gain * (np.asarray(target) - np.asarray(grip)) / 0.05, -1, 1)
  return np.concatenate([delta, [finger]]).astype(np.float32)


def run_script(env, state, targets, finger=-1.0):
  """Step toward each target of the list in turn (one env step each); returns the states."""
  _, step = _jitted(env)
  states = [state]
  for target in targets:
    grip = np.asarray(state.obs["observation"][:3])
    state = step(state, jnp.asarray(goto_action(grip, target, finger)))
    states.append(state)
  return states


def box_positions(states):
  return np.array([np.asarray(s.obs["achieved_goal"]) for s in states])


def grip_positions(states):
  return np.array([np.asarray(s.obs["observation"][:3]) for s in states])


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
  """(flags (T,) each, box positions (T + 1, 3), rewards (T,)) of a list of states."""
  after = states[1:]
  flags = {k: np.array([bool(s.info[k]) for s in after]) for k in after[0].info}
  return flags, box_positions(states), np.array([float(s.reward) for s in after])


# Scripted episodes of the wall scene, box at x = 0.10: (grip target, finger action) per step.
def grab_plan(box_rest_z):
  """Grasp, lift, carry over the wall and let go: a grab."""
  z = box_rest_z
  return ([((0.10, 0, 0.50), 1.0)] * 4 + [((0.10, 0, z + 0.005), 1.0)] * 4
          + [((0.10, 0, z + 0.005), -1.0)] * 3 + [((0.10, 0, 0.60), -1.0)] * 5
          + [((0.20, 0, 0.65), -1.0)] * 2 + [((0.20, 0, 0.65), 1.0)] * 6)


def punch_plan(press_x=0.10):
  """Press the soft box down with closed fingers at x = press_x and pull away: it springs over
  the wall."""
  return ([((press_x, 0, 0.50), -1.0)] * 4 + [((press_x, 0, 0.40), -1.0)] * 4
          + [((press_x, 0, 0.70), -1.0)] * 14)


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
