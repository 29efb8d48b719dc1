"""Pins on the env's outputs and the evaluation's reading of them: the observation
layout by name, is_success and done, behaviour labels of synthetic flag sequences, the sweep's
columns and the summary table's names.

Only the native backend is stepped (no MJX compile); labels and tables are checked on flag
sequences built by hand, whose labels follow from the definitions in mjx_envs/behaviour.py.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mjx_envs
from agents import normalizer
from agents.policy import Policy
from evaluation import tables
from evaluation.sweep import make_chunk_fn
from mjx_envs import behaviour, readout

CODE = {name: code for code, name in enumerate(behaviour.BEHAVIOURS)}


# Observation layout by name ----------------------------------------------------------------------

THETA = 0.3  # box rotated about x: Fetch's Euler angles (THETA, 0, 0)
DT = 0.04


def _readout():
  f = lambda *v: jnp.asarray(v, jnp.float32)
  return readout.Readout(
      grip_pos=f(0.11, -0.07, 0.53), grip_velp=f(0.9, -1.3, 0.4),
      finger_qpos=f(0.021, 0.034), finger_qvel=f(0.25, -0.6),
      box_pos=f(0.31, 0.05, 0.425), box_quat=f(np.cos(THETA / 2), np.sin(THETA / 2), 0, 0),
      box_velp=f(-0.7, 0.2, 1.1), box_velr=f(2.0, -3.0, 0.5),
      gripper_box_contacts=jnp.zeros(3), table_contacts=jnp.zeros(1),
      barrier_contacts=jnp.zeros(0))


def _layout(o, parts):
  """Split o by (name, width) in order; the widths must add up to o's length."""
  out, at = {}, 0
  for name, width in parts:
    out[name] = np.asarray(o[at:at + width])
    at += width
  assert at == o.shape[-1], (at, o.shape)
  return out


def test_observation_layout_by_name_25_19_and_10():
  r = _readout()
  g, b = np.asarray(r.grip_pos), np.asarray(r.box_pos)
  gv, bv = np.asarray(r.grip_velp) * DT, np.asarray(r.box_velp) * DT
  expected = {
      "grip_pos": g, "box_pos": b, "box_rel_pos": b - g,  # box minus grip
      "fingers": np.asarray(r.finger_qpos), "box_euler": np.array([THETA, 0.0, 0.0]),
      "box_rel_velp": bv - gv, "box_velr": np.asarray(r.box_velr) * DT, "grip_velp": gv,
      "finger_vel": np.asarray(r.finger_qvel) * DT}
  full = [("grip_pos", 3), ("box_pos", 3), ("box_rel_pos", 3), ("fingers", 2),
          ("box_euler", 3), ("box_rel_velp", 3), ("box_velr", 3), ("grip_velp", 3),
          ("finger_vel", 2)]
  variants = {
      25: (True, False, full),
      19: (True, True, [p for p in full if p[0] not in ("box_euler", "box_velr")]),
      10: (False, False, [("grip_pos", 3), ("fingers", 2), ("grip_velp", 3), ("finger_vel", 2)]),
  }
  for size, (has_object, drop_rot, parts) in variants.items():
    o = readout.observation(r, DT, has_object, drop_rot)
    assert o.shape == (size,)
    for name, got in _layout(o, parts).items():
      np.testing.assert_allclose(got, expected[name], rtol=1e-5, atol=1e-6,
                                 err_msg=f"{size}-wide observation, {name}")
  assert np.asarray(expected["box_rel_pos"])[0] > 0  # box ahead of the grip: a sign shows


def test_env_observation_sizes_and_the_box_relative_position_of_a_real_reset():
  assert mjx_envs.make("wall_rstatesp", backend="native").observation_size == 19
  env = mjx_envs.make("push", backend="native")
  assert env.observation_size == 25
  s = jax.jit(env.reset)(jax.random.PRNGKey(4))
  o, ag = np.asarray(s.obs["observation"]), np.asarray(s.obs["achieved_goal"])
  assert o.shape == (25,)
  np.testing.assert_allclose(o[3:6], ag, atol=1e-6)            # box position = achieved goal
  np.testing.assert_allclose(o[6:9], o[3:6] - o[0:3], atol=1e-6)  # box minus grip
  assert np.linalg.norm(o[6:8]) >= env.config.object_min_distance - 1e-3


# is_success and done on a native Reach episode ------------------------------------------------

