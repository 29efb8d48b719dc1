"""Compile a task's MJCF with its config applied, and find its fixed quantities once.

Everything here runs on the host at env construction: names become ids and sensor addresses,
the arm is settled into its start pose (as Fetch does, by pulling the mocap for a while), and
the box's resting height on the soft table is measured.
"""

from __future__ import annotations

import dataclasses
import pathlib

import mujoco
import numpy as np

from mjx_envs.config import TaskConfig

ASSETS = pathlib.Path(__file__).parent / "assets"
GRIPPER_QUAT = np.array([0.7071068, 0.0, 0.7071068, 0.0])  # gripper x axis pointing down
TABLE_TOP_Z = 0.4
BOX_HALF = 0.025
SETTLE_SECONDS = 1.5


@dataclasses.dataclass(frozen=True)
class SensorSlices:
  """Start and size in sensordata of each named sensor."""
  adr: dict[str, int]
  dim: dict[str, int]

  def has(self, name: str) -> bool:
    return name in self.adr

  def slice(self, name: str) -> slice:
    return slice(self.adr[name], self.adr[name] + self.dim[name])


@dataclasses.dataclass(frozen=True)
class Scene:
  """A compiled task scene and the constants the env logic needs."""
  mj_model: mujoco.MjModel
  sensors: SensorSlices
  init_qpos: np.ndarray          # settled arm, box at its default place
  init_grip_pos: np.ndarray      # grip site after settling: the task frame origin (x, y)
  box_qpos_adr: int              # qpos address of the box free joint (-1 without a box)
  box_rest_z: float              # box centre height at rest on the table
  finger_ctrl_range: tuple[float, float]
  table_low: np.ndarray          # table top xy bounds (union of top slabs)
  table_high: np.ndarray
  barrier_far_x: float           # x beyond which the box has crossed the barrier (inf: none)
  ditch_x: tuple[float, float] | None  # x extent of the ditch gap, if any
  table_contact_sensors: tuple[str, ...]
  barrier_contact_sensors: tuple[str, ...]
  gripper_contact_sensors: tuple[str, ...]


def _geom_ids_with_prefix(m: mujoco.MjModel, prefix: str) -> list[int]:
  return [i for i in range(m.ngeom) if (m.geom(i).name or "").startswith(prefix)]


def _apply_config(m: mujoco.MjModel, cfg: TaskConfig) -> None:
  m.opt.timestep = cfg.physics_timestep
  m.opt.iterations = cfg.solver_iterations
  m.opt.ls_iterations = cfg.ls_iterations
  m.opt.tolerance = cfg.solver_tolerance
  m.opt.solver = {"newton": mujoco.mjtSolver.mjSOL_NEWTON, "cg": mujoco.mjtSolver.mjSOL_CG}[cfg.solver]
  m.opt.integrator = {"implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
                      "euler": mujoco.mjtIntegrator.mjINT_EULER}[cfg.integrator]
  for i in range(m.npair):
    name = m.pair(i).name
    if not name.startswith("box_"):
      continue
    m.pair_solref[i] = cfg.box_solref
    m.pair_solimp[i] = cfg.box_solimp
    if name in ("box_l_finger", "box_r_finger"):
      # a pair's friction is (tangent1, tangent2, torsion, roll1, roll2): a geom's
      # (slide, torsion, roll) expands to (slide, slide, torsion, roll, roll)
      slide, torsion, roll = cfg.finger_friction
      m.pair_friction[i] = (slide, slide, torsion, roll, roll)
      if cfg.finger_solref is not None:
        m.pair_solref[i] = cfg.finger_solref
    else:
      friction = cfg.box_friction
      if name.startswith("box_table") and cfg.table_friction is not None:
        friction = cfg.table_friction
      m.pair_friction[i, :2] = friction
  if _has_body(m, "box"):
    box = m.body("box").id
    scale = cfg.box_mass / m.body_mass[box]
    m.body_mass[box] *= scale
    m.body_inertia[box] *= scale


def _has_body(m: mujoco.MjModel, name: str) -> bool:
  return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name) >= 0


def _sensor_slices(m: mujoco.MjModel) -> SensorSlices:
  adr, dim = {}, {}
  for i in range(m.nsensor):
    adr[m.sensor(i).name] = int(m.sensor_adr[i])
    dim[m.sensor(i).name] = int(m.sensor_dim[i])
  return SensorSlices(adr, dim)


