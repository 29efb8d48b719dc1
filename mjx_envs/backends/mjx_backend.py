"""MJX backends: the physics as a JAX program, vmapped over envs, for the GPU.

`mjx` is MJX's pure-JAX pipeline, which computes a fixed set of contact slots at every
substep; `warp` runs MuJoCo Warp's CUDA kernels through MJX, a port of native MuJoCo
that computes only the contacts it finds (with the scenes' nativeccd="disable" it collides
box pairs with its port of native's box-box routine: BENCHMARKS.md, Backend agreement). Warp
keeps one contact pool shared by every env of a vmapped call, so it is sized for `max_envs`
envs at construction.
"""

from __future__ import annotations

import concurrent.futures
import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

# Warp's contact pool holds this many contacts per env on average over a batch (the JAX
# pipeline's wall scene has 32 slots, of which a few are active at a time), and each env has
# room for this many constraint rows (a pyramidal condim-4 contact takes 6).
WARP_CONTACTS_PER_ENV = 32
WARP_ROWS_PER_ENV = 256


class MjxPhysics:

  def __init__(self, mj_model: mujoco.MjModel, n_substeps: int, mocap_quat: np.ndarray,
               *, backend: str = "mjx", max_envs: int = 0):
    self.name = backend
    self.n_substeps = n_substeps
    self._check_batch = lambda x: x
    if backend == "warp":
      self.model, self._data0 = _warp_model_and_data(mj_model, max_envs)
      self._mj_model = mj_model  # for the kernels' parallel build (build_kernels)
      self._check_batch = _batch_at_most(max_envs)
    else:
      self.model = mjx.put_model(mj_model, impl="jax")
      self._data0 = mjx.make_data(self.model, impl="jax")
    self._mocap_quat = jnp.asarray(mocap_quat, jnp.float32)[None]
    self._nv = mj_model.nv

  def reset(self, qpos, mocap_pos, ctrl) -> mjx.Data:
    d = self._data0.replace(
        qpos=self._check_batch(qpos), qvel=jnp.zeros(self._nv, jnp.float32), ctrl=ctrl,
        mocap_pos=mocap_pos[None], mocap_quat=self._mocap_quat)
    return mjx.forward(self.model, d)

  def step(self, d: mjx.Data, ctrl, mocap_pos) -> mjx.Data:
    d = d.replace(ctrl=ctrl, mocap_pos=mocap_pos[None])
    # sensors on every substep, as mj_step: skipping them on all but the last gained nothing
    # measurable and doubled the step in the program (BENCHMARKS.md)
    return jax.lax.fori_loop(0, self.n_substeps, lambda _, x: mjx.step(self.model, x), d)

  @staticmethod
  def sensordata(d: mjx.Data):
    return d.sensordata

  @staticmethod
  def poison(d: mjx.Data, where) -> mjx.Data:
    """d with its qpos set to NaN where `where` (fault injection)."""
    return d.replace(qpos=jnp.where(where, jnp.nan, d.qpos))

  @staticmethod
  def qpos_qvel(d: mjx.Data):
    return d.qpos, d.qvel

  @staticmethod
  def fault(d: mjx.Data):
    """A non-finite state: NaN propagates through every later substep of this env."""
    return ~(jnp.isfinite(d.qpos).all() & jnp.isfinite(d.qvel).all())

  def build_kernels(self, preload: bool = True) -> bool:
    """Warp builds its CUDA kernels (or loads them from its cache) at their first launch, not
    when XLA compiles the program around them: one env's reset and step here launch them all,
    so that a timing after this is of the steps alone. The modules they lie in are built
    first, all host cores at a time (a first launch builds one module at a time; preload=False
    leaves that to the launches, for bench/warp_kernel_build.py). Whether there were any."""
    if self.name != "warp":
      return False
    if preload:
      preload_warp_kernels(self._mj_model, _warp_device())
    ctrl, mocap = jnp.zeros_like(self._data0.ctrl), jnp.zeros(3, jnp.float32)
    run = jax.jit(lambda q: self.step(self.reset(q, mocap, ctrl), ctrl, mocap))
    jax.block_until_ready(run(self._data0.qpos).qpos)
    return True


def _warn_overflow() -> int:
  """Warp's overflow warnings: of overflowing pools, not of the solver's deliberately few
  iterations. Part of some kernels' identity, so the preload builds with the same value."""
  from mujoco.mjx.third_party.mujoco_warp import OverflowType
  return int(OverflowType.ALL & ~OverflowType.ITERATIONS & ~OverflowType.LS_ITERATIONS)


def _warp_device():
  """The warp device MJX's calls run on: the first GPU, or warp's CPU device."""
  import warp
  return warp.get_cuda_device(0) if jax.devices()[0].platform == "gpu" else warp.get_device("cpu")


