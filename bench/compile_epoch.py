"""Compile time of the training epoch in two forms, one after the other:

- `in_cycles`: as train.py compiles it: the test episodes ride along in every cycle's rollout,
  so the program holds one copy of the env step (and of the reset);
- `after_cycles`: the cycles without test episodes, then a separate test rollout of the
  deterministic policy, in one program: two copies of the env step (and of the reset).

  python bench/compile_epoch.py --env wall --backend mjx --num-envs 8192 --batch-size 8192 --json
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
import mjx_envs  # noqa: E402
from agents.config import AgentConfig  # noqa: E402
from agents.rollout import rollout  # noqa: E402
from agents.training import DDPGHER  # noqa: E402
from mjx_envs.config import parse_overrides  # noqa: E402


FORMS = ("in_cycles", "after_cycles")


@dataclasses.dataclass
class Args:
  env: str = "wall"
  """Registered env name."""
  backend: str = "auto"
  """auto | mjx | native."""
  agent: Annotated[AgentConfig, tyro.conf.OmitArgPrefixes] = AgentConfig(
      num_envs=2, num_test_envs=2, n_cycles=2, n_batches=2, batch_size=32, buffer_size=10_000)
  """The learner's settings (train.py's flags: --num-envs, --batch-size, --n-batches, ...)."""
  forms: tuple[str, ...] = FORMS
  """Which forms to compile, in this order."""
  env_set: tuple[str, ...] = ()
  """Env config overrides KEY=VALUE, as train.py's --env-set."""
  json: bool = False
  """Print one JSON object instead of a table."""


def epoch_program(form: str, env, cfg: AgentConfig):
  """(jitted epoch, a state to lower it with) of one form."""
  if form == "in_cycles":
    agent = DDPGHER(env, cfg)
    return agent.jit_epoch(), agent.init(jax.random.PRNGKey(0))
  agent = DDPGHER(env, cfg.replace(num_test_envs=0))

  def epoch(ts):
    ts, metrics = agent.epoch(ts)
    # the test episodes alone, after the cycles (a key of their own: the state's is kept)
    _, _, stats = rollout(env, agent.policy(ts), jax.random.fold_in(ts.key, 1), 0,
                          cfg.test_envs, ts.env_steps.astype(jnp.float32), agent.cfg)
    return ts, {**metrics, "test_success": stats.clean_mean(stats.success),
                "test_return": stats.clean_mean(stats.ret)}
  return jax.jit(epoch, donate_argnums=0), agent.init(jax.random.PRNGKey(0))


def compile_seconds(form: str, env, cfg: AgentConfig) -> dict:
  fn, ts = epoch_program(form, env, cfg)
  jax.block_until_ready(ts)  # backend start-up is not a compile
  t0 = time.perf_counter()
  lowered = fn.lower(ts)
  t1 = time.perf_counter()
  lowered.compile()
  t2 = time.perf_counter()
  return {"trace_s": round(t1 - t0, 2), "compile_s": round(t2 - t1, 2),
          "total_s": round(t2 - t0, 2), "hlo_lines": lowered.as_text().count("\n")}


def main(args: Args) -> dict:
  unknown = set(args.forms) - set(FORMS)
  if unknown:
    raise SystemExit(f"compile_epoch.py: unknown form(s) {sorted(unknown)}; valid: {FORMS}")
  env = mjx_envs.make(args.env, backend=args.backend,
                      max_envs=args.agent.num_envs + args.agent.test_envs,
                      **parse_overrides(args.env_set))
  cfg = args.agent
  result = {"env": args.env, "backend": env.backend, "device": jax.devices()[0].device_kind,
            "num_envs": args.agent.num_envs}
  for form in args.forms:
    result[form] = compile_seconds(form, env, cfg)
  if set(FORMS) <= set(result):
    result["ratio"] = round(result["in_cycles"]["total_s"] / result["after_cycles"]["total_s"], 2)
  if args.json:
    print(json.dumps(result))
  else:
    for k, v in result.items():
      print(f"{k:<14} {v}")
  return result


if __name__ == "__main__":
  main(tyro.cli(Args))
