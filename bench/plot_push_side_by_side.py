"""Push test success against env steps of the learners compared in RESULTS.md ("Push on the
2-core CPU: success per env step"), one PNG.

  python bench/plot_push_side_by_side.py --out docs/push_side_by_side.png

Reads the committed curves: SB3 and ours from bench/sb3_baseline.py's JSON, ours with the
native defaults from a metrics.csv, brax's PPO from bench/brax_ppo.py's JSON.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import tyro  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from agents.metrics import read_metrics  # noqa: E402


@dataclasses.dataclass
class Args:
  sb3: str = "docs/sb3_push_long.json"
  """bench/sb3_baseline.py JSON holding an "sb3" curve."""
  ours: str = "docs/push_cpu_4env_metrics.csv"
  """metrics.csv of ours at a high replay ratio."""
  ours_other_seed: str = "docs/push_cpu_4env_s1_metrics.csv"
  """metrics.csv of the same settings, another seed ("" for none)."""
  ours_label: str = "ours, 4 envs x 50 cycles"
  ours_defaults: str = "docs/push_cpu_defaults_metrics.csv"
  """metrics.csv of ours with the native defaults."""
  ppo: str = "docs/brax_ppo_push_cpu.json"
  """bench/brax_ppo.py JSON."""
  max_steps: float = 6e6
  """Native-defaults curve drawn up to this many env steps."""
  out: str = "docs/push_side_by_side.png"


def metrics_curve(path: str) -> tuple:
  cols = read_metrics(path)
  return cols["env_steps"], cols["test_success"]


def main(args: Args) -> None:
  inputs = [args.sb3, args.ours, args.ours_defaults, args.ppo] + \
      ([args.ours_other_seed] if args.ours_other_seed else [])
  missing = [p for p in inputs if not Path(p).is_file()]
  if missing:
    raise SystemExit(f"plot_push_side_by_side.py: no such curve file: {', '.join(missing)}")
  fig, ax = plt.subplots(figsize=(6.4, 3.6))
  sb3 = json.loads(Path(args.sb3).read_text())["sb3"]["curve"]
  ax.plot([r["env_steps"] for r in sb3], [r["test_success"] for r in sb3],
          label="SB3 DDPG + HER (1 env)", marker=".")
  line, = ax.plot(*metrics_curve(args.ours), label=args.ours_label)
  if args.ours_other_seed:
    ax.plot(*metrics_curve(args.ours_other_seed), color=line.get_color(), alpha=0.5, lw=0.8,
            label=args.ours_label + ", seed 1")
  steps, success = metrics_curve(args.ours_defaults)
  keep = steps <= args.max_steps
  ax.plot(steps[keep], success[keep], label="ours, native defaults")
  ppo = [r for r in json.loads(Path(args.ppo).read_text())["curve"] if r["env_steps"] > 0]
  ax.plot([r["env_steps"] for r in ppo], [r["success"] for r in ppo], label="brax PPO",
          marker="o")
  ax.set_xscale("log")
  ax.set_xlabel("env steps")
  ax.set_ylabel("test success (final step)")
  ax.set_title("Push, native backend, seed 0 unless marked (step 0 left out: log axis)")
  ax.set_ylim(0, 1)
  ax.grid(alpha=0.3)
  ax.legend(fontsize=8)
  fig.tight_layout()
  fig.savefig(args.out, dpi=100)
  print(f"wrote {args.out}")


if __name__ == "__main__":
  main(tyro.cli(Args))