def launched_warp_variants(step) -> list:
  """The (warp module, block_dim) pairs whose kernels `step()` launches with a non-empty
  grid (block_dim None: the module's default), found without running any: warp's launches
  are recorded instead, and each graph-captured loop or branch body is called once."""
  import warp
  variants = {}

  def record(kernel, dim=None, *args, block_dim=None, **kwargs):
    if int(np.prod(np.atleast_1d(dim if dim is not None else 1))) > 0:
      variants[(kernel.module.name, block_dim)] = (kernel.module, block_dim)

  def each_body_once(condition, *bodies, stream=None, while_body=None, on_true=None,
                     on_false=None, **kwargs):
    for body in (*bodies, while_body, on_true, on_false):
      if callable(body):
        body(**kwargs)

  saved = warp.launch, warp.launch_tiled, warp.capture_while, warp.capture_if
  warp.launch = warp.launch_tiled = record
  warp.capture_while = warp.capture_if = each_body_once
  try:
    step()
  finally:
    warp.launch, warp.launch_tiled, warp.capture_while, warp.capture_if = saved
  return list(variants.values())


def scene_warp_variants(mj_model: mujoco.MjModel, device) -> list:
  """The (module, block_dim) pairs of the kernels that one MuJoCo Warp forward and step of
  mj_model launch on `device` (launching none)."""
  import warp
  from mujoco.mjx.third_party import mujoco_warp as mjw
  with warp.ScopedDevice(device):
    m = mjw.put_model(mj_model)
    m.opt.warn_overflow = _warn_overflow()
    d = mjw.make_data(mj_model, nworld=1, nconmax=WARP_CONTACTS_PER_ENV,
                      njmax=WARP_ROWS_PER_ENV)
    return launched_warp_variants(lambda: (mjw.forward(m, d), mjw.step(m, d)))


def preload_warp_kernels(mj_model: mujoco.MjModel, device, max_workers: int | None = None) -> int:
  """Builds (or loads from warp's cache) the scene's warp modules on `device`, each at the
  block_dim it is launched with, max_workers (default: all host cores) at a time; returns how
  many. At their first launch warp builds them one at a time: on a fresh H100 about 80 s of a
  105 s training compile (BENCHMARKS.md)."""
  import warp
  variants = scene_warp_variants(mj_model, device)

  def build(variant):
    module, block_dim = variant
    warp.force_load(device=device, modules=[module], block_dim=block_dim, max_workers=0)

  with concurrent.futures.ThreadPoolExecutor(max_workers or os.cpu_count() or 1) as pool:
    list(pool.map(build, variants))
  return len(variants)


def release_mismatch(mujoco_version: str, mjx_version: str) -> str | None:
  """Why this MuJoCo and MJX cannot run the warp backend, or None: MJX's bundled MuJoCo Warp
  reads the model fields of its own MuJoCo release (mjx 4.1 beside mujoco 4.2 fails inside
  put_model on a renamed field), so the two must share a major.minor release."""
  release = lambda v: tuple(v.split(".")[:2])
  if release(mujoco_version) == release(mjx_version):
    return None
  return (f"the warp backend needs mujoco and mujoco-mjx of one release, found mujoco "
          f"{mujoco_version} and mujoco-mjx {mjx_version}: pip install "
          f"\"mujoco=={mjx_version}\" (or reinstall with pip install -e .)")


def _warp_model_and_data(mj_model: mujoco.MjModel, max_envs: int):
  if max_envs < 1:
    raise ValueError("the warp backend needs max_envs (the most envs stepped in one vmapped "
                     "call) to size its contact pool")
  try:
    import warp
  except ImportError:
    raise ValueError("the warp backend needs warp-lang: pip install -e \".[warp]\"") from None
  import importlib.metadata
  mismatch = release_mismatch(mujoco.__version__, importlib.metadata.version("mujoco-mjx"))
  if mismatch:
    raise ValueError(mismatch)
  warp.config.quiet = True  # no start-up banner or kernel-load lines on stdout (JSON output)
  warp.config.log_level = warp.LOG_WARNING
  model = mjx.put_model(mj_model, impl="warp")
  model = model.tree_replace({"opt._impl.warn_overflow": _warn_overflow()})
  data = mjx.make_data(mj_model, impl="warp", naconmax=max_envs * WARP_CONTACTS_PER_ENV,
                       njmax=WARP_ROWS_PER_ENV)
  return model, data


def _batch_at_most(max_envs: int):
  """Identity that refuses, while tracing, a vmap over more than max_envs envs."""

  @jax.custom_batching.custom_vmap
  def check(x):
    return x

  @check.def_vmap
  def rule(axis_size, in_batched, x):
    if axis_size > max_envs:
      raise ValueError(f"the warp backend was built for at most {max_envs} envs per vmapped "
                       f"call (its contact pool), got {axis_size}")
    return x, in_batched[0]

  return check
