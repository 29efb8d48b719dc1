"""Any registered env for gymnasium users: a vector env over one jitted batch, and a single-env
goal-conditioned view (Stable-Baselines3's HerReplayBuffer, gymnasium's and SB3's check_env).

  envs = VectorGoalEnv("push", num_envs=64, backend="native")
  obs, info = envs.reset(seed=0)          # obs: dict of (64, n) float32 arrays
  obs, reward, terminated, truncated, info = envs.step(actions)   # actions (64, 4)
  env = GoalEnv("push", backend="native") # one env: gymnasium.Env with compute_reward

- Observations: Dict(observation, achieved_goal, desired_goal) of float32 Boxes.
- The reward is the env's own (mjx_envs/reward.py); `compute_reward(achieved_goal,
  desired_goal, info)` calls that same function, vectorised over leading axes.
- Episodes are never terminated; they are truncated at the env's episode_length, and at the
  step where the physics faults (info["physics_fault"]; the rest of such an episode would be
  zeroed observations at reward -1), so that it is reset at once.
- info: the env's per-step flags (is_success, grasped, touching, ..., physics_fault).
- Resets pass the env steps taken so far as `progress`, so the moving and expanding target
  tasks move as in train.py.
"""

from __future__ import annotations

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

import mjx_envs
from mjx_envs.env import Env as TaskEnv

OBS_KEYS = ("observation", "achieved_goal", "desired_goal")


def _task(env: TaskEnv | str, make_kwargs: dict) -> TaskEnv:
  if isinstance(env, str):
    return mjx_envs.make(env, **make_kwargs)
  if make_kwargs:
    raise ValueError("make() arguments go with an env name, not with a made env")
  return env


def goal_space(task: TaskEnv) -> spaces.Dict:
  box = lambda n: spaces.Box(-np.inf, np.inf, (n,), np.float32)
  return spaces.Dict({"observation": box(task.observation_size),
                      "achieved_goal": box(task.goal_size),
                      "desired_goal": box(task.goal_size)})


def action_space(task: TaskEnv) -> spaces.Box:
  return spaces.Box(-1.0, 1.0, (task.action_size,), np.float32)


def _host_view(state):
  """What gymnasium sees of a State (one transfer): obs, reward, truncated, info flags."""
  return {"obs": {k: state.obs[k] for k in OBS_KEYS}, "reward": state.reward,
          "truncated": state.done | state.info["physics_fault"], "info": state.info}


class _Jitted:
  """The env's compiled functions, shared by the views below; `batched` vmaps them."""

  def __init__(self, task: TaskEnv, batched: bool):
    reset, step = task.reset, task.step
    if batched:
      reset, step = jax.vmap(reset, in_axes=(0, None)), jax.vmap(step)
    self.reset = jax.jit(lambda keys, progress: self._out(reset(keys, progress)))
    self.step = jax.jit(lambda state, action: self._out(step(state, action)))
    self.reward = jax.jit(task.compute_reward)

  @staticmethod
  def _out(state):
    return state, _host_view(state)


def compute_reward(jitted: _Jitted, achieved_goal, desired_goal) -> np.ndarray:
  """The env's reward of goals (..., 3): float32 in, as the env computes it."""
  ag = np.asarray(achieved_goal, np.float32)
  dg = np.asarray(desired_goal, np.float32)
  return np.asarray(jitted.reward(ag, dg))


class GoalEnv(gymnasium.Env):
  """One env as a goal-conditioned gymnasium.Env (the GoalEnv convention of
  gymnasium-robotics): compute_reward, compute_terminated and compute_truncated."""

  metadata = {"render_modes": []}

  def __init__(self, env: TaskEnv | str, **make_kwargs):
    self.task = _task(env, make_kwargs)
    self.observation_space = goal_space(self.task)
    self.action_space = action_space(self.task)
    self.episode_length = self.task.episode_length
    self._fn = _Jitted(self.task, batched=False)
    self._state = None
    self.env_steps = 0  # steps since construction: the reset's progress

  def reset(self, *, seed=None, options=None):
    super().reset(seed=seed)
    key = jax.random.PRNGKey(self.np_random.integers(2**31))
    self._state, view = self._fn.reset(key, float(self.env_steps))
    view = jax.device_get(view)
    return _copy_obs(view["obs"]), _flags(view["info"])

  def step(self, action):
    if self._state is None:
      raise RuntimeError("call reset() before step()")
    self._state, view = self._fn.step(self._state, np.asarray(action, np.float32))
    self.env_steps += 1
    view = jax.device_get(view)
    return (_copy_obs(view["obs"]), float(view["reward"]), False, bool(view["truncated"]),
            _flags(view["info"]))

  def compute_reward(self, achieved_goal, desired_goal, info=None) -> np.ndarray:
    """The env's reward of (batches of) goals; `info` is not needed."""
    return compute_reward(self._fn, achieved_goal, desired_goal)

  def compute_terminated(self, achieved_goal, desired_goal, info=None):
    """Never: the tasks have no terminal states."""
    return np.zeros(np.shape(achieved_goal)[:-1], bool)

  def compute_truncated(self, achieved_goal, desired_goal, info=None):
    """Never from the goals alone: the time limit is the env's step count."""
    return np.zeros(np.shape(achieved_goal)[:-1], bool)


