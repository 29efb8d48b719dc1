"""Offscreen videos (GIF) of recorded episodes, replayed on the native backend."""

from __future__ import annotations

from pathlib import Path

import numpy as np


class NoGLError(RuntimeError):
  """Offscreen OpenGL is not available."""


def make_renderer(mj_model, height: int = 360, width: int = 480):
  """A mujoco.Renderer; MUJOCO_GL must be set before mujoco is first imported (eval.py sets
  it to egl)."""
  import mujoco
  try:
    return mujoco.Renderer(mj_model, height, width)
  except Exception as e:  # the GL back end reports its failure in many forms
    raise NoGLError(
        f"offscreen rendering failed ({type(e).__name__}: {e}); it needs EGL or OSMesa: "
        "run with MUJOCO_GL=egl (Mesa's EGL, or a GPU driver) or MUJOCO_GL=osmesa") from None


def replay_frames(native_env, box_xy0, goal, actions, renderer, camera: str = "side"):
  """Frames of the episode that starts with the box at box_xy0 and applies `actions`."""
  import jax
  import jax.numpy as jnp
  import mujoco

  m = native_env.mj_model
  state = jax.jit(native_env.reset_to)(jnp.asarray(box_xy0), jnp.asarray(goal))
  step = jax.jit(native_env.step)
  d = mujoco.MjData(m)
  target = m.site("target").id
  old_site = m.site_pos[target].copy()
  m.site_pos[target] = goal
  frames = []
  try:
    for t in range(len(actions) + 1):
      d.qpos[:] = native_env.qpos_qvel(state.data)[0]
      mujoco.mj_forward(m, d)
      renderer.update_scene(d, camera=camera)
      frames.append(renderer.render().copy())
      if t < len(actions):
        state = step(state, jnp.asarray(actions[t]))
  finally:
    m.site_pos[target] = old_site
  return frames


def write_gif(frames, path: Path, dt: float) -> None:
  from PIL import Image
  images = [Image.fromarray(f) for f in frames]
  images[0].save(str(path), save_all=True, append_images=images[1:],
                 duration=max(int(round(dt * 1000)), 20), loop=0)
