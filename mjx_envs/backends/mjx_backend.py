"""MJX backend: the physics as a JAX program (vmapped over envs, for the GPU)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx


class MjxPhysics:
  name = "mjx"

  def __init__(self, mj_model: mujoco.MjModel, n_substeps: int, mocap_quat: np.ndarray,
               *, sensors_last_substep_only: bool):
    self.n_substeps = n_substeps
    self.model = mjx.put_model(mj_model, impl="jax")
    # Sensors are read only after the last substep: the others may skip them (a second,
    # sensor-less copy of the step in the program).
    self._model_no_sensors = self.model.replace(opt=self.model.opt.replace(
        disableflags=self.model.opt.disableflags | mjx.DisableBit.SENSOR)) \
        if sensors_last_substep_only else None
    self._data0 = mjx.make_data(self.model, impl="jax")
    self._mocap_quat = jnp.asarray(mocap_quat, jnp.float32)[None]
    self._nv = mj_model.nv

  def reset(self, qpos, mocap_pos, ctrl) -> mjx.Data:
    d = self._data0.replace(
        qpos=qpos, qvel=jnp.zeros(self._nv, jnp.float32), ctrl=ctrl,
        mocap_pos=mocap_pos[None], mocap_quat=self._mocap_quat)
    return mjx.forward(self.model, d)

  def step(self, d: mjx.Data, ctrl, mocap_pos) -> mjx.Data:
    d = d.replace(ctrl=ctrl, mocap_pos=mocap_pos[None])
    if self._model_no_sensors is None:
      return jax.lax.fori_loop(0, self.n_substeps, lambda _, x: mjx.step(self.model, x), d)
    d = jax.lax.fori_loop(0, self.n_substeps - 1,
                          lambda _, x: mjx.step(self._model_no_sensors, x), d)
    return mjx.step(self.model, d)

  @staticmethod
  def sensordata(d: mjx.Data):
    return d.sensordata
