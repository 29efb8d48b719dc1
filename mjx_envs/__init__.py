"""Goal-conditioned Fetch envs of the creativity paper, on MJX or native MuJoCo.

  env = mjx_envs.make("wall")               # backend "auto": native on a CPU, mjx or warp on a GPU
  state = jax.jit(jax.vmap(env.reset))(keys)
  state = jax.jit(jax.vmap(env.step))(state, actions)
"""

from __future__ import annotations

from mjx_envs.config import DEFAULT_CONFIGS, TaskConfig, default_config
from mjx_envs.env import Env, State


def names() -> list[str]:
  """Every registered env name."""
  return list(DEFAULT_CONFIGS)


def make(name: str, backend: str = "auto", native_threads: int = 0, max_envs: int = 0,
         **overrides) -> Env:
  """The env `name` with its default config updated by `overrides` (TaskConfig fields).

  backend: "auto" (native on a CPU; on a GPU warp when max_envs is given and warp-lang is
    installed, else mjx), "mjx", "warp" (MuJoCo Warp through
    MJX; needs warp-lang) or "native".
  native_threads: CPU threads of the native backend (0: all).
  max_envs: warp only: the most envs reset or stepped in one vmapped call.
  """
  cfg = default_config(name).replace(**overrides)
  return Env(name, cfg, backend=backend, native_threads=native_threads, max_envs=max_envs)


__all__ = ["Env", "State", "TaskConfig", "default_config", "make", "names"]
