"""Evaluate a trained run: jitted sweeps, behaviour table, the paper's figures and videos.

  python eval.py RUN_DIR [--episodes 500000] [--record-steps 20000] [--render 8] [--out DIR]
  python eval.py compare RUN_DIR [RUN_DIR ...] [--out DIR]
  python eval.py slim RUN_DIR --out DIR   # a copy without the replay, small enough to move
  python eval.py export RUN_DIR --out DIR # the policy alone (< 1 MB), evaluated like a run
  python eval.py claims RUN_DIR [RUN_DIR ...]  # the paper's claims, measured and judged
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import tyro


@dataclasses.dataclass
class EvalArgs:
  run_dir: tyro.conf.Positional[str]
  """Run directory written by train.py."""
  episodes: int = 500_000
  """Test episodes of the deterministic policy."""
  record_steps: int = 20_000
  """Keep step-by-step records of this many of them (the first ones)."""
  render: int = 0
  """Write this many recorded episodes as GIF videos (needs offscreen GL)."""
  render_kinds: bool = False
  """With --render: the episodes of the panel figure (one per strategy and outcome, successes
  first: a successful grab, punch, push...) instead of the first ones; named by their kind."""
  out: str | None = None
  """Output directory (default RUN_DIR/eval)."""
  chunk: int | None = None
  """Episodes per jitted chunk (default: 8192 on mjx, 512 on native)."""
  backend: str = "auto"
  """Physics backend of the sweep: auto | mjx | warp | native."""
  seed: int = 12345
  """Seed of the test episodes."""
  devices: int | None = None
  """Devices to shard each chunk over (default: all)."""
  env_set: tuple[str, ...] = ()
  """Scene or physics settings KEY=VALUE applied over the run's own (TaskConfig fields: e.g.
  physics_timestep=0.002 n_substeps=23 solver_iterations=50 box_solref="(0.02,0.25)"), to ask
  whether the policy's skill survives other physics; written to eval_settings.json."""
  allow_unverified: bool = False
  """Evaluate a checkpoint without readable checksums (sha256sums.json) instead of passing over
  it; eval_settings.json records that the weights were unverified."""
  raw_actor: bool = False
  """A run of --policy-average: sweep the actor as learned, not the average its test episodes
  ran (the same --seed gives both the same episodes, a paired comparison)."""


@dataclasses.dataclass
class CompareArgs:
  run_dirs: tyro.conf.Positional[tuple[str, ...]]
  """Run directories (each with metrics.csv, and optionally eval/episodes.parquet)."""
  out: str = "compare"
  """Output directory."""
  column: str = "test_return"
  """metrics.csv column of the training curves."""


@dataclasses.dataclass
class ClaimsArgs:
  run_dirs: tyro.conf.Positional[tuple[str, ...]]
  """Run directories: the seeds of each experiment (grouped by their env)."""
  eval_dir: str = "eval"
  """Folder of each run holding the final policy's eval (episodes.parquet)."""
  out: str = "claims.csv"
  """CSV of the claims: statement, measurable form, figures, verdict."""


@dataclasses.dataclass
class ExportArgs:
  run_dir: tyro.conf.Positional[str]
  """Run directory written by train.py."""
  out: str
  """New directory: the run's config and metrics and its latest policy (actor weights and
  normalizers, policy.msgpack, under 1 MB), which eval.py evaluates like a run."""
  raw_actor: bool = False
  """A run of --policy-average: export the actor as learned, not its average."""


@dataclasses.dataclass
class SlimArgs:
  run_dir: tyro.conf.Positional[str]
  """Run directory written by train.py."""
  out: str
  """New run directory: the config, metrics and the latest checkpoint with an empty replay."""


class EvalError(Exception):
  """A problem with the inputs, reported as one line."""


def load_run(run_dir: Path, backend: str, max_envs: int = 0, env_set=()):
  """agents.run_dir.load_run, its errors as EvalError."""
  from agents import run_dir as runs
  try:
    return runs.load_run(run_dir, backend, max_envs, env_set)
  except runs.RunError as e:
    raise EvalError(str(e)) from None


def load_policy(run_dir: Path, backend: str, max_envs: int = 0, env_set=(),
                allow_unverified: bool = False, raw_actor: bool = False):
  """agents.run_dir.load_policy (a run or an exported policy), its errors as EvalError."""
  from agents import run_dir as runs
  try:
    return runs.load_policy(run_dir, backend, max_envs, env_set, allow_unverified, raw_actor)
  except runs.RunError as e:
    raise EvalError(str(e)) from None


