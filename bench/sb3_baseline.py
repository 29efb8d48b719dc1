"""Stable-Baselines3's DDPG + HER against train.py on the same env and CPU, in one command.

  pip install -e ".[sb3]"        # torch: install the CPU wheel first (README, Interop)
  python bench/sb3_baseline.py --env push --steps 128000 --out sb3_push.json
  python bench/sb3_baseline.py --env push --steps 100000000 --ours-time-limit-s 600 \
      --sb3-time-limit-s 600 --out sb3_push.json     # 10 minutes of learning each
  python bench/sb3_baseline.py --env push --steps 600000 --no-run-sb3 \
      --ours-flags="--num-envs 4 --n-cycles 50" --out ours_push.json   # ours, other settings

Both learn `--env` on the native backend, one after the other in this process:
- ours: train.py's main with the native defaults (64 envs; epochs of 10 cycles of 32 gradient
  steps of 256), or those with --ours-flags over them, for --steps env steps (whole epochs);
- SB3: DDPG + HerReplayBuffer (future, n_sampled_goal 4) on mjx_envs.gym_env.GoalEnv with
  baselines' settings: 3 x 256 networks, lr 1e-3, gamma 1 - 1/T, tau 0.05, batch 256, Gaussian
  action noise 0.2, a 1M buffer, observations normalised and clipped to 5 (VecNormalize;
  --no-normalize for none), SB3's own schedule of one gradient step per env step, for
  --sb3-steps env steps (default --steps) or --sb3-time-limit-s seconds of learning.
  SB3 steps one env (DummyVecEnv), as its DDPG does.
Figures: exploration env steps/s end to end (ours: the whole main() call, compilation and
checkpoint included; SB3: its learn() calls, the tests between them left out; also per
CPU-second of this process, less sensitive to other load on the machine) and the
deterministic test success (at the final step) against env steps: ours is metrics.csv's
test_success (num_test_envs 64, rounded up to 7 a cycle: 70 episodes per epoch), SB3's is
--test-episodes episodes after every --test-every env steps (on VectorGoalEnv, one batch).
JSON to --out and stdout; SB3's curve is also written to --out after each of its tests (marked
"partial"), so a long run that is killed keeps them, and Ctrl-C ends SB3's learning with them.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import shlex
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import mjx_envs  # noqa: E402
from agents.metrics import read_rows  # noqa: E402
from agents.run_dir import read_config  # noqa: E402


@dataclasses.dataclass
class Args:
  env: str = "push"
  """Registered env name."""
  steps: int = 128_000
  """Exploration env steps of each learner (ours: rounded up to whole epochs)."""
  ours_time_limit_s: float = 0.0
  """Stop ours after the first epoch that ends this many seconds into training (0: none)."""
  sb3_steps: int | None = None
  """SB3's env steps, if other than --steps."""
  sb3_time_limit_s: float = 0.0
  """Stop SB3 after the first test that comes this many seconds into its learning (0: none)."""
  test_every: int = 8_000
  """SB3: env steps between deterministic tests."""
  test_episodes: int = 64
  """SB3: episodes per test (ours: 70 per epoch, the native defaults' 64 rounded up)."""
  learning_starts: int = 1_000
  """SB3: env steps of random actions before its first gradient step."""
  sb3_buffer_size: int = 1_000_000
  """SB3: replay capacity in transitions."""
  normalize: bool = True
  """SB3: normalise observations and goals (running mean/std, clipped to 5) as baselines."""
  seed: int = 0
  run_ours: bool = True
  run_sb3: bool = True
  ours_dir: str | None = None
  """Run directory of our trainer (default: a temporary one)."""
  ours_flags: str = ""
  """More train.py flags for ours, as one string given with '=' (--ours-flags="--num-envs 4
  --n-cycles 50"); they override the native defaults."""
  torch_threads: int = 1
  """torch.set_num_threads (0: torch's default, the CPU's cores). 1: on the 2-core CPU shared
  with other work, 2 threads made SB3's gradient steps 8x slower (OpenMP threads waiting on
  each other); 1 is SB3's fastest setting there."""
  out: str = "sb3_baseline.json"