@pytest.fixture(scope="module")
def reach_episode():
  """A Reach episode driven to the goal, back to the start, and to the goal again."""
  env = mjx_envs.make("reach", backend="native")
  reset, step = jax.jit(env.reset), jax.jit(env.step)
  origin = np.asarray(env.scene.init_grip_pos, np.float32)
  for seed in range(50):  # a goal more than 10 cm away, so that the way back fails
    state = reset(jax.random.PRNGKey(seed))
    goal = np.asarray(state.obs["desired_goal"])
    if np.linalg.norm(goal - origin) > 0.1:
      break
  else:
    pytest.fail("no Reach goal 10 cm from the start in 50 seeds")
  T = env.episode_length
  states = [state]
  for t in range(T):
    target = origin if 15 <= t < 30 else goal
    grip = np.asarray(state.obs["observation"][:3])
    action = np.concatenate([np.clip((target - grip) / 0.05, -1, 1), [0.0]]).astype(np.float32)
    state = step(state, jnp.asarray(action))
    states.append(state)
  return env, states


def test_is_success_iff_reward_zero_and_done_exactly_at_the_last_step(reach_episode):
  env, states = reach_episode
  T = env.episode_length
  assert T == 50 and env.observation_size == 10
  assert not bool(states[0].done) and int(states[0].steps) == 0
  success, done = [], []
  for t, s in enumerate(states[1:], 1):
    ag, g = np.asarray(s.obs["achieved_goal"]), np.asarray(s.obs["desired_goal"])
    np.testing.assert_array_equal(np.asarray(s.obs["observation"][:3]), ag)  # Reach: the grip
    far = np.linalg.norm(ag - g) > env.config.distance_threshold
    assert float(s.reward) == (-1.0 if far else 0.0), t
    assert bool(s.info["is_success"]) == (float(s.reward) == 0.0), t
    assert int(s.steps) == t
    success.append(bool(s.info["is_success"]))
    done.append(bool(s.done))
  assert done == [False] * (T - 1) + [True]
  # the episode reached the goal, left it and came back
  assert any(success[:15]) and not all(success[15:30]) and success[-1]


# Behaviour labels of synthetic flag sequences ---------------------------------------------------

T = 20
REST = 0.425


class Episode:
  """Per-step flags (after each step) and box positions (reset first) built by hand."""

  def __init__(self):
    self.flags = {k: np.zeros(T, bool) for k in readout.INFO_KEYS}
    self.flags["box_on_table"][:] = True
    self.box = np.tile(np.array([0.10, 0.0, REST], np.float32), (T + 1, 1))

  def touch(self, steps):
    self.flags["touching"][list(steps)] = True
    return self

  def push(self, steps, dx=0.03):
    """Contact on `steps`, the box sliding dx in total along x."""
    self.touch(steps)
    for s in steps:
      self.box[s + 1:, 0] += dx / len(steps)
    return self

  def grab(self, steps, lift=0.05):
    """Both fingers on the box on `steps`, the box lifted off the table after the first."""
    self.touch(steps)
    self.flags["grasped"][list(steps)] = True
    for s in list(steps)[1:]:
      self.box[s + 1, 2] = REST + lift
      self.flags["box_on_table"][s] = False
    return self

  def punch(self, steps, flight=3, height=0.08):
    """Contact on `steps` without a grasp, then `flight` steps in the air."""
    self.touch(steps)
    last = list(steps)[-1]
    for s in range(last + 1, last + 1 + flight):
      self.box[s + 1, 2] = REST + height
      self.flags["box_airborne"][s] = True
      self.flags["box_on_table"][s] = False
    return self

  def succeed(self, steps):
    self.flags["is_success"][list(steps)] = True
    return self

  def summary(self):
    reward = self.flags["is_success"].astype(np.float32) - 1.0
    s = behaviour.episode_summary({k: jnp.asarray(v) for k, v in self.flags.items()},
                                  jnp.asarray(self.box), jnp.asarray(reward), REST)
    return {k: np.asarray(v) for k, v in s.items()}


