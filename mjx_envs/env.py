"""The goal-conditioned Fetch env of every task: pure reset/step over a physics backend."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from mjx_envs import readout, reward, sampling
from mjx_envs.backends import make_physics, resolve_backend
from mjx_envs.config import TaskConfig
from mjx_envs.scene import GRIPPER_QUAT, build_scene


@struct.dataclass
class State:
  """One env's state (leading batch axes under vmap)."""
  data: Any      # physics state of the backend (mjx.Data or NativeData)
  obs: dict      # observation, achieved_goal, desired_goal
  reward: jax.Array
  done: jax.Array
  info: dict     # per-step flags: is_success, grasped, touching, box_on_table, ...,
                 # physics_fault (sticky within the episode)
  steps: jax.Array  # env steps taken in this episode (int32)
  fault_step: jax.Array = -1  # step at which fault injection poisons the physics (-1: never)


# fold_in tag of the reset key's stream for fault injection (the box and target streams stay
# as they are, so injection changes nothing else about an episode)
FAULT_STREAM = 0xFA17


class Env:
  """A task of the registry on one backend. Static Python object; its methods are pure."""

  goal_size = 3
  action_size = 4

  def __init__(self, name: str, config: TaskConfig, backend: str = "auto",
               native_threads: int = 0, max_envs: int = 0):
    self.name = name
    self.config = config
    self.backend = resolve_backend(backend, max_envs)
    self.scene = build_scene(config)
    self.mj_model = self.scene.mj_model
    self.episode_length = config.episode_length
    self.dt = config.dt
    self.physics = make_physics(self.backend, self.mj_model, config.n_substeps, GRIPPER_QUAT,
                                native_threads, max_envs=max_envs)
    self.observation_size = {True: 19 if config.drop_box_rotation else 25,
                             False: 10}[config.has_object]
    self._ws_low = jnp.asarray(config.workspace_low, jnp.float32)
    self._ws_high = jnp.asarray(config.workspace_high, jnp.float32)
    self._init_qpos = jnp.asarray(self.scene.init_qpos, jnp.float32)
    self._init_grip = jnp.asarray(self.scene.init_grip_pos, jnp.float32)
    self._ctrl_low, self._ctrl_high = self.scene.finger_ctrl_range

  def __repr__(self):
    return f"Env({self.name!r}, backend={self.backend!r})"

  # The reward HER also calls ------------------------------------------------------------------

  def compute_reward(self, achieved_goal, desired_goal):
    """-1 where |achieved - desired| > distance_threshold, else 0; vectorised."""
    return reward.sparse_reward(achieved_goal, desired_goal, self.config.distance_threshold)

  # Pure API -----------------------------------------------------------------------------------

  def reset(self, key, progress=0.0) -> State:
    """A new episode: box and target sampled from `key`; `progress` = global env steps."""
    k_box, k_goal = jax.random.split(key)
    box_xy = sampling.sample_box_xy(k_box, self.config, self.scene) \
        if self.config.has_object else None
    goal = sampling.sample_target(k_goal, self.config, self.scene, progress)
    return self._start(box_xy, goal, self._draw_fault_step(key))

  def reset_to(self, box_xy, goal) -> State:
    """A new episode with the box resting at `box_xy` (world frame; ignored without a box)
    and the target at `goal` (3,): scripted episodes and replays of recorded ones."""
    box_xy = jnp.asarray(box_xy, jnp.float32) if self.config.has_object else None
    return self._start(box_xy, jnp.asarray(goal, jnp.float32), jnp.full((), -1, jnp.int32))

  def _start(self, box_xy, goal, fault_step) -> State:
    qpos = self._init_qpos
    if box_xy is not None:
      adr = self.scene.box_qpos_adr
      box = jnp.concatenate([box_xy, jnp.array([self.scene.box_rest_z, 1.0, 0.0, 0.0, 0.0])])
      qpos = qpos.at[adr:adr + 7].set(box)
    ctrl = jnp.zeros(self.mj_model.nu, jnp.float32)
    data = self.physics.reset(qpos, self._init_grip, ctrl)
    return self._state(data, goal, jnp.zeros((), jnp.int32), fault_step=fault_step)

  # Layout of what the env returns, by name ---------------------------------------------------

  @property
  def observation_layout(self) -> dict[str, slice]:
    """Where each named part of the observation vector lies (readout.observation's order)."""
    return readout.observation_layout(self.config.has_object, self.config.drop_box_rotation)

  @property
  def info_keys(self) -> tuple[str, ...]:
    """The names of the per-step flags in State.info."""
    return readout.INFO_KEYS

  def qpos_qvel(self, data):
    """(qpos, qvel) of one env's physics state, as float arrays (float64 on native)."""
    return self.physics.qpos_qvel(data)

  def _draw_fault_step(self, key):
    """With probability fault_injection_prob, a uniform step of the episode, else -1."""
    p = self.config.fault_injection_prob
    if p <= 0:
      return jnp.full((), -1, jnp.int32)
    k_pick, k_step = jax.random.split(jax.random.fold_in(key, FAULT_STREAM))
    step = jax.random.randint(k_step, (), 0, self.episode_length)
    return jnp.where(jax.random.uniform(k_pick) < p, step, -1).astype(jnp.int32)

  def step(self, state: State, action) -> State:
    """Apply action (4,) in [-1, 1] for dt seconds."""
    action = jnp.asarray(action)
    if action.shape != (self.action_size,):
      raise ValueError(
          f"{self.name}: action must have shape ({self.action_size},) per env (vmap over envs "
          f"for a batch), got {action.shape}")
    # a non-finite action never reaches the physics: it is zeroed and faults the episode
    action = action.astype(jnp.float32)
    bad_action = ~jnp.isfinite(action).all()
    action = jnp.clip(jnp.where(jnp.isfinite(action), action, 0.0), -1.0, 1.0)
    r = readout.read(self.physics.sensordata(state.data), self.scene)
    mocap = jnp.clip(r.grip_pos + self.config.max_grip_delta * action[:3], self._ws_low,
                     self._ws_high)
    if self.config.block_gripper:
      ctrl = jnp.zeros(self.mj_model.nu, jnp.float32)
    else:  # as Fetch: position target = current finger position + action[3]
      ctrl = jnp.clip(r.finger_qpos + action[3], self._ctrl_low, self._ctrl_high)
    data = state.data
    if self.config.fault_injection_prob > 0:
      data = self.physics.poison(data, state.steps == state.fault_step)
    data = self.physics.step(data, ctrl, mocap)
    return self._state(data, state.obs["desired_goal"], state.steps + 1,
                       prior_fault=state.info["physics_fault"] | bad_action,
                       fault_step=state.fault_step)

  def _state(self, data, goal, steps, prior_fault=False, fault_step=-1) -> State:
    """The State of physics `data`. A physics fault (the backend's, or a non-finite
    observation or achieved goal, or `prior_fault`) zeroes the observation and achieved goal, gives
    reward -1 and clears every flag but physics_fault: a blown-up env is never a success."""
    cfg = self.config
    r = readout.read(self.physics.sensordata(data), self.scene)
    achieved = readout.achieved_goal(r, cfg.has_object)
    observation = readout.observation(r, self.dt, cfg.has_object, cfg.drop_box_rotation)
    rew = self.compute_reward(achieved, goal)
    fault = (jnp.asarray(prior_fault) | self.physics.fault(data)
             | ~jnp.isfinite(observation).all() | ~jnp.isfinite(achieved).all())
    clean = lambda x: jnp.where(fault, jnp.zeros_like(x), x)
    obs = {"observation": clean(observation), "achieved_goal": clean(achieved),
           "desired_goal": goal}
    rew = jnp.where(fault, -1.0, rew)
    info = {k: v & ~fault for k, v in readout.info_flags(r, self.scene, rew == 0.0).items()}
    info["physics_fault"] = fault  # readout.INFO_KEYS lists them all
    return State(data=data, obs=obs, reward=rew, done=steps >= self.episode_length, info=info,
                 steps=steps, fault_step=jnp.asarray(fault_step, jnp.int32))
