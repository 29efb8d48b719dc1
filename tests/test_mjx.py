"""The mjx backend: jitted and vmapped like native, and in agreement with it.

MJX compiles slowly on a CPU (about 40 s per jitted function for this arm), so this module
compiles one vmapped reset and one vmapped step and shares them.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mjx_envs
from mjx_envs.scripted import approach_and_push, native_env

N_ENVS = 2
N_STEPS = 14
# Agreement over N_STEPS env steps of an approach-and-slow-push sequence. The two backends
# differ in float32 vs float64 arithmetic and in their solvers' arithmetic, which the
# gripper's path through the stiff weld and the push amplify. Measured with the default
# physics (6 substeps, Euler, 3 solver / 4 line-search iterations): grip within 2.6 mm,
# box within 14 mm after a 10 cm push (with 6/8 iterations 10 mm; with the former 10
# substeps of 4.6 ms and 6/8 iterations 6 mm).
GRIP_TOL = 0.01
BOX_TOL = 0.02


@pytest.fixture(scope="module")
def mjx_fns():
  env = mjx_envs.make("wall", backend="mjx")
  return env, jax.jit(jax.vmap(env.reset)), jax.jit(jax.vmap(env.step))


def _native_rollout(keys):
  env = native_env("wall")
  return approach_and_push(jax.jit(jax.vmap(env.reset)), jax.jit(jax.vmap(env.step)), keys,
                           N_STEPS)


def test_mjx_reset_and_step_shapes(mjx_fns):
  env, reset, step = mjx_fns
  assert env.backend == "mjx"
  assert env.physics.build_kernels() is False  # MJX's JAX pipeline has no kernels of its own
  state = reset(jax.random.split(jax.random.PRNGKey(0), N_ENVS))
  state = step(state, jnp.zeros((N_ENVS, 4)))
  assert state.obs["observation"].shape == (N_ENVS, 25)
  assert state.reward.shape == (N_ENVS,) and (state.steps == 1).all()
  for v in jax.tree.leaves(state.obs):
    assert np.isfinite(np.asarray(v)).all()


def test_mjx_and_native_agree_on_one_action_sequence(mjx_fns):
  _, reset, step = mjx_fns
  keys = jax.random.split(jax.random.PRNGKey(11), N_ENVS)
  native_states, actions = _native_rollout(keys)
  state = reset(keys)
  np.testing.assert_allclose(state.obs["desired_goal"], native_states[0].obs["desired_goal"],
                             atol=1e-6)
  np.testing.assert_allclose(state.obs["observation"], native_states[0].obs["observation"],
                             atol=1e-4)
  for t, a in enumerate(actions):
    state = step(state, jnp.asarray(a))
    ref = native_states[t + 1]
    grip_err = np.abs(state.obs["observation"][:, :3] - ref.obs["observation"][:, :3]).max()
    box_err = np.abs(state.obs["achieved_goal"] - ref.obs["achieved_goal"]).max()
    assert grip_err < GRIP_TOL and box_err < BOX_TOL, (t, grip_err, box_err)
  moved = np.abs(native_states[-1].obs["achieved_goal"] - native_states[0].obs["achieved_goal"]).max()
  assert moved > 0.05  # the sequence does push the box along


def test_a_nan_env_is_flagged_and_spares_the_others(mjx_fns):
  """One env of the batch blown up (its qpos NaN): flagged, never a success, its observation
  zeroed; the other env steps exactly as in a batch without the fault."""
  env, reset, step = mjx_fns
  state = reset(jax.random.split(jax.random.PRNGKey(5), N_ENVS))
  actions = jnp.zeros((N_ENVS, 4))
  clean = step(state, actions)
  poisoned = state.replace(data=env.physics.poison(state.data, jnp.array([False, True])[:, None]))
  out = step(poisoned, actions)
  np.testing.assert_array_equal(np.asarray(out.info["physics_fault"]), [False, True])
  assert float(out.reward[1]) == -1.0 and not bool(out.info["is_success"][1])
  assert np.isfinite(np.asarray(out.obs["observation"])).all()
  for k in ("observation", "achieved_goal"):
    np.testing.assert_allclose(np.asarray(out.obs[k][0]), np.asarray(clean.obs[k][0]), atol=1e-6)
  # sticky: the next step still reports it
  assert bool(step(out, actions).info["physics_fault"][1])
