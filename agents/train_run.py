"""The training run behind train.py: its arguments, the settings a run resolves to, the
checks of a new or resumed run directory, and the loop (compile, epochs, metrics,
checkpoints, interruption). train.py is the CLI over `main`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import sys
import time
from pathlib import Path
from typing import Annotated

import tyro

from agents.config import PRESETS, AgentConfig, preset as preset_settings
from agents.stop import Interrupted, StopRequest, in_worker, install_stop


@dataclasses.dataclass
class TrainArgs:
  env: str = "wall"
  """Env name (see mjx_envs.names())."""
  backend: str = "auto"
  """Physics backend: auto (native on a CPU; warp on one GPU, mjx on several or without
  warp-lang), mjx, warp (MuJoCo Warp through MJX, one GPU) or native."""
  preset: str = "default"
  """Settings left unset come from: default (the backend's defaults, README), paper (the
  published baselines HER setup: 38 envs, 50 x 40 gradient steps per epoch, batch 19 x 256) or
  sample_efficient (the best success per env step measured: 16 envs, 64 x 256 gradient steps
  per cycle, critic layer norm)."""
  env_set: tuple[str, ...] = ()
  """Env config overrides KEY=VALUE (mjx_envs.config.TaskConfig fields), e.g.
  --env-set box_solref="(0.02,0.25)" n_substeps=6; saved with the run, used by eval.py."""
  total_steps: int = 100_000_000
  """Exploration env steps to train for (rounded up to whole epochs)."""
  seed: int = 0
  """Seed of the networks, exploration and env sampling."""
  seeds: tuple[int, ...] = ()
  """Train these seeds side by side instead (one process each, sharing the device), into
  OUT-sSEED (OUT default runs/ENV); --resume resumes each."""
  out: str | None = None
  """Run directory (default runs/ENV-sSEED)."""
  resume: bool = False
  """Continue the run in --out from its latest checkpoint."""
  init_from: str | None = None
  """Start from the weights and normalizer of another run directory's latest checkpoint."""
  checkpoint_every: int = 5
  """Checkpoint every this many epochs (and at the end, and on Ctrl-C)."""
  time_limit_s: float = 0.0
  """Stop and checkpoint after the first epoch that ends this many seconds after training
  started in this process (0: no limit); continue later with --resume."""
  max_fault_share: float = 0.5
  """Stop the run (exit 3) after an epoch in which more than this share of the episodes had a
  physics fault: its metrics would describe too few episodes (1: never stop)."""
  allow_unverified: bool = False
  """With --resume or --init-from: restore a checkpoint without readable checksums
  (sha256sums.json) instead of passing over it."""
  native_threads: int = 0
  """CPU threads of the native backend (0: all)."""
  devices: int | None = None
  """Devices to shard envs, replay and batches over (default: all local devices)."""
  distributed: bool = False
  """Call jax.distributed.initialize() first (multi-host; see the README)."""
  coordinator: str | None = None
  """With --distributed: host:port of process 0 (default: detected from the cluster)."""
  num_processes: int | None = None
  """With --distributed: number of processes (default: detected)."""
  process_id: int | None = None
  """With --distributed: this process's index (default: detected)."""
  agent: Annotated[AgentConfig | None, tyro.conf.OmitArgPrefixes,
                   tyro.conf.AvoidSubcommands] = None
  """The learner's settings; None: those of --preset (the backend's defaults, README) for a new
  run, the run's own for --resume. The CLI shows and starts from the same, and the flags given
  replace single fields."""
  given_flags: tyro.conf.Suppress[tuple[str, ...] | None] = None
  """The settings named on the command line (set by parse_args): --resume compares these with
  the run's. None (arguments made in code): those that differ from the defaults."""


class UsageError(Exception):
  """A bad argument, reported as one line."""


class DivergedError(Exception):
  """Training produced non-finite losses or weights; reported as one line."""


class FaultError(Exception):
  """Too many episodes of an epoch had a physics fault; reported as one line."""




# Settings a --resume may change (saved back to config.json); any other given with a value
# other than the run's is refused, since the checkpoint was made with it.
RESUME_MAY_CHANGE = ("total_steps", "checkpoint_every", "time_limit_s", "max_fault_share",
                     "native_threads", "devices", "distributed", "coordinator", "num_processes",
                     "process_id")