def pick_panel_episodes(records: dict, table: dict, n_records: int):
  """One recorded episode of each (strategy, success) kind, successes first, a success that
  sent the box over the barrier (wall, ditch) before one that did not; table: the whole
  episode table (indices are those of the records), physics faults never picked."""
  import numpy as np
  picks = []
  clean = ~np.asarray(table["physics_fault"][:n_records], bool)
  crossed = np.asarray(table["crossed_barrier"][:n_records], bool)
  for ok in (True, False):
    for name in ("grab", "punch", "push", "none"):
      kind = (table["strategy"][:n_records] == name) & clean & \
          (table["success"][:n_records].astype(bool) == ok)
      idx = np.flatnonzero(kind & crossed) if ok else np.empty(0, int)
      over = idx.size > 0
      idx = idx if over else np.flatnonzero(kind)
      if idx.size:
        label = f"{name}, {'success' if ok else 'miss'}{', over the barrier' if over else ''}"
        picks.append((int(idx[0]), f"{label} (ep {idx[0]})"))
  return picks[:6]


def select_gl(render: int) -> None:
  """Picks offscreen EGL for --render before mujoco's first import (it fixes its GL back end
  then); without --render no GL is asked for, so a host without libEGL can still evaluate."""
  if not render:
    return
  os.environ.setdefault("MUJOCO_GL", "egl")
  try:
    import mujoco  # noqa: F401
  except Exception as e:  # PyOpenGL reports a missing libEGL as an AttributeError
    raise EvalError(
        f"--render needs offscreen GL, and MUJOCO_GL={os.environ['MUJOCO_GL']} failed to load "
        f"({type(e).__name__}: {e}); install libEGL (or use MUJOCO_GL=osmesa), or drop "
        "--render") from None


def evaluate(args: EvalArgs) -> int:
  select_gl(args.render)
  import jax
  import numpy as np
  from evaluation import figures, sweep, tables

  run_dir = Path(args.run_dir)
  if args.episodes < 1:
    raise EvalError("--episodes must be at least 1")
  from agents import sharding
  try:
    mesh = sharding.make_mesh(args.devices)
  except ValueError as e:
    raise EvalError(str(e)) from None
  from mjx_envs.backends import resolve_backend
  try:
    # the sweep sizes warp's contact pool, so auto may pick warp on one GPU
    backend = resolve_backend(args.backend, max_envs=1, n_devices=sharding.n_shards(mesh))
  except ValueError as e:
    raise EvalError(str(e)) from None
  if backend == "warp" and mesh is not None:
    raise EvalError("the warp backend runs on one device (--devices 1)")
  chunk = args.chunk or (8192 if backend in ("mjx", "warp") else 512)
  env, policy, epoch, env_steps, verified = load_policy(
      run_dir, backend, max_envs=min(chunk, args.episodes), env_set=args.env_set,
      allow_unverified=args.allow_unverified, raw_actor=args.raw_actor)
  out = Path(args.out) if args.out else run_dir / "eval"
  try:
    (out / "figures").mkdir(parents=True, exist_ok=True)
    write_settings(out / "eval_settings.json", run_dir, env, epoch, args, env_steps, verified)
  except OSError as e:  # before the sweep's compile
    raise EvalError(f"cannot write the eval output to {out} ({e.strerror or e})") from None
  record = min(args.record_steps, args.episodes)
  print(f"eval {env.name} (epoch {epoch}) on {env.backend}: {args.episodes:,} episodes in "
        f"chunks of {min(chunk, args.episodes)} -> {out}", file=sys.stderr)
  timing = {}

  def report_rate(done, total):
    rate = done / max(time.perf_counter() - timing["start"], 1e-9)
    print(f"\r  {done:,}/{total:,} episodes  {rate:,.0f} episodes/s  "
          f"ETA {(total - done) / max(rate, 1e-9):.0f} s", end="", file=sys.stderr)

  # targets from the region the run ended with (it moves or grows in the ancillary runs)
  cols, records = sweep.sweep(env, policy, args.episodes, chunk,
                              jax.random.PRNGKey(args.seed), record, report_rate, mesh,
                              timing, progress=float(env_steps))
  print(f"\ncompiled in {timing['compile_s']:.1f} s; {args.episodes:,} episodes in "
        f"{timing['sweep_s']:.1f} s after compile "
        f"({args.episodes / timing['sweep_s']:,.0f} episodes/s)", file=sys.stderr)
  tables.write_parquet(cols, out / "episodes.parquet")
  table = tables.read_parquet(out / "episodes.parquet")
  rows = tables.write_summary(table, out / "summary.csv")
  episodes = table  # all of them, in record order
  faults = np.asarray(table["physics_fault"], bool)
  if faults.any():
    print(f"  {int(faults.sum()):,} episodes had a physics fault: left out of the figures and "
          "rates (summary.csv counts them)", file=sys.stderr)
  table = {k: np.asarray(v)[~faults] for k, v in table.items()}
  if records is not None:
    np.savez_compressed(out / "steps.npz", **records)
  figures.return_vs_distance(table, out / "figures" / "return_vs_distance.png")
  figures.attempts_vs_steps_left(table, out / "figures" / "attempts_vs_steps_left.png")
  figures.success_density({env.name: table}, out / "figures" / "success_density.png")
  if records is not None:
    picks = pick_panel_episodes(records, episodes, len(records["action"]))
    figures.episode_panels(records, picks, env.dt, out / "figures" / "episodes.png",
                           env.observation_layout)
  if args.render:
    if records is None:
      raise EvalError("--render needs recorded episodes (--record-steps > 0)")
    n = len(records["action"])
    picks = (pick_panel_episodes(records, episodes, n) if args.render_kinds else
             [(i, "") for i in range(n)])
    render_videos(env, records, picks[:args.render], out / "videos")
  if faults.all():
    print(f"  every one of the {len(faults):,} episodes had a physics fault: no success rate "
          "or return to report", file=sys.stderr)
    return 0
  for r in rows[:-1]:
    if not r["episodes"]:
      print(f"  {r['strategy']:<6} {0:>8} episodes", file=sys.stderr)
      continue
    print(f"  {r['strategy']:<6} {r['episodes']:>8} episodes  share {r['share']:.3f}  "
          f"success {r['success_rate']:.3f}  return {r['mean_return']:.1f}", file=sys.stderr)
  if tables.varies_in_height(table):  # air targets: success by height, to by_height.csv
    print("  by target height above the achieved goal's start:", file=sys.stderr)
    for r in tables.write_height_rows(table, out / "by_height.csv"):
      print(f"    {tables.height_line(r)}", file=sys.stderr)
  return 0


