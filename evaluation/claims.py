"""The paper's claims, each in a measurable form, checked against run directories.

  python eval.py claims RUN_DIR [RUN_DIR ...] [--out claims.csv]

A run directory gives its env (config.json), its training curve (metrics.csv) and, once
eval.py has run on it, its final policy's episodes (eval/episodes.parquet, or the
eval_BACKEND/ folder named by --eval-dir). Runs of one env are the seeds of that experiment:
each figure below is given as the mean over seeds and their range [min, max]. A claim whose
runs are missing is "not measured", never "holds".
"""

from __future__ import annotations

import csv
import dataclasses
from pathlib import Path

import numpy as np

from agents.metrics import read_metrics
from evaluation import tables

MAIN = ("wall", "ditch", "wall_target_near")
HOLDS, FAILS, MISSING = "holds", "does not hold", "not measured"


@dataclasses.dataclass
class Run:
  name: str
  env: str
  metrics: dict          # column -> np.ndarray over epochs
  episodes: dict | None  # eval table of the final policy, without physics faults


@dataclasses.dataclass
class Claim:
  id: str
  statement: str   # the paper's claim
  measure: str     # its measurable form, as checked here
  figures: str     # what was measured
  verdict: str


def load_runs(run_dirs, eval_dir: str = "eval") -> list[Run]:
  """The runs read back; an invalid config.json (agents.run_config.ConfigError) or metrics.csv
  (agents.metrics.MetricsError) raises its one-line error."""
  from agents.run_dir import read_config
  runs = []
  for d in map(Path, run_dirs):
    settings = read_config(d, required=("env",))  # its env is all it needs
    episodes = None
    path = d / eval_dir / "episodes.parquet"
    if path.exists():
      t = tables.read_parquet(path)
      keep = ~np.asarray(t.get("physics_fault", np.zeros(len(t["success"]))), bool)
      episodes = {k: np.asarray(v)[keep] for k, v in t.items()}
    runs.append(Run(d.name, settings["env"], read_metrics(d / "metrics.csv"), episodes))
  return runs


def _by_env(runs) -> dict[str, list[Run]]:
  out: dict[str, list[Run]] = {}
  for r in runs:
    out.setdefault(r.env, []).append(r)
  return out


def _spread(values) -> str:
  v = np.asarray(values, float)
  if v.size == 1:
    return f"{v[0]:.3f} (1 seed)"
  return f"{v.mean():.3f} [{v.min():.3f}, {v.max():.3f}] ({v.size} seeds)"


def _ends(x: np.ndarray, share: float = 0.1):
  """Means of the first and last `share` of a curve (at least one epoch each)."""
  n = max(1, int(round(len(x) * share)))
  return float(np.nanmean(x[:n])), float(np.nanmean(x[-n:]))


def _with_episodes(runs):
  return [r for r in runs if r.episodes is not None and len(r.episodes["success"])]


def c1_learning(groups) -> Claim:
  statement = "All three main experiments (Wall, Ditch, Wall-TargetNear) learn."
  measure = ("per seed, test success and return averaged over the last 10% of epochs exceed "
             "those of the first 10% (success by >= 0.05)")
  missing = [e for e in MAIN if e not in groups]
  if missing:
    return Claim("C1", statement, measure, f"no runs of {', '.join(missing)}", MISSING)
  figs, ok = [], True
  for env in MAIN:
    gains = []
    for r in groups[env]:
      s0, s1 = _ends(r.metrics["test_success"])
      g0, g1 = _ends(r.metrics["test_return"])
      gains.append(s1 - s0)
      ok &= (s1 - s0 >= 0.05) and (g1 > g0)
    figs.append(f"{env}: success gain {_spread(gains)}")
  return Claim("C1", statement, measure, "; ".join(figs), HOLDS if ok else FAILS)


def _success_shares(r: Run):
  ok = r.episodes["success"].astype(bool)
  strategy = r.episodes["strategy"][ok]
  n = max(int(ok.sum()), 1)
  return {s: float((strategy == s).sum()) / n for s in ("punch", "grab", "push", "none")}


def c2_punch_and_grab(groups) -> Claim:
  statement = "In Wall both punch and grab appear among the successful episodes."
  measure = "in every seed's final-policy eval, punches and grabs each make >= 1% of successes"
  runs = _with_episodes(groups.get("wall", []))
  if not runs:
    return Claim("C2", statement, measure, "no evaluated wall runs", MISSING)
  shares = [_success_shares(r) for r in runs]
  punch, grab = [s["punch"] for s in shares], [s["grab"] for s in shares]
  ok = min(punch) >= 0.01 and min(grab) >= 0.01
  return Claim("C2", statement, measure,
               f"punch share of successes {_spread(punch)}; grab {_spread(grab)}",
               HOLDS if ok else FAILS)


