"""The training run behind train.py, in baselines' layering: `main` takes the parsed
arguments (agents/train_settings.py), `run` holds the run directory's lock, `learn` sets the
run up (settings, env, agent, first state, the checks made before the compile) and `train`
loops (compile, epochs, metrics, checkpoints, interruption). train.py is the CLI over `cli`.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import time
from pathlib import Path

from agents.stop import Interrupted, StopRequest, in_worker, install_stop
from agents.train_settings import (TrainArgs, UsageError, as_flags, check_counts,
                                   init_distributed, parse_args, run_dir_of, run_settings)


class DivergedError(Exception):
  """Training produced non-finite losses or weights; reported as one line."""


class FaultError(Exception):
  """Too many episodes of an epoch had a physics fault; reported as one line."""


def cli(argv: list[str]) -> int:
  """train.py: Ctrl-C is a stop request from the first instruction on (JAX's start-up
  included), so it is never swallowed nor a traceback."""
  stop = install_stop()
  try:
    args = parse_args(argv)
    stop.check()
    code = main(args)
  except (KeyboardInterrupt, Interrupted):
    print("train.py: interrupted before training started; nothing of this run was written",
          file=sys.stderr)
    code = 130
  if code == 130:  # a compile left in its worker thread must not outlive the interpreter
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
  return code



def load_init_source(src_dir: Path, agent, env, allow_unverified: bool = False):
  """The Weights (agents/training.py) of another run's latest good checkpoint, read from its
  weights item alone, refused in one line if its networks do not fit this env."""
  import jax
  from agents import checkpoint, run_dir
  from agents.run_config import ConfigError
  if not run_dir.has_config(src_dir):
    raise UsageError(f"--init-from: {src_dir} is not a run directory (no {run_dir.CONFIG_FILE})")
  try:
    src_settings = run_dir.read_config(src_dir)
    # the source's own shapes (its replay may differ from ours); native: no device memory
    src_env, src_agent = run_dir.make_env_and_agent(src_settings, "native")
  except (ConfigError, run_dir.SettingsError) as e:
    raise UsageError(f"--init-from: {e}") from None
  if (src_env.observation_size, src_env.goal_size) != (env.observation_size, env.goal_size):
    raise UsageError(
        f"--init-from: {src_dir} is a {src_settings['env']} run (observation "
        f"{src_env.observation_size}, goal {src_env.goal_size}); {env.name} needs observation "
        f"{env.observation_size}, goal {env.goal_size}")
  # compared by shape before anything is restored (nothing allocated for either)
  src_shapes = src_agent.state_shapes()
  net_shapes = lambda ts: jax.tree.map(lambda x: x.shape, (ts.actor_params, ts.critic_params))
  theirs, ours = net_shapes(src_shapes), net_shapes(agent.state_shapes())
  if jax.tree.structure(theirs) != jax.tree.structure(ours) or \
      jax.tree.leaves(theirs) != jax.tree.leaves(ours):
    raise UsageError(
        f"--init-from: the networks of {src_dir} (hidden {src_agent.cfg.hidden}, critic layer "
        f"norm {src_agent.cfg.critic_layer_norm}) do not fit this run's (hidden "
        f"{agent.cfg.hidden}, critic layer norm {agent.cfg.critic_layer_norm})")
  try:
    _, src, _ = checkpoint.restore_weights(src_dir, src_shapes,
                                           allow_unverified=allow_unverified)
  except checkpoint.CheckpointError as e:
    raise UsageError(f"--init-from: {e}") from None
  return src


def main(args: TrainArgs) -> int:
  stop = install_stop()
  try:
    if args.seeds:
      return run_several(args)
    return run(args, stop)
  except UsageError as e:
    print(f"train.py: error: {e}", file=sys.stderr)
    return 2
  except (DivergedError, FaultError) as e:
    print(f"train.py: error: {e}", file=sys.stderr)
    return 3
  except Interrupted as e:
    print(f"train.py: {e}", file=sys.stderr)
    return 130
  except Exception as e:  # what the machine refused: memory, disk, permissions
    line = system_error(e)
    if line is None:
      raise
    print(f"train.py: error: {line}", file=sys.stderr)
    return 1
  finally:
    stop.uninstall()


def system_error(e: Exception) -> str | None:
  """One line for an error of the machine rather than of the code (None for the others)."""
  from agents.checkpoint import SaveError
  text = str(e).strip().splitlines()
  first = text[0][:200] if text else type(e).__name__
  if isinstance(e, MemoryError) or "RESOURCE_EXHAUSTED" in first or \
      "Out of memory" in first:
    return (f"out of memory ({first}); lower --buffer-size, --num-envs, --batch-size or "
            "--num-test-envs")
  if isinstance(e, SaveError):
    return str(e)
  if isinstance(e, OSError):
    where = f": {e.filename}" if e.filename else ""
    return f"{e.strerror or first}{where}"
  return None


def run_several(args: TrainArgs) -> int:
  from agents.seed_runs import run_seeds
  if len(set(args.seeds)) != len(args.seeds):
    raise UsageError(f"--seeds repeats a seed: {list(args.seeds)}")
  if args.seed != TrainArgs().seed:
    raise UsageError("give either --seed or --seeds")
  return run_seeds(main, args, args.seeds, args.out or f"runs/{args.env}")


def run_interruptible(epoch_fn, ts, poll_s: float = 0.05):
  """(state, metrics on the host) of one epoch, in a worker thread (in_worker): a second
  Ctrl-C can end the process mid-epoch."""
  import jax
  return in_worker(lambda: (lambda r: (r[0], jax.device_get(r[1])))(epoch_fn(ts)),
                   poll_s=poll_s)


def check_finite(m: dict, epoch: int, last_saved) -> None:
  """Non-finite weights, or a non-finite metric that must be finite (agents/metrics.py), end
  the run."""
  from agents.metrics import divergence
  bad = divergence(m)
  if bad:
    kept = (f"the last good checkpoint is epoch {last_saved} (--resume continues from it)"
            if last_saved else "no checkpoint was saved")
    raise DivergedError(f"training diverged in epoch {epoch} ({', '.join(bad)}); nothing of "
                        f"it was saved, {kept}. Lower the learning rates or check --env-set")


def check_faults(m: dict, epoch: int, max_share: float, last_saved) -> None:
  """End the run where the share of the epoch's episodes with a physics fault is above
  max_share: its metrics would speak for too few episodes."""
  faults = m.get("physics_faults", 0.0)
  total = faults + m.get("train_episodes", 0.0) + m.get("test_episodes", 0.0)
  if total and faults / total > max_share:
    kept = (f"the last checkpoint is epoch {last_saved}" if last_saved else
            "no checkpoint was saved")
    raise FaultError(
        f"{int(faults)} of the {int(total)} episodes of epoch {epoch} ({faults / total:.0%}) "
        f"had a physics fault, more than --max-fault-share {max_share}: stopping ({kept}; the "
        "epoch's row in metrics.csv counts them). Check --env-set and the scene's settings")


def check_writable(run_dir: Path) -> None:
  """Refuse, before the compile, a run directory whose files cannot be written."""
  from agents.run_dir import config_path
  ck = run_dir / "checkpoints"
  if ck.exists() and not ck.is_dir():
    raise UsageError(f"{ck} is not a directory; move it away")
  for p in (run_dir, ck, run_dir / "metrics.csv", config_path(run_dir)):
    if p.exists() and not os.access(p, os.W_OK | (os.X_OK if p.is_dir() else 0)):
      raise UsageError(f"{p} is not writable")


def state_bytes(agent) -> int:
  """Bytes of the agent's training state (the replay, mostly), allocating nothing."""
  import jax
  return sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(agent.state_shapes()))


