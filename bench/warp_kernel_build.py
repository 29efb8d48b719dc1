"""Cold build of the warp backend's kernels: built at their first launch, one module at a time,
against preloaded (the scene's modules found without launching, then built all host cores at a
time; what `build_kernels()` does). Each build runs in a fresh process with an empty kernel
cache of its own, the two modes alternating, so the figures are of cold builds side by side.

  python bench/warp_kernel_build.py --env wall --repeats 2 --json
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import mjx_envs  # noqa: E402

MODES = ("launch", "preload")


@dataclasses.dataclass
class Args:
  env: str = "wall"
  """Registered env name."""
  repeats: int = 1
  """Cold builds of each mode (alternating)."""
  json: bool = False
  """Print one JSON object instead of a table."""
  one: str = ""
  """Internal: build once in this process, in this mode (launch | preload), and print seconds."""


def build_once(env_name: str, mode: str) -> dict:
  env = mjx_envs.make(env_name, backend="warp", max_envs=1)
  t0 = time.perf_counter()
  env.physics.build_kernels(preload=(mode == "preload"))
  return {"mode": mode, "build_s": round(time.perf_counter() - t0, 2)}


def cold_build(env_name: str, mode: str) -> dict:
  with tempfile.TemporaryDirectory(prefix="warp_cache_") as cache:
    out = subprocess.run(
        [sys.executable, __file__, "--env", env_name, "--one", mode],
        env={**os.environ, "WARP_CACHE_PATH": cache},
        capture_output=True, text=True, check=False)
  if out.returncode != 0:
    raise SystemExit(f"warp_kernel_build.py: the {mode} build failed:\n{out.stderr[-2000:]}")
  return json.loads(out.stdout.strip().splitlines()[-1])


def main(args: Args) -> None:
  if args.env not in mjx_envs.names():
    raise SystemExit(f"warp_kernel_build.py: unknown env {args.env!r}; valid: "
                     f"{', '.join(mjx_envs.names())}")
  if args.one:
    if args.one not in MODES:
      raise SystemExit(f"warp_kernel_build.py: unknown mode {args.one!r}; valid: {MODES}")
    print(json.dumps(build_once(args.env, args.one)))
    return
  if args.repeats < 1:
    raise SystemExit(f"warp_kernel_build.py: --repeats must be >= 1, got {args.repeats}")
  rows = []
  for _ in range(args.repeats):
    for mode in MODES:
      rows.append(cold_build(args.env, mode))
      print(f"{mode}: cold build in {rows[-1]['build_s']:.1f} s", file=sys.stderr)
  means = {m: round(sum(r["build_s"] for r in rows if r["mode"] == m) / args.repeats, 2)
           for m in MODES}
  result = {"env": args.env, "builds": rows, "mean_s": means,
            "launch_over_preload": round(means["launch"] / means["preload"], 2)}
  if args.json:
    print(json.dumps(result))
  else:
    for m in MODES:
      print(f"{m:8s} {means[m]:7.1f} s")
    print(f"launch / preload: {result['launch_over_preload']:.2f}x")


if __name__ == "__main__":
  main(tyro.cli(Args))
