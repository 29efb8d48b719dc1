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
import signal
import sys
import time
from pathlib import Path
from typing import Annotated

import tyro

from agents.config import PRESETS, AgentConfig, preset as preset_settings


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


class UsageError(Exception):
  """A bad argument, reported as one line."""


class DivergedError(Exception):
  """Training produced non-finite losses or weights; reported as one line."""


# Settings a --resume may change (saved back to config.json); any other given with a value
# other than the run's is refused, since the checkpoint was made with it.
RESUME_MAY_CHANGE = ("total_steps", "checkpoint_every", "time_limit_s", "native_threads",
                     "devices", "distributed", "coordinator", "num_processes", "process_id")
# Arguments about this invocation only, never compared with the run's.
INVOCATION_ONLY = ("out", "resume", "init_from", "seeds")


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
  cfg = {k: v for k, v in dataclasses.asdict(args).items() if k != "agent"}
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
    try:
      return TrainArgs(agent=AgentConfig.from_dict(json.loads(saved.read_text())))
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
  """train.py's arguments: flags over cli_defaults(argv)."""
  try:
    return tyro.cli(TrainArgs, args=argv, default=cli_defaults(argv))
  except ValueError as e:  # AgentConfig refused a value
    print(f"train.py: error: {as_flags(str(e))}", file=sys.stderr)
    sys.exit(2)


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
  if args.time_limit_s < 0:
    raise UsageError(f"--time-limit-s must be >= 0, got {args.time_limit_s}")


def resume_settings(args: TrainArgs, saved: dict) -> dict:
  """The run's saved settings with the changes a resume may make; refuses the others."""
  defaults = TrainArgs()
  as_saved = lambda v: list(v) if isinstance(v, tuple) else v
  changed, refused = {}, []
  # run-level settings count as given where they differ from the defaults; the agent's, all
  # of them where args.agent is set (the CLI starts it from the run's own)
  given_settings = [(f.name, getattr(args, f.name)) for f in dataclasses.fields(TrainArgs)
                    if f.name != "agent" and getattr(args, f.name) != getattr(defaults, f.name)]
  if args.agent is not None:
    given_settings += list(agent_settings(args.agent).items())
  for k, given in given_settings:
    if k in INVOCATION_ONLY or k not in saved:
      continue
    if as_saved(given) == as_saved(saved[k]):
      continue
    if k in RESUME_MAY_CHANGE:
      changed[k] = given
    else:
      refused.append(f"--{k.replace('_', '-')} (run: {saved[k]!r}, given: {given!r})")
  if refused:
    raise UsageError("--resume cannot change " + ", ".join(refused) + "; start a new run "
                     "with another --out for that")
  return {**saved, **changed}


def load_init_source(src_dir: Path, agent, env):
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
  src_cfg = json.loads(cfg_path.read_text())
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
    _, src = checkpoint.restore(src_dir, src_agent.init(jax.random.PRNGKey(0)))
  except checkpoint.CheckpointError as e:
    raise UsageError(f"--init-from: {e}") from None
  return src


def main(args: TrainArgs) -> int:
  try:
    if args.seeds:
      return run_several(args)
    return run(args)
  except UsageError as e:
    print(f"train.py: error: {e}", file=sys.stderr)
    return 2
  except DivergedError as e:
    print(f"train.py: error: {e}", file=sys.stderr)
    return 3


def run_several(args: TrainArgs) -> int:
  from agents.seed_runs import run_seeds
  if len(set(args.seeds)) != len(args.seeds):
    raise UsageError(f"--seeds repeats a seed: {list(args.seeds)}")
  if args.seed != TrainArgs().seed:
    raise UsageError("give either --seed or --seeds")
  return run_seeds(main, args, args.seeds, args.out or f"runs/{args.env}")


def run_interruptible(epoch_fn, ts, poll_s: float = 0.05):
  """(state, metrics on the host) of one epoch, run in a worker thread: Python runs signal
  handlers in the main thread only, and not while it blocks inside XLA, so the main thread
  waits here in short joins and a second Ctrl-C can end the process mid-epoch."""
  import threading
  import jax
  out = {}

  def work():
    try:
      new_ts, m = epoch_fn(ts)
      out["result"] = (new_ts, jax.device_get(m))
    except BaseException as e:  # re-raised in the main thread
      out["error"] = e

  worker = threading.Thread(target=work, daemon=True)
  worker.start()
  while worker.is_alive():
    worker.join(poll_s)
  if "error" in out:
    raise out["error"]
  return out["result"]


def check_finite(m: dict, epoch: int, last_saved) -> None:
  bad = [f"{k}={m[k]}" for k in ("critic_loss", "actor_loss", "q_mean")
         if k in m and not math.isfinite(m[k])]
  if not m.get("params_finite", 1.0):
    bad.append("non-finite network weights")
  if bad:
    kept = (f"the last good checkpoint is epoch {last_saved} (--resume continues from it)"
            if last_saved else "no checkpoint was saved")
    raise DivergedError(f"training diverged in epoch {epoch} ({', '.join(bad)}); nothing of "
                        f"it was saved, {kept}. Lower the learning rates or check --env-set")


