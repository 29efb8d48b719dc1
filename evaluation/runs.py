"""A trained run read back: its env (with its own scene settings, and any asked for on top),
its agent and its latest good checkpoint. What eval.py and the benches evaluate."""

from __future__ import annotations

import json
from pathlib import Path


class RunError(Exception):
  """A run directory that cannot be read; the message is one line."""


def load_run(run_dir: Path, backend: str, mesh=None, max_envs: int = 0, env_set=()):
  """(env, agent, training state, epoch) of a run's latest good checkpoint; max_envs: the
  largest vmapped batch the env will see (the warp backend sizes its contact pool for it);
  env_set: KEY=VALUE settings applied over the run's own."""
  import jax
  import mjx_envs
  from mjx_envs.config import parse_overrides
  from agents import checkpoint
  from agents.config import AgentConfig
  from agents.training import DDPGHER

  run_dir = Path(run_dir)
  if not run_dir.is_dir():
    raise RunError(f"{run_dir} is not a directory")
  cfg_path = run_dir / "config.json"
  if not cfg_path.exists():
    raise RunError(f"{run_dir} is not a run directory (no config.json)")
  try:
    cfg = json.loads(cfg_path.read_text())
    env_name = cfg["env"]
  except (json.JSONDecodeError, KeyError) as e:
    raise RunError(f"{cfg_path} is unreadable ({e})") from None
  if checkpoint.latest_epoch(run_dir) is None:
    raise RunError(f"{run_dir} has no checkpoint (train longer, or check --out)")
  try:
    agent_cfg = AgentConfig.from_dict(cfg)
  except (ValueError, TypeError) as e:
    raise RunError(f"{cfg_path}: bad agent settings ({e})") from None
  try:
    run_overrides = parse_overrides(cfg.get("env_set", ()))
  except ValueError as e:
    raise RunError(f"{cfg_path}: bad env_set ({e})") from None
  try:
    extra = parse_overrides(env_set)
    env = mjx_envs.make(env_name, backend=backend, max_envs=max_envs,
                        **{**run_overrides, **extra})
  except (ValueError, TypeError) as e:
    raise RunError(f"--env-set: {e}") from None
  # restored on one device: the sweep needs only the weights and the normaliser
  agent = DDPGHER(env, agent_cfg)
  try:
    epoch, ts = checkpoint.restore(run_dir, agent.init(jax.random.PRNGKey(0)))
  except checkpoint.CheckpointError as e:
    raise RunError(f"cannot restore {run_dir}: {e}") from None
  if not bool(agent.params_finite(ts)):
    raise RunError(f"the checkpoint of epoch {epoch} in {run_dir} holds non-finite weights")
  return env, agent, ts, epoch
