"""Jitted, vmapped evaluation chunks of the deterministic policy."""

from __future__ import annotations

import concurrent.futures
import time

import jax
import jax.numpy as jnp
import numpy as np

from agents.unroll import box_path, episode_summaries, reset, trajectory, unroll


def make_chunk_fn(env, chunk: int, record: bool = False, constrain=lambda x: x):
  """fn(policy, key, progress=0.0) -> (per-episode columns, per-step records or None) for
  `chunk` episodes of the deterministic agents.policy.Policy; `constrain` places the batch
  arrays (sharding over devices); targets come from the region at global env step `progress`
  (an argument, so that one program serves policies of any epoch)."""
  origin = jnp.asarray(env.scene.init_grip_pos, jnp.float32)

  def run(policy, key, progress=0.0):
    state = reset(env, key, chunk, progress, constrain)
    act = lambda obs, _: policy.act(obs["observation"], obs["desired_goal"])
    final, steps = unroll(env, state, act, constrain=constrain)
    box_pos = box_path(steps, final.obs)
    cols = episode_summaries(env, steps, final.obs)
    goal = state.obs["desired_goal"]
    cols.update(target_x=goal[:, 0] - origin[0], target_y=goal[:, 1] - origin[1],
                target_distance=jnp.linalg.norm(goal[:, :2] - origin[:2], axis=-1),
                target_height=goal[:, 2] - box_pos[:, 0, 2],  # above the box's start
                box_x0=box_pos[:, 0, 0] - origin[0], box_y0=box_pos[:, 0, 1] - origin[1])
    records = None
    if record:
      obs = trajectory(steps.obs["observation"], final.obs["observation"])
      records = {"observation": obs.swapaxes(0, 1), "action": steps.action.swapaxes(0, 1),
                 "box_pos": box_pos, "desired_goal": goal,
                 **{k: v.swapaxes(0, 1) for k, v in steps.flags.items()}}
    return cols, records

  return run


def sweep(env, policy, episodes: int, chunk: int, key, record_steps: int, on_chunk=None,
          mesh=None, timing: dict | None = None, progress: float = 0.0, programs=None):
  """Columns of `episodes` episodes (numpy), and per-step records of the first record_steps.
  With a mesh, each chunk's episodes are sharded over its devices. `timing`, if given, gets
  compile_s, start (perf_counter when the sweep begins, after compile) and sweep_s (the
  episodes after compile, host transfers included). on_chunk(done, total), if given, is
  called after each chunk is fetched. progress: the global env step whose target region the
  episodes sample (the moving and expanding target experiments). The compiled chunk programs
  land in timing["programs"]; passed back as `programs` to a sweep of another policy of the
  same run (same episodes, chunk and record_steps), they are not compiled again."""
  timing = {} if timing is None else timing
  from agents import sharding
  shards = sharding.n_shards(mesh)
  chunk = max(1, min(chunk, episodes))
  chunk = -(-chunk // shards) * shards  # a whole number of episodes per device
  constrain = lambda tree: sharding.constrain_batch(tree, mesh)
  if mesh is not None:  # the weights on every device of the mesh
    replicated = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())
    policy = jax.device_put(policy, replicated)
  progress = jnp.float32(progress)
  t0 = time.perf_counter()
  if programs is None:
    fns = [jax.jit(make_chunk_fn(env, chunk, record=rec, constrain=constrain))
           for rec in ([False, True] if record_steps > 0 else [False])]
    # compiled ahead, side by side (XLA compiles release the GIL), so the sweep is timed alone
    with concurrent.futures.ThreadPoolExecutor(len(fns)) as pool:
      programs = list(pool.map(lambda f: f.lower(policy, key, progress).compile(), fns))
    env.physics.build_kernels()  # warp's kernels: a compile, not part of the sweep
  timing["compile_s"] = time.perf_counter() - t0
  timing["programs"] = programs
  run, run_rec = programs[0], (programs[1] if len(programs) > 1 else None)
  t0 = timing["start"] = time.perf_counter()
  # the chunks' keys and programs, planned ahead so that chunk i+1 is dispatched before
  # chunk i is fetched: the GPU never waits for the host's copy
  plan, start = [], 0
  while start < episodes:
    key, sub = jax.random.split(key)
    plan.append((run_rec if (run_rec is not None and start < record_steps) else run, sub, start))
    start += chunk
  cols, recs = [], []
  pending = plan[0][0](policy, plan[0][1], progress)
  for i, (_, _, start) in enumerate(plan):
    nxt = plan[i + 1][0](policy, plan[i + 1][1], progress) if i + 1 < len(plan) else None
    c, r = jax.device_get(pending)
    pending = nxt
    take = min(chunk, episodes - start)
    cols.append({k: np.asarray(v)[:take] for k, v in c.items()})
    if r is not None:
      keep = min(take, record_steps - start)
      recs.append({k: np.asarray(v)[:keep] for k, v in r.items()})
    if on_chunk is not None:
      on_chunk(start + take, episodes)
  timing["sweep_s"] = time.perf_counter() - t0
  columns = {k: np.concatenate([c[k] for c in cols]) for k in cols[0]}
  columns["episode"] = np.arange(episodes)
  records = {k: np.concatenate([r[k] for r in recs]) for k in recs[0]} if recs else None
  return columns, records
