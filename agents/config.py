"""Settings of the DDPG + HER agent (baselines' defaults unless noted)."""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class AgentConfig:
  num_envs: int = 64
  """Episodes collected in parallel per cycle."""
  num_test_envs: int = 64
  """Deterministic test episodes per epoch: a share of each cycle's rollout, rounded up to a
  whole number per cycle and device (0: none)."""
  n_cycles: int = 10
  """Cycles (collect, store, update) per epoch."""
  n_batches: int = 40
  """Gradient steps per cycle."""
  batch_size: int = 256
  """Transitions per gradient step."""
  buffer_size: int = 1_000_000
  """Replay capacity in transitions (whole episodes are kept)."""
  replay_strategy: str = "future"
  """HER strategy: future | final | none."""
  replay_k: int = 4
  """HER ratio: a fraction 1 - 1/(1+k) of sampled transitions is relabelled."""
  gamma: float | None = None
  """Discount; None means 1 - 1/T."""
  actor_lr: float = 1e-3
  critic_lr: float = 1e-3
  polyak: float = 0.95
  """target <- polyak * target + (1 - polyak) * main."""
  target_update_every: int = 0
  """Update the targets every this many gradient steps; 0: once per cycle, after its
  n_batches steps (baselines). Large cycles need it: the critic's bootstrap advances one
  target update at a time."""
  action_l2: float = 1.0
  """Penalty on (pi / max_u)^2 in the actor loss."""
  hidden: tuple[int, ...] = (256, 256, 256)
  max_u: float = 1.0
  random_eps: float = 0.3
  """Probability of a uniform random action during collection."""
  noise_eps: float = 0.2
  """Std of the Gaussian action noise (times max_u)."""
  noise_eps_range: tuple[float, float] | None = None
  """If set, each env draws its own noise std uniformly from this range every cycle."""
  clip_obs: float = 200.0
  norm_clip: float = 5.0
  norm_eps: float = 0.01

  def discount(self, episode_length: int) -> float:
    return 1.0 - 1.0 / episode_length if self.gamma is None else self.gamma

  @classmethod
  def from_dict(cls, settings: dict) -> "AgentConfig":
    """The agent's fields of a run's config.json (JSON lists become tuples)."""
    names = {f.name for f in dataclasses.fields(cls)}
    return cls(**{k: tuple(v) if isinstance(v, list) else v
                  for k, v in settings.items() if k in names})

  def replace(self, **kw) -> "AgentConfig":
    return dataclasses.replace(self, **kw)