def check_memory(agent, n_shards: int) -> None:
  """Refuse, before anything is allocated, a training state larger than one device's memory
  (on a CPU: the machine's)."""
  import jax
  need = state_bytes(agent) / max(n_shards, 1)
  stats = jax.devices()[0].memory_stats() or {}
  have = stats.get("bytes_limit")
  if have is None and hasattr(os, "sysconf"):
    try:
      have = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError):
      have = None
  if have and need > have:
    raise UsageError(f"the training state needs {need / 2**30:.1f} GiB per device (mostly the "
                     f"replay of --buffer-size {agent.cfg.buffer_size:,}), more than the "
                     f"{have / 2**30:.1f} GiB there are; lower --buffer-size")


def check_disk(run_dir: Path, agent) -> None:
  """Refuse, before the compile, a run directory without the space of one checkpoint."""
  import shutil
  need, free = state_bytes(agent), shutil.disk_usage(run_dir).free
  if free < need:
    raise UsageError(f"{run_dir} has {free / 2**20:,.0f} MiB free, less than the "
                     f"{need / 2**20:,.0f} MiB of one checkpoint (the replay of --buffer-size "
                     f"{agent.cfg.buffer_size:,}, mostly); free some space or lower --buffer-size")


def run(args: TrainArgs, stop: StopRequest | None = None) -> int:
  """The run of args: its backend resolved and its directory locked (one writer) around
  learn()."""
  stop = stop or install_stop()
  import jax
  if args.distributed:
    init_distributed(args)
  import mjx_envs
  from mjx_envs.backends import resolve_backend
  from agents import run_lock
  stop.check()

  if args.env not in mjx_envs.names():
    raise UsageError(f"unknown env {args.env!r}; valid: {', '.join(mjx_envs.names())}")
  try:
    # this run sizes warp's contact pool (max_envs), so auto may pick warp on one GPU
    backend = resolve_backend(args.backend, max_envs=1,
                              n_devices=args.devices or jax.device_count())
  except ValueError as e:
    raise UsageError(str(e)) from None
  check_counts(args)
  run_dir = run_dir_of(args)
  lock = None
  if jax.process_index() == 0:  # one writer: the processes of a multi-host run share it
    try:
      lock = run_lock.acquire(run_dir)
    except run_lock.BusyError as e:
      raise UsageError(str(e)) from None
    except OSError as e:
      raise UsageError(f"cannot write to {run_dir} ({e.strerror or e})") from None
  try:
    return learn(args, run_dir, backend, stop)
  finally:
    stop.training = False
    if lock is not None:
      lock.release()


