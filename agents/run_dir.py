"""A run directory, read and written in one place: its config.json (train.py writes it; every
reader checks it), the env and agent it describes, its latest good checkpoint (the whole state,
or its weights alone), and the policy alone exported from it (POLICY_FILE: the actor's weights
and the normalizers, well under 1 MB, checked by its SHA-256) or a copy with its replay
emptied. train.py and eval.py go through it.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

POLICY_FILE = "policy.msgpack"
# where train.py --policy-every keeps epochs' policies, one exported policy per epoch
POLICIES_DIR = "policies"
CONFIG_FILE = "config.json"


class RunError(Exception):
  """A run directory that cannot be read; the message is one line."""


class SettingsError(ValueError):
  """Settings that make no env or agent; `part` says which: "agent" (the agent's settings),
  "env_set" (the run's own scene settings), "env" (the scene of those and any given on top)."""

  def __init__(self, part: str, message: str):
    super().__init__(message)
    self.part = part


def config_path(run_dir: Path) -> Path:
  return Path(run_dir) / CONFIG_FILE


def has_config(run_dir: Path) -> bool:
  """Whether run_dir holds a run's settings: what makes it a run directory."""
  return config_path(run_dir).exists()


def read_config(run_dir: Path, required=None) -> dict:
  """The settings of run_dir's config.json, checked (agents/run_config.py: ConfigError naming
  every fault in one line); required: the keys it must hold (default: those of every run)."""
  from agents import run_config
  return run_config.read_config(config_path(run_dir),
                                run_config.REQUIRED if required is None else required)


def write_config(run_dir: Path, settings: dict) -> None:
  config_path(run_dir).write_text(json.dumps(settings, indent=1))


def make_env_and_agent(settings: dict, backend: str, max_envs: int = 0, env_set=(),
                       native_threads: int = 0, mesh=None):
  """(env, agent) of a run's settings: its env with its own scene settings and env_set's
  (KEY=VALUE) on top, its agent's settings; max_envs: the largest vmapped batch the env will
  see (the warp backend sizes its contact pool for it). A fault is a SettingsError."""
  import mjx_envs
  from mjx_envs.config import parse_overrides
  from agents.config import AgentConfig
  try:
    agent_cfg = AgentConfig.from_dict(settings)
  except (ValueError, TypeError) as e:
    raise SettingsError("agent", str(e)) from None
  try:
    own = parse_overrides(settings.get("env_set", ()))
  except (ValueError, TypeError) as e:
    raise SettingsError("env_set", str(e)) from None
  try:
    env = mjx_envs.make(settings["env"], backend=backend, native_threads=native_threads,
                        max_envs=max_envs, **{**own, **parse_overrides(env_set)})
  except (ValueError, TypeError) as e:
    raise SettingsError("env", str(e)) from None
  return env, make_agent(env, settings, mesh, agent_cfg)


def make_agent(env, settings: dict, mesh=None, agent_cfg=None):
  """The agent of a run's settings on env (agent_cfg: those settings, already parsed)."""
  from agents.config import AgentConfig
  from agents.training import DDPGHER
  try:
    return DDPGHER(env, agent_cfg or AgentConfig.from_dict(settings), mesh)
  except (ValueError, TypeError) as e:
    raise SettingsError("agent", str(e)) from None


def _config(run_dir: Path) -> dict:
  run_dir = Path(run_dir)
  if not run_dir.is_dir():
    raise RunError(f"{run_dir} is not a directory")
  if not has_config(run_dir):
    raise RunError(f"{run_dir} is not a run directory (no {CONFIG_FILE})")
  from agents.run_config import ConfigError
  try:
    return read_config(run_dir)
  except ConfigError as e:
    raise RunError(str(e)) from None


def _env_and_agent(run_dir: Path, settings: dict, backend: str, max_envs: int, env_set):
  cfg_path = config_path(run_dir)
  try:
    return make_env_and_agent(settings, backend, max_envs, env_set)
  except SettingsError as e:
    if e.part == "agent":
      raise RunError(f"{cfg_path}: bad agent settings ({e})") from None
    if e.part == "env_set":
      raise RunError(f"{cfg_path}: bad env_set ({e})") from None
    raise RunError(f"--env-set: {e}") from None


def export_policy(run_dir: Path, out: Path, raw_actor: bool = False) -> int:
  """Write a run's latest good policy to out/ (config.json, metrics.csv, POLICY_FILE and its
  digest); returns its epoch. raw_actor: the actor as learned, not its average (a run of
  policy_average; elsewhere the two are one)."""
  import shutil
  _, agent, weights, epoch, _ = load_weights_checked(run_dir, "native")
  out = Path(out)
  out.mkdir(parents=True, exist_ok=True)
  write_policy(out, read_config(run_dir), _policy_of(agent, weights, raw_actor), epoch,
               int(weights.env_steps))
  if (Path(run_dir) / "metrics.csv").exists():
    shutil.copy(Path(run_dir) / "metrics.csv", out / "metrics.csv")
  return epoch


def write_policy(out: Path, settings: dict, policy, epoch: int, env_steps: int) -> None:
  """out/ as an exported policy that load_policy reads: POLICY_FILE (the policy's actor
  weights and normalizers, its epoch and env steps), its digest, and config.json (settings)."""
  from flax import serialization
  blob = serialization.to_bytes({"actor_params": policy.actor_params, "norm_o": policy.norm_o,
                                 "norm_g": policy.norm_g, "epoch": epoch,
                                 "env_steps": env_steps})
  out = Path(out)
  (out / POLICY_FILE).write_bytes(blob)
  (out / (POLICY_FILE + ".sha256")).write_text(hashlib.sha256(blob).hexdigest() + "\n")
  write_config(out, settings)


def keep_policy(run_dir: Path, settings: dict, policy, epoch: int, env_steps: int) -> Path:
  """The policy of `epoch` written to run_dir/policies/EPOCH (write_policy's files), whole or
  not at all: it is written beside and renamed into place; one a resume passes again is first
  renamed aside (.EPOCH.old) and removed after, so that a kill at any point leaves a whole
  policy of that epoch (kept_policy_dirs reads one set aside). Returns its directory."""
  import shutil
  kept = Path(run_dir) / POLICIES_DIR
  kept.mkdir(parents=True, exist_ok=True)
  final, tmp, aside = kept / str(epoch), kept / f".{epoch}.tmp", kept / f".{epoch}.old"
  shutil.rmtree(tmp, ignore_errors=True)
  tmp.mkdir()
  write_policy(tmp, settings, policy, epoch, env_steps)
  if final.exists():
    shutil.rmtree(aside, ignore_errors=True)
    final.rename(aside)
  tmp.rename(final)
  shutil.rmtree(aside, ignore_errors=True)
  return final


def kept_policy_dirs(run_dir: Path) -> dict[int, Path]:
  """The run's whole kept policies by epoch: policies/EPOCH, or where a kill in keep_policy
  left none, the one it had set aside (.EPOCH.old); unfinished .EPOCH.tmp folders left out."""
  kept = Path(run_dir) / POLICIES_DIR
  placed, aside = {}, {}
  for p in (kept.iterdir() if kept.is_dir() else ()):
    if not (p / POLICY_FILE).exists():
      continue
    if p.name.isdigit():
      placed[int(p.name)] = p
    elif p.name.startswith(".") and p.name.endswith(".old") and p.name[1:-4].isdigit():
      aside[int(p.name[1:-4])] = p
  return {**aside, **placed}


def _policy_of(agent, weights, raw_actor: bool):
  """The test policy of a checkpoint's weights (the average where the run keeps one), or with
  raw_actor the actor as learned."""
  return agent.policy(weights) if raw_actor else agent.test_policy(weights)


def load_policy(run_dir: Path, backend: str, max_envs: int = 0, env_set=(),
                allow_unverified: bool = False, raw_actor: bool = False):
  """(env, Policy, epoch, env steps, verified) of a run's latest good checkpoint, or of an
  exported policy (a directory with POLICY_FILE, always verified by its digest); raw_actor:
  a run's actor as learned rather than the average a run of policy_average tests."""
  run_dir = Path(run_dir)
  path = run_dir / POLICY_FILE
  if not path.exists():
    env, agent, weights, epoch, verified = load_weights_checked(run_dir, backend, max_envs,
                                                                env_set, allow_unverified)
    return (env, _policy_of(agent, weights, raw_actor), epoch, int(weights.env_steps),
            verified)
  if raw_actor:
    raise RunError(f"{run_dir} is an exported policy, which holds one actor: export the run "
                   "with --raw-actor instead")
  settings = _config(run_dir)
  env, agent = _env_and_agent(run_dir, settings, backend, max_envs, env_set)
  policy, epoch, env_steps = read_exported_policy(run_dir, agent, settings["env"])
  return env, policy, epoch, env_steps, True


def read_exported_policy(policy_dir: Path, agent, env_name: str):
  """(Policy, epoch, env steps) of an exported policy (POLICY_FILE, checked by its digest)
  for `agent`, whose networks it must fit; RunError where it is damaged or does not fit."""
  import jax
  import numpy as np
  from flax import serialization
  path = Path(policy_dir) / POLICY_FILE
  if not path.exists():
    raise RunError(f"{policy_dir} holds no exported policy ({POLICY_FILE} missing)")
  blob = path.read_bytes()
  digest = Path(policy_dir) / (POLICY_FILE + ".sha256")
  if not digest.exists() or digest.read_text().strip() != hashlib.sha256(blob).hexdigest():
    raise RunError(f"{path} is damaged or has no {digest.name} (its SHA-256 does not match)")
  ts = agent.state_shapes()
  like = {"actor_params": ts.actor_params, "norm_o": ts.norm_o, "norm_g": ts.norm_g,
          "epoch": 0, "env_steps": 0}
  try:
    saved = serialization.from_bytes(like, blob)
  except Exception as e:  # msgpack reports a wrong shape or structure in many forms
    raise RunError(f"{path} does not fit a {env_name} policy ({type(e).__name__})") from None
  shapes = lambda tree: [getattr(x, "shape", None) for x in jax.tree.leaves(tree)]
  if shapes(saved["actor_params"]) != shapes(like["actor_params"]) or \
      shapes(saved["norm_o"]) != shapes(like["norm_o"]):
    raise RunError(f"{path} does not fit a {env_name} policy (other network shapes)")
  leaves = jax.tree.leaves((saved["actor_params"], saved["norm_o"], saved["norm_g"]))
  if not all(np.isfinite(np.asarray(x)).all() for x in leaves):
    raise RunError(f"{path} holds non-finite weights")
  policy = agent.policy(ts).replace(actor_params=saved["actor_params"],
                                    norm_o=saved["norm_o"], norm_g=saved["norm_g"])
  return policy, int(saved["epoch"]), int(saved["env_steps"])


def load_run(run_dir: Path, backend: str, max_envs: int = 0, env_set=(),
             allow_unverified: bool = False):
  """(env, agent, training state, epoch) of a run's latest good checkpoint; max_envs: the
  largest vmapped batch the env will see (the warp backend sizes its contact pool for it);
  env_set: KEY=VALUE settings applied over the run's own; a checkpoint without readable
  checksums only where allow_unverified."""
  return load_run_checked(run_dir, backend, max_envs, env_set, allow_unverified)[:4]


def load_run_checked(run_dir: Path, backend: str, max_envs: int = 0, env_set=(),
                     allow_unverified: bool = False):
  """load_run's (env, agent, training state, epoch) and whether its checksums verified."""
  from agents import checkpoint
  # restored into the state's shapes (nothing allocated before the restore: the replay of a
  # GPU run takes GBs), on one device, as the agent is made without the mesh
  restore = lambda agent: checkpoint.restore_checked(run_dir, agent.state_shapes(),
                                                     allow_unverified=allow_unverified)
  return _load_checked(run_dir, backend, max_envs, env_set, restore)


def load_weights_checked(run_dir: Path, backend: str, max_envs: int = 0, env_set=(),
                         allow_unverified: bool = False):
  """(env, agent, Weights, epoch, verified) of a run's latest good checkpoint, read from its
  weights item alone (agents/checkpoint.py: the replay is never read)."""
  from agents import checkpoint
  restore = lambda agent: checkpoint.restore_weights(run_dir, agent.state_shapes(),
                                                     allow_unverified=allow_unverified)
  return _load_checked(run_dir, backend, max_envs, env_set, restore)


def _load_checked(run_dir: Path, backend: str, max_envs: int, env_set, restore):
  """(env, agent, what restore(agent) -> (epoch, it, verified) restored, epoch, verified),
  each fault a RunError."""
  from agents import checkpoint
  run_dir = Path(run_dir)
  settings = _config(run_dir)
  if checkpoint.latest_epoch(run_dir) is None:
    raise RunError(f"{run_dir} has no checkpoint (train longer, or check --out)")
  env, agent = _env_and_agent(run_dir, settings, backend, max_envs, env_set)
  try:
    epoch, restored, verified = restore(agent)
  except checkpoint.CheckpointError as e:
    raise RunError(f"cannot restore {run_dir}: {e}") from None
  if not bool(agent.params_finite(restored)):
    raise RunError(f"the checkpoint of epoch {epoch} in {run_dir} holds non-finite weights")
  return env, agent, restored, epoch, verified


def slim_run(src: Path, dst: Path) -> tuple[int, int]:
  """Copy the run in src to dst with its latest good checkpoint's replay emptied and shrunk to
  the smallest its settings allow (one cycle of episodes, and one batch): the sweep needs only
  the weights and the normaliser. Kept policies (policies/) are copied as they are. Returns
  (epoch, the copy's buffer size)."""
  import shutil
  import jax
  from agents import checkpoint
  env, agent, ts, epoch = load_run(src, "auto")
  settings = read_config(src)
  settings["buffer_size"] = max(agent.cfg.num_envs * env.episode_length, agent.cfg.batch_size)
  small = make_agent(env, settings)
  ts = ts.replace(replay=small.init(jax.random.PRNGKey(0)).replay)
  Path(dst).mkdir(parents=True, exist_ok=True)
  write_config(dst, settings)
  for name in ("metrics.csv", "compile_times.csv"):
    if (Path(src) / name).exists():
      shutil.copy(Path(src) / name, Path(dst) / name)
  if (Path(src) / POLICIES_DIR).is_dir():  # the kept policies are small: they travel too
    shutil.copytree(Path(src) / POLICIES_DIR, Path(dst) / POLICIES_DIR,
                    ignore=shutil.ignore_patterns(".*.tmp"))
  checkpoint.save(checkpoint.manager(dst), epoch, ts)
  return epoch, settings["buffer_size"]