def write_settings(path: Path, run_dir: Path, env, epoch: int, args: EvalArgs,
                   env_steps: int, verified: bool = True) -> None:
  """What the sweep ran: the run, its checkpoint (and whether its checksums verified it), the
  backend, the env step whose target region it sampled, and every scene setting (the run's,
  with --env-set over them)."""
  settings = {"run_dir": str(run_dir), "epoch": epoch, "weights_verified": verified,
              "backend": env.backend,
              "target_region_at_env_step": env_steps,
              "episodes": args.episodes, "seed": args.seed, "env": env.name,
              "raw_actor": args.raw_actor,
              "env_set": list(args.env_set), "task_config": dataclasses.asdict(env.config)}
  path.write_text(json.dumps(settings, indent=1))


def render_videos(env, records, picks, out: Path) -> None:
  """GIFs of the recorded episodes picks = [(index, kind label or "")], replayed natively."""
  import mjx_envs
  from evaluation import video
  native = env if env.backend == "native" else mjx_envs.Env(env.name, env.config, "native")
  try:
    renderer = video.make_renderer(native.mj_model)
  except video.NoGLError as e:
    raise EvalError(str(e)) from None
  out.mkdir(parents=True, exist_ok=True)
  for i, kind in picks:
    frames = video.replay_frames(native, records["box_pos"][i, 0, :2],
                                 records["desired_goal"][i], records["action"][i], renderer)
    # "grab, success, over the barrier (ep 12)" -> episode_012_grab_success_over_the_barrier.gif
    suffix = "_" + "_".join(kind.split(" (")[0].replace(",", "").split()) if kind else ""
    video.write_gif(frames, out / f"episode_{i:03d}{suffix}.gif", env.dt)


