"""The warp backend (MuJoCo Warp through MJX, here on its CPU device).

It agrees with native MuJoCo, whose algorithms it ports, on a push, and labels the scripted
grab as native does. On the scripted push the box path agrees but the contact flags, sampled
once per env step, split the contact into other runs, so the label may differ. It does not
agree on the press-and-release punch (bench/backend_agreement.py, BENCHMARKS.md): pressed down
by the tilted fingers, the box's contacts with the table take the box's tilted face normal where
native MuJoCo takes the table's, and the released box leaves differently.
"""

import jax
import numpy as np
import pytest

import mjx_envs
from evaluation import behaviour
from evaluation.scripted import (approach_and_push, episode_records, grab_plan, native_env,
                                 reset_with_box, run_script_fingers)

N_ENVS = 2
N_STEPS = 14
# Agreement over the approach-and-push sequence of the mjx test (float32 against float64
# only: the same collision functions, contact sets and solver). Measured: grip within 0.13 mm,
# box within 4.6 mm after the 10 cm push (the mjx backend: 2.6 mm and 14 mm).
GRIP_TOL = 0.001
BOX_TOL = 0.01


@pytest.fixture(scope="module")
def warp_env():
  env = mjx_envs.make("wall", backend="warp", max_envs=N_ENVS)
  env.physics.build_kernels()  # as eval.py and train.py do before their timings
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
  assert behaviour.STRATEGIES[int(warp["strategy"])] == "grab"
  for k in ("strategy", "attempts", "crossed_barrier"):
    assert int(warp[k]) == int(native[k]), k
  assert abs(float(warp["box_peak_height"]) - float(native["box_peak_height"])) < 0.02


def test_warp_refuses_a_batch_larger_than_its_contact_pool(warp_env):
  keys = jax.random.split(jax.random.PRNGKey(0), N_ENVS + 1)
  with pytest.raises(ValueError, match=f"at most {N_ENVS} envs"):
    jax.jit(jax.vmap(warp_env.reset))(keys)
  with pytest.raises(ValueError, match="max_envs"):
    mjx_envs.make("wall", backend="warp")