# Arguments about this invocation only, never compared with the run's.
INVOCATION_ONLY = ("out", "resume", "init_from", "seeds", "allow_unverified", "given_flags")


def agent_settings(agent: AgentConfig) -> dict:
  """An AgentConfig as config.json holds it (test envs resolved)."""
  return {**dataclasses.asdict(agent), "num_test_envs": agent.test_envs}


def resolve(args: TrainArgs, backend: str) -> dict:
  """The settings of a new run as config.json holds them: flat, the agent's from --preset
  where args.agent is None."""
  try:
    agent = args.agent or preset_settings(args.preset, backend)
  except ValueError as e:
    raise UsageError(f"--preset: {e}") from None
  cfg = {k: v for k, v in dataclasses.asdict(args).items()
         if k not in ("agent", "given_flags", "allow_unverified")}
  return {**cfg, **agent_settings(agent), "backend": backend}


def run_dir_of(args: TrainArgs) -> Path:
  """The run directory: --out, or runs/ENV-sSEED."""
  return Path(args.out or f"runs/{args.env}-s{args.seed}")


def cli_defaults(argv: list[str]) -> TrainArgs:
  """The defaults the CLI parses argv against: the agent settings of --preset for the backend
  this machine resolves --backend to or, with --resume, the run's saved ones."""
  import jax
  from mjx_envs.backends import resolve_backend
  first = tyro.cli(TrainArgs, args=[a for a in argv if a not in ("-h", "--help")],
                   default=TrainArgs(agent=AgentConfig()))
  saved = run_dir_of(first) / "config.json"
  if first.resume and saved.exists():
    from agents.run_config import read_config
    try:
      return TrainArgs(agent=AgentConfig.from_dict(read_config(saved)))
    except (ValueError, TypeError):
      return TrainArgs(agent=AgentConfig())  # run() reports the unreadable config
  if first.distributed:  # before anything asks JAX for its devices
    init_distributed(first)
  try:
    backend = resolve_backend(first.backend, max_envs=1,
                              n_devices=first.devices or jax.device_count())
    return TrainArgs(agent=preset_settings(first.preset, backend))
  except ValueError:
    return TrainArgs(agent=AgentConfig())  # run() reports the bad --backend or --preset


def parse_args(argv: list[str]) -> TrainArgs:
  """train.py's arguments: flags over cli_defaults(argv), with the settings argv names."""
  try:
    args = tyro.cli(TrainArgs, args=argv, default=cli_defaults(argv))
  except ValueError as e:  # AgentConfig refused a value
    print(f"train.py: error: {as_flags(str(e))}", file=sys.stderr)
    sys.exit(2)
  return dataclasses.replace(args, given_flags=flags_in(argv))


def flags_in(argv: list[str]) -> tuple[str, ...]:
  """The settings argv names: --num-envs 4, --num-envs=4, --critic-layer-norm and
  --no-critic-layer-norm all name num_envs or critic_layer_norm."""
  names = {f.name for f in dataclasses.fields(TrainArgs) + dataclasses.fields(AgentConfig)}
  found = []
  for a in argv:
    if not a.startswith("--"):
      continue
    name = a[2:].split("=", 1)[0].replace("-", "_")
    if name not in names and name.startswith("no_"):
      name = name[3:]
    if name in names and name not in found:
      found.append(name)
  return tuple(found)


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


def init_distributed(args: TrainArgs) -> None:
  import jax
  if not jax.distributed.is_initialized():
    jax.distributed.initialize(coordinator_address=args.coordinator,
                               num_processes=args.num_processes, process_id=args.process_id)


def as_flags(message: str) -> str:
  """A config error with its field names written as this CLI's flags (num_envs -> --num-envs)."""
  for f in dataclasses.fields(TrainArgs) + dataclasses.fields(AgentConfig):
    message = re.sub(rf"(?<![-\w]){f.name}(?!\w)", "--" + f.name.replace("_", "-"), message)
  return message