def cpu_model() -> str:
  for line in Path("/proc/cpuinfo").read_text().splitlines():
    if line.startswith("model name"):
      return line.split(":", 1)[1].strip()
  return "unknown"


# Ours ---------------------------------------------------------------------------------------

def run_ours(args: Args) -> dict:
  import train
  with tempfile.TemporaryDirectory() as tmp:
    run_dir = Path(args.ours_dir or Path(tmp) / "run")
    t0, c0 = time.perf_counter(), time.process_time()
    argv = ["--env", args.env, "--backend", "native", "--total-steps", str(args.steps),
            "--seed", str(args.seed), "--out", str(run_dir),
            "--time-limit-s", str(args.ours_time_limit_s), "--checkpoint-every", str(10**6),
            *shlex.split(args.ours_flags)]
    rc = train.main(train.parse_args(argv))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    if rc:
      raise SystemExit(f"train.py exited with {rc}")
    rows = read_rows(run_dir / "metrics.csv")[0]
    compile_s = float((run_dir / "compile_times.csv").read_text().split(",")[1])
    cfg = read_config(run_dir)
  env_steps = int(rows[-1]["env_steps"])
  return {
      "settings": {k: cfg[k] for k in ("num_envs", "n_cycles", "n_batches", "batch_size",
                                       "buffer_size", "num_test_envs", "seed")},
      "env_steps": env_steps, "wall_s": wall, "cpu_s": cpu, "compile_s": compile_s,
      "env_steps_per_s": env_steps / wall, "env_steps_per_cpu_s": env_steps / cpu,
      "env_steps_per_s_training": env_steps / float(rows[-1]["wall_time"]),
      "curve": [{"env_steps": int(r["env_steps"]), "wall_s": float(r["wall_time"]),
                 "test_success": float(r["test_success"]),
                 "train_success": float(r["train_success"])} for r in rows],
  }


# SB3 ----------------------------------------------------------------------------------------

def sb3_model(task, args: Args):
  from stable_baselines3 import DDPG, HerReplayBuffer
  from stable_baselines3.common.monitor import Monitor
  from stable_baselines3.common.noise import NormalActionNoise
  from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize
  from mjx_envs.gym_env import GoalEnv
  gamma = 1.0 - 1.0 / task.episode_length
  venv = DummyVecEnv([lambda: Monitor(GoalEnv(task))])
  if args.normalize:
    venv = VecNormalize(venv, norm_obs=True, norm_reward=False, clip_obs=5.0, gamma=gamma)
  noise = NormalActionNoise(np.zeros(task.action_size), 0.2 * np.ones(task.action_size))
  return DDPG(
      "MultiInputPolicy", venv, learning_rate=1e-3, buffer_size=args.sb3_buffer_size,
      learning_starts=args.learning_starts, batch_size=256, tau=0.05, gamma=gamma,
      action_noise=noise, replay_buffer_class=HerReplayBuffer,
      replay_buffer_kwargs=dict(n_sampled_goal=4, goal_selection_strategy="future"),
      policy_kwargs=dict(net_arch=[256, 256, 256]), seed=args.seed, device="cpu", verbose=0)


def sb3_test(model, test_env, episodes_env_seed: int) -> dict:
  """Deterministic episodes of the SB3 policy, one per env of `test_env`: success at the
  final step and return."""
  from stable_baselines3.common.vec_env import VecNormalize
  norm = model.get_env() if isinstance(model.get_env(), VecNormalize) else None
  obs, _ = test_env.reset(seed=episodes_env_seed)
  ret = np.zeros(test_env.num_envs)
  for _ in range(test_env.episode_length):
    policy_obs = norm.normalize_obs(obs) if norm is not None else obs
    action, _ = model.predict(policy_obs, deterministic=True)
    obs, reward, _, _, info = test_env.step(action)
    ret += reward
  return {"test_success": float(info["is_success"].mean()), "test_return": float(ret.mean())}