def _settle_arm(m: mujoco.MjModel, target: np.ndarray, box_qpos_adr: int) -> np.ndarray:
  """Pull the mocap to `target` from the straight arm and return the settled qpos."""
  d = mujoco.MjData(m)
  if box_qpos_adr >= 0:  # park the box out of the way while the arm swings in
    d.qpos[box_qpos_adr:box_qpos_adr + 3] = [0.0, 0.2, TABLE_TOP_Z + BOX_HALF]
  d.mocap_pos[0] = target
  d.mocap_quat[0] = GRIPPER_QUAT
  for _ in range(int(SETTLE_SECONDS / m.opt.timestep)):
    mujoco.mj_step(m, d)
  qpos = d.qpos.copy()
  return qpos


def _box_rest_z(m: mujoco.MjModel, qpos: np.ndarray, box_qpos_adr: int) -> float:
  d = mujoco.MjData(m)
  d.qpos[:] = qpos
  d.qpos[box_qpos_adr:box_qpos_adr + 7] = [0.0, 0.2, TABLE_TOP_Z + BOX_HALF, 1, 0, 0, 0]
  mujoco.mj_forward(m, d)
  d.mocap_pos[0] = d.site("grip").xpos
  d.mocap_quat[0] = GRIPPER_QUAT
  for _ in range(int(1.0 / m.opt.timestep)):
    mujoco.mj_step(m, d)
  return float(d.qpos[box_qpos_adr + 2])


def build_scene(cfg: TaskConfig) -> Scene:
  """Compile cfg.scene with cfg applied and compute the scene constants."""
  path = ASSETS / cfg.scene
  if not path.exists():
    raise ValueError(f"scene file {path} does not exist")
  spec = mujoco.MjSpec.from_file(str(path))
  if cfg.max_contact_points > 0:  # read by MJX's collision driver; native keeps every contact
    spec.add_numeric(name="max_contact_points", data=[cfg.max_contact_points])
  m = spec.compile()
  _apply_config(m, cfg)
  sensors = _sensor_slices(m)

  has_box = _has_body(m, "box")
  if cfg.has_object and not has_box:
    raise ValueError(f"{cfg.scene} has no body 'box' but the config has has_object=True")
  box_qpos_adr = int(m.jnt_qposadr[m.joint("box_joint").id]) if has_box else -1

  target = np.array([0.0, 0.0, TABLE_TOP_Z + cfg.gripper_height])
  init_qpos = _settle_arm(m, target, box_qpos_adr)
  d = mujoco.MjData(m)
  d.qpos[:] = init_qpos
  mujoco.mj_forward(m, d)
  init_grip_pos = d.site("grip").xpos.copy()
  box_rest_z = _box_rest_z(m, init_qpos, box_qpos_adr) if has_box else TABLE_TOP_Z + BOX_HALF

  tops = _geom_ids_with_prefix(m, "table")
  lows = np.array([m.geom_pos[i, :2] - m.geom_size[i, :2] for i in tops])
  highs = np.array([m.geom_pos[i, :2] + m.geom_size[i, :2] for i in tops])

  barrier_far_x = np.inf
  ditch_x = None
  if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "wall") >= 0:
    g = m.geom("wall").id
    barrier_far_x = float(m.geom_pos[g, 0] + m.geom_size[g, 0])
  if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "ditch_floor") >= 0:
    g = m.geom("ditch_floor").id
    ditch_x = (float(m.geom_pos[g, 0] - m.geom_size[g, 0]),
               float(m.geom_pos[g, 0] + m.geom_size[g, 0]))
    barrier_far_x = ditch_x[1]

  names = list(sensors.adr)
  act = m.actuator("l_finger_act").id
  return Scene(
      mj_model=m,
      sensors=sensors,
      init_qpos=init_qpos,
      init_grip_pos=init_grip_pos,
      box_qpos_adr=box_qpos_adr,
      box_rest_z=box_rest_z,
      finger_ctrl_range=tuple(float(v) for v in m.actuator_ctrlrange[act]),
      table_low=lows.min(axis=0),
      table_high=highs.max(axis=0),
      barrier_far_x=barrier_far_x,
      ditch_x=ditch_x,
      table_contact_sensors=tuple(n for n in names if n.startswith("touch_box_table")),
      barrier_contact_sensors=tuple(
          n for n in names if n in ("touch_box_wall", "touch_box_ditch")),
      gripper_contact_sensors=tuple(
          n for n in names if n in ("touch_l_finger_box", "touch_r_finger_box", "touch_palm_box")),
  )
