"""Where a gradient step's time goes, phase by phase, on a replay filled to capacity.

  python bench/update_profile.py --env wall --backend native --batch-size 256 --n-batches 40
  python bench/update_profile.py --env wall --backend mjx --num-envs 2048 --batch-size 8192 \
      --n-batches 200 --buffer-size 10000000 --critic-layer-norm --json
  XLA_FLAGS=--xla_force_host_platform_device_count=2 python bench/update_profile.py \
      --env wall --backend native --batch-size 256 --n-batches 64 --critic-layer-norm --devices 2

Each stage is one jitted scan of n_batches steps that does everything the stage before it did
plus one more phase, so that no phase is timed apart from the work it feeds (XLA would drop or
fuse it otherwise); a phase's cost is the difference between its stage and the one before:

  sample   HER indices, relabelling and the gathers of the batch from the replay
  target   + the normalised inputs and the critic target (target actor and critic on o')
  critic   + the critic's forward and backward pass (its loss gradient)
  actor    + the actor's loss gradient (actor forward, critic forward and backward to the
             action, actor backward)
  adam     + both Adam updates, i.e. the whole DDPGHER.update
  polyak   + the target networks' update after every step (the default is every 10th)

The yardstick is the multiply-adds of the networks' matrix products per sample (4 actor and 6
critic passes' worth: target actor and critic forward, critic forward and backward, actor
forward, critic forward and backward to the action, actor backward), as a rate in TFLOP/s.
`step_ops` counts the top-level operations of one compiled gradient step by opcode (on a GPU
about one kernel each: fusions, library calls for the products, copies), the count a step's
fixed latency grows with. A loop counts once: the operations its body runs on each trip are
not in the count, so it is a lower bound on the kernels a step launches.
"""

from __future__ import annotations

import collections
import dataclasses
import json
import sys
from pathlib import Path
from typing import Annotated

import jax
import jax.numpy as jnp
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
import mjx_envs  # noqa: E402
from agents import losses, replay, sharding  # noqa: E402
from agents.config import AgentConfig  # noqa: E402
from agents.training import DDPGHER  # noqa: E402
from mjx_envs.config import parse_overrides  # noqa: E402
from train_throughput import matmul_macs_per_sample, timed  # noqa: E402

STAGES = ("sample", "target", "critic", "actor", "adam", "polyak")


@dataclasses.dataclass
class Args:
  env: str = "wall"
  """Registered env name (sets the observation and goal sizes)."""
  backend: str = "native"
  """auto | mjx | warp | native (the env is not stepped: only its sizes and reward are used)."""
  agent: Annotated[AgentConfig, tyro.conf.OmitArgPrefixes] = AgentConfig(num_test_envs=1)
  """The learner's settings (train.py's flags: --batch-size, --n-batches, --buffer-size, ...)."""
  seconds: float = 3.0
  """Approximate measuring time per stage."""
  json: bool = False
  """Print one JSON object instead of a table."""
  env_set: tuple[str, ...] = ()
  """Env config overrides KEY=VALUE, as train.py's --env-set."""
  devices: int = 1
  """Data parallelism over this many devices, as train.py's --devices (the replay and each
  batch split across them, gradients averaged); on a CPU, XLA_FLAGS=
  --xla_force_host_platform_device_count=N makes N host devices."""
  stages: tuple[str, ...] = STAGES
  """The stages to time (adam among them: the whole gradient step; --stages adam times it
  alone). A phase is the difference to the stage timed before it."""


def stage_fn(agent: DDPGHER, stage: str):
  """One scan of n_batches steps doing the phases up to `stage`; returns what they compute."""
  upto = STAGES.index(stage)
  cfg = agent.cfg

  def step(carry, key):
    ts, acc = carry
    if upto >= STAGES.index("adam"):
      ts, m = agent.update(ts, key)
      if upto >= STAGES.index("polyak"):
        ts = agent.update_targets(ts)
      return (ts, acc + m["critic_loss"] + m["actor_loss"]), None
    batch = agent.sample(key, ts)
    out = batch.r.sum() + batch.o.sum() + batch.o2.sum() + batch.g.sum() + batch.u.sum()
    policy = agent.policy(ts)
    if upto >= STAGES.index("target"):
      out += losses.td_target(batch, policy.with_params(ts.target_actor_params),
                              ts.target_critic_params, agent.critic, agent.target_rule).sum()
    if upto >= STAGES.index("critic"):
      (c_loss, _), c_grads = jax.value_and_grad(losses.critic_loss, has_aux=True)(
          ts.critic_params, policy.with_params(ts.target_actor_params),
          ts.target_critic_params, agent.critic, batch, agent.target_rule)
      out += c_loss + sum(g.sum() for g in jax.tree.leaves(c_grads))
    if upto >= STAGES.index("actor"):
      a_loss, a_grads = jax.value_and_grad(losses.actor_loss)(
          ts.actor_params, policy, losses.first_critic(ts.critic_params, cfg.twin_critics),
          agent.critic, batch, cfg.action_l2, cfg.max_u)
      out += a_loss + sum(g.sum() for g in jax.tree.leaves(a_grads))
    return (ts, acc + out), None

  def run(ts):
    (ts, acc), _ = jax.lax.scan(step, (ts, jnp.float32(0)), jax.random.split(ts.key, cfg.n_batches),
                                unroll=cfg.update_unroll)
    return acc, ts.actor_params, ts.critic_params, ts.target_critic_params
  return run


