"""Native backend: the physics on CPU threads through mujoco.batch, inside the jitted program.

The physics state travels through JAX as the float64 bits of qpos, qvel and qacc_warmstart
(as uint32 pairs), so nothing is rounded between steps and a step is a pure function: rows in,
rows out. One `jax.pure_callback` steps the whole vmapped batch at once.
"""

from __future__ import annotations

import threading

import jax
import jax.numpy as jnp
import mujoco
import mujoco.batch
import numpy as np
from flax import struct


@struct.dataclass
class NativeData:
  """Physics state of one env (leading batch axes under vmap)."""
  qpos_bits: jax.Array       # uint32 (2 nq,): float64 qpos
  qvel_bits: jax.Array       # uint32 (2 nv,)
  warmstart_bits: jax.Array  # uint32 (2 nv,): solver warm start, for exact continuation
  sensordata: jax.Array      # float32 (nsensordata,)


def _to_bits(x: np.ndarray) -> np.ndarray:
  return np.ascontiguousarray(x, np.float64).view(np.uint32)


def _from_bits(b: np.ndarray) -> np.ndarray:
  return np.ascontiguousarray(b, np.uint32).view(np.float64)


class NativePhysics:
  name = "native"

  def __init__(self, mj_model: mujoco.MjModel, n_substeps: int, mocap_quat: np.ndarray,
               nthread: int = 0):
    self.mj_model = mj_model
    self.n_substeps = n_substeps
    self.nthread = nthread
    self._mocap_quat = np.asarray(mocap_quat, np.float64)
    self._batches: dict[int, tuple[mujoco.batch.Batch, dict[str, np.ndarray]]] = {}
    self._lock = threading.Lock()
    m = mj_model
    self._out_shapes = (
        jax.ShapeDtypeStruct((2 * m.nq,), jnp.uint32),
        jax.ShapeDtypeStruct((2 * m.nv,), jnp.uint32),
        jax.ShapeDtypeStruct((2 * m.nv,), jnp.uint32),
        jax.ShapeDtypeStruct((m.nsensordata,), jnp.float32),
    )

  # Host side ---------------------------------------------------------------------------------

  def _batch(self, nsim: int):
    if nsim not in self._batches:
      b = mujoco.batch.Batch(self.mj_model, nsim=nsim, nthread=self.nthread)
      b.reset(stage=mujoco.mjtStage.mjSTAGE_NONE.value)
      fields = {k: b.bind(k) for k in (
          "qpos", "qvel", "qacc_warmstart", "ctrl", "mocap_pos", "mocap_quat", "sensordata")}
      fields["mocap_quat"][:] = self._mocap_quat
      self._batches[nsim] = (b, fields)
    return self._batches[nsim]

  def _outputs(self, f, lead):
    # copies: the bound arrays are live and the next call overwrites them
    return (_to_bits(f["qpos"]).reshape(lead + (-1,)).copy(),
            _to_bits(f["qvel"]).reshape(lead + (-1,)).copy(),
            _to_bits(f["qacc_warmstart"]).reshape(lead + (-1,)).copy(),
            np.array(f["sensordata"], np.float32).reshape(lead + (-1,)))

  def _reset_host(self, qpos, mocap_pos, ctrl):
    lead = qpos.shape[:-1]
    n = int(np.prod(lead, dtype=np.int64))
    with self._lock:
      b, f = self._batch(n)
      f["qpos"][:] = np.asarray(qpos, np.float64).reshape(n, -1)
      f["qvel"][:] = 0.0
      f["qacc_warmstart"][:] = 0.0
      f["ctrl"][:] = np.asarray(ctrl, np.float64).reshape(n, -1)
      f["mocap_pos"][:] = np.asarray(mocap_pos, np.float64).reshape(n, 1, 3)
      f["mocap_quat"][:] = self._mocap_quat
      b.forward()
      return self._outputs(f, lead)

  def _step_host(self, qpos_bits, qvel_bits, warm_bits, ctrl, mocap_pos):
    lead = qpos_bits.shape[:-1]
    n = int(np.prod(lead, dtype=np.int64))
    with self._lock:
      b, f = self._batch(n)
      f["qpos"][:] = _from_bits(qpos_bits.reshape(n, -1))
      f["qvel"][:] = _from_bits(qvel_bits.reshape(n, -1))
      f["qacc_warmstart"][:] = _from_bits(warm_bits.reshape(n, -1))
      f["ctrl"][:] = np.asarray(ctrl, np.float64).reshape(n, -1)
      f["mocap_pos"][:] = np.asarray(mocap_pos, np.float64).reshape(n, 1, 3)
      f["mocap_quat"][:] = self._mocap_quat
      b.step(nstep=self.n_substeps)
      return self._outputs(f, lead)

  # JAX side ----------------------------------------------------------------------------------

  def reset(self, qpos, mocap_pos, ctrl) -> NativeData:
    out = jax.pure_callback(self._reset_host, self._out_shapes, qpos, mocap_pos, ctrl,
                            vmap_method="broadcast_all")
    return NativeData(*out)

  def step(self, d: NativeData, ctrl, mocap_pos) -> NativeData:
    out = jax.pure_callback(self._step_host, self._out_shapes, d.qpos_bits, d.qvel_bits,
                            d.warmstart_bits, ctrl, mocap_pos, vmap_method="broadcast_all")
    return NativeData(*out)

  def build_kernels(self) -> None:
    """Nothing is built at first use (the backend protocol's hook for warp)."""

  @staticmethod
  def sensordata(d: NativeData):
    return d.sensordata
