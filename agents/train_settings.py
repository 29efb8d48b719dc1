"""The settings of a training run: train.py's arguments (TrainArgs), what a new run resolves
them to (the agent's from --preset), and the rules of a resume (what it may change, what it
refuses). agents/train_run.py sets the run up from them and trains it.
"""

from __future__ import annotations

import dataclasses
import math
import re
import sys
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
  sample_efficient (the best success per env step measured on Wall: 16 envs, 64 x 256
  gradient steps per cycle, critic layer norm) or fetch (the best measured on PickAndPlace and
  Slide: 4 envs, 50 cycles of 40 x 256 gradient steps, critic layer norm)."""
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
  policy_every: int = 0
  """Also keep the test policy of every this many epochs, alone and never rotated away (as
  `eval.py export` writes one, under 1 MB), in RUN/policies/EPOCH: `eval.py RUN/policies/EPOCH`
  sweeps it, e.g. to see how far a run's policy moves between epochs (0: keep none; the
  checkpoints keep the last two epochs' only)."""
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


# Settings a --resume may change (saved back to config.json); any other given with a value
# other than the run's is refused, since the checkpoint was made with it.
RESUME_MAY_CHANGE = ("total_steps", "checkpoint_every", "policy_every", "time_limit_s",
                     "max_fault_share", "native_threads", "devices", "distributed", "coordinator",
                     "num_processes", "process_id")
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
  settings = {k: v for k, v in dataclasses.asdict(args).items()
              if k not in ("agent", "given_flags", "allow_unverified")}
  return {**settings, **agent_settings(agent), "backend": backend}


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
  from agents.run_dir import has_config, read_config
  if first.resume and has_config(run_dir_of(first)):
    try:
      return TrainArgs(agent=AgentConfig.from_dict(read_config(run_dir_of(first))))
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
  if args.policy_every < 0:
    raise UsageError(f"--policy-every must be >= 0 (0: keep no policies), got {args.policy_every}")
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


def run_settings(args: TrainArgs, run_dir: Path, backend: str) -> tuple[dict, bool]:
  """(settings as config.json holds them, whether the run starts from epoch 0) of the run
  in run_dir: a resume's saved ones with the changes it may make, or a new run's; refuses a
  resume of no run, a new run over one that checkpointed and bad counts, in one line."""
  from agents import checkpoint
  from agents.run_config import ConfigError
  from agents.run_dir import CONFIG_FILE, has_config, read_config
  start_fresh = not args.resume
  if args.resume:
    if not has_config(run_dir):
      raise UsageError(f"--resume: {run_dir} is not a run directory (no {CONFIG_FILE})")
    if args.init_from:
      raise UsageError("--resume continues the run's own weights; --init-from is for new runs")
    try:
      saved = read_config(run_dir)
    except ConfigError as e:
      raise UsageError(f"--resume: {e}") from None
    settings = resume_settings(args, saved, backend)
    if checkpoint.latest_epoch(run_dir) is None:
      print(f"{run_dir} has no checkpoint yet (its start was cut off): starting it from "
            "epoch 0 with its saved settings", file=sys.stderr)
      start_fresh = True
  else:
    if has_config(run_dir):
      if checkpoint.latest_epoch(run_dir) is not None:
        raise UsageError(f"{run_dir} already holds a run: continue it with --resume, or choose "
                         "another --out")
      print(f"{run_dir} holds a run that never checkpointed: starting it anew",
            file=sys.stderr)
    settings = resolve(args, backend)
    if settings["num_test_envs"] < 1:
      raise UsageError(f"--num-test-envs must be at least 1, got {settings['num_test_envs']}")
  if args.init_from and not (Path(args.init_from) / "checkpoints").exists():
    raise UsageError(f"--init-from: no checkpoints in {args.init_from}")
  settings["time_limit_s"] = args.time_limit_s  # this invocation's limit, recorded
  return settings, start_fresh