def make_learner(settings: dict, backend: str, devices: int | None):
  """(env, agent, mesh) of a run's settings (agents/run_dir.py), each fault one line naming
  the flag."""
  from agents import run_dir, sharding
  if backend == "warp" and devices not in (None, 1):
    raise UsageError("the warp backend runs on one device (--devices 1)")
  try:
    mesh = sharding.make_mesh(devices)
    # warp sizes its contact pool for the most envs of one rollout: exploration plus test
    env, agent = run_dir.make_env_and_agent(
        settings, backend, max_envs=settings["num_envs"] + settings["num_test_envs"],
        native_threads=settings["native_threads"], mesh=mesh)
  except run_dir.SettingsError as e:
    raise UsageError(as_flags(str(e)) if e.part == "agent" else f"--env-set: {e}") from None
  except ValueError as e:  # the mesh
    raise UsageError(as_flags(str(e))) from None
  return env, agent, mesh


@dataclasses.dataclass
class Learning:
  """What learn() sets up and train() runs."""
  run_dir: Path
  settings: dict       # the settings config.json holds (with a resume's changes)
  env: object
  agent: object        # agents.training.DDPGHER
  mesh: object
  ts: object           # the first TrainingState: fresh, restored or with --init-from's weights
  start_epoch: int     # epochs the state has trained (a resume's checkpoint)
  start_fresh: bool    # metrics.csv starts anew
  n_epochs: int
  steps_per_epoch: int