def check_counts(args: TrainArgs) -> None:
  """Refuse counts the loop cannot run with, naming the flag (and an unknown preset)."""
  if args.preset not in PRESETS:
    raise UsageError(f"unknown --preset {args.preset!r}; valid: {', '.join(PRESETS)}")
  for name in ("total_steps", "checkpoint_every"):
    if getattr(args, name) < 1:
      raise UsageError(f"--{name.replace('_', '-')} must be at least 1, got {getattr(args, name)}")
  if not (math.isfinite(args.time_limit_s) and args.time_limit_s >= 0):
    raise UsageError(f"--time-limit-s must be a finite number >= 0 (0: no limit), got "
                     f"{args.time_limit_s}")
  if not 0 <= args.max_fault_share <= 1:  # NaN fails too
    raise UsageError(f"--max-fault-share must be in [0, 1], got {args.max_fault_share}")
  for name in ("native_threads", "devices", "num_processes", "process_id"):
    if (getattr(args, name) or 0) < 0:
      raise UsageError(f"--{name.replace('_', '-')} must be >= 0, got {getattr(args, name)}")


def given_settings(args: TrainArgs, backend: str) -> list[tuple[str, object]]:
  """(setting, value) of each setting given: those argv named (args.given_flags) or, for
  arguments made in code, the run-level ones that differ from the defaults and all of the
  agent's where args.agent is set (the CLI starts it from the run's own)."""
  agent = agent_settings(args.agent) if args.agent is not None else {}
  value = lambda k: backend if k == "backend" else agent[k] if k in agent else getattr(args, k)
  if args.given_flags is not None:
    return [(k, value(k)) for k in args.given_flags
            if k in agent or (k != "agent" and hasattr(args, k))]
  defaults = TrainArgs()
  run_level = [f.name for f in dataclasses.fields(TrainArgs)
               if f.name != "agent" and getattr(args, f.name) != getattr(defaults, f.name)]
  return [(k, value(k)) for k in run_level] + list(agent.items())


def resume_settings(args: TrainArgs, saved: dict, backend: str | None = None) -> dict:
  """The run's saved settings with the changes a resume may make; refuses the others.
  backend: what this machine resolves --backend to (compared with the run's)."""
  as_saved = lambda v: list(v) if isinstance(v, tuple) else v
  changed, refused = {}, []
  run_defaults = dataclasses.asdict(TrainArgs())
  agent_defaults = agent_settings(AgentConfig())
  for k, given in given_settings(args, backend or args.backend):
    if k in INVOCATION_ONLY:
      continue
    # a setting an older run did not record is the default it ran with
    before = saved.get(k, {**run_defaults, **agent_defaults}.get(k))
    if as_saved(given) == as_saved(before):
      continue
    if k in RESUME_MAY_CHANGE:
      changed[k] = given
    elif k in saved or k in agent_defaults:
      refused.append(f"--{k.replace('_', '-')} (run: {before!r}, given: {given!r})")
  if refused:
    raise UsageError("--resume cannot change " + ", ".join(refused) + "; start a new run "
                     "with another --out for that")
  return {**saved, **changed}


def load_init_source(src_dir: Path, agent, env, allow_unverified: bool = False):
  """The weights and normalizers of another run's latest good checkpoint, refused in one line
  if its networks do not fit this env."""
  import jax
  import mjx_envs
  from mjx_envs.config import parse_overrides
  from agents import checkpoint
  from agents.training import DDPGHER
  cfg_path = src_dir / "config.json"
  if not cfg_path.exists():
    raise UsageError(f"--init-from: {src_dir} is not a run directory (no config.json)")
  from agents.run_config import ConfigError, read_config
  try:
    src_cfg = read_config(cfg_path)
  except ConfigError as e:
    raise UsageError(f"--init-from: {e}") from None
  # the source's own shapes (its replay may differ from ours); native: no device memory
  src_env = mjx_envs.make(src_cfg["env"], backend="native",
                          **parse_overrides(src_cfg.get("env_set", ())))
  if (src_env.observation_size, src_env.goal_size) != (env.observation_size, env.goal_size):
    raise UsageError(
        f"--init-from: {src_dir} is a {src_cfg['env']} run (observation {src_env.observation_size}"
        f", goal {src_env.goal_size}); {env.name} needs observation {env.observation_size}, goal "
        f"{env.goal_size}")
  src_agent = DDPGHER(src_env, AgentConfig.from_dict(src_cfg))
  # compared by shape before anything is restored (nothing allocated for either)
  def net_shapes(a):
    ts = jax.eval_shape(a._init, jax.random.PRNGKey(0))
    return jax.tree.map(lambda x: x.shape, (ts.actor_params, ts.critic_params))
  theirs, ours = net_shapes(src_agent), net_shapes(agent)
  if jax.tree.structure(theirs) != jax.tree.structure(ours) or \
      jax.tree.leaves(theirs) != jax.tree.leaves(ours):
    raise UsageError(
        f"--init-from: the networks of {src_dir} (hidden {src_agent.cfg.hidden}, critic layer "
        f"norm {src_agent.cfg.critic_layer_norm}) do not fit this run's (hidden "
        f"{agent.cfg.hidden}, critic layer norm {agent.cfg.critic_layer_norm})")
  try:
    _, src = checkpoint.restore(src_dir, src_agent.init(jax.random.PRNGKey(0)),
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
  ck = run_dir / "checkpoints"
  if ck.exists() and not ck.is_dir():
    raise UsageError(f"{ck} is not a directory; move it away")
  for p in (run_dir, ck, run_dir / "metrics.csv", run_dir / "config.json"):
    if p.exists() and not os.access(p, os.W_OK | (os.X_OK if p.is_dir() else 0)):
      raise UsageError(f"{p} is not writable")


def state_bytes(agent) -> int:
  """Bytes of the agent's training state (the replay, mostly), allocating nothing."""
  import jax
  shapes = jax.eval_shape(agent._init, jax.random.PRNGKey(0))
  return sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(shapes))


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
    return train(args, run_dir, backend, stop)
  finally:
    stop.training = False
    if lock is not None:
      lock.release()


