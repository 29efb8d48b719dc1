"""Any registered env as a brax env, for brax's trainers (PPO, SAC, ...) and tools.

  from brax.training.agents.ppo import train as ppo
  from mjx_envs.brax_env import BraxGoalEnv, wrap_for_training
  env = BraxGoalEnv(mjx_envs.make("reach", backend="native"))
  ppo.train(env, num_timesteps=..., episode_length=env.episode_length,
            wrap_env_fn=wrap_for_training, ...)

- Observation: one flat vector, observation then desired goal (observation_size + 3).
- `done` is always 0: the tasks never terminate, they only run out of time, which brax's
  EpisodeWrapper reports (done = 1 with info["truncation"] = 1 at episode_length). Passing our
  env's own done (steps >= T) through would make brax read the time limit as a termination.
- `metrics`: is_success and physics_fault of the step (as floats; EpisodeWrapper sums them
  over the episode).
- pipeline_state is our env's State (physics data, the goal dict, the info flags).

brax's AutoResetWrapper restores the first state of each env slot, so every episode of a slot
would have the same box and target; `wrap_for_training` uses `GoalAutoResetWrapper` instead,
which resets a finished slot from a fresh key carried in the state's info. Resets use
progress 0: the moving and expanding target tasks stay at their initial region here.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs import base as brax_base
from brax.envs.wrappers import training as brax_training

from mjx_envs.env import Env as TaskEnv

RESET_KEY = "goal_reset_key"  # info entry: the key of each slot's next reset


def flat_obs(obs: dict):
  """The policy input brax expects: observation then desired goal."""
  return jnp.concatenate([obs["observation"], obs["desired_goal"]], axis=-1)


def step_metrics(s) -> dict:
  return {"is_success": s.info["is_success"].astype(jnp.float32),
          "physics_fault": s.info["physics_fault"].astype(jnp.float32)}


class BraxGoalEnv(brax_base.Env):
  """One env of mjx_envs (any backend) behind brax's Env interface; pure reset/step."""

  def __init__(self, task: TaskEnv):
    self.task = task
    self.episode_length = task.episode_length
    self.dt = task.dt

  def _state(self, s, like: brax_base.State | None = None) -> brax_base.State:
    fields = dict(pipeline_state=s, obs=flat_obs(s.obs), reward=s.reward,
                  done=jnp.zeros_like(s.reward))
    if like is None:
      return brax_base.State(**fields, metrics=step_metrics(s))
    # keeps what wrappers added to info and metrics (EvalWrapper's metrics["reward"])
    return like.replace(**fields, metrics={**like.metrics, **step_metrics(s)})

  def reset(self, rng: jax.Array) -> brax_base.State:
    return self._state(self.task.reset(rng))

  def step(self, state: brax_base.State, action: jax.Array) -> brax_base.State:
    return self._state(self.task.step(state.pipeline_state, action), like=state)

  @property
  def observation_size(self) -> int:
    return self.task.observation_size + self.task.goal_size

  @property
  def action_size(self) -> int:
    return self.task.action_size

  @property
  def backend(self) -> str:
    return self.task.backend


class GoalAutoResetWrapper(brax_base.Wrapper):
  """brax's AutoResetWrapper, but a finished slot starts an episode with a new box and target,
  drawn from a per-slot key in info[RESET_KEY]. Wraps a batched env (one leading axis), as
  `wrap_for_training` builds it; the reset runs only on steps where some slot finished."""

  def reset(self, rng: jax.Array) -> brax_base.State:
    state = self.env.reset(rng)
    # a stream apart from the one the first reset used
    state.info[RESET_KEY] = jax.vmap(lambda k: jax.random.fold_in(k, 1))(rng)
    return state

  def step(self, state: brax_base.State, action: jax.Array) -> brax_base.State:
    info = dict(state.info)  # the caller's state stays as it was
    if "steps" in info:  # EpisodeWrapper's count restarts with the new episode
      info["steps"] = jnp.where(state.done, 0, info["steps"])
    state = self.env.step(state.replace(done=jnp.zeros_like(state.done), info=info), action)
    split = jax.vmap(jax.random.split)(state.info[RESET_KEY])
    next_keys, reset_keys = split[:, 0], split[:, 1]
    done = state.done.astype(bool)

    def restart(state):
      fresh = jax.vmap(self.env.unwrapped.reset)(reset_keys)

      def pick(new, old):
        return jnp.where(done.reshape(done.shape + (1,) * (old.ndim - 1)), new, old)
      return state.replace(pipeline_state=jax.tree.map(pick, fresh.pipeline_state,
                                                       state.pipeline_state),
                           obs=jax.tree.map(pick, fresh.obs, state.obs))

    state = jax.lax.cond(done.any(), restart, lambda s: s, state)
    return state.replace(info={**state.info, RESET_KEY: next_keys})


def wrap_for_training(env: brax_base.Env, episode_length: int = 1000, action_repeat: int = 1,
                      randomization_fn=None) -> brax_base.Wrapper:
  """brax.envs.training.wrap with GoalAutoResetWrapper: usable as `wrap_env_fn` of brax's
  trainers. Domain randomisation of a brax System does not apply to these envs."""
  if randomization_fn is not None:
    raise ValueError("randomization_fn needs a brax System; mjx_envs envs have none (change "
                     "scene settings with mjx_envs.make(name, **overrides) instead)")
  env = brax_training.VmapWrapper(env)
  env = brax_training.EpisodeWrapper(env, episode_length, action_repeat)
  return GoalAutoResetWrapper(env)


# The axis name of brax's trainers' pmap (ppo, sac, apg): their pmapped outputs and these
# arrays meet in one jitted program, which needs one mesh.
BRAX_PMAP_AXIS = "i"


def _device_put_replicated(tree, devices):
  """A copy of `tree` on each of `devices` along a new leading axis, from public APIs."""
  mesh = jax.sharding.Mesh(np.asarray(devices), (BRAX_PMAP_AXIS,))
  sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec(BRAX_PMAP_AXIS))

  def put(x):
    x = jnp.asarray(x)
    return jax.device_put(jnp.broadcast_to(x, (len(devices),) + x.shape), sharding)
  return jax.tree.map(put, tree)


def patch_jax_for_brax_training() -> None:
  """brax 0.14's trainers call jax.device_put_replicated, which JAX 0.10 removed (brax issue
  671); this puts an equivalent back. Call it before brax.training's train functions."""
  try:
    jax.device_put_replicated
  except AttributeError:
    jax.device_put_replicated = _device_put_replicated
