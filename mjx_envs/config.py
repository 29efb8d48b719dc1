"""Task configuration: one frozen dataclass, one `default_config()` per task.

Lengths are metres, times seconds. Positions are in the world frame, whose x, y origin is the
gripper's start position and whose z is height above the floor (table top at 0.4 m).
"""

from __future__ import annotations

import ast
import dataclasses
from typing import Any

from mjx_envs import validation

Vec3 = tuple[float, float, float]


_SOLVERS = ("newton", "cg")
_INTEGRATORS = ("euler", "implicitfast")


@dataclasses.dataclass(frozen=True)
class TaskConfig:
  """Everything that defines one task; `mjx_envs.make(name, **overrides)` replaces fields."""

  scene: str
  """MJCF file under mjx_envs/assets/."""
  episode_length: int = 60
  """Env steps per episode (60 for the paper's tasks, 50 for the Fetch tasks)."""
  physics_timestep: float = 0.046 / 6
  """MuJoCo timestep; env dt = physics_timestep * n_substeps (0.046 s for the paper)."""
  n_substeps: int = 6
  """Physics steps per env step (6 and 10 keep the punch; 5 and 8 lose it: BENCHMARKS.md)."""
  solver_iterations: int = 3
  """Constraint solver iterations."""
  ls_iterations: int = 4
  """Line-search iterations of the solver."""
  solver_tolerance: float = 1e-8
  """Solver stops early once the cost improvement falls below this (MJX: all envs of a batch)."""
  solver: str = "newton"
  """Constraint solver: newton | cg."""
  integrator: str = "euler"
  """Integrator: euler | implicitfast."""
  max_contact_points: int = -1
  """MJX only: keep at most this many contacts per contact dimension (the deepest); -1 keeps
  all. Native MuJoCo always keeps every contact."""

  has_object: bool = True
  """Whether the task has the box (False for Reach)."""
  block_gripper: bool = False
  """Hold the fingers closed and ignore action[3] (Fetch Push, Slide, Reach)."""
  gripper_height: float = 0.115
  """Start height of the grip site above the table top (Fetch: 0.135 + gripper_extra_height)."""
  max_grip_delta: float = 0.05
  """Mocap target = grip position + max_grip_delta * action[:3]."""
  workspace_low: Vec3 = (-0.15, -0.30, 0.40)
  """Lower corner of the box the mocap target is clipped to. z at the table top lets the
  fingertips (1.85 cm below the grip site) press into the box and the table."""
  workspace_high: Vec3 = (0.20, 0.30, 0.75)
  """Upper corner of that box. x = 0.20 keeps the gripper short of the barrier (wall face at
  0.275, ditch edge at 0.25)."""

  object_range: float = 0.1
  """Box start: gripper xy + U(-object_range, object_range) per axis..."""
  object_min_distance: float = 0.1
  """...resampled until at least this far from the gripper in xy (as in Fetch)."""
  target_center: Vec3 = (0.40, 0.0, 0.0)
  """Centre of the target region relative to the gripper's start (z: offset from the box's
  resting height, or from the gripper height when has_object is False)."""
  target_range: Vec3 = (0.15, 0.15, 0.0)
  """Half-widths of the uniform target region."""
  target_in_air_prob: float = 0.0
  """Probability that a target is lifted U(0, target_air_height) (Fetch PickAndPlace)."""
  target_air_height: float = 0.45
  """Largest lift of such a target."""
  target_shift_per_step: float = 0.0
  """TargetMoving: the region moves in +x by this much per global env step (paper 2.0e-8 m)."""
  target_growth_per_step: float = 0.0
  """TargetExpanding: the region's far x bound and its y half-width grow by this much per global
  env step (paper 6.67e-9 m)."""
  target_clip_margin: float = 0.025
  """Targets are clipped to the table top shrunk by this margin."""

  distance_threshold: float = 0.05
  """Success radius of the sparse reward."""
  drop_box_rotation: bool = False
  """Drop box Euler angles and angular velocity from the observation (wall_rstatesp: 19)."""

  box_solref: tuple[float, float] = (0.04, 0.25)
  """solref (time constant, damping ratio) of every contact of the box: its flexibility. A low
  damping ratio keeps the elastic energy of a press, which is what lets a punch launch it."""
  box_solimp: tuple[float, float, float, float, float] = (0.8, 0.95, 0.02, 0.5, 2.0)
  """solimp of every contact of the box."""
  finger_solref: tuple[float, float] | None = (0.01, 1.0)
  """solref of the finger-box contacts (None: box_solref). The same stiffness as the box's
  contacts with more damping, so that a squeezed box does not spring the fingers open."""
  box_friction: float = 1.0
  """Sliding friction of the box on the table and barrier."""
  table_friction: float | None = None
  """Sliding friction of the box on the table, if it differs (Fetch Slide: 0.1)."""
  finger_friction: tuple[float, float, float] = (1.0, 0.05, 0.01)
  """Friction (slide, torsion, roll) of the finger-box pairs, as Fetch's finger geoms; the slide
  acts in both tangent directions."""
  box_mass: float = 2.0
  """Mass of the box (kg)."""

  fault_injection_prob: float = 0.0
  """Testing: the probability that an episode's physics state is set to NaN at a uniformly
  drawn step (fault isolation tests and experiments). 0 in every real task."""

  def __post_init__(self):
    validation.check_types(self)
    validation.check_ranges(self, _SOLVERS, _INTEGRATORS)

  def replace(self, **overrides: Any) -> "TaskConfig":
    """A copy with fields replaced; unknown names raise ValueError listing the valid ones."""
    valid = {f.name for f in dataclasses.fields(self)}
    unknown = sorted(set(overrides) - valid)
    if unknown:
      raise ValueError(
          f"unknown config key(s) {unknown}; valid keys: {sorted(valid)}")
    return dataclasses.replace(self, **overrides)

  @property
  def dt(self) -> float:
    return self.physics_timestep * self.n_substeps


