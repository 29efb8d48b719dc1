"""Every metric of a training run, once: how an epoch reduces its cycles' values to it, whether
a non-finite value ends the run, and whether metrics.csv has a column for it; and metrics.csv
read back (the one reader: resumes, seed status lines, claims, figures and benches use it).

The epoch program, the CSV and TensorBoard log, the progress line and the divergence check all
go by METRICS: a key it does not name is an error, never dropped in silence.
"""

from __future__ import annotations

import csv
import dataclasses
import math
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from mjx_envs.behaviour import BEHAVIOURS

# How an epoch's value is made from its cycles' (Metric.reduction):
TRAIN_MEAN = "train_mean"      # the cycles' sums over the epoch's clean exploration episodes
TEST_MEAN = "test_mean"        # the cycles' sums over the epoch's clean test episodes
LEARNED_MEAN = "learned_mean"  # the mean of the cycles that had a replay to learn from
SUM = "sum"                    # a count over the cycles
TEST_CYCLE_MIN = "test_cycle_min"  # the lowest of the cycles' own test success rates
TEST_CYCLE_MAX = "test_cycle_max"  # the highest of them
OF_STATE = "of_state"          # of the epoch's final training state
OF_LOOP = "of_loop"            # set by the Python loop around the epoch program


@dataclasses.dataclass(frozen=True)
class Metric:
  name: str
  """Its key in the epoch's metrics and its column in metrics.csv."""
  reduction: str
  """How the epoch makes it from its cycles' values (one of the names above); the means are
  NaN where they have nothing to divide by (no measurement, never a flattering 0)."""
  column: bool = True
  """Written to metrics.csv and TensorBoard (else it serves the checks only)."""
  finite: bool = False
  """A non-finite value in an epoch where a cycle learned ends the run (diverged)."""
  filled: bool = False
  """Every row of metrics.csv has a value (the others are empty where nothing was measured)."""


def _behaviour_metrics(kind: str) -> list[Metric]:
  # share_B: the share of the clean test episodes labelled B (mjx_envs/behaviour.py);
  # success_B: the share that succeeded with B (they add up to test_success)
  return [Metric(f"{kind}_{b}", TEST_MEAN) for b in BEHAVIOURS]


# In metrics.csv's column order (a file contract: readers go by these names).
METRICS = (
    Metric("epoch", OF_LOOP, filled=True),
    Metric("env_steps", OF_LOOP, filled=True),
    Metric("wall_time", OF_LOOP, filled=True),
    Metric("test_success", TEST_MEAN),
    Metric("test_return", TEST_MEAN),
    Metric("train_success", TRAIN_MEAN),
    Metric("train_return", TRAIN_MEAN),
    Metric("critic_loss", LEARNED_MEAN, finite=True),
    Metric("actor_loss", LEARNED_MEAN, finite=True),
    Metric("q_mean", LEARNED_MEAN, finite=True),
    Metric("physics_faults", SUM),  # faulty episodes, exploration and test
    Metric("steps_per_s", OF_LOOP),
    *_behaviour_metrics("share"),
    *_behaviour_metrics("success"),
    # how far the policy's test success moves between the cycles of an epoch (each cycle tests
    # the policy at its start, after the last cycle's gradient steps); a cycle's rate rests on
    # its num_test_envs / n_cycles episodes alone, so with few of them it spreads by chance
    Metric("test_success_cycle_min", TEST_CYCLE_MIN),
    Metric("test_success_cycle_max", TEST_CYCLE_MAX),
    # the divisors of the means and the checks' inputs
    Metric("train_episodes", SUM, column=False),
    Metric("test_episodes", SUM, column=False),
    Metric("learned_cycles", SUM, column=False),
    Metric("params_finite", OF_STATE, column=False),
)
BY_NAME = {m.name: m for m in METRICS}
COLUMNS = [m.name for m in METRICS if m.column]
FILLED = tuple(m.name for m in METRICS if m.filled)
MUST_BE_FINITE = tuple(m.name for m in METRICS if m.finite)
# the divisor of each kind of mean
DIVISOR = {TRAIN_MEAN: "train_episodes", TEST_MEAN: "test_episodes"}


def check_known(metrics: dict, reductions=None) -> None:
  """Refuse a key METRICS does not name (or, given reductions, one made another way)."""
  unknown = [k for k in metrics if k not in BY_NAME]
  if unknown:
    raise KeyError(f"metrics not in agents/metrics.py's METRICS: {', '.join(unknown)}")
  if reductions is not None:
    wrong = [k for k in metrics if BY_NAME[k].reduction not in reductions]
    if wrong:
      raise KeyError(f"metrics not made here: {', '.join(wrong)} (see their reduction)")


def mean_over(values, n):
  """values' sum over n (a count), NaN where n is 0."""
  return jnp.where(n > 0, values.sum() / jnp.maximum(n, 1), jnp.nan)


def reduce_cycles(cycle_metrics: dict) -> dict:
  """The epoch's metrics from its cycles' ({name: (n_cycles,)}), each by its reduction: every
  clean episode weighs the same, whichever cycle it ran in."""
  check_known(cycle_metrics, (TRAIN_MEAN, TEST_MEAN, LEARNED_MEAN, SUM))
  reduction = lambda k: BY_NAME[k].reduction
  totals = {k: v.sum() for k, v in cycle_metrics.items() if reduction(k) != LEARNED_MEAN}
  out = {k: v for k, v in totals.items() if reduction(k) == SUM}
  learned = cycle_metrics["learned_cycles"]
  for k, v in cycle_metrics.items():
    if reduction(k) == LEARNED_MEAN:
      out[k] = mean_over(v * learned, learned.sum())
  for k, total in totals.items():
    if reduction(k) in DIVISOR:
      out[k] = mean_over(total, totals[DIVISOR[reduction(k)]])
  if "test_success" in cycle_metrics:
    out.update(cycle_extremes(cycle_metrics["test_success"], cycle_metrics["test_episodes"]))
  return out


