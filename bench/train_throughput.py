"""Throughput of the training loop, phase by phase, for one env and training settings.

  python bench/train_throughput.py --env push --backend native --num-envs 32 --batch-size 256
  python bench/train_throughput.py --env wall --backend mjx --num-envs 2048 --batch-size 8192 --json

Each phase is its own jitted program, timed after a warm-up over about --seconds:
physics (vmapped env steps with random actions), collect (exploration rollout: physics +
policy), replay (insert + normalizer update + HER sampling of one cycle's batches),
update (n_batches gradient steps) and the whole cycle (end to end).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Annotated

import jax
import jax.numpy as jnp
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
import mjx_envs  # noqa: E402
from agents import replay  # noqa: E402
from agents.config import AgentConfig  # noqa: E402
from agents.rollout import rollout  # noqa: E402
from agents.training import DDPGHER  # noqa: E402
from env_throughput import rollout_fn  # noqa: E402
from mjx_envs.config import parse_overrides  # noqa: E402


@dataclasses.dataclass
class Args:
  env: str = "push"
  """Registered env name."""
  backend: str = "auto"
  """auto | mjx | native."""
  agent: Annotated[AgentConfig, tyro.conf.OmitArgPrefixes] = AgentConfig(num_test_envs=1)
  """The learner's settings (train.py's flags: --num-envs, --batch-size, --n-batches, ...)."""
  seconds: float = 5.0
  """Approximate measuring time per phase."""
  json: bool = False
  """Print one JSON object instead of a table."""
  env_set: tuple[str, ...] = ()
  """Env config overrides KEY=VALUE, as train.py's --env-set."""
  update_only: bool = False
  """Time only the gradient steps, on a replay of random episodes (no env program to compile):
  grad_steps_per_s, samples_per_s, compile_s (of the n_batches steps), peak memory, and the
  networks' matrix products as TFLOP/s and as a share of --peak-tflops."""
  peak_tflops: float | None = None
  """The device's dense float32 matrix rate in TFLOP/s that --update-only's share is of
  (default: PEAK_TFLOPS for a known GPU, e.g. an H100's TF32 rate; none on a CPU)."""


def matmul_macs_per_sample(agent: DDPGHER) -> int:
  """Multiply-adds of one gradient step's matrix products per sample (the yardstick)."""
  env, hidden = agent.env, tuple(agent.cfg.hidden)
  def mlp(n_in, n_out):
    widths = (n_in,) + hidden + (n_out,)
    return sum(a * b for a, b in zip(widths[:-1], widths[1:]))
  og = env.observation_size + env.goal_size
  actor, critic = mlp(og, env.action_size), mlp(og + env.action_size, 1)
  critics = 2 if agent.cfg.twin_critics else 1
  # target actor + target critics forward; critics forward and backward (3 passes); actor
  # forward; critic forward and backward to the action (2); actor backward (2)
  return actor + critics * critic + 3 * critics * critic + actor + 2 * critic + 2 * actor


def timed(fn, *args, seconds: float):
  """(compile s, seconds per call) of jit(fn)(*args), after one warm-up call."""
  t0 = time.perf_counter()
  compiled = jax.jit(fn).lower(*args).compile()
  compile_s = time.perf_counter() - t0
  jax.block_until_ready(compiled(*args))
  n, t0 = 0, time.perf_counter()
  while True:
    jax.block_until_ready(compiled(*args))
    n += 1
    if time.perf_counter() - t0 >= seconds:
      break
  return compile_s, (time.perf_counter() - t0) / n


def updates_fn(agent, n_batches: int):
  def updates(ts):
    ts, m = jax.lax.scan(agent.update, ts, jax.random.split(ts.key, n_batches))
    # everything the update writes, or XLA drops the actor's half as dead code
    return (ts.actor_params, ts.critic_params, ts.actor_opt, ts.critic_opt,
            m["critic_loss"].mean(), m["actor_loss"].mean())
  return updates


# Dense TF32 tensor-core rates (TFLOP/s) by device kind: XLA runs float32 matrix products on
# them by default on these GPUs.
PEAK_TFLOPS = {"NVIDIA H100 80GB HBM3": 494.7, "NVIDIA H200": 494.7}