def compare(args: CompareArgs) -> int:
  from agents.metrics import MetricsError, read_metrics
  from evaluation import figures, tables
  runs = distinct_runs(args.run_dirs)
  for r in runs:
    if not (r / "metrics.csv").exists():
      raise EvalError(f"{r} has no metrics.csv")
    try:
      columns = read_metrics(r / "metrics.csv")
    except MetricsError as e:
      raise EvalError(str(e)) from None
    if args.column not in columns:
      raise EvalError(f"--column {args.column!r} is not in {r / 'metrics.csv'}; its columns: "
                      f"{', '.join(columns)}")
  out = Path(args.out)
  out.mkdir(parents=True, exist_ok=True)
  figures.training_curves(runs, out / "training_curves.png", args.column)
  evals = {r.name: tables.read_parquet(r / "eval" / "episodes.parquet") for r in runs
           if (r / "eval" / "episodes.parquet").exists()}
  if evals:
    figures.success_density(evals, out / "success_density.png")
  print(f"wrote {out}", file=sys.stderr)
  return 0


def distinct_runs(run_dirs) -> list[Path]:
  """The run directories, refused in one line where one is given twice (by any path): a run
  counted twice would pass as two seeds."""
  seen = {}
  for r in map(Path, run_dirs):
    key = r.resolve()
    if key in seen:
      raise EvalError(f"{r} is given twice (as {seen[key]} too); give each run once")
    seen[key] = r
  return list(seen.values())


def claims(args: ClaimsArgs) -> int:
  """The paper's claims C1-C8, each measured and judged (evaluation/claims.py)."""
  from agents.run_config import ConfigError
  from evaluation import claims as paper_claims
  from agents.metrics import MetricsError
  from agents.run_dir import CONFIG_FILE, has_config
  runs = distinct_runs(args.run_dirs)
  for r in runs:
    if not has_config(r):
      raise EvalError(f"{r} has no {CONFIG_FILE}")
    if not (r / "metrics.csv").exists():
      raise EvalError(f"{r} has no metrics.csv")
  try:
    found = paper_claims.check(paper_claims.load_runs(runs, args.eval_dir))
  except (ConfigError, MetricsError) as e:
    raise EvalError(str(e)) from None
  print(paper_claims.format_table(found))
  paper_claims.write_csv(found, Path(args.out))
  print(f"wrote {args.out}", file=sys.stderr)
  return 0


def export(args: ExportArgs) -> int:
  from agents import run_dir as runs
  dst = Path(args.out)
  if dst.exists() and any(dst.iterdir()):
    raise EvalError(f"{dst} exists and is not empty (export writes a new directory)")
  try:
    epoch = runs.export_policy(Path(args.run_dir), dst, args.raw_actor)
  except runs.RunError as e:
    raise EvalError(str(e)) from None
  size = (dst / runs.POLICY_FILE).stat().st_size
  print(f"wrote {dst} (epoch {epoch}, policy {size / 1024:.0f} KB)", file=sys.stderr)
  return 0


def slim(args: SlimArgs) -> int:
  """A GPU run's checkpoint holds its whole replay (GBs); eval.py reads only the weights and
  the normaliser. The copy keeps those and shrinks the replay to the smallest its settings
  allow (one cycle of episodes), empty; a --resume of the copy starts with that empty replay."""
  from agents import run_dir as runs
  src, dst = Path(args.run_dir), Path(args.out)
  if dst.exists() and any(dst.iterdir()):
    raise EvalError(f"{dst} exists and is not empty (slim writes a new run directory)")
  try:
    epoch, buffer_size = runs.slim_run(src, dst)
  except runs.RunError as e:
    raise EvalError(str(e)) from None
  print(f"wrote {dst} (epoch {epoch}, replay of {buffer_size:,} transitions, empty)",
        file=sys.stderr)
  return 0


def main(argv: list[str]) -> int:
  try:
    if argv[:1] == ["compare"]:
      return compare(tyro.cli(CompareArgs, args=argv[1:]))
    if argv[:1] == ["slim"]:
      return slim(tyro.cli(SlimArgs, args=argv[1:]))
    if argv[:1] == ["export"]:
      return export(tyro.cli(ExportArgs, args=argv[1:]))
    if argv[:1] == ["claims"]:
      return claims(tyro.cli(ClaimsArgs, args=argv[1:]))
    return evaluate(tyro.cli(EvalArgs, args=argv))
  except EvalError as e:
    print(f"eval.py: error: {e}", file=sys.stderr)
    return 2
  except OSError as e:  # the machine refused a write or a read: full disk, permissions
    where = f": {e.filename}" if e.filename else ""
    print(f"eval.py: error: {e.strerror or e}{where}", file=sys.stderr)
    return 1


if __name__ == "__main__":
  sys.exit(main(sys.argv[1:]))