CASES = {
    # name: (episode, strategy, attempts, success, first success step)
    "push then grab, success after the grab": (
        lambda: Episode().push(range(2, 5)).grab(range(8, 12)).succeed(range(12, T)),
        "grab", 2, True, 12),
    "grab then push, failure: the last attempt": (
        lambda: Episode().grab(range(2, 6)).push(range(10, 14)), "push", 2, False, -1),
    "grab then a still contact, failure": (
        lambda: Episode().grab(range(2, 6)).touch(range(10, 13)), "none", 2, False, -1),
    "push to a success, lost later by a punch": (
        lambda: Episode().push(range(2, 5)).succeed(range(6, 10)).punch(range(12, 14)),
        "push", 2, False, 6),
    "punch alone": (lambda: Episode().punch(range(4, 7)), "punch", 1, False, -1),
    "contact without motion": (lambda: Episode().touch(range(3, 7)), "none", 1, False, -1),
    "no contact, success at the last step only": (
        lambda: Episode().succeed([T - 1]), "none", 0, True, T - 1),
}


@pytest.mark.parametrize("case", list(CASES))
def test_behaviour_label_of_a_synthetic_episode(case):
  make, strategy, attempts, success, first = CASES[case]
  s = make().summary()
  assert behaviour.BEHAVIOURS[int(s["strategy"])] == strategy
  assert int(s["attempts"]) == attempts
  assert bool(s["success"]) == success  # the last step's
  assert int(s["first_success_step"]) == first
  assert int(s["steps_left"]) == (T - 1 - first if first >= 0 else 0)


def test_crossing_the_barrier_without_a_grasp_is_a_punch():
  ep = Episode().touch(range(4, 6))
  ep.flags["crossed_barrier"][8:] = True
  s = ep.summary()
  assert behaviour.BEHAVIOURS[int(s["strategy"])] == "punch" and bool(s["crossed_barrier"])


# The summary table's names -----------------------------------------------------------------------

def _columns(summaries):
  n = len(summaries)
  cols = {}
  for name in tables.COLUMNS:
    if name in summaries[0]:
      cols[name] = np.array([s[name] for s in summaries])
    elif name == "episode":
      cols[name] = np.arange(n)
    else:
      cols[name] = np.zeros(n)
  return cols


def test_table_and_summary_name_each_strategy_by_its_label(tmp_path):
  picks = ["push then grab, success after the grab", "grab then push, failure: the last attempt",
           "punch alone", "contact without motion", "push to a success, lost later by a punch",
           "no contact, success at the last step only"]
  summaries = [CASES[p][0]().summary() for p in picks]
  expected = [CASES[p][1] for p in picks]  # grab, push, punch, none, push, none
  table = tables.to_table(_columns(summaries))
  assert table.column("strategy").to_pylist() == expected
  tables.write_parquet(_columns(summaries), tmp_path / "e.parquet")
  back = tables.read_parquet(tmp_path / "e.parquet")
  assert list(back["strategy"]) == expected
  rows = tables.summary_rows(back)
  assert [r["strategy"] for r in rows[:len(behaviour.BEHAVIOURS) + 1]] == \
      list(behaviour.BEHAVIOURS) + ["all"]
  by = {r["strategy"]: r for r in rows}
  assert (by["grab"]["episodes"], by["grab"]["success_rate"]) == (1, 1.0)
  assert (by["push"]["episodes"], by["push"]["success_rate"]) == (2, 0.0)
  assert (by["punch"]["episodes"], by["punch"]["success_rate"]) == (1, 0.0)
  assert (by["none"]["episodes"], by["none"]["success_rate"]) == (2, 0.5)
  assert by["all"]["episodes"] == 6 and by["push"]["share"] == pytest.approx(2 / 6, abs=1e-4)
  # returns count the failing steps: the grab episode fails on steps 0-11 (-12); of the
  # pushes one fails throughout (-T), the other succeeds on 4 steps (-(T - 4))
  assert by["grab"]["mean_return"] == pytest.approx(-12)
  assert by["push"]["mean_return"] == pytest.approx((-T + -(T - 4)) / 2)


# Sweep columns -----------------------------------------------------------------------------------

class GoalSeeker:
  """A stand-in actor (a Policy calls only its .apply): heads the grip for the goal. With an
  identity normaliser it sees the raw observation and goal."""

  @staticmethod
  def apply(params, o, g):
    move = jnp.clip((g - o[..., :3]) / 0.05, -1.0, 1.0)
    return jnp.concatenate([move, jnp.zeros_like(move[..., :1])], -1)


class StandStill:
  @staticmethod
  def apply(params, o, g):
    return jnp.zeros(o.shape[:-1] + (4,), jnp.float32)


def _identity(n):
  return normalizer.init(n)  # mean 0, std 1


