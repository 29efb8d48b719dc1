"""How the physics backends agree with native MuJoCo on scripted episodes (no timing).

  python bench/backend_agreement.py --backends native mjx warp --env wall ditch

Per scene and backend, one vmapped batch runs the scripted grab and push, the press-and-release
punch at the box centre (on native a push since the finger friction fix: RESULTS.md) and 10,
15, 20 mm before it, and 64 punches pressed over the box top (an 8 x 8 grid within +-15 mm of
its centre in x and y). Per scripted episode it prints the label of mjx_envs/behaviour.py,
the box's peak height above its rest and where it ends in x; for
the 64 presses, the share that crossed the barrier's far side and the mean peak height. Each
row of another backend is checked against native's: the same label and a peak within
PEAK_REL; for the presses, the crossed share within SHARE_ABS and the mean peak within
PEAK_REL. The punch is the paper's behaviour: the energy a press stores in the soft box's
contacts and how the box leaves decide where it lands.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import jax
import numpy as np
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import mjx_envs  # noqa: E402
from mjx_envs import behaviour, scripted  # noqa: E402
from mjx_envs.config import parse_overrides  # noqa: E402

BOX_XY = (0.10, 0.0)
PRESS_OFFSETS = (0.0, -0.010, -0.015, -0.020)  # the last one is punch_plan's default press
GRID = np.linspace(-0.015, 0.015, 8)  # press offsets of the distribution, per axis
PEAK_REL = 0.2   # peak heights agree within 20% of native's
SHARE_ABS = 0.1  # crossed shares agree within 0.1
DISTRIBUTION = "64 presses"
PUNCH = behaviour.BEHAVIOURS.index("punch")


@dataclasses.dataclass
class Args:
  backends: tuple[str, ...] = ("native", "mjx")
  """Backends to compare (native is the reference; mjx compiles for minutes on a CPU)."""
  env: tuple[str, ...] = ("wall", "ditch")
  """Scenes."""
  env_set: tuple[str, ...] = ()
  """Config overrides KEY=VALUE for every backend, e.g. --env-set solver_iterations=5."""
  json: bool = False
  """Print the rows as JSON instead of a table."""


def scripted_plans(box_rest_z: float) -> dict:
  plans = {"grab": scripted.grab_plan(box_rest_z), "push": scripted.push_plan(box_rest_z)}
  for dx in PRESS_OFFSETS:
    plans[f"press {dx * 1000:+.0f} mm"] = scripted.punch_plan(BOX_XY[0] + dx)
  return plans


def press_grid() -> list:
  return [scripted.punch_plan(BOX_XY[0] + dx, BOX_XY[1] + dy) for dx in GRID for dy in GRID]


def run(scene: str, backend: str, overrides: dict) -> list[dict]:
  grid = press_grid()
  env = mjx_envs.make(scene, backend=backend, max_envs=2 + len(PRESS_OFFSETS) + len(grid),
                      **overrides)
  named = scripted_plans(env.scene.box_rest_z)
  s = scripted.batch_summaries(env, list(named.values()) + grid, BOX_XY)
  base = {"scene": scene, "backend": env.backend, "overrides": overrides,
          "device": jax.devices()[0].device_kind}
  rows = [{**base, "episode": name,
           "strategy": behaviour.BEHAVIOURS[int(s["strategy"][i])],
           "box_peak_height": round(float(s["box_peak_height"][i]), 4),
           "box_final_x": round(float(s["box_final_x"][i]), 3),
           "crossed_barrier": bool(s["crossed_barrier"][i])}
          for i, name in enumerate(named)]
  g = slice(len(named), None)
  rows.append({**base, "episode": DISTRIBUTION, "n": len(grid),
               "share_crossed": round(float(s["crossed_barrier"][g].mean()), 4),
               "mean_peak_height": round(float(s["box_peak_height"][g].mean()), 4),
               "median_peak_height": round(float(np.median(s["box_peak_height"][g])), 4),
               "max_peak_height": round(float(s["box_peak_height"][g].max()), 4),
               "share_punch": round(float((s["strategy"][g] == PUNCH).mean()), 4)})
  return rows


def peak_agrees(peak: float, ref: float) -> bool:
  return abs(peak - ref) <= PEAK_REL * abs(ref)


def agrees(row: dict, ref: dict) -> bool:
  """Whether a row agrees with native's row of the same scene and episode."""
  if row["episode"] == DISTRIBUTION:
    return (abs(row["share_crossed"] - ref["share_crossed"]) <= SHARE_ABS
            and peak_agrees(row["mean_peak_height"], ref["mean_peak_height"]))
  return row["strategy"] == ref["strategy"] and peak_agrees(row["box_peak_height"],
                                                            ref["box_peak_height"])


def judged(rows: list[dict]) -> list[dict]:
  """The rows, each of another backend with `agrees` (None where native was not run)."""
  ref = {(r["scene"], r["episode"]): r for r in rows if r["backend"] == "native"}
  out = []
  for r in rows:
    if r["backend"] != "native":
      key = (r["scene"], r["episode"])
      r = {**r, "agrees": agrees(r, ref[key]) if key in ref else None}
    out.append(r)
  return out


def cell(r: dict) -> str:
  mark = {True: " ok", False: " FAIL", None: ""}[r.get("agrees")]
  if r["episode"] == DISTRIBUTION:
    return f"{r['share_crossed']:.2f} crossed, {r['mean_peak_height']:.3f} m{mark}"
  return f"{r['strategy']} {r['box_peak_height']:.3f} m, {r['box_final_x']:.3f} m{mark}"


def main(args: Args) -> None:
  overrides = parse_overrides(list(args.env_set))
  rows = judged([r for scene in args.env for b in args.backends
                 for r in run(scene, b, overrides)])
  if args.json:
    print(json.dumps(rows, indent=1))
    return
  print(f"{'scene':<6} {'episode':<16} " + " ".join(f"{b:>32}" for b in args.backends))
  for scene, name in dict.fromkeys((r["scene"], r["episode"]) for r in rows):
    cells = [cell(r) for r in rows if (r["scene"], r["episode"]) == (scene, name)]
    print(f"{scene:<6} {name:<16} " + " ".join(f"{c:>32}" for c in cells))
  print("cells: label, box peak height above rest, box final x; for the presses the share that "
        "crossed the barrier and the mean peak; ok / FAIL: agreement with native")


if __name__ == "__main__":
  main(tyro.cli(Args))
