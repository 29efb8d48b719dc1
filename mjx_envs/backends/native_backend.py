"""Native backend: the physics on CPU threads through mujoco.batch, inside the jitted program.

The physics state travels through JAX as the float64 bits of qpos, qvel and qacc_warmstart
(as uint32 pairs), so nothing is rounded between steps and a step is a pure function: rows in,
rows out. One `jax.pure_callback` steps the whole vmapped batch at once.

A row whose state comes in non-finite, or that MuJoCo resets for instability during the step
(its warning "the simulation is unstable"), is a physics fault: it is reported in `fault` and
stepped from the model's reference pose instead, so no NaN reaches the C engine.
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
  fault: jax.Array           # bool (): the state came in non-finite or MuJoCo reset it


def _to_bits(x: np.ndarray) -> np.ndarray:
  return np.ascontiguousarray(x, np.float64).view(np.uint32)


def _from_bits(b: np.ndarray) -> np.ndarray:
  return np.ascontiguousarray(b, np.uint32).view(np.float64)


# The NaN of float64 as its two uint32 words (little endian), for poison().
_NAN_BITS = np.array([np.nan], np.float64).view(np.uint32)

# Time written into every row before a step: MuJoCo's reset for instability sets it to 0,
# which is how a reset row is told from the others after the step.
_CLOCK = 1.0e3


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
        jax.ShapeDtypeStruct((), jnp.bool_),
    )

  # Host side ---------------------------------------------------------------------------------

  def _batch(self, nsim: int):
    if nsim not in self._batches:
      b = mujoco.batch.Batch(self.mj_model, nsim=nsim, nthread=self.nthread)
      b.reset(stage=mujoco.mjtStage.mjSTAGE_NONE.value)
      fields = {k: b.bind(k) for k in (
          "qpos", "qvel", "qacc_warmstart", "ctrl", "mocap_pos", "mocap_quat", "sensordata",
          "time")}
      fields["mocap_quat"][:] = self._mocap_quat
      self._batches[nsim] = (b, fields)
    return self._batches[nsim]

  def _outputs(self, f, lead, fault):
    # copies: the bound arrays are live and the next call overwrites them
    return (_to_bits(f["qpos"]).reshape(lead + (-1,)).copy(),
            _to_bits(f["qvel"]).reshape(lead + (-1,)).copy(),
            _to_bits(f["qacc_warmstart"]).reshape(lead + (-1,)).copy(),
            np.array(f["sensordata"], np.float32).reshape(lead + (-1,)),
            fault.reshape(lead))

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
      return self._outputs(f, lead, ~np.isfinite(f["qpos"]).all(1))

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
      bad_in = ~(np.isfinite(f["qpos"]).all(1) & np.isfinite(f["qvel"]).all(1)
                 & np.isfinite(f["qacc_warmstart"]).all(1) & np.isfinite(f["ctrl"]).all(1)
                 & np.isfinite(f["mocap_pos"]).reshape(n, -1).all(1))
      if bad_in.any():  # step those rows from the reference pose: MuJoCo gets no NaN
        f["qpos"][bad_in] = self.mj_model.qpos0
        f["qvel"][bad_in] = 0.0
        f["qacc_warmstart"][bad_in] = 0.0
        f["ctrl"][bad_in] = 0.0
        f["mocap_pos"][bad_in] = 0.0
      f["time"][:] = _CLOCK
      b.step(nstep=self.n_substeps)
      reset = f["time"] < _CLOCK  # MuJoCo's reset for instability zeroes the time
      return self._outputs(f, lead, bad_in | reset)

  # JAX side ----------------------------------------------------------------------------------

  def reset(self, qpos, mocap_pos, ctrl) -> NativeData:
    out = jax.pure_callback(self._reset_host, self._out_shapes, qpos, mocap_pos, ctrl,
                            vmap_method="broadcast_all")
    return NativeData(*out)

  def step(self, d: NativeData, ctrl, mocap_pos) -> NativeData:
    out = jax.pure_callback(self._step_host, self._out_shapes, d.qpos_bits, d.qvel_bits,
                            d.warmstart_bits, ctrl, mocap_pos, vmap_method="broadcast_all")
    return NativeData(*out)

  @staticmethod
  def poison(d: NativeData, where) -> NativeData:
    """d with its qpos set to NaN where `where` (fault injection)."""
    nan = jnp.tile(jnp.asarray(_NAN_BITS), d.qpos_bits.shape[-1] // 2)
    return d.replace(qpos_bits=jnp.where(where, nan, d.qpos_bits))

  @staticmethod
  def fault(d: NativeData):
    return d.fault

  @staticmethod
  def qpos_qvel(d: NativeData):
    """The float64 qpos and qvel of a state (on the host: the bits decoded)."""
    return (_from_bits(np.asarray(d.qpos_bits)), _from_bits(np.asarray(d.qvel_bits)))

  def build_kernels(self, preload: bool = True) -> bool:
    """Nothing is built at first use (the backend protocol's hook for warp): False."""
    return False

  @staticmethod
  def sensordata(d: NativeData):
    return d.sensordata