def update_only(agent, ts, args: Args) -> dict:
  env, T = agent.env, agent.env.episode_length
  n = min(agent.capacity, max(args.agent.num_envs, args.agent.batch_size // T + 1))
  k = jax.random.split(jax.random.PRNGKey(2), 4)
  episodes = replay.Episodes(
      obs=jax.random.normal(k[0], (n, T + 1, env.observation_size)),
      ag=jax.random.normal(k[1], (n, T + 1, env.goal_size)),
      g=jax.random.normal(k[2], (n, env.goal_size)),
      u=jax.random.uniform(k[3], (n, T, env.action_size), minval=-1, maxval=1))
  ts = ts.replace(replay=replay.insert(ts.replay, episodes))
  compile_s, t_update = timed(updates_fn(agent, args.agent.n_batches), ts, seconds=args.seconds)
  stats = jax.devices()[0].memory_stats() or {}
  kind = jax.devices()[0].device_kind
  tflops = 2 * matmul_macs_per_sample(agent) * args.agent.batch_size * \
      args.agent.n_batches / t_update / 1e12
  peak = args.peak_tflops or PEAK_TFLOPS.get(kind)
  return {
      "env": args.env, "backend": env.backend, "device": kind,
      "matmul_tflops": round(tflops, 4),
      "flop_share": round(tflops / peak, 4) if peak else None,
      "num_envs": args.agent.num_envs, "batch_size": args.agent.batch_size,
      "n_batches": args.agent.n_batches,
      "compile_s": round(compile_s, 2), "collect_env_steps_per_s": None,
      "grad_steps_per_s": round(args.agent.n_batches / t_update, 1),
      "samples_per_s": round(args.agent.n_batches * args.agent.batch_size / t_update, 1),
      "end_to_end_env_steps_per_s": None, "peak_memory_bytes": stats.get("peak_bytes_in_use"),
  }


def report(args: Args, result: dict) -> dict:
  if args.json:
    print(json.dumps(result))
  else:
    for k, v in result.items():
      print(f"{k:<28} {v}")
  return result


def main(args: Args) -> dict:
  env = mjx_envs.make(args.env, backend=args.backend, max_envs=args.agent.num_envs + 1,
                      **parse_overrides(args.env_set))
  cfg = args.agent
  agent = DDPGHER(env, cfg)
  ts = agent.init(jax.random.PRNGKey(0))
  T = env.episode_length
  steps_per_cycle = args.agent.num_envs * T
  if args.update_only:
    return report(args, update_only(agent, ts, args))

  physics = rollout_fn(env, args.agent.num_envs, T)
  _, t_physics = timed(physics, jax.random.PRNGKey(1), seconds=args.seconds)

  def collect(ts):
    return rollout(env, agent.policy(ts), ts.key, args.agent.num_envs, 0, 0.0, cfg)[0]
  _, t_collect = timed(collect, ts, seconds=args.seconds)
  episodes = jax.jit(collect)(ts)

  def store_and_sample(ts, episodes):  # what a cycle does between rollout and updates
    keep = jnp.ones(args.agent.num_envs, bool)
    ts = agent.store_and_update_normalizers(ts, episodes, keep, ts.key)
    keys = jax.random.split(ts.key, args.agent.n_batches)
    batches = jax.vmap(lambda k: agent.sample(k, ts))(keys)
    return ts.replay.size, ts.norm_o.mean.sum(), ts.norm_g.mean.sum(), batches.r.sum()
  _, t_replay = timed(store_and_sample, ts, episodes, seconds=args.seconds)

  ts = ts.replace(replay=replay.insert(ts.replay, episodes))
  _, t_update = timed(updates_fn(agent, args.agent.n_batches), ts, seconds=args.seconds)

  def cycle(ts):  # all but the replay (returning it would add a copy of the buffer)
    ts, m = agent.cycle(ts)
    return (ts.actor_params, ts.critic_params, ts.target_actor_params,
            ts.target_critic_params, ts.actor_opt, ts.critic_opt, ts.norm_o, ts.norm_g, m)
  compile_s, t_cycle = timed(cycle, ts, seconds=args.seconds)
  stats = jax.devices()[0].memory_stats() or {}
  t_policy = max(t_collect - t_physics, 0.0)
  phases = {"physics": t_physics, "policy": t_policy, "replay": t_replay, "update": t_update}
  total = sum(phases.values())
  result = {
      "env": args.env, "backend": env.backend, "device": jax.devices()[0].device_kind,
      "num_envs": args.agent.num_envs, "batch_size": args.agent.batch_size,
      "n_batches": args.agent.n_batches,
      "compile_s": round(compile_s, 2),
      "physics_env_steps_per_s": round(steps_per_cycle / t_physics, 1),
      "collect_env_steps_per_s": round(steps_per_cycle / t_collect, 1),
      "grad_steps_per_s": round(args.agent.n_batches / t_update, 1),
      "samples_per_s": round(args.agent.n_batches * args.agent.batch_size / t_update, 1),
      "end_to_end_env_steps_per_s": round(steps_per_cycle / t_cycle, 1),
      "peak_memory_bytes": stats.get("peak_bytes_in_use"),
      "share": {k: round(v / total, 3) for k, v in phases.items()},
  }
  return report(args, result)


if __name__ == "__main__":
  main(tyro.cli(Args))