# what a compiled module names without running it as a kernel of its own
NOT_KERNELS = {"parameter", "constant", "get-tuple-element", "tuple", "bitcast"}


def entry_ops(hlo_text: str) -> collections.Counter:
  """Opcodes of the ENTRY computation's instructions in a compiled module's text, less those
  that launch nothing (NOT_KERNELS)."""
  lines = hlo_text.splitlines()
  start = next(k for k, line in enumerate(lines) if line.startswith("ENTRY"))
  ops = collections.Counter()
  for line in lines[start + 1:]:
    if line.startswith("}"):
      break
    if " = " not in line:
      continue
    rhs = line.split(" = ", 1)[1]
    if rhs.startswith("("):  # a tuple's type: the opcode follows its closing parenthesis
      depth = 0
      for k, c in enumerate(rhs):
        depth += (c == "(") - (c == ")")
        if depth == 0:
          break
      rhs = rhs[k + 1:].lstrip()
    else:
      rhs = rhs.split(" ", 1)[1]
    op = rhs.split("(", 1)[0]
    if op not in NOT_KERNELS:
      ops[op] += 1
  return ops


def step_ops(agent: DDPGHER, ts) -> dict:
  """The top-level operations of one compiled gradient step (DDPGHER.update), by opcode."""
  text = jax.jit(agent.update).lower(ts, jax.random.PRNGKey(1)).compile().as_text()
  ops = entry_ops(text)
  return {"total": sum(ops.values()), "by_op": dict(ops.most_common())}


def filled_state(agent: DDPGHER, ts):
  """The state with its replay filled to capacity with random episodes (gathers then reach
  the whole buffer, as in a long training run, not a cache-sized corner of it), placed on the
  agent's mesh."""
  data = ts.replay.data
  keys = jax.random.split(jax.random.PRNGKey(2), 4)
  fill = jax.jit(lambda: replay.Episodes(
      obs=jax.random.normal(keys[0], data.obs.shape), ag=jax.random.normal(keys[1], data.ag.shape),
      g=jax.random.normal(keys[2], data.g.shape),
      u=jax.random.uniform(keys[3], data.u.shape, minval=-1, maxval=1)))
  cap = data.g.shape[0]
  ts = ts.replace(replay=replay.ReplayState(fill(), jnp.zeros((), jnp.int32),
                                            jnp.asarray(cap, jnp.int32)))
  return sharding.place_training_state(ts, agent.mesh)


def main(args: Args) -> dict:
  env = mjx_envs.make(args.env, backend=args.backend, max_envs=args.agent.num_envs + 1,
                      **parse_overrides(args.env_set))
  try:
    agent = DDPGHER(env, args.agent, sharding.make_mesh(args.devices))
  except ValueError as e:  # sizes that do not fit together: one line, as train.py
    raise SystemExit(f"update_profile: {e}") from None
  ts = filled_state(agent, agent.init(jax.random.PRNGKey(0)))
  n, b = args.agent.n_batches, args.agent.batch_size
  macs = matmul_macs_per_sample(agent)
  unknown = set(args.stages) - set(STAGES)
  if unknown or "adam" not in args.stages:
    raise SystemExit(f"update_profile: --stages must include adam and be among {STAGES}, got "
                     f"{args.stages}")
  rows, before = [], 0.0
  for stage in (s for s in STAGES if s in args.stages):
    compile_s, t = timed(stage_fn(agent, stage), ts, seconds=args.seconds)
    per_step = t / n
    rows.append({"stage": stage, "ms_per_step": round(per_step * 1e3, 4),
                 "phase_ms": round((per_step - before) * 1e3, 4), "compile_s": round(compile_s, 1)})
    before = per_step
  full = next(r for r in rows if r["stage"] == "adam")["ms_per_step"] / 1e3
  result = {
      "env": args.env, "device": jax.devices()[0].device_kind, "devices": args.devices,
      "batch_size": b, "n_batches": n,
      "replay_episodes": agent.capacity, "critic_layer_norm": args.agent.critic_layer_norm,
      "fused_update": args.agent.fused_update, "update_unroll": args.agent.update_unroll,
      "matmul_dtype": args.agent.matmul_dtype, "hidden_kernel": agent.critic.hidden_kernel,
      "macs_per_sample": macs,
      "grad_steps_per_s": round(1 / full, 1),
      "samples_per_s": round(b / full, 1),
      "matmul_tflops": round(2 * macs * b / full / 1e12, 3), "stages": rows,
      "step_ops": step_ops(agent, ts)}
  if args.json:
    print(json.dumps(result))
  else:
    for k, v in result.items():
      if k not in ("stages", "step_ops"):
        print(f"{k:<20} {v}")
    print(f"{'step ops':<20} {result['step_ops']['total']} {result['step_ops']['by_op']}")
    print(f"{'stage':<8} {'ms/step':>10} {'phase ms':>10} {'share':>7}")
    for r in rows:
      print(f"{r['stage']:<8} {r['ms_per_step']:>10.4f} {r['phase_ms']:>10.4f} "
            f"{r['phase_ms'] / (full * 1e3):>7.2f}")
  return result


if __name__ == "__main__":
  main(tyro.cli(Args))