def _copy_obs(obs: dict) -> dict:
  return {k: np.array(obs[k], np.float32) for k in OBS_KEYS}


def _flags(info: dict) -> dict:
  return {k: bool(v) for k, v in info.items()}


class VectorGoalEnv(gymnasium.vector.VectorEnv):
  """`num_envs` envs stepped as one jitted, vmapped batch.

  autoreset_mode (gymnasium 1.x semantics):
  - NEXT_STEP (default): the step after an env's episode ended resets it (its action is
    ignored) and returns the first observation of the new episode, reward 0, not terminated
    or truncated.
  - SAME_STEP: an env whose episode ends is reset in the same step; the returned observation
    is the new episode's, the last one of the ended episode is in info["final_obs"] (rows
    where info["_final_obs"]) and its flags in info["final_info"].
  info holds the env's flags as (num_envs,) bool arrays, each with its "_name" mask.
  """

  def __init__(self, env: TaskEnv | str, num_envs: int,
               autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP, **make_kwargs):
    self.task = _task(env, make_kwargs)
    self.num_envs = num_envs
    self.autoreset_mode = AutoresetMode(autoreset_mode)
    if self.autoreset_mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
      raise ValueError(f"autoreset_mode must be NEXT_STEP or SAME_STEP, got {autoreset_mode}")
    self.metadata = {"autoreset_mode": self.autoreset_mode, "render_modes": []}
    self.single_observation_space = goal_space(self.task)
    self.single_action_space = action_space(self.task)
    self.observation_space = batch_space(self.single_observation_space, num_envs)
    self.action_space = batch_space(self.single_action_space, num_envs)
    self.episode_length = self.task.episode_length
    self._fn = _Jitted(self.task, batched=True)
    self._select = jax.jit(lambda mask, new, old: jax.tree.map(
        lambda a, b: jnp.where(mask.reshape(mask.shape + (1,) * (b.ndim - 1)), a, b), new, old))
    self._state = None
    self._ended = np.zeros(num_envs, bool)  # envs whose episode ended at the last step
    self.env_steps = 0

  def _keys(self):
    key = jax.random.PRNGKey(self.np_random.integers(2**31))
    return jax.random.split(key, self.num_envs)

  def reset(self, *, seed=None, options=None):
    super().reset(seed=seed)
    self._state, view = self._fn.reset(self._keys(), float(self.env_steps))
    self._ended[:] = False
    obs, _, _, info = _unpack(view)
    return obs, info

  def _reset_where(self, mask: np.ndarray):
    """The state with the envs of `mask` reset, and its host view."""
    fresh, view = self._fn.reset(self._keys(), float(self.env_steps))
    if mask.all():
      return fresh, view
    state = self._select(jnp.asarray(mask), fresh, self._state)
    return state, _host_view(state)

  def step(self, actions):
    if self._state is None:
      raise RuntimeError("call reset() before step()")
    actions = np.asarray(actions, np.float32).reshape(self.num_envs, -1)
    if self.autoreset_mode == AutoresetMode.NEXT_STEP:
      return self._step_next(actions)
    return self._step_same(actions)

  def _step_next(self, actions):
    restart = self._ended.copy()
    if not restart.all():  # episodes end together unless physics faults, so mostly all or none
      self._state, view = self._fn.step(self._state, actions)
      self.env_steps += int(np.sum(~restart))
    if restart.any():
      self._state, view = self._reset_where(restart)
    obs, reward, truncated, info = _unpack(view)
    reward[restart] = 0.0
    truncated[restart] = False
    self._ended = truncated.copy()
    return obs, reward, np.zeros(self.num_envs, bool), truncated, info

  def _step_same(self, actions):
    self._state, view = self._fn.step(self._state, actions)
    self.env_steps += self.num_envs
    obs, reward, truncated, info = _unpack(view)
    if truncated.any():
      self._state, view = self._reset_where(truncated)
      final_obs, final_info = obs, info
      obs, _, _, info = _unpack(view)
      info.update({"final_obs": final_obs, "_final_obs": truncated.copy(),
                   "final_info": final_info, "_final_info": truncated.copy()})
    return obs, reward, np.zeros(self.num_envs, bool), truncated, info

  def compute_reward(self, achieved_goal, desired_goal, info=None) -> np.ndarray:
    """The env's reward of (batches of) goals, as GoalEnv.compute_reward."""
    return compute_reward(self._fn, achieved_goal, desired_goal)


def _unpack(view):
  """Host copies of a batch's view: obs, reward, truncated, info."""
  view = jax.device_get(view)
  return (_copy_obs(view["obs"]), np.array(view["reward"], np.float32),
          np.array(view["truncated"], bool), _batch_info(view["info"]))


def _batch_info(info: dict) -> dict:
  """Flags as gymnasium's vector infos: a bool array and an all-True "_name" mask each."""
  out = {}
  for k, v in info.items():
    out[k] = np.asarray(v, bool).copy()
    out["_" + k] = np.ones_like(out[k])
  return out