def _punch_far_vs_near(r: Run):
  ok = r.episodes["success"].astype(bool)
  d = r.episodes["target_distance"][ok]
  punch = r.episodes["strategy"][ok] == "punch"
  if ok.sum() < 30:
    return None
  lo, hi = np.quantile(d, [1 / 3, 2 / 3])
  return float(punch[d <= lo].mean()), float(punch[d >= hi].mean())


def c3_punch_with_distance(groups) -> Claim:
  statement = "In Wall, the farther the target, the more likely a punch."
  measure = ("among successful episodes, the punch share in the farthest third of target "
             "distances exceeds that in the nearest third, in every seed")
  runs = _with_episodes(groups.get("wall", []))
  pairs = [p for p in (_punch_far_vs_near(r) for r in runs) if p is not None]
  if not pairs:
    return Claim("C3", statement, measure, "no evaluated wall runs with >= 30 successes",
                 MISSING)
  near, far = [p[0] for p in pairs], [p[1] for p in pairs]
  ok = all(f > n for n, f in pairs)
  return Claim("C3", statement, measure,
               f"punch share near {_spread(near)}, far {_spread(far)}", HOLDS if ok else FAILS)


def _success_by_third(r: Run):
  x = r.episodes["target_x"]
  ok = r.episodes["success"].astype(bool)
  edges = np.quantile(x, [0, 1 / 3, 2 / 3, 1])
  idx = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, 2)
  return np.array([ok[idx == i].mean() for i in range(3)])


def c4_success_along_x(groups) -> Claim:
  statement = ("Success along x: Ditch about uniform, Wall better close to the barrier, "
               "Wall-TargetNear best close in.")
  measure = ("success rate in thirds of target x (near, middle, far): Ditch's thirds within "
             "1.5x of each other; Wall's near third above its far third; Wall-TargetNear's "
             "near third the highest; each in the mean over seeds")
  need = {e: _with_episodes(groups.get(e, [])) for e in MAIN}
  missing = [e for e, r in need.items() if not r]
  if missing:
    return Claim("C4", statement, measure, f"no evaluated runs of {', '.join(missing)}",
                 MISSING)
  thirds = {e: np.mean([_success_by_third(r) for r in runs], 0) for e, runs in need.items()}
  d, w, n = thirds["ditch"], thirds["wall"], thirds["wall_target_near"]
  ditch_ok = d.min() > 0 and d.max() / d.min() <= 1.5
  ok = ditch_ok and w[0] > w[2] and n[0] == n.max()
  fmt = lambda t: "/".join(f"{v:.3f}" for v in t)
  return Claim("C4", statement, measure,
               f"near/middle/far success: ditch {fmt(d)}, wall {fmt(w)}, "
               f"wall_target_near {fmt(n)}", HOLDS if ok else FAILS)


def _first_step_above(r: Run, column: str, level: float):
  x = r.metrics.get(column)
  if x is None or not np.isfinite(x).any():
    return None
  above = np.flatnonzero(x >= level)
  return float(r.metrics["env_steps"][above[0]]) if above.size else np.inf


def c5_time_to_learn(groups) -> Claim:
  statement = ("The time to learn punch and grab differs little across the three "
               "experiments.")
  measure = ("env steps until a skill first gives >= 2% of test episodes as successes "
             "(metrics.csv success_punch, success_grab), mean over seeds; the slowest "
             "experiment within 2x of the fastest, for each skill")
  missing = [e for e in MAIN if e not in groups]
  if missing:
    return Claim("C5", statement, measure, f"no runs of {', '.join(missing)}", MISSING)
  figs, ok = [], True
  for skill in ("punch", "grab"):
    times = {}
    for env in MAIN:
      t = [_first_step_above(r, f"success_{skill}", 0.02) for r in groups[env]]
      if any(v is None for v in t):
        return Claim("C5", statement, measure, f"{env} runs have no success_{skill} column",
                     MISSING)
      times[env] = t
    means = np.array([np.mean(t) for t in times.values()])  # inf where a seed never learned it
    ok &= bool(np.isfinite(means).all() and means.max() <= 2 * means.min())
    figs.append(f"{skill}: " + ", ".join(f"{e} {_time_to_learn(t)}" for e, t in times.items()))
  return Claim("C5", statement, measure, "; ".join(figs), HOLDS if ok else FAILS)


def _time_to_learn(times: list) -> str:
  """The mean over seeds, or over those that learned the skill, naming how many never did."""
  learned = [t for t in times if np.isfinite(t)]
  if not learned:
    return f"never ({len(times)} seeds)"
  mean = f"{np.mean(learned) / 1e6:.1f}M"
  if len(learned) == len(times):
    return mean
  return f"{mean} in {len(learned)} of {len(times)} seeds, never in the others"


