"""The warp backend (MuJoCo Warp through MJX, here on its CPU device).

It agrees with native MuJoCo, whose algorithms it ports, on a push, labels the scripted grab as
native does, and launches the pressed-and-released box as native does. The punch needs the
scenes' `nativeccd="disable"` (fetch_table.xml): with MuJoCo Warp's convex CCD the pressed,
tilted box's contacts with the table took the box face's normal where native MuJoCo takes the
table's (BENCHMARKS.md, Backend agreement).
"""

import jax
import numpy as np
import pytest

import mjx_envs
from mjx_envs import behaviour
from mjx_envs.scripted import (approach_and_push, batch_summaries, episode_records, grab_plan,
                               native_env, punch_plan, reset_with_box, run_script_fingers)

N_ENVS = 2
N_STEPS = 14
# Agreement over the approach-and-push sequence of the mjx test (float32 against float64
# only: the same collision functions, contact sets and solver). Measured: grip within 0.13 mm,
# box within 4.6 mm after the 10 cm push (the mjx backend: 2.6 mm and 14 mm).
GRIP_TOL = 0.001
BOX_TOL = 0.01
# Punches of bench/backend_agreement.py: at the centre warp's convex CCD left the box on the
# table, and 10 mm before it warp launched it 4x higher with the CCD and, with the collider
# fixed, 2.3x lower while native's Euler integrated the unconverged solve's force (the
# scenes' nativeccd and eulerdamp flags; BENCHMARKS.md, Backend agreement). With both finger
# tangents at friction 1 (2026-12-15, later) a press at the centre no longer launches the box
# on native; 15 and 20 mm before it both backends launch it 6-10 cm, within 10% of each
# other, while 5-10 mm before it warp's launches are 25-37% lower (measured on the CPU).
PRESS_OFFSETS = (-0.020, -0.015)
PEAK_REL = 0.2


def test_warp_needs_mujoco_and_mjx_of_one_release(monkeypatch):
  import importlib.metadata
  import mujoco
  from mjx_envs.backends.mjx_backend import release_mismatch
  assert release_mismatch("4.1.0", "4.1.0") is None
  assert release_mismatch("4.1.2", "4.1.0") is None
  assert "mujoco 4.2.0 and mujoco-mjx 4.1.0" in release_mismatch("4.2.0", "4.1.0")
  # the installed pair (pyproject pins both to one release)
  assert release_mismatch(mujoco.__version__, importlib.metadata.version("mujoco-mjx")) is None
  # a mismatched pair ends in that message, not in an AttributeError inside put_model
  monkeypatch.setattr(mujoco, "__version__", "9.9.0")
  with pytest.raises(ValueError, match="one release, found mujoco 9.9.0"):
    mjx_envs.make("wall", backend="warp", max_envs=N_ENVS)


@pytest.fixture(scope="module")
def warp_env():
  env = mjx_envs.make("wall", backend="warp", max_envs=N_ENVS)
  assert env.physics.build_kernels() is True  # as eval.py and train.py do before their timings
  return env


def test_warp_and_native_agree_on_one_action_sequence(warp_env):
  keys = jax.random.split(jax.random.PRNGKey(11), N_ENVS)
  native = native_env("wall")
  ref, actions = approach_and_push(jax.jit(jax.vmap(native.reset)), jax.jit(jax.vmap(native.step)),
                                   keys, N_STEPS)
  states, _ = approach_and_push(jax.jit(jax.vmap(warp_env.reset)),
                                jax.jit(jax.vmap(warp_env.step)), keys, N_STEPS)
  for t, (s, r) in enumerate(zip(states, ref)):
    grip_err = np.abs(s.obs["observation"][:, :3] - r.obs["observation"][:, :3]).max()
    box_err = np.abs(s.obs["achieved_goal"] - r.obs["achieved_goal"]).max()
    assert grip_err < GRIP_TOL and box_err < BOX_TOL, (t, grip_err, box_err)
    np.testing.assert_array_equal(s.info["touching"], r.info["touching"])
  moved = np.abs(ref[-1].obs["achieved_goal"] - ref[0].obs["achieved_goal"]).max()
  assert moved > 0.05  # the sequence does push the box along
  assert np.asarray(states[-1].info["touching"]).shape == (N_ENVS,)


def test_scripted_grab_gets_the_native_label(warp_env):
  plan = grab_plan(warp_env.scene.box_rest_z)
  summaries = {}
  for env in (warp_env, native_env("wall")):
    state = reset_with_box(env, jax.random.PRNGKey(0), (0.10, 0.0))
    flags, box_pos, reward = episode_records(run_script_fingers(env, state, plan))
    summaries[env.backend] = behaviour.episode_summary(flags, box_pos, reward,
                                                       env.scene.box_rest_z)
  warp, native = summaries["warp"], summaries["native"]
  assert behaviour.BEHAVIOURS[int(warp["strategy"])] == "grab"
  for k in ("strategy", "attempts", "crossed_barrier"):
    assert int(warp[k]) == int(native[k]), k
  assert abs(float(warp["box_peak_height"]) - float(native["box_peak_height"])) < 0.02


def test_punches_launch_the_box_as_native_does(warp_env):
  plans = [punch_plan(0.10 + dx) for dx in PRESS_OFFSETS]
  warp, native = (batch_summaries(env, plans, (0.10, 0.0))
                  for env in (warp_env, native_env("wall")))
  for i, dx in enumerate(PRESS_OFFSETS):
    assert behaviour.BEHAVIOURS[int(native["strategy"][i])] == "punch", dx
    assert int(warp["strategy"][i]) == int(native["strategy"][i]), dx
    assert bool(warp["crossed_barrier"][i]) == bool(native["crossed_barrier"][i]), dx
    peak, ref = float(warp["box_peak_height"][i]), float(native["box_peak_height"][i])
    assert abs(peak - ref) <= PEAK_REL * ref, (dx, peak, ref)


def test_warp_refuses_a_batch_larger_than_its_contact_pool(warp_env):
  keys = jax.random.split(jax.random.PRNGKey(0), N_ENVS + 1)
  with pytest.raises(ValueError, match=f"at most {N_ENVS} envs"):
    jax.jit(jax.vmap(warp_env.reset))(keys)
  with pytest.raises(ValueError, match="max_envs"):
    mjx_envs.make("wall", backend="warp")


def test_the_preload_builds_every_module_the_steps_launch(warp_env):
  import warp
  from warp._src.context import user_modules
  from mjx_envs.backends import mjx_backend
  cpu = warp.get_device("cpu")
  preloaded = {m.name for m, _ in mjx_backend.scene_warp_variants(warp_env.mj_model, cpu)}
  assert len(preloaded) > 20
  # the fixture's build (the preload, then a reset and step) and this file's episodes loaded
  # these on warp's CPU device: beyond the preload only MJX's own call module, so a first
  # launch built nothing one at a time
  loaded = {name for name, m in user_modules.items()
            if any(variant[0] == cpu.context for variant in m.execs)}
  assert preloaded <= loaded
  assert loaded - preloaded == {"mujoco.mjx.warp.ffi"}, loaded - preloaded