def learn(args: TrainArgs, run_dir: Path, backend: str, stop: StopRequest) -> int:
  """The run in run_dir (locked) set up, everything that can be refused refused before the
  compile; then train()."""
  import jax
  from agents import checkpoint, sharding
  from agents.training import averaged_actor
  check_writable(run_dir)
  settings, start_fresh = run_settings(args, run_dir, backend)
  env, agent, mesh = make_learner(settings, settings["backend"], args.devices)
  check_memory(agent, sharding.n_shards(mesh))
  check_disk(run_dir, agent)
  stop.check()
  steps_per_epoch = agent.cfg.num_envs * env.episode_length * agent.cfg.n_cycles
  n_epochs = max(1, math.ceil(settings["total_steps"] / steps_per_epoch))
  ts = in_worker(agent.init, jax.random.PRNGKey(settings["seed"]), stop=stop)
  start_epoch = 0
  if not start_fresh:
    try:
      start_epoch, ts = checkpoint.restore(run_dir, ts, allow_unverified=args.allow_unverified)
    except checkpoint.CheckpointError as e:
      raise UsageError(f"--resume: {e}") from None
    if start_epoch >= n_epochs:  # nothing to do: the run directory is left as it is
      print(f"{run_dir} has trained {start_epoch} epochs ({int(ts.env_steps):,} env steps), "
            f"all of the {n_epochs} that --total-steps {settings['total_steps']:,} asks for: "
            "nothing to train, nothing changed (a larger --total-steps continues it)",
            file=sys.stderr)
      return 0
  elif args.init_from:
    src = load_init_source(Path(args.init_from), agent, env, args.allow_unverified)
    ts = ts.replace(actor_params=src.actor_params, critic_params=src.critic_params,
                    target_actor_params=src.target_actor_params,
                    target_critic_params=src.target_critic_params,
                    norm_o=src.norm_o, norm_g=src.norm_g)
    if averaged_actor(ts) is not None:  # the average starts at the actor it continues
      ts = ts.replace(avg_actor_params=jax.tree.map(jax.numpy.copy, src.actor_params))
    ts = sharding.place_training_state(ts, mesh)
  stop.check()
  return train(args, Learning(run_dir, settings, env, agent, mesh, ts, start_epoch, start_fresh,
                              n_epochs, steps_per_epoch), stop)


def compile_epoch(learning: Learning, stop: StopRequest):
  """The compiled epoch program (and warp's kernels) and its compile time in seconds."""
  t0 = time.perf_counter()
  epoch_fn = in_worker(lambda: learning.agent.jit_epoch(like=learning.ts)
                       .lower(learning.ts).compile(), stop=stop)
  t1 = time.perf_counter()
  built = learning.env.physics.build_kernels()  # warp's kernels, built at first launch
  t2 = time.perf_counter()
  if built:
    print(f"XLA compile {t1 - t0:.1f} s, warp's kernels {t2 - t1:.1f} s", file=sys.stderr)
  return epoch_fn, t2 - t0


def start_record(learning: Learning, log, compile_s: float) -> float:
  """The run directory's record, once the run has started cleanly: metrics.csv started or
  made to agree with the checkpoint, config.json (with a resume's changes), the compile time.
  Returns the wall time of the epochs already trained."""
  from agents import checkpoint
  from agents.run_dir import write_config
  run_dir, start_epoch = learning.run_dir, learning.start_epoch
  run_dir.mkdir(parents=True, exist_ok=True)
  say = lambda msg: print(msg, file=sys.stderr)
  elapsed0 = 0.0
  if learning.start_fresh:
    log.start()
  else:
    elapsed0 = log.resume(start_epoch, say)
  checkpoint.set_aside_after(run_dir, start_epoch, say)
  write_config(run_dir, learning.settings)
  with (run_dir / "compile_times.csv").open("a") as f:
    f.write(f"{start_epoch},{compile_s:.2f}\n")
  return elapsed0