def _relative_end(r: Run):
  s0, s1 = _ends(r.metrics["test_success"])
  return s1 / max(s0, 1e-9), s0, s1


def c6_moving_and_expanding(groups) -> Claim:
  statement = ("TargetMoving deteriorates catastrophically; TargetExpanding holds up "
               "better.")
  measure = ("from the Wall policy they start with: TargetMoving's test success at the end is "
             "below half of its start, and TargetExpanding keeps a larger fraction of its "
             "start than TargetMoving, in the mean over seeds")
  moving, expanding = groups.get("wall_target_moving"), groups.get("wall_target_expanding")
  if not moving or not expanding:
    return Claim("C6", statement, measure, "no runs of wall_target_moving and "
                 "wall_target_expanding", MISSING)
  m = [_relative_end(r)[0] for r in moving]
  e = [_relative_end(r)[0] for r in expanding]
  ok = np.mean(m) < 0.5 and np.mean(e) > np.mean(m)
  return Claim("C6", statement, measure,
               f"end/start success: moving {_spread(m)}, expanding {_spread(e)}",
               HOLDS if ok else FAILS)


def _area(r: Run, steps: float):
  """Mean test success over the first `steps` env steps (the area under the curve)."""
  x, s = r.metrics["env_steps"], r.metrics["test_success"]
  keep = x <= steps
  return float(np.nanmean(s[keep])) if keep.any() else np.nan


def c7_rstatesp_slower(groups) -> Claim:
  statement = "RStateSp (no box rotation in the state) learns slower than Wall."
  measure = ("mean test success over the common training span (area under the curve) of "
             "wall_rstatesp below that of wall, in the mean over seeds")
  wall, rs = groups.get("wall"), groups.get("wall_rstatesp")
  if not wall or not rs:
    return Claim("C7", statement, measure, "no runs of wall and wall_rstatesp", MISSING)
  span = min(float(r.metrics["env_steps"].max()) for r in wall + rs)
  a_wall, a_rs = [_area(r, span) for r in wall], [_area(r, span) for r in rs]
  ok = np.mean(a_rs) < np.mean(a_wall)
  return Claim("C7", statement, measure,
               f"area over {span / 1e6:.0f}M steps: wall {_spread(a_wall)}, rstatesp "
               f"{_spread(a_rs)}", HOLDS if ok else FAILS)


def c8_persistence(groups) -> Claim:
  statement = ("Persistence: more attempts when more steps are left; most successes within "
               "two attempts.")
  measure = ("in Wall's final-policy eval: > 50% of successes take <= 2 attempts, and "
             "episodes that succeed after more attempts succeed later (positive rank "
             "correlation of attempts and first success step), in every seed")
  runs = _with_episodes(groups.get("wall", []))
  if not runs:
    return Claim("C8", statement, measure, "no evaluated wall runs", MISSING)
  within, corr = [], []
  for r in runs:
    ok = r.episodes["success"].astype(bool)
    a, t = r.episodes["attempts"][ok], r.episodes["first_success_step"][ok]
    within.append(float((a <= 2).mean()) if ok.any() else 0.0)
    corr.append(_rank_corr(a, t) if ok.sum() > 2 else np.nan)
  ok = min(within) > 0.5 and np.nanmin(corr) > 0
  return Claim("C8", statement, measure,
               f"successes within 2 attempts {_spread(within)}; rank correlation of attempts "
               f"and success step {_spread(corr)}", HOLDS if ok else FAILS)


def _rank_corr(a, b) -> float:
  ra, rb = _ranks(a), _ranks(b)
  if ra.std() == 0 or rb.std() == 0:
    return float("nan")
  return float(np.corrcoef(ra, rb)[0, 1])


def _ranks(x):
  x = np.asarray(x, float)
  order = np.argsort(x, kind="stable")
  ranks = np.empty(len(x))
  ranks[order] = np.arange(len(x))
  for v in np.unique(x):  # ties share their mean rank
    m = x == v
    ranks[m] = ranks[m].mean()
  return ranks


CLAIMS = (c1_learning, c2_punch_and_grab, c3_punch_with_distance, c4_success_along_x,
          c5_time_to_learn, c6_moving_and_expanding, c7_rstatesp_slower, c8_persistence)


def check(runs) -> list[Claim]:
  groups = _by_env(runs)
  return [c(groups) for c in CLAIMS]


def write_csv(claims, path: Path) -> None:
  with Path(path).open("w", newline="") as f:
    w = csv.DictWriter(f, [f.name for f in dataclasses.fields(Claim)])
    w.writeheader()
    w.writerows(dataclasses.asdict(c) for c in claims)


def format_table(claims) -> str:
  lines = []
  for c in claims:
    lines.append(f"{c.id} [{c.verdict}] {c.statement}\n    measured as: {c.measure}\n"
                 f"    found: {c.figures}")
  return "\n".join(lines)
