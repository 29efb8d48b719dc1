"""The one unroll of a batch of episodes, in the manner of brax's training/acting.py
generate_unroll: a batch reset, then a lax.scan of act -> env.step that keeps each step's
transition (time-major). The training rollout (agents/rollout.py) and the eval sweep
(evaluation/sweep.py) both run their episodes through it and label them with
`episode_summaries`."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from mjx_envs.behaviour import episode_summary
from mjx_envs.readout import INFO_KEYS


@struct.dataclass
class Steps:
  """The transitions of an unroll, each leaf (T, n, ...)."""
  obs: dict          # the observation dict each action was chosen from
  action: jax.Array
  reward: jax.Array  # the reward of the step
  flags: dict        # the env's per-step flags (INFO_KEYS it has) after the step


def reset(env, key, n: int, progress, constrain=lambda x: x):
  """n new episodes of env from key, their targets from the region at global env step
  `progress`; `constrain` places the batch arrays (sharding over devices)."""
  keys = constrain(jax.random.split(key, n))
  return constrain(jax.vmap(env.reset, in_axes=(0, None))(keys, progress))


def unroll(env, state, act, xs=None, constrain=lambda x: x):
  """(final state, Steps) of one episode of the batch `state`: act(obs, x) -> actions (n,
  action_size), with obs the state's observation dict and x the step's slice of xs (per-step
  keys, say) or None."""

  def body(state, x):
    u = act(state.obs, x)
    nxt = constrain(jax.vmap(env.step)(state, u))
    flags = {k: nxt.info[k] for k in INFO_KEYS if k in nxt.info}
    return nxt, Steps(obs=state.obs, action=u, reward=nxt.reward, flags=flags)

  return jax.lax.scan(body, state, xs, length=env.episode_length)


def trajectory(per_step, last):
  """(T + 1, n, ...): a quantity of the states each action was chosen from, then of the
  final state."""
  return jnp.concatenate([per_step, last[None]], 0)


def box_path(steps: Steps, last_obs: dict):
  """(n, T + 1, 3): each episode's box position (its achieved goal), from the reset on."""
  return trajectory(steps.obs["achieved_goal"], last_obs["achieved_goal"]).swapaxes(0, 1)


def episode_summaries(env, steps: Steps, last_obs: dict) -> dict:
  """mjx_envs.behaviour.episode_summary of each episode of the unroll, as (n,) columns;
  last_obs: the final state's observation dict."""
  rest_z = float(env.scene.box_rest_z)
  swap = lambda x: x.swapaxes(0, 1)
  return jax.vmap(lambda f, b, r: episode_summary(f, b, r, rest_z))(
      jax.tree.map(swap, steps.flags), box_path(steps, last_obs), swap(steps.reward))