def run_sb3(args: Args, on_test=lambda partial: None) -> dict:
  """SB3's learning in chunks of --test-every steps with a test after each; `on_test` gets
  the result so far after every test, and Ctrl-C ends the run with the tests made."""
  import torch
  from mjx_envs.gym_env import VectorGoalEnv
  if args.torch_threads:
    torch.set_num_threads(args.torch_threads)
  # one env: one MuJoCo thread (more would only wait on each other)
  task = mjx_envs.make(args.env, backend="native", native_threads=1)
  model = sb3_model(task, args)
  test_env = VectorGoalEnv(mjx_envs.make(args.env, backend="native"), args.test_episodes)
  total = args.sb3_steps or args.steps
  curve, learn_s, learn_cpu_s, test_s = [], 0.0, 0.0, 0.0

  settings = {"algo": "DDPG", "replay": "HerReplayBuffer future k=4", "net": [256] * 3,
              "learning_rate": 1e-3, "gamma": 1 - 1 / task.episode_length, "tau": 0.05,
              "batch_size": 256, "action_noise": 0.2, "buffer_size": args.sb3_buffer_size,
              "learning_starts": args.learning_starts, "train_freq": 1,
              "gradient_steps": 1, "normalize": args.normalize, "n_envs": 1,
              "torch_threads": torch.get_num_threads(), "torch": torch.__version__}

  def result() -> dict:
    steps = curve[-1]["env_steps"] if curve else 0
    return {"settings": settings, "env_steps": steps, "wall_s": learn_s, "cpu_s": learn_cpu_s,
            "test_s": test_s, "env_steps_per_s": steps / max(learn_s, 1e-9),
            "env_steps_per_cpu_s": steps / max(learn_cpu_s, 1e-9), "curve": curve}

  try:
    while model.num_timesteps < total:
      chunk = min(args.test_every, total - model.num_timesteps)
      t0, c0 = time.perf_counter(), time.process_time()
      model.learn(chunk, reset_num_timesteps=False)
      learn_s += time.perf_counter() - t0
      learn_cpu_s += time.process_time() - c0
      t0 = time.perf_counter()
      row = sb3_test(model, test_env, args.seed + len(curve))
      test_s += time.perf_counter() - t0
      ep = model.ep_success_buffer  # the last 100 training episodes
      curve.append({"env_steps": int(model.num_timesteps), "wall_s": learn_s, **row,
                    "train_success": float(np.mean(ep)) if len(ep) else float("nan")})
      print(f"sb3 {curve[-1]}", file=sys.stderr)
      on_test(result())
      if args.sb3_time_limit_s and learn_s >= args.sb3_time_limit_s:
        break
  except KeyboardInterrupt:  # keep the tests made; the unfinished chunk is dropped
    print(f"sb3 interrupted after {len(curve)} tests", file=sys.stderr)
  return result()


def main(args: Args) -> dict:
  if args.env not in mjx_envs.names():
    raise SystemExit(f"unknown env {args.env!r}; valid: {', '.join(mjx_envs.names())}")
  out = {"env": args.env, "backend": "native", "machine": cpu_model(),
         "date": datetime.date.today().isoformat(), "args": dataclasses.asdict(args)}
  if args.run_ours:
    out["ours"] = run_ours(args)
  if args.run_sb3:
    def write_partial(partial: dict) -> None:
      Path(args.out).write_text(json.dumps({**out, "sb3": partial, "partial": True}, indent=1))
    out["sb3"] = run_sb3(args, write_partial)
  if args.run_ours and args.run_sb3:
    for k in ("env_steps_per_s", "env_steps_per_cpu_s"):
      out[f"ratio_{k}"] = out["ours"][k] / out["sb3"][k]
  Path(args.out).write_text(json.dumps(out, indent=1))
  print(json.dumps(out, indent=1))
  return out


if __name__ == "__main__":
  main(tyro.cli(Args))
