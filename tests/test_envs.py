"""Env behaviour on the native backend (fast on a CPU); MJX checks are in test_mjx.py."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import mjx_envs
from mjx_envs import readout, sampling
from mjx_envs.scene import BOX_HALF, GRIPPER_QUAT, TABLE_TOP_Z
from mjx_envs.scripted import (box_positions, grip_positions, native_env, punch_plan,
                               reset_with_box, run_script, run_script_fingers)

N_ENVS = 3


@pytest.mark.parametrize("name", mjx_envs.names())
def test_every_env_resets_and_steps_jitted_and_vmapped(name):
  env = native_env(name)
  keys = jax.random.split(jax.random.PRNGKey(1), N_ENVS)
  state = jax.jit(jax.vmap(env.reset))(keys)
  step = jax.jit(jax.vmap(env.step))
  actions = jax.random.uniform(jax.random.PRNGKey(2), (4, N_ENVS, 4), minval=-1, maxval=1)
  for a in actions:
    state = step(state, a)
  obs = state.obs
  assert obs["observation"].shape == (N_ENVS, env.observation_size)
  assert obs["achieved_goal"].shape == (N_ENVS, 3) and obs["desired_goal"].shape == (N_ENVS, 3)
  assert state.reward.shape == (N_ENVS,) and state.done.shape == (N_ENVS,)
  assert (state.steps == 4).all() and not state.done.any()
  for k in ("is_success", "grasped", "touching", "box_on_table", "box_airborne",
            "crossed_barrier"):
    assert state.info[k].shape == (N_ENVS,) and state.info[k].dtype == jnp.bool_
  for v in jax.tree.leaves(obs):
    assert np.isfinite(np.asarray(v)).all()
  low, high = sampling.target_bounds(env.config, env.scene, 0.0)
  goal = np.asarray(obs["desired_goal"])
  assert (goal[:, :2] >= np.asarray(low) - 1e-6).all() and (goal[:, :2] <= np.asarray(high) + 1e-6).all()
  assert env.goal_size == 3 and env.action_size == 4
  assert env.physics.build_kernels() is False  # native MuJoCo builds nothing at first launch
  assert env.episode_length == (50 if name in ("reach", "push", "slide", "pick_and_place") else 60)


def test_paper_timing_and_observation_sizes():
  wall = native_env("wall")
  assert wall.dt == pytest.approx(0.046) and wall.episode_length * wall.dt == pytest.approx(2.76)
  assert wall.observation_size == 25
  assert native_env("wall_rstatesp").observation_size == 19
  assert native_env("reach").observation_size == 10
  assert native_env("push").dt == pytest.approx(0.04)


def test_targets_follow_the_paper_ranges():
  env = native_env("wall")
  keys = jax.random.split(jax.random.PRNGKey(3), 4000)
  goals = np.asarray(jax.jit(jax.vmap(lambda k: sampling.sample_target(
      k, env.config, env.scene, 0.0)))(keys))
  x = goals[:, 0] - env.scene.init_grip_pos[0]
  assert x.min() >= 0.25 - 1e-6 and x.max() <= 0.55 + 1e-6
  assert x.min() < 0.26 and x.max() > 0.54  # uniform over the whole range
  assert np.allclose(goals[:, 2], env.scene.box_rest_z)
  near = native_env("wall_target_near")
  lo, hi = sampling.target_bounds(near.config, near.scene, 0.0)
  assert float(lo[0]) - near.scene.init_grip_pos[0] == pytest.approx(0.10, abs=1e-6)


def test_progress_moves_and_grows_the_target_region_within_the_table():
  moving = native_env("wall_target_moving")
  lo0, hi0 = sampling.target_bounds(moving.config, moving.scene, 0.0)
  lo1, hi1 = sampling.target_bounds(moving.config, moving.scene, 1e6)
  assert float(lo1[0] - lo0[0]) == pytest.approx(0.02, rel=1e-3)  # 2.0e-6 cm/step x 1e6 steps
  lo_far, hi_far = sampling.target_bounds(moving.config, moving.scene, 1e9)
  assert float(hi_far[0]) <= moving.scene.table_high[0] - moving.config.target_clip_margin + 1e-6
  growing = native_env("wall_target_expanding")
  glo0, ghi0 = sampling.target_bounds(growing.config, growing.scene, 0.0)
  glo1, ghi1 = sampling.target_bounds(growing.config, growing.scene, 3e6)
  assert float(ghi1[0] - ghi0[0]) == pytest.approx(0.02, rel=1e-2)
  assert float(ghi1[1] - ghi0[1]) == pytest.approx(0.02, rel=1e-2)
  assert float(glo1[0]) == pytest.approx(float(glo0[0]))


def test_box_starts_on_the_robot_side_away_from_the_gripper():
  env = native_env("wall")
  keys = jax.random.split(jax.random.PRNGKey(4), 500)
  xy = np.asarray(jax.jit(jax.vmap(lambda k: sampling.sample_box_xy(k, env.config, env.scene)))(keys))
  d = np.linalg.norm(xy - env.scene.init_grip_pos[:2], axis=1)
  assert d.min() >= 0.1 - 1e-6 and np.abs(xy - env.scene.init_grip_pos[:2]).max() <= 0.1 + 1e-6
  assert xy[:, 0].max() < env.scene.barrier_far_x - 0.1


def test_sparse_reward_threshold_and_vectorised():
  env = native_env("wall")
  goal = jnp.zeros(3)
  d = jnp.array([0.0, 0.03, 0.0499, 0.0501, 0.2])
  achieved = jnp.stack([d, jnp.zeros(5), jnp.zeros(5)], -1)
  r = env.compute_reward(achieved, goal)
  assert r.shape == (5,) and r.dtype == jnp.float32
  assert r.tolist() == [0.0, 0.0, 0.0, -1.0, -1.0]
  batch = env.compute_reward(jnp.zeros((7, 11, 3)), jnp.full((7, 11, 3), 0.1))
  assert batch.shape == (7, 11) and (batch == -1).all()


def test_unknown_names_keys_and_bad_actions_fail_clearly():
  with pytest.raises(ValueError, match="valid names: wall, ditch"):
    mjx_envs.make("wal")
  with pytest.raises(ValueError, match="unknown config key"):
    mjx_envs.make("wall", box_softness=1.0)
  with pytest.raises(ValueError, match="n_substeps must be >= 1"):
    mjx_envs.make("wall", n_substeps=0)
  with pytest.raises(ValueError, match="unknown backend"):
    mjx_envs.make("wall", backend="gpu")
  env = native_env("wall")
  state = jax.jit(env.reset)(jax.random.PRNGKey(0))
  with pytest.raises(ValueError, match=r"action must have shape \(4,\)"):
    env.step(state, jnp.zeros(3))
  assert set(mjx_envs.names()) == {
      "wall", "ditch", "wall_target_near", "wall_target_moving", "wall_target_expanding",
      "wall_rstatesp", "reach", "push", "slide", "pick_and_place"}


def _slide_box(env, x0, vx, seconds):
  """Slide the box along +x from x0 at vx (raw physics, gripper parked); return the history
  of (box pos, info flags)."""
  m = env.mj_model
  d = mujoco.MjData(m)
  d.qpos[:] = env.scene.init_qpos
  adr = env.scene.box_qpos_adr
  d.qpos[adr:adr + 7] = [x0, 0.0, env.scene.box_rest_z, 1, 0, 0, 0]
  dof = m.jnt_dofadr[m.joint("box_joint").id]
  d.qvel[dof] = vx
  d.mocap_pos[0] = env.scene.init_grip_pos
  d.mocap_quat[0] = GRIPPER_QUAT
  hist = []
  for _ in range(int(seconds / env.dt)):
    mujoco.mj_step(m, d, env.config.n_substeps)
    r = readout.read(jnp.asarray(d.sensordata, jnp.float32), env.scene)
    flags = readout.info_flags(r, env.scene, jnp.zeros((), bool))
    hist.append((d.qpos[adr:adr + 3].copy(), {k: bool(v) for k, v in flags.items()}))
  return hist


def test_box_slid_into_the_wall_stops_in_front_of_it():
  env = native_env("wall")
  hist = _slide_box(env, 0.10, 2.0, 1.5)
  wall = env.mj_model.geom("wall")
  near_face = wall.pos[0] - wall.size[0]
  xs = np.array([p[0] for p, _ in hist])
  # the soft box may squash against the wall by up to a centimetre, never pass it
  assert xs.max() <= near_face - BOX_HALF + 0.01
  assert near_face - BOX_HALF - 0.06 < xs[-1] <= near_face - BOX_HALF
  assert any(f["box_on_table"] for _, f in hist) and not any(f["crossed_barrier"] for _, f in hist)
  assert abs(hist[-1][0][2] - env.scene.box_rest_z) < 0.005


def test_box_pushed_into_the_ditch_stays_in_it():
  env = native_env("ditch")
  hist = _slide_box(env, 0.22, 0.8, 2.0)
  lo, hi = env.scene.ditch_x
  final, flags = hist[-1]
  assert flags["in_ditch"] and not flags["crossed_barrier"]
  assert lo - BOX_HALF < final[0] < hi + BOX_HALF
  assert final[2] < env.scene.box_rest_z - 0.001  # tipped into the gap
  # and it does not climb out: the last half second it hardly moves
  late = np.array([p for p, _ in hist[-10:]])
  assert np.abs(late - late[-1]).max() < 0.002


def test_gripper_cannot_cross_its_workspace_bound():
  env = native_env("wall")
  state = jax.jit(env.reset)(jax.random.PRNGKey(5))
  far = [(1.0, 0.5, 0.45)] * 25
  grips = grip_positions(run_script(env, state, far, finger=1.0))
  high = np.asarray(env.config.workspace_high)
  assert grips[:, 0].max() <= high[0] + 0.01 and grips[:, 1].max() <= high[1] + 0.01
  assert grips[-1, 0] > high[0] - 0.02  # it got to the bound
  down = grip_positions(run_script(env, state, [(0.0, 0.0, 0.0)] * 15))
  assert down[:, 2].min() > TABLE_TOP_Z - 0.02  # it may press, not sink through


def _punch(env):
  """Gripper above the box, pressed down into it (2 cm before its centre) and the table, then
  lifted away fast."""
  state = reset_with_box(env, jax.random.PRNGKey(0), (0.10, 0.0))
  states = run_script_fingers(env, state, punch_plan()[:20])
  return states, box_positions(states)


def test_punch_launches_the_soft_box_and_not_a_stiff_one():
  soft = native_env("wall")
  states, boxes = _punch(soft)
  rest = soft.scene.box_rest_z
  pressed = np.argmin(boxes[:10, 2])  # within the press (the launched box may leave the table)
  assert boxes[pressed, 2] < rest - 0.01  # pressed into the table
  assert boxes[pressed:, 2].max() > rest + 0.03  # launched after release
  assert any(bool(s.info["box_airborne"]) for s in states[pressed:])
  stiff = native_env("wall", box_solref=(0.02, 1.0), box_solimp=(0.9, 0.95, 0.001, 0.5, 2.0))
  _, stiff_boxes = _punch(stiff)
  assert stiff_boxes[:, 2].max() < stiff.scene.box_rest_z + 0.015  # tilted by the press, no launch


def test_softness_is_in_the_scene():
  env = native_env("wall")
  m = env.mj_model
  box_pairs = [i for i in range(m.npair) if m.pair(i).name.startswith("box_")]
  assert box_pairs
  for i in box_pairs:
    finger = m.pair(i).name in ("box_l_finger", "box_r_finger")
    want = env.config.finger_solref if finger else env.config.box_solref
    assert tuple(m.pair_solref[i]) == pytest.approx(want)
    assert tuple(m.pair_solimp[i]) == pytest.approx(env.config.box_solimp)
  other = native_env("wall", box_solref=(0.05, 0.5))
  i = other.mj_model.pair("box_table").id
  assert tuple(other.mj_model.pair_solref[i]) == pytest.approx((0.05, 0.5))


def test_finger_friction_acts_in_both_tangent_directions():
  for name in ("wall", "ditch", "slide", "pick_and_place"):
    env = native_env(name)
    m = env.mj_model
    slide, torsion, roll = env.config.finger_friction
    for pair in ("box_l_finger", "box_r_finger"):
      np.testing.assert_allclose(m.pair_friction[m.pair(pair).id],
                                 (slide, slide, torsion, roll, roll), rtol=1e-6)


def test_grasped_box_stays_between_the_fingers_on_full_speed_carries():
  """Grasp, lift 3 cm, carry at the full 5 cm per step along -x, then +y: the held box may
  not slide along the fingers (it slid 3.7 cm along x when one tangent had friction 0.05)."""
  env = native_env("pick_and_place")
  bx, by, z = 0.10, -0.10, env.scene.box_rest_z
  state = reset_with_box(env, jax.random.PRNGKey(1), (bx, by))
  grasp = ([((bx, by, z + 0.05), 1.0)] * 8 + [((bx, by, z), 1.0)] * 4
           + [((bx, by, z), -1.0)] * 3)
  carry = ([((bx, by, z + 0.03), -1.0)] * 2 + [((bx - 0.25, by, z + 0.03), -1.0)] * 8
           + [((bx - 0.25, by + 0.25, z + 0.03), -1.0)] * 8)
  states = run_script_fingers(env, state, grasp + carry)
  held = states[len(grasp):]
  offset = box_positions(held) - grip_positions(held)
  assert np.abs(offset).max() < 0.01
  assert all(bool(s.info["grasped"]) for s in held)
  assert box_positions(held)[-1] == pytest.approx((bx - 0.25, by + 0.25, z + 0.03), abs=0.01)


def test_resting_box_stays_put():
  env = native_env("wall")
  state = reset_with_box(env, jax.random.PRNGKey(6), (0.0, 0.15))
  steps = int(np.ceil(2.0 / env.dt))
  states = run_script(env, state, [tuple(env.scene.init_grip_pos)] * steps)
  boxes = box_positions(states)
  assert np.linalg.norm(boxes - boxes[0], axis=1).max() < 1e-3


def test_only_explicit_pairs_collide():
  for name in ("wall", "ditch", "push", "reach"):
    m = native_env(name).mj_model
    assert (m.geom_contype == 0).all() and (m.geom_conaffinity == 0).all()
    assert m.npair > 0


def test_native_step_is_deterministic():
  env = native_env("wall")
  state = jax.jit(env.reset)(jax.random.PRNGKey(7))
  step = jax.jit(env.step)
  a = jnp.array([0.3, -0.2, -0.5, 0.4])
  s1, s2 = step(state, a), step(state, a)
  for x, y in zip(jax.tree.leaves(s1), jax.tree.leaves(s2)):
    np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_solver_and_integrator_options_reach_the_model_and_bad_ones_fail():
  m = mjx_envs.make("wall", backend="native", integrator="implicitfast", solver="cg",
                    solver_iterations=5, solver_tolerance=1e-6).mj_model
  assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
  assert m.opt.solver == mujoco.mjtSolver.mjSOL_CG
  assert m.opt.iterations == 5 and m.opt.tolerance == pytest.approx(1e-6)
  assert mjx_envs.make("wall", backend="native").mj_model.opt.integrator == \
      mujoco.mjtIntegrator.mjINT_EULER
  with pytest.raises(ValueError, match="integrator must be one of"):
    mjx_envs.make("wall", integrator="rk5")
  with pytest.raises(ValueError, match="solver must be one of"):
    mjx_envs.make("wall", solver="pgs")


def test_parse_overrides_reads_literals_and_bare_words():
  from mjx_envs.config import parse_overrides
  assert parse_overrides(["n_substeps=6", "box_solref=(0.02,0.25)", "integrator=euler"]) == {
      "n_substeps": 6, "box_solref": (0.02, 0.25), "integrator": "euler"}
  with pytest.raises(ValueError, match="KEY=VALUE"):
    parse_overrides(["n_substeps"])
