"""Physics backends: the same MJCF stepped by MJX (JAX), MuJoCo Warp (through MJX) or native
MuJoCo threads.

All expose `reset(qpos, mocap_pos, ctrl) -> data`, `step(data, ctrl, mocap_pos) -> data` and
`sensordata(data)`, pure functions of arrays for one env that work under jit and vmap, and
`build_kernels()`, which builds what a backend compiles at first launch (warp's kernels) and says
whether there was any. After a step, sensordata describes the state at the start of the last
substep, as mj_step leaves it. `fault(data)` says whether an env's physics blew up (non-finite
state, or native MuJoCo's reset for instability), `poison(data, where)` makes it blow up
(fault-injection tests), and `qpos_qvel(data)` gives the state as MuJoCo's qpos and qvel.
"""

from __future__ import annotations

import jax

BACKENDS = ("auto", "mjx", "warp", "native")


def warp_available() -> bool:
  import importlib.util
  return importlib.util.find_spec("warp") is not None


def resolve_backend(backend: str, max_envs: int = 0, n_devices: int = 1) -> str:
  """'auto' is native MuJoCo on a CPU and, on a GPU, the fastest backend that agrees with
  native on bench/backend_agreement.py: warp, where warp-lang is installed and the caller
  sizes its contact pool (max_envs) on one device; else mjx."""
  if backend not in BACKENDS:
    raise ValueError(f"unknown backend {backend!r}; valid: {', '.join(BACKENDS)}")
  if backend == "auto":
    if jax.default_backend() != "gpu":
      return "native"
    return "warp" if (max_envs > 0 and n_devices == 1 and warp_available()) else "mjx"
  return backend


def make_physics(backend: str, mj_model, n_substeps: int, mocap_quat, native_threads: int = 0,
                 *, max_envs: int = 0):
  backend = resolve_backend(backend, max_envs)
  if backend in ("mjx", "warp"):
    from mjx_envs.backends.mjx_backend import MjxPhysics
    return MjxPhysics(mj_model, n_substeps, mocap_quat, backend=backend, max_envs=max_envs)
  from mjx_envs.backends.native_backend import NativePhysics
  return NativePhysics(mj_model, n_substeps, mocap_quat, native_threads)