def run(args: TrainArgs) -> int:
  import jax
  if args.distributed:
    init_distributed(args)
  import mjx_envs
  from mjx_envs.backends import resolve_backend
  from mjx_envs.config import parse_overrides
  from agents import checkpoint, sharding
  from agents.metrics_log import MetricsLog, progress_line
  from agents.training import DDPGHER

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
  start_fresh = not args.resume
  if args.resume:
    if not (run_dir / "config.json").exists():
      raise UsageError(f"--resume: {run_dir} is not a run directory (no config.json)")
    if args.init_from:
      raise UsageError("--resume continues the run's own weights; --init-from is for new runs")
    try:
      saved = json.loads((run_dir / "config.json").read_text())
      saved["env"], saved["backend"]
    except (json.JSONDecodeError, KeyError, TypeError) as e:
      raise UsageError(f"--resume: {run_dir / 'config.json'} is unreadable ({e})") from None
    cfg = resume_settings(args, saved)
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

  steps_per_epoch = agent_cfg.num_envs * env.episode_length * agent_cfg.n_cycles
  n_epochs = max(1, math.ceil(cfg["total_steps"] / steps_per_epoch))
  ts = agent.init(jax.random.PRNGKey(cfg["seed"]))
  start_epoch, elapsed0 = 0, 0.0
  log = MetricsLog(run_dir)
  if not start_fresh:
    try:
      start_epoch, ts = checkpoint.restore(run_dir, ts)
    except checkpoint.CheckpointError as e:
      raise UsageError(f"--resume: {e}") from None
    checkpoint.set_aside_after(run_dir, start_epoch)
  elif args.init_from:
    src = load_init_source(Path(args.init_from), agent, env)
    ts = ts.replace(actor_params=src.actor_params, critic_params=src.critic_params,
                    target_actor_params=src.target_actor_params,
                    target_critic_params=src.target_critic_params,
                    norm_o=src.norm_o, norm_g=src.norm_g)
    ts = sharding.place_training_state(ts, mesh)

  stop = {"asked": False}
  def on_sigint(signum, frame):
    if stop["asked"]:  # the second: abort now, even inside a running epoch
      print("\naborted; the last checkpoint is kept", file=sys.stderr)
      os._exit(130)
    stop["asked"] = True
    print("\ninterrupt: finishing this epoch, then checkpointing (Ctrl-C again to abort)",
          file=sys.stderr)
  previous = signal.signal(signal.SIGINT, on_sigint)
  previous_term = signal.signal(signal.SIGTERM, on_sigint)  # batch schedulers send SIGTERM

  print(f"{cfg['env']} on {backend} ({sharding.n_shards(mesh)} x "
        f"{jax.devices()[0].device_kind}): {n_epochs} epochs of "
        f"{steps_per_epoch:,} env steps -> {run_dir}", file=sys.stderr)
  try:
    t0 = time.perf_counter()
    epoch_fn = agent.jit_epoch(like=ts).lower(ts).compile()
    env.physics.build_kernels()  # warp's kernels, built at first launch
    compile_s = time.perf_counter() - t0
    print(f"compiled the epoch program in {compile_s:.1f} s", file=sys.stderr)
    # the run directory's record starts once the run has started cleanly
    run_dir.mkdir(parents=True, exist_ok=True)
    if start_fresh:
      log.start()
    else:
      elapsed0 = log.truncate(start_epoch)
    (run_dir / "config.json").write_text(json.dumps(cfg, indent=1))  # with a resume's changes
    mgr = checkpoint.manager(run_dir)
    with (run_dir / "compile_times.csv").open("a") as f:
      f.write(f"{start_epoch},{compile_s:.2f}\n")
    t_start = time.perf_counter()
    epoch = start_epoch
    last_saved = start_epoch or None
    while epoch < n_epochs and not stop["asked"]:
      t0 = time.perf_counter()
      ts, m = run_interruptible(epoch_fn, ts)
      m = {k: float(v) for k, v in m.items()}
      epoch += 1
      check_finite(m, epoch, last_saved)
      dt = time.perf_counter() - t0
      row = log.append(epoch, int(ts.env_steps), elapsed0 + time.perf_counter() - t_start, m,
                       steps_per_epoch / dt)
      print(progress_line(row, n_epochs, n_epochs * steps_per_epoch), file=sys.stderr)
      if epoch % cfg["checkpoint_every"] == 0 or epoch == n_epochs:
        checkpoint.save(mgr, epoch, ts)
        last_saved = epoch
      if args.time_limit_s and time.perf_counter() - t_start >= args.time_limit_s:
        print(f"time limit of {args.time_limit_s:.0f} s reached", file=sys.stderr)
        stop["asked"] = True
    if stop["asked"] and mgr.latest_step() != epoch:
      checkpoint.save(mgr, epoch, ts)
      print(f"checkpointed epoch {epoch} in {run_dir}; continue with --resume", file=sys.stderr)
    peak = (jax.devices()[0].memory_stats() or {}).get("peak_bytes_in_use")
    if peak:
      print(f"peak device memory {peak / 2**30:.2f} GiB", file=sys.stderr)
  finally:
    signal.signal(signal.SIGINT, previous)
    signal.signal(signal.SIGTERM, previous_term)
    log.close()
  return 0
