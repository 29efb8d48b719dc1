"""Checks of a TaskConfig's values: types from the annotations, then physical ranges.

Each failure is a ValueError of one line naming the field, so that the CLIs can print it as
it is. The ranges are those inside which the scenes' physics was seen to hold; outside them
MuJoCo still runs, but the box flies off (negative mass, near-rigid springs) or the solver
diverges (long timesteps), and what is learned there says nothing about the paper's task.
"""

from __future__ import annotations

import dataclasses
import numbers
import typing

# Longest physics timestep accepted (s): the paper's tasks use 7.7 ms and the Fetch tasks 4 ms;
# at 50 ms with one solver iteration the box scene blows up.
MAX_TIMESTEP = 0.02
# Longest env step (s): Fetch's is 0.04, the paper's 0.046.
MAX_DT = 0.1


def _is_real(v) -> bool:
  return isinstance(v, numbers.Real) and not isinstance(v, bool)


def _is_int(v) -> bool:
  return isinstance(v, numbers.Integral) and not isinstance(v, bool)


def _matches(v, hint) -> bool:
  origin, args = typing.get_origin(hint), typing.get_args(hint)
  if hint is float:
    return _is_real(v)
  if hint is int:
    return _is_int(v)
  if hint is bool:
    return isinstance(v, bool)
  if hint is str:
    return isinstance(v, str)
  if origin is typing.Union or str(origin) == "<class 'types.UnionType'>":
    return any(_matches(v, a) for a in args)
  if hint is type(None):
    return v is None
  if origin is tuple:
    if not isinstance(v, tuple) or len(v) != len(args):
      return False
    return all(_matches(x, a) for x, a in zip(v, args))
  return True


def _describe(hint) -> str:
  text = str(hint).replace("typing.", "")
  return text.replace("<class '", "").replace("'>", "")


def check_types(cfg) -> None:
  """Every field has the type its annotation names (an int passes for a float; a tuple must
  have the annotated length: no silent broadcasting of a scalar)."""
  hints = typing.get_type_hints(type(cfg))
  for f in dataclasses.fields(cfg):
    v = getattr(cfg, f.name)
    if isinstance(v, list):  # JSON gives lists; the config holds tuples
      v = tuple(v)
      object.__setattr__(cfg, f.name, v)
    if not _matches(v, hints[f.name]):
      raise ValueError(f"{f.name} must be {_describe(hints[f.name])}, got {v!r}")


def _at_least(cfg, name: str, low, strict: bool = False) -> None:
  v = getattr(cfg, name)
  if (v <= low) if strict else (v < low):
    raise ValueError(f"{name} must be {'>' if strict else '>='} {low}, got {v}")


def _within(cfg, name: str, low, high) -> None:
  v = getattr(cfg, name)
  if not low <= v <= high:
    raise ValueError(f"{name} must be in [{low}, {high}], got {v}")


def check_solref(name: str, solref) -> None:
  """(time constant, damping ratio), both positive (MuJoCo reads negative values as direct
  stiffness and damping, which these scenes do not use; it raises a time constant below two
  timesteps to two). A damping ratio far below the soft box's 0.25 makes contacts bounce like
  a superball: (0.0001, 0.01) sent the box 113 m up."""
  timeconst, dampratio = solref
  if not timeconst > 0:
    raise ValueError(f"{name}[0] (time constant) must be > 0, got {timeconst}")
  if not 0.05 <= dampratio <= 10:
    raise ValueError(f"{name}[1] (damping ratio {dampratio}) must be in [0.05, 10]")


def check_solimp(name: str, solimp) -> None:
  dmin, dmax, width, midpoint, power = solimp
  if not 0 < dmin <= dmax < 1:
    raise ValueError(f"{name}: need 0 < dmin <= dmax < 1, got dmin {dmin}, dmax {dmax}")
  if not width > 0:
    raise ValueError(f"{name}: width must be > 0, got {width}")
  if not 0 < midpoint < 1:
    raise ValueError(f"{name}: midpoint must be in (0, 1), got {midpoint}")
  if not power >= 1:
    raise ValueError(f"{name}: power must be >= 1, got {power}")


def check_ranges(cfg, solvers, integrators) -> None:
  for name in ("episode_length", "n_substeps", "solver_iterations", "ls_iterations"):
    _at_least(cfg, name, 1)
  for name in ("distance_threshold", "max_grip_delta", "solver_tolerance", "box_mass",
               "box_friction"):
    _at_least(cfg, name, 0, strict=True)
  _at_least(cfg, "physics_timestep", 0, strict=True)
  if cfg.physics_timestep > MAX_TIMESTEP:
    raise ValueError(f"physics_timestep must be <= {MAX_TIMESTEP} s (the solver does not hold "
                     f"the box scenes beyond it), got {cfg.physics_timestep}")
  if cfg.dt > MAX_DT:
    raise ValueError(f"physics_timestep x n_substeps (the env step) must be <= {MAX_DT} s, "
                     f"got {cfg.dt:.4g}")
  for name, allowed in (("solver", solvers), ("integrator", integrators)):
    if getattr(cfg, name) not in allowed:
      raise ValueError(f"{name} must be one of {sorted(allowed)}, got {getattr(cfg, name)!r}")
  if any(lo > hi for lo, hi in zip(cfg.workspace_low, cfg.workspace_high)):
    raise ValueError(f"workspace_low {cfg.workspace_low} exceeds workspace_high "
                     f"{cfg.workspace_high}")
  for name in ("object_range", "object_min_distance", "target_air_height", "target_clip_margin",
               "target_shift_per_step", "target_growth_per_step"):
    _at_least(cfg, name, 0)
  if cfg.object_min_distance >= cfg.object_range * 2 ** 0.5 and cfg.object_range > 0:
    raise ValueError(f"object_min_distance {cfg.object_min_distance} leaves no room in the "
                     f"start square of half-width object_range {cfg.object_range}")
  if min(cfg.target_range) < 0:
    raise ValueError(f"target_range must be >= 0 per axis, got {cfg.target_range}")
  for name in ("target_in_air_prob", "fault_injection_prob"):
    _within(cfg, name, 0.0, 1.0)
  if cfg.table_friction is not None:
    _at_least(cfg, "table_friction", 0, strict=True)
  if min(cfg.finger_friction) < 0 or cfg.finger_friction[0] <= 0:
    raise ValueError(f"finger_friction must be (> 0, >= 0, >= 0), got {cfg.finger_friction}")
  check_solref("box_solref", cfg.box_solref)
  if cfg.finger_solref is not None:
    check_solref("finger_solref", cfg.finger_solref)
  check_solimp("box_solimp", cfg.box_solimp)
