"""Vmapped episodes of the current policy (exploration or deterministic), as one lax.scan."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from agents import normalizer
from agents.config import AgentConfig
from agents.replay import Episodes


@struct.dataclass
class RolloutStats:
  success: jax.Array  # (n,) success at the final step
  ret: jax.Array      # (n,) sum of rewards


def exploration_actions(key, u, noise_std, cfg: AgentConfig):
  """Policy + Gaussian noise (per-env std), clipped; a uniform random action with
  probability random_eps."""
  k_noise, k_rand, k_pick = jax.random.split(key, 3)
  u = u + noise_std[:, None] * cfg.max_u * jax.random.normal(k_noise, u.shape)
  u = jnp.clip(u, -cfg.max_u, cfg.max_u)
  random_u = jax.random.uniform(k_rand, u.shape, minval=-cfg.max_u, maxval=cfg.max_u)
  pick = jax.random.uniform(k_pick, u.shape[:1]) < cfg.random_eps
  return jnp.where(pick[:, None], random_u, u)


def noise_scales(key, n: int, cfg: AgentConfig):
  if cfg.noise_eps_range is None:
    return jnp.full((n,), cfg.noise_eps, jnp.float32)
  lo, hi = cfg.noise_eps_range
  return jax.random.uniform(key, (n,), minval=lo, maxval=hi)


def rollout(env, actor, actor_params, norm_o, norm_g, key, n: int, progress, explore: bool,
            cfg: AgentConfig, constrain=lambda x: x):
  """n whole episodes; returns (Episodes, RolloutStats). `constrain` places batch arrays
  (sharding over devices)."""
  k_reset, k_noise, k_steps = jax.random.split(key, 3)
  keys = constrain(jax.random.split(k_reset, n))
  state = constrain(jax.vmap(env.reset, in_axes=(0, None))(keys, progress))
  noise_std = constrain(noise_scales(k_noise, n, cfg))

  def policy(obs, k):
    o = normalizer.normalize(norm_o, obs["observation"], cfg.norm_clip)
    g = normalizer.normalize(norm_g, obs["desired_goal"], cfg.norm_clip)
    u = actor.apply(actor_params, o, g)
    return exploration_actions(k, u, noise_std, cfg) if explore else u

  def body(state, k):
    u = policy(state.obs, k)
    nxt = constrain(jax.vmap(env.step)(state, u))
    return nxt, (state.obs["observation"], state.obs["achieved_goal"], u, nxt.reward)

  final, (o, ag, u, r) = jax.lax.scan(body, state, jax.random.split(k_steps, env.episode_length))
  obs = jnp.concatenate([o, final.obs["observation"][None]], 0).swapaxes(0, 1)
  ags = jnp.concatenate([ag, final.obs["achieved_goal"][None]], 0).swapaxes(0, 1)
  episodes = constrain(Episodes(obs=obs, ag=ags, g=final.obs["desired_goal"],
                                u=u.swapaxes(0, 1)))
  stats = RolloutStats(success=final.info["is_success"].astype(jnp.float32), ret=r.sum(0))
  return episodes, stats
