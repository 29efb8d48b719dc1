"""What a run's replay holds, by the target's height above the box's start: the exploring
policy's training episodes, their success, whether the box reached the target at some step,
and how high it rose. Set against `eval.py`'s by_height.csv of the same run (the greedy
policy), it tells whether the policy misses targets it never experienced. With --rollouts N,
the same table of N fresh exploration episodes of the run's last actor instead, under the
exploration settings given (the run's by default): which kind of noise keeps the exploring
policy from its targets.

  python bench/replay_heights.py RUN [--csv OUT]
  python bench/replay_heights.py RUN --rollouts 2000 [--random-eps R] [--noise-eps E]
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path
from typing import Annotated

import numpy as np
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from evaluation import tables  # noqa: E402

LIFTS = (0.15, 0.30)  # the box's highest rise (m) whose shares are counted


@dataclasses.dataclass
class Args:
  run: Annotated[str, tyro.conf.Positional]
  """A run directory whose last checkpoint holds the replay (not a slimmed copy)."""
  csv: str | None = None
  """Also write the rows to this CSV."""
  rollouts: int = 0
  """Fresh exploration episodes of the last actor to table instead of the replay (0: the
  replay)."""
  random_eps: float | None = None
  """With --rollouts: the probability of a uniform random action per step (default: the
  run's)."""
  noise_eps: float | None = None
  """With --rollouts: the Gaussian action noise's std (default: the run's)."""
  chunk: int = 500
  """With --rollouts: episodes per jitted batch."""
  seed: int = 0
  """With --rollouts: the seed of the episodes (the same seed, the same targets and boxes)."""


def height_rows(ag: np.ndarray, g: np.ndarray, reward_fn) -> list[dict]:
  """Per band of target height (tables.HEIGHT_EDGES): the episodes, their success at the last
  step, the rate of reaching the target at some step (reward_fn, the env's reward, is 0
  there), and the shares of episodes whose box rose at least each of LIFTS above its start.
  ag: (n, T + 1, 3) achieved goals, g: (n, 3) desired goals."""
  ag, g = np.asarray(ag, np.float64), np.asarray(g, np.float64)
  hit = np.asarray(reward_fn(ag[:, 1:], g[:, None, :])) == 0  # (n, T): after each step
  first = np.where(hit.any(1), hit.argmax(1), -1)
  base = ag[:, 0, 2]
  rise = ag[:, :, 2].max(1) - base
  table = {"target_height": g[:, 2] - base, "success": hit[:, -1], "first_success_step": first}
  return tables.height_rows(table, shares={f"rose_{lift:.2f}": rise >= lift for lift in LIFTS})


def explore(env, policy, cfg, episodes: int, chunk: int, seed: int, progress: float):
  """Achieved and desired goals of `episodes` exploration episodes of `policy` under cfg's
  exploration settings, in jitted batches of `chunk`: ((n, T + 1, 3), (n, 3))."""
  import jax
  from agents.rollout import rollout
  chunk = max(1, min(chunk, episodes))
  run = jax.jit(lambda key: rollout(env, policy, key, chunk, 0, progress, cfg)[0])
  ags, gs, key = [], [], jax.random.PRNGKey(seed)
  for _ in range(-(-episodes // chunk)):
    key, sub = jax.random.split(key)
    ep = jax.device_get(run(sub))
    ags.append(np.asarray(ep.ag))
    gs.append(np.asarray(ep.g))
  return np.concatenate(ags)[:episodes], np.concatenate(gs)[:episodes]


def main(argv=None) -> int:
  args = tyro.cli(Args, args=argv)
  if args.rollouts <= 0 and (args.random_eps is not None or args.noise_eps is not None):
    print("replay_heights: error: --random-eps and --noise-eps set fresh exploration: they "
          "need --rollouts N (N > 0)", file=sys.stderr)
    return 2
  from agents import run_dir as runs
  try:
    env, agent, ts, epoch = runs.load_run(Path(args.run), "native", max_envs=args.chunk)
  except runs.RunError as e:
    print(f"replay_heights: error: {e}", file=sys.stderr)
    return 2
  reward_fn = lambda a, b: np.asarray(env.compute_reward(a, b))
  if args.rollouts > 0:
    cfg = agent.cfg
    try:  # AgentConfig refuses a random_eps outside [0, 1] or a negative noise_eps
      cfg = cfg.replace(
          random_eps=cfg.random_eps if args.random_eps is None else args.random_eps,
          random_eps_range=cfg.random_eps_range if args.random_eps is None else None,
          noise_eps=cfg.noise_eps if args.noise_eps is None else args.noise_eps,
          noise_eps_range=cfg.noise_eps_range if args.noise_eps is None else None)
    except ValueError as e:
      print(f"replay_heights: error: {e}", file=sys.stderr)
      return 2
    ag, g = explore(env, agent.policy(ts), cfg, args.rollouts, args.chunk, args.seed,
                    float(ts.env_steps))
    n = len(g)
    print(f"{args.run} (epoch {epoch}): {n:,} fresh exploration episodes of the last actor, "
          f"random_eps {cfg.random_eps_range if cfg.random_eps_range else cfg.random_eps}, "
          f"noise_eps "
          f"{cfg.noise_eps_range if cfg.noise_eps_range else cfg.noise_eps}")
  else:
    n = int(ts.replay.size)
    if n == 0:
      print(f"replay_heights: error: the replay of {args.run} is empty (a slimmed copy?)",
            file=sys.stderr)
      return 2
    ag, g = np.asarray(ts.replay.data.ag[:n]), np.asarray(ts.replay.data.g[:n])
    print(f"{args.run} (epoch {epoch}): {n:,} training episodes in the replay")
  rows = height_rows(ag, g, reward_fn)
  for r in rows:
    rose = "".join(f"  rose >= {lift:.2f} m {r[f'rose_{lift:.2f}']:.3f}" for lift in LIFTS)
    print(f"  {tables.height_line(r, rose)}")
  if args.csv:
    tables.write_rows(rows, Path(args.csv))
  return 0


if __name__ == "__main__":
  sys.exit(main())
