"""The scripted pick and place's success on a Fetch task with a box: the ceiling the physics
leaves a policy that grasps every time (RESULTS.md, the finger friction).

  python bench/scripted_pick_and_place.py [--env pick_and_place] [--episodes 256] [--gain 1.0]
      [--env-set KEY=VALUE ...] [--json]
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import mjx_envs  # noqa: E402
from mjx_envs import config as env_config  # noqa: E402
from mjx_envs.scripted import scripted_pick_and_place  # noqa: E402


@dataclasses.dataclass
class Args:
  env: str = "pick_and_place"
  """A task with a box and fingers that open (pick_and_place; push and slide hold them closed,
  so their boxes are never grasped)."""
  episodes: int = 256
  """Episodes, one vmapped batch on the native backend."""
  gain: float = 1.0
  """Carry speed: the share of the distance to the carry target moved per step (1: up to the
  full 5 cm per step)."""
  lift: float = 0.03
  """Height above the target (or the box) at which the box is carried."""
  seed: int = 0
  env_set: tuple[str, ...] = ()
  """Config overrides KEY=VALUE, as train.py's --env-set."""
  json: bool = False
  """Print one JSON object instead of lines of text."""


def main(args: Args) -> dict:
  if args.episodes < 1:
    raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
  overrides = env_config.parse_overrides(args.env_set)
  env = mjx_envs.make(args.env, backend="native", **overrides)
  if env.scene.box_qpos_adr < 0:
    raise ValueError(f"env {args.env!r} has no box to pick")
  start = time.perf_counter()
  out = scripted_pick_and_place(env, jax.random.split(jax.random.PRNGKey(args.seed),
                                                      args.episodes), args.gain, args.lift)
  in_air = out["goal"][:, 2] > env.scene.box_rest_z + 0.01
  row = {"env": args.env, "episodes": args.episodes, "gain": args.gain, "lift": args.lift,
         "overrides": overrides, "success": float(out["success"].mean()),
         "grasped": float(out["grasped"].mean()), "air_targets": float(in_air.mean()),
         "success_air": float(out["success"][in_air].mean()) if in_air.any() else None,
         "success_table": float(out["success"][~in_air].mean()) if (~in_air).any() else None,
         "seconds": time.perf_counter() - start}
  if args.json:
    print(json.dumps(row))
  else:
    for key, value in row.items():
      print(f"{key}: {value:.3f}" if isinstance(value, float) else f"{key}: {value}")
  return row


if __name__ == "__main__":
  try:
    main(tyro.cli(Args))
  except ValueError as e:  # bad input (unknown env or key, no box, no episodes): one line
    sys.exit(f"scripted_pick_and_place.py: error: {e}")
