"""eval.py claims: each claim's verdict on synthetic runs made to hold it or break it, written
with the project's own writers (MetricsLog for metrics.csv, tables for episodes.parquet)."""

import json

import numpy as np
import pytest

from agents.metrics_log import MetricsLog
from evaluation import claims, tables

N_EP = 3000


def _curve(n_epochs, start, end, punch_from, grab_from):
  """Metrics rows of a run whose test success goes from start to end; punch and grab
  successes appear at the given epochs."""
  rows = []
  for i in range(n_epochs):
    s = start + (end - start) * i / max(n_epochs - 1, 1)
    punch = 0.6 * s if i >= punch_from else 0.0
    grab = 0.2 * s if i >= grab_from else 0.0
    rows.append({"test_success": s, "test_return": -60 + 50 * s, "success_punch": punch,
                 "success_grab": grab, "success_push": 0.0, "success_none": 0.0,
                 "share_punch": punch, "share_grab": grab, "share_push": 0.0,
                 "share_none": 1 - punch - grab, "critic_loss": 0.1, "physics_faults": 0})
  return rows


def _episodes(rng, env, good=True):
  """An eval table: success along x shaped per env; punches far, grabs near; few attempts."""
  x = rng.uniform(0.25, 0.55, N_EP)
  rate = {"ditch": np.full(N_EP, 0.5), "wall": 0.8 - (x - 0.25),
          "wall_target_near": 0.9 - 1.5 * (x - 0.1)}.get(env, np.full(N_EP, 0.5))
  if env == "wall_target_near":
    x = rng.uniform(0.10, 0.70, N_EP)
    rate = np.clip(0.9 - 1.2 * (x - 0.1), 0.05, 1)
  if not good:
    rate = rate[::-1]
  success = rng.random(N_EP) < rate
  far = x > np.median(x)
  strategy = np.where(far == good, 2, 3)  # punch far, grab near (codes of BEHAVIOURS)
  attempts = rng.choice([1, 2, 3], N_EP, p=[0.6, 0.3, 0.1])
  first = np.where(success, 8 * attempts + rng.integers(0, 5, N_EP), -1)
  return {"episode": np.arange(N_EP), "target_x": x, "target_y": rng.uniform(-0.1, 0.1, N_EP),
          "target_distance": x, "box_x0": np.zeros(N_EP), "box_y0": np.zeros(N_EP),
          "return": np.where(success, -first, -60.0), "success": success,
          "first_success_step": first, "steps_left": np.where(success, 59 - first, 0),
          "attempts": attempts, "strategy": strategy, "box_peak_height": np.zeros(N_EP),
          "crossed_barrier": far, "fell_in_ditch": np.zeros(N_EP, bool),
          "physics_fault": np.zeros(N_EP, bool)}


def _write_run(d, env, rows, episodes=None):
  d.mkdir(parents=True)
  (d / "config.json").write_text(json.dumps({"env": env}))
  log = MetricsLog(d)
  log.start()
  for i, row in enumerate(rows):
    log.append(i + 1, (i + 1) * 1_000_000, float(i), row, 1.0)
  log.close()
  if episodes is not None:
    (d / "eval").mkdir()
    tables.write_parquet(episodes, d / "eval" / "episodes.parquet")
  return d


@pytest.fixture(scope="module")
def paper_like(tmp_path_factory):
  """Three seeds of each of the six experiments, shaped as the paper reports."""
  root = tmp_path_factory.mktemp("claims")
  rng = np.random.default_rng(0)
  dirs = []
  for seed in range(3):
    for env in claims.MAIN:
      dirs.append(_write_run(root / f"{env}-s{seed}", env, _curve(20, 0.0, 0.5, 4, 6),
                             _episodes(rng, env)))
    dirs.append(_write_run(root / f"rs-s{seed}", "wall_rstatesp", _curve(20, 0.0, 0.3, 8, 12)))
    dirs.append(_write_run(root / f"mov-s{seed}", "wall_target_moving",
                           _curve(10, 0.5, 0.1, 0, 0)))
    dirs.append(_write_run(root / f"exp-s{seed}", "wall_target_expanding",
                           _curve(10, 0.5, 0.4, 0, 0)))
  return root, dirs