def train(args: TrainArgs, run_dir: Path, backend: str, stop: StopRequest) -> int:
  """The run in run_dir (locked): settings, set-up, compile, then the epochs."""
  import jax
  import mjx_envs
  from mjx_envs.config import parse_overrides
  from agents import checkpoint, sharding
  from agents.metrics_log import MetricsLog, progress_line
  from agents.run_config import ConfigError, read_config
  from agents.training import DDPGHER

  check_writable(run_dir)
  start_fresh = not args.resume
  if args.resume:
    if not (run_dir / "config.json").exists():
      raise UsageError(f"--resume: {run_dir} is not a run directory (no config.json)")
    if args.init_from:
      raise UsageError("--resume continues the run's own weights; --init-from is for new runs")
    try:
      saved = read_config(run_dir / "config.json")
    except ConfigError as e:
      raise UsageError(f"--resume: {e}") from None
    cfg = resume_settings(args, saved, backend)
    backend = cfg["backend"]
    if checkpoint.latest_epoch(run_dir) is None:
      print(f"{run_dir} has no checkpoint yet (its start was cut off): starting it from "
            "epoch 0 with its saved settings", file=sys.stderr)
      start_fresh = True
  else:
    if (run_dir / "config.json").exists():
      if checkpoint.latest_epoch(run_dir) is not None:
        raise UsageError(f"{run_dir} already holds a run: continue it with --resume, or choose "
                         "another --out")
      print(f"{run_dir} holds a run that never checkpointed: starting it anew",
            file=sys.stderr)
    cfg = resolve(args, backend)
    if cfg["num_test_envs"] < 1:
      raise UsageError(f"--num-test-envs must be at least 1, got {cfg['num_test_envs']}")
  if args.init_from and not (Path(args.init_from) / "checkpoints").exists():
    raise UsageError(f"--init-from: no checkpoints in {args.init_from}")

  cfg["time_limit_s"] = args.time_limit_s  # this invocation's limit, recorded
  max_fault_share = cfg.get("max_fault_share", args.max_fault_share)
  try:
    agent_cfg = AgentConfig.from_dict(cfg)
  except (ValueError, TypeError) as e:
    raise UsageError(as_flags(str(e))) from None
  if backend == "warp" and args.devices not in (None, 1):
    raise UsageError("the warp backend runs on one device (--devices 1)")
  try:
    # warp sizes its contact pool for the most envs of one rollout: exploration plus test
    env = mjx_envs.make(cfg["env"], backend=backend, native_threads=cfg["native_threads"],
                        max_envs=cfg["num_envs"] + cfg["num_test_envs"],
                        **parse_overrides(cfg.get("env_set", ())))
  except (ValueError, TypeError) as e:
    raise UsageError(f"--env-set: {e}") from None
  try:
    mesh = sharding.make_mesh(args.devices)
    agent = DDPGHER(env, agent_cfg, mesh)
  except ValueError as e:
    raise UsageError(as_flags(str(e))) from None
  check_memory(agent, sharding.n_shards(mesh))
  check_disk(run_dir, agent)
  stop.check()

  steps_per_epoch = agent_cfg.num_envs * env.episode_length * agent_cfg.n_cycles
  n_epochs = max(1, math.ceil(cfg["total_steps"] / steps_per_epoch))
  ts = in_worker(agent.init, jax.random.PRNGKey(cfg["seed"]), stop=stop)
  start_epoch, elapsed0 = 0, 0.0
  log = MetricsLog(run_dir)
  if not start_fresh:
    try:
      start_epoch, ts = checkpoint.restore(run_dir, ts, allow_unverified=args.allow_unverified)
    except checkpoint.CheckpointError as e:
      raise UsageError(f"--resume: {e}") from None
    if start_epoch >= n_epochs:  # nothing to do: the run directory is left as it is
      print(f"{run_dir} has trained {start_epoch} epochs ({int(ts.env_steps):,} env steps), "
            f"all of the {n_epochs} that --total-steps {cfg['total_steps']:,} asks for: nothing "
            "to train, nothing changed (a larger --total-steps continues it)", file=sys.stderr)
      return 0
  elif args.init_from:
    src = load_init_source(Path(args.init_from), agent, env, args.allow_unverified)
    ts = ts.replace(actor_params=src.actor_params, critic_params=src.critic_params,
                    target_actor_params=src.target_actor_params,
                    target_critic_params=src.target_critic_params,
                    norm_o=src.norm_o, norm_g=src.norm_g)
    ts = sharding.place_training_state(ts, mesh)
  stop.check()

  print(f"{cfg['env']} on {backend} ({sharding.n_shards(mesh)} x "
        f"{jax.devices()[0].device_kind}): {n_epochs} epochs of "
        f"{steps_per_epoch:,} env steps -> {run_dir}", file=sys.stderr)
  try:
    t0 = time.perf_counter()
    epoch_fn = in_worker(lambda: agent.jit_epoch(like=ts).lower(ts).compile(), stop=stop)
    env.physics.build_kernels()  # warp's kernels, built at first launch
    compile_s = time.perf_counter() - t0
    stop.check()
    stop.training = True  # from here a Ctrl-C checkpoints what exists
    print(f"compiled the epoch program in {compile_s:.1f} s", file=sys.stderr)
    # the run directory's record starts once the run has started cleanly
    run_dir.mkdir(parents=True, exist_ok=True)
    say = lambda msg: print(msg, file=sys.stderr)
    if start_fresh:
      log.start()
    else:
      elapsed0 = log.resume(start_epoch, say)
    checkpoint.set_aside_after(run_dir, start_epoch, say)
    (run_dir / "config.json").write_text(json.dumps(cfg, indent=1))  # with a resume's changes
    mgr = checkpoint.manager(run_dir)
    with (run_dir / "compile_times.csv").open("a") as f:
      f.write(f"{start_epoch},{compile_s:.2f}\n")
    t_start = time.perf_counter()
    epoch = start_epoch
    last_saved = start_epoch or None
    while epoch < n_epochs and not stop.asked:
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
      if epoch % cfg["checkpoint_every"] == 0 or epoch == n_epochs:
        checkpoint.save(mgr, epoch, ts)
        last_saved = epoch
      if args.time_limit_s and time.perf_counter() - t_start >= args.time_limit_s:
        print(f"time limit of {args.time_limit_s:.0f} s reached", file=sys.stderr)
        stop.asked = True
    if stop.asked and epoch > start_epoch and last_saved != epoch:
      checkpoint.save(mgr, epoch, ts)
      print(f"checkpointed epoch {epoch} in {run_dir}; continue with --resume", file=sys.stderr)
    elif stop.asked and epoch == start_epoch:
      print("interrupted before the first epoch ended: nothing new to checkpoint",
            file=sys.stderr)
    peak = (jax.devices()[0].memory_stats() or {}).get("peak_bytes_in_use")
    if peak:
      print(f"peak device memory {peak / 2**30:.2f} GiB", file=sys.stderr)
  finally:
    log.close()
  return 0
