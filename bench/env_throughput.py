"""Env steps/s of reset + random-action episodes, for one env and backend over batch sizes.

  python bench/env_throughput.py --env wall --backend native --batch 64 256
  python bench/env_throughput.py --env wall --backend mjx --batch 1024 4096 8192 --json

Each measurement jit-compiles one program (vmapped reset, then a lax.scan over the episode
with uniform random actions), runs it once to warm up, then repeats it for about --seconds.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import json
import os
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import mjx_envs  # noqa: E402
from mjx_envs.config import parse_overrides  # noqa: E402


@dataclasses.dataclass
class Args:
  env: str = "wall"
  """Registered env name."""
  backend: str = "auto"
  """auto | mjx | warp | native."""
  batch: tuple[int, ...] = (1024,)
  """Numbers of envs stepped at once (one row each)."""
  seconds: float = 5.0
  """Approximate measuring time per batch size (after compile and warm-up)."""
  steps: int | None = None
  """Env steps per measured rollout (default: one episode); shorter for MJX on a CPU."""
  native_threads: int = 0
  """Threads of the native backend (0: all CPUs)."""
  json: bool = False
  """Print the rows as JSON instead of a table."""
  env_set: tuple[str, ...] = ()
  """Config overrides KEY=VALUE (Python literals), e.g. --env-set n_substeps=5
  physics_timestep=0.0092."""
  measure_lock: str | None = None
  """A file that serialises the timed part across processes sharing it, so that several
  variants compile in parallel but are timed one at a time on the same device."""


@contextlib.contextmanager
def exclusive(lock_path: str | None):
  """Hold an exclusive lock on lock_path (no-op for None) while timing."""
  if lock_path is None:
    yield
    return
  with open(lock_path, "a") as f:
    fcntl.flock(f, fcntl.LOCK_EX)
    try:
      yield
    finally:
      fcntl.flock(f, fcntl.LOCK_UN)


def random_rollout(env, batch: int, steps: int):
  """key -> (final State, per-step reward sums) of `batch` envs reset and stepped `steps`
  times with uniform random actions."""
  def run(key):
    k_reset, k_act = jax.random.split(key)
    state = jax.vmap(env.reset)(jax.random.split(k_reset, batch))

    def body(state, k):
      a = jax.random.uniform(k, (batch, env.action_size), minval=-1.0, maxval=1.0)
      state = jax.vmap(env.step)(state, a)
      return state, state.reward.sum()

    return jax.lax.scan(body, state, jax.random.split(k_act, steps))
  return run


def rollout_fn(env, batch: int, steps: int):
  """key -> a scalar of `batch` envs reset and stepped `steps` times with random actions."""
  run = random_rollout(env, batch, steps)

  def rollout(key):
    state, rewards = run(key)
    return rewards.sum() + state.obs["achieved_goal"].sum()
  return rollout


def measure(env, batch: int, seconds: float, steps: int | None = None,
            overrides: dict | None = None, lock_path: str | None = None) -> dict:
  steps = steps or env.episode_length
  fn = rollout_fn(env, batch, steps)
  key = jax.random.PRNGKey(0)
  t0 = time.perf_counter()
  compiled = jax.jit(fn).lower(key).compile()
  env.physics.build_kernels()  # warp builds its kernels at first launch: part of the compile
  compile_s = time.perf_counter() - t0
  with exclusive(lock_path):
    jax.block_until_ready(compiled(key))  # warm-up
    episodes, t0 = 0, time.perf_counter()
    while True:
      key, sub = jax.random.split(key)
      jax.block_until_ready(compiled(sub))
      episodes += 1
      elapsed = time.perf_counter() - t0
      if elapsed >= seconds:
        break
  device = jax.devices()[0]
  stats = device.memory_stats() or {}
  return {
      "env": env.name, "backend": env.backend, "device": device.device_kind, "batch": batch,
      "compile_s": round(compile_s, 2),
      "env_steps_per_s": round(episodes * batch * steps / elapsed, 1),
      "peak_memory_bytes": stats.get("peak_bytes_in_use"),
      "overrides": overrides or {},
      "xla_flags": os.environ.get("XLA_FLAGS", ""),
  }


def main(args: Args) -> None:
  overrides = parse_overrides(args.env_set)
  env = mjx_envs.make(args.env, backend=args.backend, native_threads=args.native_threads,
                      max_envs=max(args.batch), **overrides)
  rows = []
  for b in args.batch:
    rows.append(measure(env, b, args.seconds, args.steps, overrides, args.measure_lock))
    if not args.json:
      print(f"  measured batch {b}: {rows[-1]['env_steps_per_s']:,.0f} env steps/s",
            file=sys.stderr)
  if args.json:
    print(json.dumps(rows, indent=1))
    return
  head = f"{'env':<8} {'backend':<7} {'device':<22} {'batch':>6} {'compile s':>9} {'env steps/s':>12}"
  print(head)
  for r in rows:
    print(f"{r['env']:<8} {r['backend']:<7} {r['device'][:22]:<22} {r['batch']:>6} "
          f"{r['compile_s']:>9.1f} {r['env_steps_per_s']:>12,.0f}")


if __name__ == "__main__":
  main(tyro.cli(Args))
