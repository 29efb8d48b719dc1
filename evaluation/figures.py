"""The paper's figures from eval tables, per-step records and training logs (PNG)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from agents.metrics import read_metrics  # noqa: E402
from evaluation import tables  # noqa: E402

COLORS = {"grab": "tab:blue", "punch": "tab:orange", "push": "tab:green", "none": "tab:gray"}


def return_vs_distance(table: dict, path: Path) -> None:
  """Fig. 3a: return against target distance for successful episodes, by strategy."""
  ok = np.asarray(table["success"]).astype(bool)
  fig, ax = plt.subplots(figsize=(6, 4))
  for name, color in COLORS.items():
    m = ok & (np.asarray(table["strategy"]) == name)
    if m.any():
      ax.scatter(np.asarray(table["target_distance"])[m], np.asarray(table["return"])[m], s=4,
                 alpha=0.5, color=color, label=f"{name} ({int(m.sum())})")
  ax.set_xlabel("target distance from the gripper's start (m)")
  ax.set_ylabel("episode return")
  ax.set_title("successful episodes by strategy")
  if ax.get_legend_handles_labels()[0]:
    ax.legend(markerscale=3, fontsize=8)
  fig.tight_layout()
  fig.savefig(path, dpi=100)
  plt.close(fig)


def attempts_vs_steps_left(table: dict, path: Path) -> None:
  """Fig. 3b: attempts per episode against steps left at the first success."""
  ok = np.asarray(table["success"]).astype(bool)
  a, s = np.asarray(table["attempts"])[ok], np.asarray(table["steps_left"])[ok]
  fig, ax = plt.subplots(figsize=(6, 4))
  if ok.any():
    bins = [np.arange(-0.5, max(a.max(), 1) + 1.5), np.arange(-0.5, max(s.max(), 1) + 1.5)]
    h = ax.hist2d(a, s, bins=bins, cmap="viridis", cmin=1)
    fig.colorbar(h[3], ax=ax, label="episodes")
  ax.set_xlabel("attempts in the episode")
  ax.set_ylabel("steps left at first success")
  fig.tight_layout()
  fig.savefig(path, dpi=100)
  plt.close(fig)


def episode_panels(records: dict, episodes: list[tuple[int, str]], dt: float, path: Path,
                   layout: dict[str, slice]):
  """Fig. 4: per-episode panels of gripper and box height and x, finger opening and contacts."""
  n = max(len(episodes), 1)
  fig, axes = plt.subplots(3, n, figsize=(3.2 * n, 7), squeeze=False, sharex=True)
  for j, (i, title) in enumerate(episodes):
    obs = records["observation"][i]
    t = np.arange(obs.shape[0]) * dt
    # the achieved goal: the box, or the grip itself in a task without one
    grip, box = obs[:, layout["grip_pos"]], records["box_pos"][i]
    fingers = obs[:, layout["finger_pos"]].sum(-1)
    ax = axes[0, j]
    ax.plot(t, grip[:, 2], label="gripper z")
    ax.plot(t, box[:, 2], label="box z")
    ax.set_title(title, fontsize=9)
    ax = axes[1, j]
    ax.plot(t, grip[:, 0], label="gripper x")
    ax.plot(t, box[:, 0], label="box x")
    ax.axhline(records["desired_goal"][i, 0], color="r", ls=":", label="target x")
    ax = axes[2, j]
    ax.plot(t, fingers, color="k", label="finger opening")
    ts = t[1:]
    for k, (flag, color) in enumerate([("touching", "tab:purple"), ("grasped", "tab:blue"),
                                       ("box_airborne", "tab:orange"),
                                       ("is_success", "tab:green")]):
      on = np.asarray(records[flag][i]).astype(bool)
      ax.scatter(ts[on], np.full(on.sum(), 0.11 + 0.01 * k), s=6, color=color, label=flag)
    ax.set_xlabel("time (s)")
  for r, label in enumerate(["height (m)", "x (m)", "fingers (m) / contacts"]):
    axes[r, 0].set_ylabel(label)
    axes[r, 0].legend(fontsize=6)
  fig.tight_layout()
  fig.savefig(path, dpi=90)
  plt.close(fig)


def training_curves(run_dirs: list[Path], path: Path, column: str = "test_return") -> None:
  """Fig. 5a: a column of metrics.csv against env steps, one line per run."""
  fig, ax = plt.subplots(figsize=(6, 4))
  for run in run_dirs:
    cols = read_metrics(Path(run) / "metrics.csv")
    ax.plot(cols["env_steps"], cols[column], label=Path(run).name)
  ax.set_xlabel("env steps")
  ax.set_ylabel(column.replace("_", " "))
  ax.legend(fontsize=8)
  fig.tight_layout()
  fig.savefig(path, dpi=100)
  plt.close(fig)


def success_density(tables: dict[str, dict], path: Path, bins: int = 30) -> None:
  """Fig. 5b: density of successful episodes along target x, one line per experiment."""
  fig, ax = plt.subplots(figsize=(6, 4))
  for name, table in tables.items():
    ok = np.asarray(table["success"]).astype(bool)
    x = np.asarray(table["target_x"])
    if ok.any():
      hist, edges = np.histogram(x[ok], bins=bins, range=(x.min(), x.max()), density=True)
      ax.plot(0.5 * (edges[1:] + edges[:-1]), hist, label=f"{name} ({ok.mean():.2f} success)")
  ax.set_xlabel("target x (m from the gripper's start)")
  ax.set_ylabel("density of successful episodes")
  if ax.get_legend_handles_labels()[0]:
    ax.legend(fontsize=8)
  fig.tight_layout()
  fig.savefig(path, dpi=100)
  plt.close(fig)