def cycle_extremes(success_sums, episodes) -> dict:
  """The lowest and highest test success rate among the cycles that had clean test episodes
  (NaN where none had)."""
  tested = episodes > 0
  rate = success_sums / jnp.maximum(episodes, 1)
  lowest = jnp.where(tested, rate, jnp.inf).min()
  highest = jnp.where(tested, rate, -jnp.inf).max()
  none = ~tested.any()
  return {"test_success_cycle_min": jnp.where(none, jnp.nan, lowest),
          "test_success_cycle_max": jnp.where(none, jnp.nan, highest)}


def divergence(metrics: dict) -> list[str]:
  """What in an epoch's metrics (on the host) says training diverged: a metric that must be
  finite and is not, in an epoch where a cycle learned (one in which every episode faulted has
  NaN losses by design), and non-finite weights."""
  learned = metrics.get("learned_cycles", 1) > 0
  bad = [f"{k}={metrics[k]}" for k in MUST_BE_FINITE
         if learned and k in metrics and not math.isfinite(metrics[k])]
  if not metrics.get("params_finite", 1.0):
    bad.append("non-finite network weights")
  return bad


def csv_row(epoch: int, env_steps: int, wall_time: float, steps_per_s: float,
            metrics: dict) -> dict:
  """The row of metrics.csv of an epoch: the loop's numbers and the epoch's columns."""
  check_known(metrics, (TRAIN_MEAN, TEST_MEAN, LEARNED_MEAN, SUM, OF_STATE, TEST_CYCLE_MIN,
                        TEST_CYCLE_MAX))
  row = {"epoch": epoch, "env_steps": env_steps, "wall_time": round(wall_time, 3),
         "steps_per_s": round(steps_per_s, 1)}
  row.update({k: v for k, v in metrics.items() if BY_NAME[k].column})
  return row


# Reading metrics.csv ------------------------------------------------------------------------------

class MetricsError(ValueError):
  """A metrics.csv that cannot be read as a training curve; the message is one line."""


def _row_fault(fields: list[str], header: list[str]) -> str | None:
  """Why a line's fields are not a row of metrics.csv, None if they are."""
  if len(fields) != len(header):
    return f"{len(fields)} fields where the header has {len(header)}"
  row = dict(zip(header, fields))
  for k in FILLED:
    if k in row and row[k] == "":
      return f"no {k}"
  if not row.get("epoch", "").isdigit() or int(row["epoch"]) < 1:
    return f"epoch {row.get('epoch')!r} is not a whole number >= 1"
  for k, v in row.items():
    if k in COLUMNS and v != "":
      try:
        float(v)
      except ValueError:
        return f"{k} {v[:20]!r} is not a number"
  return None


def read_rows(path: Path):
  """(rows as dicts of strings, faults, cut) of a metrics.csv: faults name each line that is
  not a whole row ("line 7: 3 fields where the header has 20"); cut: whether the last line
  lacks its line end (a write cut off, or one under way)."""
  text = Path(path).read_text()
  lines = text.splitlines()
  faults = []
  if not lines:
    return [], ["it is empty"], False
  header = next(csv.reader([lines[0]]), [])
  first = 2
  if "epoch" not in header:  # no header: the rows are read against this version's columns
    faults.append("it has no header row")
    header, first = COLUMNS, 1
  rows = []
  for n, line in enumerate(lines[first - 1:], start=first):
    if not line.strip():
      continue
    fields = next(csv.reader([line]), [])
    fault = _row_fault(fields, header)
    if fault:
      faults.append(f"line {n}: {fault}")
    else:
      rows.append(dict(zip(header, fields)))
  return rows, faults, bool(text) and not text.endswith("\n")


def read_metrics(path: Path, warn=None) -> dict:
  """A metrics.csv as a training curve, {column: array}: numbers as floats (empty cells NaN),
  other columns as strings. A last line cut short (a training writing it) is left out with a
  note through `warn` (default: stderr); any other line that is not a whole row, an empty or
  header-only file is a MetricsError."""
  import sys
  path = Path(path)
  warn = warn or (lambda msg: print(msg, file=sys.stderr))
  try:
    rows, faults, cut = read_rows(path)
  except (OSError, UnicodeDecodeError) as e:
    raise MetricsError(f"{path} cannot be read ({type(e).__name__}: {e})") from None
  n_lines = len(path.read_text().splitlines())
  if cut and faults and faults[-1].startswith(f"line {n_lines}:"):
    warn(f"{path}: its last line is cut short (being written?): left out")
    faults = faults[:-1]
  if faults:
    raise MetricsError(f"{path} is damaged: {'; '.join(faults)}")
  if not rows:
    raise MetricsError(f"{path} holds no epochs (a header alone)")
  cols = {}
  for k in rows[0]:
    vals = [r[k] for r in rows]
    try:
      cols[k] = np.array([float(v) if v != "" else np.nan for v in vals])
    except ValueError:
      cols[k] = np.array(vals)
  return cols