def test_sweep_columns_of_reach_episodes_that_reach_their_goals():
  # targets 5-15 cm ahead of the gripper's start, within 5 cm sideways and up or down
  env = mjx_envs.make("reach", backend="native", target_center=(0.10, 0.0, 0.0),
                      target_range=(0.05, 0.05, 0.05))
  origin = np.asarray(env.scene.init_grip_pos, np.float32)
  T, n = env.episode_length, 3
  fn = jax.jit(make_chunk_fn(env, n, record=True))
  policy = Policy(None, _identity(10), _identity(3), GoalSeeker())
  cols, rec = jax.device_get(fn(policy, jax.random.PRNGKey(2)))
  goal, ag = np.asarray(rec["desired_goal"]), np.asarray(rec["box_pos"])  # ag: the grip
  assert ag.shape == (n, T + 1, 3)
  tx, ty = np.asarray(cols["target_x"]), np.asarray(cols["target_y"])
  assert ((tx > 0.05 - 1e-5) & (tx < 0.15 + 1e-5)).all(), tx  # ahead: positive
  assert (np.abs(ty) < 0.05 + 1e-5).all()
  np.testing.assert_allclose(tx, goal[:, 0] - origin[0], atol=1e-6)
  np.testing.assert_allclose(ty, goal[:, 1] - origin[1], atol=1e-6)
  np.testing.assert_allclose(cols["target_distance"], np.hypot(tx, ty), atol=1e-6)
  np.testing.assert_allclose(cols["target_height"], goal[:, 2] - ag[:, 0, 2], atol=1e-6)
  # Reach's achieved goal is the grip, which starts at the origin of the task frame
  np.testing.assert_allclose(cols["box_x0"], 0.0, atol=1e-4)
  np.testing.assert_allclose(cols["box_y0"], 0.0, atol=1e-4)
  # success bookkeeping from the recorded positions: within 5 cm after step t
  near = np.linalg.norm(ag[:, 1:] - goal[:, None], axis=-1) <= env.config.distance_threshold
  assert near.any(1).all()  # every episode got there
  first = np.where(near.any(1), near.argmax(1), -1)
  np.testing.assert_array_equal(cols["first_success_step"], first)
  np.testing.assert_array_equal(cols["steps_left"], T - 1 - first)
  np.testing.assert_array_equal(cols["success"], near[:, -1])
  np.testing.assert_allclose(cols["return"], -(~near).sum(1))
  np.testing.assert_array_equal(rec["is_success"], near)
  assert (np.asarray(cols["attempts"]) == 0).all()
  assert tables.to_table(_columns([{k: v[i] for k, v in cols.items()} for i in range(n)])) \
      .column("strategy").to_pylist() == ["none"] * n


def test_sweep_columns_of_wall_episodes_in_the_task_frame():
  env = mjx_envs.make("wall", backend="native")
  n = 2
  fn = jax.jit(make_chunk_fn(env, n))
  cols, _ = jax.device_get(fn(Policy(None, _identity(25), _identity(3), StandStill()),
                              jax.random.PRNGKey(1)))
  tx, ty = np.asarray(cols["target_x"]), np.asarray(cols["target_y"])
  # the paper's targets: x in 40 +- 15 cm beyond the gripper's start, y within 15 cm
  assert ((tx >= 0.25 - 1e-5) & (tx <= 0.55 + 1e-5)).all(), tx
  assert (np.abs(ty) <= 0.15 + 1e-5).all()
  # the box starts within 10 cm per axis of the gripper, at least 10 cm from it
  bx, by = np.asarray(cols["box_x0"]), np.asarray(cols["box_y0"])
  assert (np.abs(bx) <= 0.1 + 1e-3).all() and (np.abs(by) <= 0.1 + 1e-3).all()
  assert (np.hypot(bx, by) >= 0.1 - 1e-3).all()
  np.testing.assert_allclose(cols["target_height"], 0.0, atol=1e-4)  # on the table
  # a gripper standing still never touches the box, which rests 15+ cm short of the target
  T = env.episode_length
  np.testing.assert_array_equal(cols["first_success_step"], -1)
  np.testing.assert_array_equal(cols["success"], False)
  np.testing.assert_allclose(cols["return"], -T)
  np.testing.assert_array_equal(cols["attempts"], 0)
  np.testing.assert_array_equal(cols["strategy"], CODE["none"])
