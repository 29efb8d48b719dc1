"""brax's PPO on one of our envs through mjx_envs/brax_env.py, against our DDPG + HER.

  python bench/brax_ppo.py --env reach --steps 1000000 --json

Trains brax's own PPO (brax.training.agents.ppo) on the env's brax view, and at each of its
evaluations measures the deterministic policy the way train.py measures its test episodes:
success at an episode's final step, over --test-episodes fresh episodes. Prints the curve
(env steps, wall seconds, success) and the env steps per second of the whole run.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import mjx_envs  # noqa: E402
from mjx_envs.brax_env import (BraxGoalEnv, flat_obs, patch_jax_for_brax_training,  # noqa: E402
                               wrap_for_training)


@dataclasses.dataclass
class Args:
  env: str = "reach"
  """Env name."""
  backend: str = "native"
  """Physics backend."""
  steps: int = 1_000_000
  """Env steps of PPO training."""
  num_envs: int = 64
  """PPO's parallel envs."""
  num_evals: int = 10
  """Evaluations over the run (each one point of the curve)."""
  test_episodes: int = 100
  """Episodes per evaluation (success at the final step)."""
  hidden: tuple[int, ...] = (256, 256, 256)
  """Hidden layer widths of PPO's policy and value networks."""
  seed: int = 0
  json: bool = False
  """Print one JSON object."""


def final_step_success(env, policy, key, n: int) -> float:
  """Share of n episodes of the deterministic policy that end at the goal."""
  state = jax.vmap(env.reset)(jax.random.split(key, n))

  def body(s, k):
    action, _ = policy(flat_obs(s.obs), k)
    return jax.vmap(env.step)(s, action), None

  final, _ = jax.lax.scan(body, state, jax.random.split(key, env.episode_length))
  return final.info["is_success"].mean()


def main(args: Args) -> dict:
  if not args.hidden or min(args.hidden) < 1:
    raise SystemExit(f"brax_ppo.py: --hidden must be one or more layer widths >= 1, got "
                     f"{args.hidden}")
  from brax.training.agents.ppo import networks as ppo_networks
  from brax.training.agents.ppo import train as ppo
  patch_jax_for_brax_training()
  env = mjx_envs.make(args.env, backend=args.backend, max_envs=max(args.num_envs,
                                                                  args.test_episodes))
  curve, t0, compiled = [], time.perf_counter(), {}

  def policy_params_fn(n, make_policy, params):  # brax calls it at each of its evaluations
    if "fn" not in compiled:  # the policy's weights are traced, its builder is fixed
      compiled["fn"] = jax.jit(lambda p, key: final_step_success(
          env, make_policy(p, deterministic=True), key, args.test_episodes))
    ok = float(compiled["fn"](params, jax.random.PRNGKey(len(curve))))
    curve.append({"env_steps": int(n), "wall_s": round(time.perf_counter() - t0, 1),
                  "success": round(ok, 4)})
    print(f"  {n:,} steps  success {ok:.3f}", file=sys.stderr)

  _, params, metrics = ppo.train(
      BraxGoalEnv(env), num_timesteps=args.steps, episode_length=env.episode_length,
      wrap_env_fn=wrap_for_training, num_envs=args.num_envs, batch_size=args.num_envs,
      num_minibatches=8, unroll_length=10, num_updates_per_batch=4, num_evals=args.num_evals,
      num_eval_envs=args.num_envs, normalize_observations=True, seed=args.seed,
      learning_rate=3e-4, entropy_cost=1e-2, discounting=0.98,
      network_factory=functools.partial(ppo_networks.make_ppo_networks,
                                        policy_hidden_layer_sizes=args.hidden,
                                        value_hidden_layer_sizes=args.hidden),
      policy_params_fn=policy_params_fn)
  wall = time.perf_counter() - t0
  return {"env": args.env, "backend": env.backend, "device": jax.devices()[0].device_kind,
          "steps": args.steps, "wall_s": round(wall, 1),
          "env_steps_per_s": round(args.steps / wall, 1), "curve": curve,
          "brax_metrics": {k: float(v) for k, v in metrics.items()},  # brax's last evaluation
          "params_finite": all(bool(jnp.isfinite(x).all()) for x in jax.tree.leaves(params))}


if __name__ == "__main__":
  args = tyro.cli(Args)
  print(json.dumps(main(args), indent=None if args.json else 1))