def test_every_claim_holds_on_runs_shaped_as_the_paper(paper_like, tmp_path, capsys):
  import eval as evaluate
  _, dirs = paper_like
  out = tmp_path / "claims.csv"
  assert evaluate.main(["claims", *map(str, dirs), "--out", str(out)]) == 0
  printed = capsys.readouterr().out
  found = claims.check(claims.load_runs(dirs))
  assert [c.id for c in found] == [f"C{i}" for i in range(1, 9)]
  assert [c.verdict for c in found] == [claims.HOLDS] * 8, claims.format_table(found)
  assert "3 seeds" in found[1].figures and printed.count("[holds]") == 8
  assert out.read_text().count("\n") == 9  # header and one row per claim


def test_claims_fail_where_the_runs_contradict_them(tmp_path):
  rng = np.random.default_rng(1)
  dirs = [
      _write_run(tmp_path / "wall", "wall", _curve(20, 0.3, 0.3, 0, 50),
                 _episodes(rng, "wall", good=False)),
      _write_run(tmp_path / "ditch", "ditch", _curve(20, 0.0, 0.5, 2, 3),
                 _episodes(rng, "ditch")),
      _write_run(tmp_path / "near", "wall_target_near", _curve(20, 0.0, 0.5, 2, 3),
                 _episodes(rng, "wall_target_near", good=False)),
      _write_run(tmp_path / "rs", "wall_rstatesp", _curve(20, 0.3, 0.9, 0, 0)),
      _write_run(tmp_path / "mov", "wall_target_moving", _curve(10, 0.5, 0.45, 0, 0)),
      _write_run(tmp_path / "exp", "wall_target_expanding", _curve(10, 0.5, 0.1, 0, 0)),
  ]
  verdicts = {c.id: c.verdict for c in claims.check(claims.load_runs(dirs))}
  # flat wall curve (C1), no grab in wall's successes... grabs are near here (C2 holds), punch
  # near instead of far (C3), wall better far (C4), wall never learns grab (C5), moving keeps
  # its success (C6), rstatesp learns faster (C7)
  for cid in ("C1", "C3", "C4", "C5", "C6", "C7"):
    assert verdicts[cid] == claims.FAILS, (cid, verdicts)


def test_time_to_learn_names_the_seeds_that_never_learn_a_skill(tmp_path):
  """C5 with one of two Wall seeds never grabbing: the mean over seeds is infinite, so the
  claim fails, and the figures give the mean of the seed that learned and say the other never
  did (instead of an infinite mean)."""
  dirs = [_write_run(tmp_path / "wall-s0", "wall", _curve(20, 0.0, 0.5, 4, 6)),
          _write_run(tmp_path / "wall-s1", "wall", _curve(20, 0.0, 0.5, 4, 100))]
  for env in ("ditch", "wall_target_near"):
    dirs.append(_write_run(tmp_path / env, env, _curve(20, 0.0, 0.5, 4, 6)))
  c5 = next(c for c in claims.check(claims.load_runs(dirs)) if c.id == "C5")
  assert c5.verdict == claims.FAILS
  # grab successes of >= 2% come at the first epoch with s >= 0.1 from epoch 6 on: 7M steps
  assert "grab: wall 7.0M in 1 of 2 seeds, never in the others, ditch 7.0M" in c5.figures
  assert "inf" not in c5.figures and "punch: wall 5.0M," in c5.figures


def test_missing_runs_are_not_measured(tmp_path):
  rng = np.random.default_rng(2)
  dirs = [_write_run(tmp_path / "wall", "wall", _curve(10, 0.0, 0.4, 2, 3))]  # no eval
  verdicts = {c.id: c.verdict for c in claims.check(claims.load_runs(dirs))}
  assert set(verdicts.values()) == {claims.MISSING}
  dirs.append(_write_run(tmp_path / "wall2", "wall", _curve(10, 0.0, 0.4, 2, 3),
                         _episodes(rng, "wall")))
  verdicts = {c.id: c.verdict for c in claims.check(claims.load_runs(dirs))}
  assert verdicts["C2"] == claims.HOLDS and verdicts["C1"] == claims.MISSING
