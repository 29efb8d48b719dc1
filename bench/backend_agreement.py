"""How the physics backends agree on the wall scene's scripted episodes (no timing).

  python bench/backend_agreement.py --backends native mjx warp

Runs the scripted grab and push and the press-and-release punch at several press points
(the box centre and 5, 10, 15 mm before it) on each backend, and prints per episode the label
of evaluation/behaviour.py, the box's peak height above its rest and where it ends in x. The
punch is the paper's behaviour: the energy a press stores in the soft box's contacts and how
the box leaves decide where it lands.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import jax
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import mjx_envs  # noqa: E402
from evaluation import behaviour, scripted  # noqa: E402

BOX_XY = (0.10, 0.0)
PRESS_OFFSETS = (0.0, -0.005, -0.010, -0.015)


@dataclasses.dataclass
class Args:
  backends: tuple[str, ...] = ("native", "mjx")
  """Backends to compare (mjx compiles for about a minute on a CPU)."""
  json: bool = False
  """Print the rows as JSON instead of a table."""


def episodes(box_rest_z: float) -> dict:
  plans = {"grab": scripted.grab_plan(box_rest_z), "push": scripted.push_plan(box_rest_z)}
  for dx in PRESS_OFFSETS:
    plans[f"press {dx * 1000:+.0f} mm"] = scripted.punch_plan(BOX_XY[0] + dx)
  return plans


def run(backend: str) -> list[dict]:
  env = mjx_envs.make("wall", backend=backend, max_envs=1)
  rows = []
  for name, plan in episodes(env.scene.box_rest_z).items():
    state = scripted.reset_with_box(env, jax.random.PRNGKey(0), BOX_XY)
    flags, box_pos, reward = scripted.episode_records(scripted.run_script_fingers(env, state,
                                                                                  plan))
    s = behaviour.episode_summary(flags, box_pos, reward, env.scene.box_rest_z)
    rows.append({"backend": env.backend, "episode": name,
                 "strategy": behaviour.STRATEGIES[int(s["strategy"])],
                 "box_peak_height": round(float(s["box_peak_height"]), 3),
                 "box_final_x": round(float(box_pos[-1, 0]), 3),
                 "device": jax.devices()[0].device_kind})
  return rows


def main(args: Args) -> None:
  rows = [r for b in args.backends for r in run(b)]
  if args.json:
    print(json.dumps(rows, indent=1))
    return
  print(f"{'episode':<16} " + " ".join(f"{b:>26}" for b in args.backends))
  for name in dict.fromkeys(r["episode"] for r in rows):
    cells = [f"{r['strategy']:>6} {r['box_peak_height']:6.3f} m {r['box_final_x']:6.3f} m"
             for r in rows if r["episode"] == name]
    print(f"{name:<16} " + " ".join(f"{c:>26}" for c in cells))
  print("cells: label, box peak height above rest, box final x")


if __name__ == "__main__":
  main(tyro.cli(Args))
