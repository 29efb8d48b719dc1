"""Where an MJX physics substep spends its time: each stage of mjx.step timed alone, vmapped.

  python bench/physics_phases.py --env wall --batch 8192
  python bench/physics_phases.py --env wall --batch 8192 --env-set solver_iterations=3 --json

The batch of states comes from resetting `batch` envs and stepping them with random actions for
--warm-steps env steps (so that some boxes are in contact with the gripper). Each stage
(kinematics, collision, constraint assembly, solver, integrator, sensors, ...) is jitted alone
over that batch and timed; the sum of the stages is shown beside one whole `mjx.step`, so the
share of each stage in a substep is visible. Meant for the GPU; on a CPU use a small batch.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

import jax
import tyro
from mujoco import mjx

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import mjx_envs  # noqa: E402
from bench.env_throughput import exclusive, random_rollout  # noqa: E402
from mjx_envs.config import parse_overrides  # noqa: E402


@dataclasses.dataclass
class Args:
  env: str = "wall"
  """Registered env name."""
  batch: int = 8192
  """Number of states stepped at once."""
  warm_steps: int = 20
  """Random-action env steps taken before timing, to reach states with contacts."""
  repeats: int = 20
  """Timed calls per stage (after one warm-up call)."""
  json: bool = False
  """Print the rows as JSON instead of a table."""
  env_set: tuple[str, ...] = ()
  """Config overrides KEY=VALUE (Python literals), e.g. --env-set solver_iterations=3."""
  measure_lock: str | None = None
  """A file that serialises the timed part across processes sharing it (see env_throughput)."""


def stages(m: mjx.Model) -> list[tuple[str, callable]]:
  """The stages of one mjx.step in order (JAX implementation)."""
  integrate = {mjx.IntegratorType.EULER: mjx.euler,
               mjx.IntegratorType.IMPLICITFAST: mjx.implicit,
               mjx.IntegratorType.RK4: mjx.rungekutta4}[m.opt.integrator]
  return [
      ("kinematics", mjx.kinematics), ("com_pos", mjx.com_pos), ("crb", mjx.crb),
      ("factor_m", mjx.factor_m), ("collision", mjx.collision),
      ("make_constraint", mjx.make_constraint), ("transmission", mjx.transmission),
      ("sensor_pos", mjx.sensor_pos), ("fwd_velocity", mjx.fwd_velocity),
      ("sensor_vel", mjx.sensor_vel), ("fwd_actuation", mjx.fwd_actuation),
      ("fwd_acceleration", mjx.fwd_acceleration), ("solve", mjx.solve),
      ("sensor_acc", mjx.sensor_acc), ("integrate", integrate),
  ]


def changed_leaves(fn, m):
  """d -> the leaves of fn(m, d) that fn computed (passed-through leaves would only add copies)."""
  def run(d):
    out = fn(m, d)
    ins = {id(x) for x in jax.tree.leaves(d)}
    return [x for x in jax.tree.leaves(out) if id(x) not in ins]
  return jax.jit(jax.vmap(run))


def time_call(compiled, arg, repeats: int) -> float:
  jax.block_until_ready(compiled(arg))
  t0 = time.perf_counter()
  for _ in range(repeats):
    out = compiled(arg)
  jax.block_until_ready(out)
  return (time.perf_counter() - t0) / repeats


def warm_states(env, batch: int, steps: int):
  run = random_rollout(env, batch, steps)
  return jax.jit(lambda key: run(key)[0].data)(jax.random.PRNGKey(0))


def main(args: Args) -> None:
  overrides = parse_overrides(args.env_set)
  env = mjx_envs.make(args.env, backend="mjx", **overrides)
  m = env.physics.model
  d = warm_states(env, args.batch, args.warm_steps)
  jax.block_until_ready(d)
  compiled = []
  for name, fn in stages(m) + [("step (whole)", mjx.step)]:
    t0 = time.perf_counter()
    compiled.append((name, changed_leaves(fn, m).lower(d).compile(), time.perf_counter() - t0))
  rows = []
  with exclusive(args.measure_lock):
    for name, fn, compile_s in compiled:
      seconds = time_call(fn, d, args.repeats)
      rows.append({"stage": name, "ms": round(seconds * 1e3, 4), "compile_s": round(compile_s, 1)})
  step_ms = rows[-1]["ms"]
  stage_sum = sum(r["ms"] for r in rows[:-1])
  for r in rows:
    r["share_of_stage_sum"] = round(r["ms"] / stage_sum, 3)
  ncon = int(d._impl.contact.dist.shape[-1])
  nefc = int(d._impl.efc_J.shape[-2])
  summary = {"env": args.env, "device": jax.devices()[0].device_kind, "batch": args.batch,
             "ncon": ncon, "nefc": nefc, "stage_sum_ms": round(stage_sum, 4),
             "step_ms": step_ms, "substeps_per_s": round(args.batch / (step_ms / 1e3)),
             "overrides": overrides, "rows": rows}
  if args.json:
    print(json.dumps(summary, indent=1))
    return
  print(f"{args.env}: batch {args.batch} on {summary['device']}, {ncon} contacts, "
        f"{nefc} constraint rows; overrides {overrides or 'none'}")
  print(f"{'stage':<18} {'ms':>9} {'share':>6} {'compile s':>9}")
  for r in rows:
    print(f"{r['stage']:<18} {r['ms']:>9.3f} {r['share_of_stage_sum']:>6.1%} {r['compile_s']:>9.1f}")
  print(f"sum of stages {stage_sum:.3f} ms; one whole step {step_ms:.3f} ms = "
        f"{summary['substeps_per_s']:,} substeps/s")


if __name__ == "__main__":
  main(tyro.cli(Args))
