"""Vmapped episodes of the current policy, as one unroll (agents/unroll.py): exploration
episodes and, in the same batch, episodes of the deterministic policy (so that one copy of the
env step serves both)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from agents.config import AgentConfig
from agents.policy import Policy
from agents.replay import Episodes
from agents.unroll import Steps, episode_summaries, reset, trajectory, unroll
from mjx_envs.behaviour import BEHAVIOURS
from mjx_envs.readout import INFO_KEYS


def strategy_sums(stats: RolloutStats) -> dict:
  """Over the episodes without a physics fault: share_S, the number whose strategy is S;
  success_S, the number that succeeded with S. Divided by the clean episodes they are the
  shares (success_S add up to the success rate)."""
  out = {}
  for code, name in enumerate(BEHAVIOURS):
    is_s = (stats.strategy == code).astype(jnp.float32)
    out[f"share_{name}"] = stats.clean_sum(is_s)
    out[f"success_{name}"] = stats.clean_sum(is_s * stats.success)
  return out


def _labels(env, steps: Steps, last_obs: dict, n_test: int):
  """Strategy codes of the test episodes, from their steps and final observation."""
  config = getattr(env, "config", None)
  if not (getattr(config, "has_object", False) and set(INFO_KEYS) <= set(steps.flags)):
    return jnp.full((n_test,), -1, jnp.int32)
  return episode_summaries(env, steps, last_obs)["strategy"].astype(jnp.int32)


@struct.dataclass
class RolloutStats:
  success: jax.Array  # (n,) success at the final step
  ret: jax.Array      # (n,) sum of rewards
  fault: jax.Array    # (n,) bool: a physics fault in the episode (kept out of the means)
  strategy: jax.Array  # (n,) int32: code of mjx_envs.behaviour.BEHAVIOURS (-1: no box)

  def clean_sum(self, x):
    """Sum of x over the episodes without a physics fault."""
    return jnp.where(~self.fault, x, 0.0).sum()

  def n_clean(self):
    """The number of episodes without a physics fault."""
    return (~self.fault).sum()

  def clean_mean(self, x):
    """Mean of x over the episodes without a physics fault (NaN if there are none: no
    measurement, never a flattering 0)."""
    n = self.n_clean()
    return jnp.where(n > 0, self.clean_sum(x) / jnp.maximum(n, 1), jnp.nan)


def exploration_actions(key, u, noise_std, random_eps, cfg: AgentConfig):
  """Policy + Gaussian noise (per-env std), clipped; a uniform random action with per-env
  probability random_eps. Where both are 0 the action is the policy's, unchanged."""
  k_noise, k_rand, k_pick = jax.random.split(key, 3)
  u = u + noise_std[:, None] * cfg.max_u * jax.random.normal(k_noise, u.shape)
  u = jnp.clip(u, -cfg.max_u, cfg.max_u)
  random_u = jax.random.uniform(k_rand, u.shape, minval=-cfg.max_u, maxval=cfg.max_u)
  pick = jax.random.uniform(k_pick, u.shape[:1]) < random_eps
  return jnp.where(pick[:, None], random_u, u)


def _per_env(key, n: int, fixed: float, spread: tuple[float, float] | None):
  """One exploration level per env: `fixed` for all, or each env's own draw from `spread`."""
  if spread is None:
    return jnp.full((n,), fixed, jnp.float32)
  return jax.random.uniform(key, (n,), minval=spread[0], maxval=spread[1])


def noise_scales(key, n: int, cfg: AgentConfig):
  return _per_env(key, n, cfg.noise_eps, cfg.noise_eps_range)


def random_action_rates(key, n: int, cfg: AgentConfig):
  return _per_env(key, n, cfg.random_eps, cfg.random_eps_range)


def rollout(env, policy: Policy, key, n_explore: int, n_test: int, progress, cfg: AgentConfig,
            constrain=lambda x: x, test_policy: Policy | None = None):
  """n_explore exploration episodes, then n_test of the deterministic policy (test_policy
  where given, else policy), as one batch. Returns (Episodes of the exploration episodes,
  their RolloutStats, the test RolloutStats). `constrain` places batch arrays (sharding over
  devices)."""
  n = n_explore + n_test
  k_reset, k_noise, k_steps = jax.random.split(key, 3)
  state = reset(env, k_reset, n, progress, constrain)
  explore = jnp.arange(n) < n_explore
  noise_std = constrain(jnp.where(explore, noise_scales(k_noise, n, cfg), 0.0))
  # its own key folded from the noise's, so runs without a range draw what they always drew
  random_eps = constrain(jnp.where(
      explore, random_action_rates(jax.random.fold_in(k_noise, 1), n, cfg), 0.0))

  def act(obs, k):
    u = policy.act(obs["observation"], obs["desired_goal"])
    if test_policy is not None:
      u = jnp.where(explore[:, None], u,
                    test_policy.act(obs["observation"], obs["desired_goal"]))
    return exploration_actions(k, u, noise_std, random_eps, cfg)

  final, steps = unroll(env, state, act, jax.random.split(k_steps, env.episode_length),
                        constrain)
  fault = final.info.get("physics_fault", jnp.zeros(n, bool))  # sticky within an episode
  tested = lambda x: x[:, n_explore:]  # (time, env, ...) -> the test episodes
  test_strategy = _labels(env, jax.tree.map(tested, steps),
                          jax.tree.map(lambda x: x[n_explore:], final.obs), n_test)
  strategy = jnp.concatenate([jnp.full((n_explore,), -1, jnp.int32), test_strategy])
  stats = RolloutStats(success=final.info["is_success"].astype(jnp.float32),
                       ret=steps.reward.sum(0), fault=fault, strategy=strategy)
  explore_stats = jax.tree.map(lambda x: x[:n_explore], stats)
  test_stats = jax.tree.map(lambda x: x[n_explore:], stats)
  explored = lambda x: x[:, :n_explore]  # (time, env, ...) -> the exploration episodes
  obs = explored(trajectory(steps.obs["observation"], final.obs["observation"]))
  ags = explored(trajectory(steps.obs["achieved_goal"], final.obs["achieved_goal"]))
  episodes = constrain(Episodes(obs=obs.swapaxes(0, 1), ag=ags.swapaxes(0, 1),
                                g=final.obs["desired_goal"][:n_explore],
                                u=explored(steps.action).swapaxes(0, 1)))
  return episodes, explore_stats, test_stats