_PAPER = dict(scene="wall.xml")
# the Fetch tasks keep the physics their recorded results (RESULTS.md) were trained with
_FETCH = dict(
    episode_length=50, physics_timestep=0.004, n_substeps=10, solver_iterations=6,
    ls_iterations=8, integrator="implicitfast", gripper_height=0.135,
    workspace_low=(-0.35, -0.40, 0.40), workspace_high=(0.30, 0.40, 0.90),
    target_center=(0.0, 0.0, 0.0), box_solref=(0.02, 1.0),
    box_solimp=(0.9, 0.95, 0.001, 0.5, 2.0))


def _wall() -> TaskConfig:
  return TaskConfig(**_PAPER)


def _ditch() -> TaskConfig:
  return TaskConfig(scene="ditch.xml")


def _wall_target_near() -> TaskConfig:
  return TaskConfig(**_PAPER, target_range=(0.30, 0.25, 0.0))


def _wall_target_moving() -> TaskConfig:
  return TaskConfig(**_PAPER, target_shift_per_step=2.0e-8)


def _wall_target_expanding() -> TaskConfig:
  return TaskConfig(**_PAPER, target_growth_per_step=6.67e-9)


def _wall_rstatesp() -> TaskConfig:
  return TaskConfig(**_PAPER, drop_box_rotation=True)


def _reach() -> TaskConfig:
  return TaskConfig(scene="fetch_reach.xml", has_object=False, block_gripper=True,
                    **{**_FETCH, "target_range": (0.15, 0.15, 0.15)})


def _push() -> TaskConfig:
  return TaskConfig(scene="fetch_push.xml", block_gripper=True, object_range=0.15,
                    **{**_FETCH, "target_range": (0.15, 0.15, 0.0)})


def _slide() -> TaskConfig:
  return TaskConfig(scene="fetch_slide.xml", block_gripper=True, table_friction=0.1,
                    **{**_FETCH, "gripper_height": 0.115, "target_center": (0.4, 0.0, 0.0),
                       "target_range": (0.3, 0.3, 0.0),
                       "workspace_high": (0.30, 0.45, 0.90)})


def _pick_and_place() -> TaskConfig:
  return TaskConfig(scene="fetch_push.xml", object_range=0.15, target_in_air_prob=0.5,
                    **{**_FETCH, "gripper_height": 0.335, "target_range": (0.15, 0.15, 0.0)})


DEFAULT_CONFIGS = {
    "wall": _wall,
    "ditch": _ditch,
    "wall_target_near": _wall_target_near,
    "wall_target_moving": _wall_target_moving,
    "wall_target_expanding": _wall_target_expanding,
    "wall_rstatesp": _wall_rstatesp,
    "reach": _reach,
    "push": _push,
    "slide": _slide,
    "pick_and_place": _pick_and_place,
}
"""The one registry: env name -> its default_config()."""


def default_config(name: str) -> TaskConfig:
  """The default config of env `name`; unknown names raise ValueError listing valid ones."""
  if name not in DEFAULT_CONFIGS:
    raise ValueError(f"unknown env {name!r}; valid names: {', '.join(DEFAULT_CONFIGS)}")
  return DEFAULT_CONFIGS[name]()


def parse_overrides(pairs) -> dict:
  """["KEY=VALUE", ...] -> {KEY: VALUE}; values are Python literals, bare words are strings.

  Keys are checked when the config is built (TaskConfig.replace)."""
  out = {}
  for p in pairs:
    if "=" not in p:
      raise ValueError(f"expected KEY=VALUE, got {p!r}")
    k, v = p.split("=", 1)
    try:
      out[k] = ast.literal_eval(v)
    except (ValueError, SyntaxError):
      out[k] = v  # a bare word: a string option such as integrator=euler
  return out
