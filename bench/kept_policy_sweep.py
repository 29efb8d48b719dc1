"""A run's kept policies (train.py --policy-every) swept one after another in one process, newest
first, on one compiled program: how far the final policy moves from one epoch to the next, and
what picking the best of them on one set of episodes scores on fresh ones.

  python bench/kept_policy_sweep.py RUN [--episodes 100000] [--backend auto] [--deadline-s 0]
      [--newest 0] [--test-episodes 0] [--csv RUN/kept_sweep.csv]
  python bench/kept_policy_sweep.py --plot OUT.png LABEL=KEPT.csv ...   # draw written CSVs

Each kept policy is swept over --episodes episodes of --seed (the same episodes for all); with
--test-episodes N, the best of them by that success and the newest are swept again over N
episodes of --test-seed, so the pick is scored on episodes it was not picked on. One CSV row
per sweep (role: selection | test_best | test_newest).
"""

from __future__ import annotations

import csv
import dataclasses
import sys
import time
from pathlib import Path
from typing import Annotated

import numpy as np
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from agents import run_dir as runs  # noqa: E402

FIELDS = ("role", "epoch", "env_steps", "test_success_of_epoch", "episodes", "seed",
          "success", "mean_return", "mean_box_peak_height", "grab_share", "punch_share",
          "push_share", "none_share", "physics_faults", "sweep_s")


@dataclasses.dataclass
class Args:
  run_dir: Annotated[str, tyro.conf.Positional]
  """A run directory trained with --policy-every (RUN/policies/EPOCH)."""
  episodes: int = 100_000
  """Episodes per kept policy (the selection sweeps)."""
  seed: int = 12345
  """Seed of the selection episodes (eval.py's default)."""
  test_episodes: int = 0
  """Sweep the best policy by selection success and the newest again over this many fresh
  episodes (0: no such sweep)."""
  test_seed: int = 54321
  """Seed of the fresh episodes."""
  backend: str = "auto"
  """Physics backend: auto | mjx | warp | native."""
  chunk: int | None = None
  """Episodes per jitted chunk (default: 8192 on mjx and warp, 512 on native)."""
  newest: int = 0
  """Sweep at most this many kept policies, the newest (0: all)."""
  deadline_s: float = 0.0
  """Start no selection sweep after this many seconds (0: no limit); the test sweeps still run."""
  csv: str | None = None
  """Output CSV (default RUN/kept_sweep.csv)."""


@dataclasses.dataclass
class PlotArgs:
  curves: Annotated[tuple[str, ...], tyro.conf.Positional]
  """LABEL=PATH of a CSV this script wrote, one per run."""
  plot: str
  """The PNG to write: each run's kept policies' success and its training curve's test
  success of the same epochs, against env steps."""
  title: str = ""
  """Figure title."""


def kept_epochs(run_dir: Path) -> dict[int, Path]:
  """The run's whole kept policies (runs.kept_policy_dirs), newest first."""
  kept = run_dir / runs.POLICIES_DIR
  if not kept.is_dir():
    raise SystemExit(f"{run_dir} keeps no policies ({kept} missing): train it with "
                     "--policy-every N")
  dirs = runs.kept_policy_dirs(run_dir)
  if not dirs:
    raise SystemExit(f"{kept} holds no whole kept policy")
  return dict(sorted(dirs.items(), reverse=True))


def epoch_test_success(run_dir: Path) -> dict[int, float]:
  """test_success of each epoch in the run's metrics.csv ({} without one)."""
  from agents.metrics import read_metrics
  if not (run_dir / "metrics.csv").exists():
    return {}
  cols = read_metrics(run_dir / "metrics.csv")
  return {int(e): float(s) for e, s in zip(cols["epoch"], cols["test_success"])}


def shares(columns: dict) -> dict:
  """Success, mean return and the box's mean peak height (the throws and bounces) and the
  strategy shares of a sweep's columns, physics faults left out."""
  from evaluation import tables
  from mjx_envs.behaviour import BEHAVIOURS
  named = dict(columns, strategy=np.asarray(BEHAVIOURS)[np.asarray(columns["strategy"], int)])
  rows = {r["strategy"]: r for r in tables.summary_rows(named)}
  out = {f"{s}_share": rows[s]["share"] for s in ("grab", "punch", "push", "none")}
  clean = ~np.asarray(columns["physics_fault"], bool)
  peak = np.asarray(columns["box_peak_height"], np.float64)[clean]
  out["mean_box_peak_height"] = round(float(peak.mean()), 5) if peak.size else float("nan")
  return dict(out, success=rows["all"]["success_rate"], mean_return=rows["all"]["mean_return"],
              physics_faults=rows["physics_fault"]["episodes"])


