"""Compile time of the training epoch: as one program (as train.py compiles it), and as two
programs (the cycles, and the test rollout) compiled side by side in two threads.

  python bench/compile_epoch.py --env wall --backend mjx --num-envs 8192 --batch-size 8192 --json

The one-program form holds two copies of the env step (exploration and test rollouts); the
two programs hold one each and compile in parallel threads.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import json
import sys
import time
from pathlib import Path

import jax
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import mjx_envs  # noqa: E402
from agents.config import AgentConfig  # noqa: E402
from agents.training import DDPGHER, test_inputs  # noqa: E402
from mjx_envs.config import parse_overrides  # noqa: E402


@dataclasses.dataclass
class Args:
  env: str = "wall"
  """Registered env name."""
  backend: str = "auto"
  """auto | mjx | native."""
  num_envs: int = 2
  """Episodes collected per cycle."""
  num_test_envs: int = 2
  """Test episodes per epoch."""
  batch_size: int = 32
  """Transitions per gradient step."""
  n_batches: int = 2
  """Gradient steps per cycle."""
  n_cycles: int = 2
  """Cycles per epoch."""
  buffer_size: int = 10_000
  """Replay capacity in transitions."""
  set: tuple[str, ...] = ()
  """Env config overrides KEY=VALUE, as train.py's --env-set."""
  json: bool = False
  """Print one JSON object instead of a table."""


def one_program_s(agent: DDPGHER, ts) -> float:
  """Seconds to trace and compile the epoch as train.py does."""
  t0 = time.perf_counter()
  agent.jit_epoch().lower(ts).compile()
  return time.perf_counter() - t0


def two_programs_s(agent: DDPGHER, ts) -> dict:
  """Seconds to trace the cycles and the test one after the other (Python), then compile
  them side by side (XLA releases the GIL): each, both, and in all."""
  t0 = time.perf_counter()
  lowered = {"cycles": jax.jit(agent.train_cycles, donate_argnums=0).lower(ts),
             "test": jax.jit(agent.test).lower(*test_inputs(ts))}
  seconds = {"trace": time.perf_counter() - t0}

  def build(name):
    t = time.perf_counter()
    lowered[name].compile()
    seconds[name] = time.perf_counter() - t

  with concurrent.futures.ThreadPoolExecutor(2) as pool:
    list(pool.map(build, lowered))
  seconds["total"] = time.perf_counter() - t0
  return seconds


def main(args: Args) -> dict:
  env = mjx_envs.make(args.env, backend=args.backend, **parse_overrides(args.set))
  cfg = AgentConfig(num_envs=args.num_envs, num_test_envs=args.num_test_envs,
                    n_cycles=args.n_cycles, n_batches=args.n_batches,
                    batch_size=args.batch_size, buffer_size=args.buffer_size)
  agent = DDPGHER(env, cfg)
  ts = agent.init(jax.random.PRNGKey(0))
  jax.block_until_ready(ts)  # backend start-up is not a compile
  single = one_program_s(agent, ts)
  split = two_programs_s(agent, ts)
  result = {"env": args.env, "backend": env.backend, "device": jax.devices()[0].device_kind,
            "num_envs": args.num_envs, "one_program_s": round(single, 2),
            "two_programs_s": round(split["total"], 2),
            **{f"{k}_s": round(split[k], 2) for k in ("trace", "cycles", "test")},
            "ratio": round(single / split["total"], 2)}
  if args.json:
    print(json.dumps(result))
  else:
    for k, v in result.items():
      print(f"{k:<16} {v}")
  return result


if __name__ == "__main__":
  main(tyro.cli(Args))