def keep_policy(learning: Learning, epoch: int, ts) -> None:
  """The epoch's test policy kept in RUN/policies/EPOCH (--policy-every; process 0 writes)."""
  import jax
  from agents import run_dir
  if jax.process_index() == 0:
    weights = jax.device_get(ts.weights())
    run_dir.keep_policy(learning.run_dir, learning.settings, learning.agent.test_policy(weights),
                        epoch, int(weights.env_steps))


def train(args: TrainArgs, learning: Learning, stop: StopRequest) -> int:
  """Compile, then the epochs: each one's metrics checked, logged and printed, a checkpoint
  every checkpoint_every epochs, at the end, at the time limit and on a stop request, and the
  test policy alone every policy_every epochs."""
  import jax
  from agents import checkpoint, sharding
  from agents.metrics_log import MetricsLog, progress_line
  settings, ts, n_epochs = learning.settings, learning.ts, learning.n_epochs
  steps_per_epoch, run_dir = learning.steps_per_epoch, learning.run_dir
  max_fault_share = settings.get("max_fault_share", args.max_fault_share)
  print(f"{settings['env']} on {settings['backend']} ({sharding.n_shards(learning.mesh)} x "
        f"{jax.devices()[0].device_kind}): {n_epochs} epochs of "
        f"{steps_per_epoch:,} env steps -> {run_dir}", file=sys.stderr)
  log = MetricsLog(run_dir)
  try:
    epoch_fn, compile_s = compile_epoch(learning, stop)
    stop.check()
    stop.training = True  # from here a Ctrl-C checkpoints what exists
    print(f"compiled the epoch program in {compile_s:.1f} s", file=sys.stderr)
    elapsed0 = start_record(learning, log, compile_s)
    mgr = checkpoint.manager(run_dir)
    t_start = time.perf_counter()
    epoch = learning.start_epoch
    last_saved = epoch or None
    # the time limit is not a Ctrl-C: a scheduler's signal during the final save must not
    # count as the second one that aborts it
    time_up = False
    while epoch < n_epochs and not stop.asked and not time_up:
      t0 = time.perf_counter()
      ts, m = run_interruptible(epoch_fn, ts)
      m = {k: float(v) for k, v in m.items()}
      epoch += 1
      check_finite(m, epoch, last_saved)
      dt = time.perf_counter() - t0
      row = log.append(epoch, int(ts.env_steps), elapsed0 + time.perf_counter() - t_start, m,
                       steps_per_epoch / dt)
      print(progress_line(row, n_epochs, n_epochs * steps_per_epoch), file=sys.stderr)
      check_faults(m, epoch, max_fault_share, last_saved)
      if epoch % settings["checkpoint_every"] == 0 or epoch == n_epochs:
        checkpoint.save(mgr, epoch, ts)
        last_saved = epoch
      if settings.get("policy_every") and epoch % settings["policy_every"] == 0:
        keep_policy(learning, epoch, ts)
      if args.time_limit_s and time.perf_counter() - t_start >= args.time_limit_s:
        print(f"time limit of {args.time_limit_s:.0f} s reached", file=sys.stderr)
        time_up = True
    stopped = stop.asked or time_up
    if stopped and epoch > learning.start_epoch:
      if last_saved != epoch:  # a stop right after a scheduled save needs none of its own
        checkpoint.save(mgr, epoch, ts)
      print(f"checkpointed epoch {epoch} in {run_dir}; continue with --resume", file=sys.stderr)
    elif stopped and epoch == learning.start_epoch:
      print("interrupted before the first epoch ended: nothing new to checkpoint",
            file=sys.stderr)
    peak = (jax.devices()[0].memory_stats() or {}).get("peak_bytes_in_use")
    if peak:
      print(f"peak device memory {peak / 2**30:.2f} GiB", file=sys.stderr)
  finally:
    log.close()
  return 0