def main(args: Args) -> int:
  import jax
  from evaluation import sweep
  from mjx_envs.backends import resolve_backend
  run_dir = Path(args.run_dir)
  if args.episodes < 1 or args.newest < 0 or args.test_episodes < 0:
    raise SystemExit("--episodes must be at least 1, --newest and --test-episodes at least 0")
  kept = kept_epochs(run_dir)
  epochs = list(kept)[:args.newest] if args.newest else list(kept)
  try:
    settings = runs.read_config(run_dir)
    backend = resolve_backend(args.backend, max_envs=1, n_devices=1)
    chunk = args.chunk or (8192 if backend in ("mjx", "warp") else 512)
    env, agent = runs.make_env_and_agent(
        settings, backend, max_envs=min(chunk, max(args.episodes, args.test_episodes)))
  except Exception as e:  # a bad config, backend or scene setting: one line
    raise SystemExit(f"{type(e).__name__}: {e}") from None
  curve = epoch_test_success(run_dir)
  out = Path(args.csv) if args.csv else run_dir / "kept_sweep.csv"
  out.parent.mkdir(parents=True, exist_ok=True)
  programs = {}  # episodes per chunk -> the compiled chunk programs
  t0, rows = time.perf_counter(), []

  def run(role: str, epoch: int, episodes: int, seed: int) -> dict:
    try:
      policy, _, env_steps = runs.read_exported_policy(kept[epoch], agent, settings["env"])
    except runs.RunError as e:  # a damaged kept policy: one line, the rows so far kept
      raise SystemExit(f"epoch {epoch}: {e}") from None
    timing = {}
    size = min(chunk, episodes)
    cols, _ = sweep.sweep(env, policy, episodes, size, jax.random.PRNGKey(seed), 0,
                          timing=timing, progress=float(env_steps),
                          programs=programs.get(size))
    programs[size] = timing["programs"]
    row = {"role": role, "epoch": epoch, "env_steps": env_steps,
           "test_success_of_epoch": curve.get(epoch, float("nan")), "episodes": episodes,
           "seed": seed, **shares(cols), "sweep_s": round(timing["sweep_s"], 2)}
    rows.append(row)
    with open(out, "w", newline="") as f:  # rewritten whole after each sweep: Ctrl-C keeps it
      w = csv.DictWriter(f, FIELDS)
      w.writeheader()
      w.writerows(rows)
    print(f"{role:<11} epoch {epoch:>5}  {env_steps:>12,} env steps  success "
          f"{row['success']:.4f} (curve {row['test_success_of_epoch']:.3f})  grab "
          f"{row['grab_share']:.3f} punch {row['punch_share']:.3f}  "
          f"[{time.perf_counter() - t0:.0f} s]", file=sys.stderr)
    return row

  print(f"{len(epochs)} kept policies of {run_dir} on {env.backend}, newest first -> {out}",
        file=sys.stderr)
  try:
    for epoch in epochs:
      if args.deadline_s and time.perf_counter() - t0 > args.deadline_s:
        print(f"deadline: {args.deadline_s:.0f} s passed", file=sys.stderr)
        break
      run("selection", epoch, args.episodes, args.seed)
  except KeyboardInterrupt:
    print("interrupted: the sweeps so far are in the CSV", file=sys.stderr)
    if not rows:
      return 130
  selected = [r for r in rows if r["role"] == "selection"]
  ok = np.asarray([r["success"] for r in selected], float)
  print(f"{len(ok)} policies (epochs {selected[-1]['epoch']}-{selected[0]['epoch']}): success "
        f"mean {ok.mean():.4f} sd {ok.std(ddof=1) if len(ok) > 1 else 0.0:.4f} "
        f"min {ok.min():.4f} max {ok.max():.4f}", file=sys.stderr)
  if args.test_episodes:
    best = selected[int(np.argmax(ok))]["epoch"]
    run("test_best", best, args.test_episodes, args.test_seed)
    if best != selected[0]["epoch"]:
      run("test_newest", selected[0]["epoch"], args.test_episodes, args.test_seed)
  return 0


def plot(args: PlotArgs) -> int:
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  fig, ax = plt.subplots(figsize=(7, 4))
  for spec in args.curves:
    label, sep, path = spec.partition("=")
    if not sep or not Path(path).exists():
      raise SystemExit(f"{spec!r}: give LABEL=PATH of an existing CSV")
    rows = sorted((r for r in csv.DictReader(open(path)) if r["role"] == "selection"),
                  key=lambda r: int(r["env_steps"]))
    if not rows:
      raise SystemExit(f"{path} holds no selection sweep")
    x = [int(r["env_steps"]) / 1e6 for r in rows]
    line, = ax.plot(x, [float(r["success"]) for r in rows], "o-", ms=3,
                    label=f"{label}: final policy of the epoch, {rows[0]['episodes']} episodes")
    ax.plot(x, [float(r["test_success_of_epoch"]) for r in rows], "--", color=line.get_color(),
            alpha=0.7, label=f"{label}: the epoch's test episodes (training curve)")
  ax.set_xlabel("env steps (M)")
  ax.set_ylabel("success")
  ax.set_title(args.title)
  ax.grid(alpha=0.3)
  ax.legend(fontsize=7)
  fig.tight_layout()
  fig.savefig(args.plot, dpi=110)
  print(f"wrote {args.plot}", file=sys.stderr)
  return 0


if __name__ == "__main__":
  if "--plot" in sys.argv[1:]:
    sys.exit(plot(tyro.cli(PlotArgs)))
  sys.exit(main(tyro.cli(Args)))
