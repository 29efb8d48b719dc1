"""Settings of the DDPG + HER agent (baselines' defaults unless noted), and the presets the
CLIs start from: one per backend and the published setup."""

from __future__ import annotations

import dataclasses
import math

from agents.her import relabel_probability
from agents.networks import HIDDEN_KERNELS, MATMUL_DTYPES
from agents.replay import RETENTIONS


@dataclasses.dataclass(frozen=True)
class AgentConfig:
  num_envs: int = 64
  """Episodes collected in parallel per cycle."""
  num_test_envs: int | None = None
  """Deterministic test episodes per epoch: a share of each cycle's rollout, rounded up to a
  whole number per cycle and device (0: none; None: min(num_envs, 1000))."""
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
  """Adam learning rate of the actor."""
  critic_lr: float = 1e-3
  """Adam learning rate of the critic."""
  polyak: float = 0.95
  """target <- polyak * target + (1 - polyak) * main."""
  target_update_every: int = 0
  """Update the targets every this many gradient steps; 0: once per cycle, after its
  n_batches steps (baselines). Large cycles need it: the critic's bootstrap advances one
  target update at a time."""
  action_l2: float = 1.0
  """Penalty on (pi / max_u)^2 in the actor loss."""
  hidden: tuple[int, ...] = (256, 256, 256)
  """Hidden layer widths of the actor and the critic."""
  critic_layer_norm: bool = False
  """Layer norm in the critic's hidden layers (not in baselines)."""
  twin_critics: bool = False
  """Two critics, each regressed on the smaller of the two target critics' values; the actor
  follows the first (TD3's clipped double Q)."""
  target_noise: float = 0.0
  """Std (times max_u) of Gaussian noise on the target actor's action in the critic target,
  clipped to +-target_noise_clip (TD3's target-policy smoothing; 0: none)."""
  target_noise_clip: float = 0.5
  """Bound (times max_u) of the target-policy noise."""
  actor_update_every: int = 1
  """Update the actor every this many critic steps (TD3's delay; 1: every step)."""
  n_step: int = 1
  """Critic targets from n-step returns of the relabelled rewards, truncated at the episode
  end and bootstrapped with gamma^(steps taken); 1: one-step targets (baselines)."""
  max_grad_norm: float = 0.0
  """Clip each network's gradient to this global norm before Adam (0: no clipping)."""
  replay_retention: str = "fifo"
  """Which episodes a full replay overwrites: fifo (the oldest) or random (uniformly random
  ones, as baselines' buffer)."""
  policy_average: float = 0.0
  """The policy of the test episodes and of a checkpoint (eval, export): an exponential average
  of the actor's weights over cycles, avg <- policy_average * avg + (1 - policy_average) *
  actor after each cycle's gradient steps (0: the actor itself). Exploration always runs the
  actor. It smooths the swings of the policy from cycle to cycle."""
  fused_update: bool = False
  """One gradient step's network passes batched: the target and online actors as one stacked
  pass, the target critic on o' and the critic on (o, u) and (o, pi) as another (fewer, larger
  GPU kernels; the same losses and gradients)."""
  update_unroll: int = 1
  """Gradient steps per iteration of the cycle's update loop (XLA unrolls them: fewer loop
  iterations, the same arithmetic)."""
  matmul_dtype: str = "float32"
  """The networks' matrix products: float32, or bfloat16 (their inputs rounded to bfloat16;
  weights, sums, losses and Adam stay float32): faster on GPUs, a change to what is learned."""
  hidden_kernel: str = "xla"
  """How each hidden layer (product, critic layer norm, ReLU) runs: xla (XLA's product and
  fusions) or pallas (one Pallas kernel forward and one backward per layer, the activations'
  rows kept on the chip between product, statistics and ReLU; the same function up to float
  rounding). GPUs only: elsewhere the agent runs the xla form, and the same weights serve both,
  so a run trained with pallas on a GPU evaluates with xla on a CPU. Slower than xla on an H200
  (0.94x gradient steps/s at batch 8192, BENCHMARKS.md), so off."""
  max_u: float = 1.0
  """Largest action component."""
  random_eps: float = 0.3
  """Probability of a uniform random action during collection."""
  random_eps_range: tuple[float, float] | None = None
  """If set, each env draws its own random-action probability uniformly from this range every
  cycle (random_eps is then unused): some episodes explore widely, others carry far."""
  noise_eps: float = 0.2
  """Std of the Gaussian action noise (times max_u)."""
  noise_eps_range: tuple[float, float] | None = None
  """If set, each env draws its own noise std uniformly from this range every cycle."""
  norm_clip: float = 5.0
  """Normalised observations and goals are clipped to [-norm_clip, norm_clip]."""
  norm_eps: float = 0.01
  """Smallest standard deviation of the normalisers."""

  def __post_init__(self):
    for name, value in dataclasses.asdict(self).items():
      for v in (value if isinstance(value, (tuple, list)) else (value,)):
        if isinstance(v, float) and not math.isfinite(v):
          raise ValueError(f"{name} must be finite, got {value}")
    for name in ("num_envs", "n_cycles", "n_batches", "batch_size", "buffer_size",
                 "actor_update_every", "n_step", "update_unroll"):
      if getattr(self, name) < 1:
        raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
    if self.num_test_envs is not None and self.num_test_envs < 0:
      raise ValueError(f"num_test_envs must be >= 0, got {self.num_test_envs}")
    for name in ("replay_k", "target_update_every", "action_l2", "noise_eps",
                 "norm_eps", "target_noise", "target_noise_clip", "max_grad_norm"):
      if getattr(self, name) < 0:
        raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
    for name in ("actor_lr", "critic_lr", "max_u", "norm_clip"):
      if not getattr(self, name) > 0:
        raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
    for name in ("polyak", "random_eps"):
      if not 0 <= getattr(self, name) <= 1:
        raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
    if not 0 <= self.policy_average < 1:
      raise ValueError(f"policy_average must be in [0, 1), got {self.policy_average}")
    if self.gamma is not None and not 0 < self.gamma < 1:
      raise ValueError(f"gamma must be in (0, 1), got {self.gamma}")
    for name, top in (("noise_eps_range", math.inf), ("random_eps_range", 1.0)):
      spread = getattr(self, name)
      if spread is not None and not (len(spread) == 2 and 0 <= spread[0] <= spread[1] <= top):
        raise ValueError(f"{name} must be (low, high) with 0 <= low <= high"
                         f"{' <= 1' if top == 1 else ''}, got {spread}")
    if self.batch_size > self.buffer_size:
      raise ValueError(f"batch_size={self.batch_size} is larger than "
                       f"buffer_size={self.buffer_size}")
    relabel_probability(self.replay_strategy, self.replay_k)  # an unknown strategy is refused
    if self.fused_update and self.twin_critics:
      raise ValueError("fused_update does not batch twin critics; use one of the two")
    if self.matmul_dtype not in MATMUL_DTYPES:
      raise ValueError(f"unknown matmul_dtype {self.matmul_dtype!r}; valid: "
                       f"{', '.join(MATMUL_DTYPES)}")
    if self.hidden_kernel not in HIDDEN_KERNELS:
      raise ValueError(f"unknown hidden_kernel {self.hidden_kernel!r}; valid: "
                       f"{', '.join(HIDDEN_KERNELS)}")
    if self.replay_retention not in RETENTIONS:
      raise ValueError(f"unknown replay_retention {self.replay_retention!r}; valid: "
                       f"{', '.join(RETENTIONS)}")
    if not self.hidden or min(self.hidden) < 1:
      raise ValueError(f"hidden must be one or more layer widths >= 1, got {self.hidden}")

  @property
  def test_envs(self) -> int:
    """Deterministic test episodes per epoch (num_test_envs resolved)."""
    return min(self.num_envs, 1000) if self.num_test_envs is None else self.num_test_envs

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


# The presets. The GPU backends (mjx, warp) share one learner: only the physics differs.
# Chosen by the Wall screen on one H200 (2026-12-15, RESULTS.md): 67 gradient samples per
# stored transition, 2048 envs so that the policy changes often per env step, a layer-normed
# critic; 5 cycles keep an epoch at a few seconds (one cycle is ~1 s on warp). The policy the
# tests, eval and export run is the actor averaged over about ten cycles (policy_average 0.9):
# the actor swings from cycle to cycle late in training, and on Wall (one H100, 2026-12-22,
# seeds 0 and 1, 36-39M steps) the average beat the same run's actor on the same episodes.
# Networks of 3 x 512 since 2026-12-24: with an H100 to itself for 420 s of training (seed 0),
# they reached 0.754 on Wall and 0.589 on Wall-TargetNear over 500,000 episodes where 3 x 256
# had 0.664 and 0.455, in 32M env steps instead of 46-54M (a gradient step costs 1.9x;
# RESULTS.md).
GPU_DEFAULTS = AgentConfig(num_envs=2048, n_cycles=5, n_batches=1000, batch_size=8192,
                           buffer_size=10_000_000, target_update_every=10,
                           critic_layer_norm=True, policy_average=0.9, hidden=(512, 512, 512))
# The published HER setup (baselines): 19 MPI workers x 2 envs, 50 cycles of 40 gradient steps
# per epoch, each on 256 transitions per worker with the gradients averaged (one batch of
# 19 x 256), a 1M-transition buffer per worker, targets updated once per cycle.
PAPER_PRESET = AgentConfig(num_envs=38, n_cycles=50, n_batches=40, batch_size=19 * 256,
                           buffer_size=19_000_000, target_update_every=0)
# The best success per env step measured on Wall (2-core CPU study, 2026-12-15, RESULTS.md):
# 16 envs a cycle and 64 x 256 gradient steps (17 samples per stored transition), a
# layer-normed critic; the same on any backend (slow per second on a GPU). Its tests, eval and
# export run the actor averaged over cycles, as the GPU default's: on Wall at 2M steps (2-core
# CPU, 2026-12-22, seeds 0 and 1) and on Push the average beat the same run's actor.
SAMPLE_EFFICIENT = AgentConfig(num_envs=16, num_test_envs=40, n_cycles=20, n_batches=64,
                               batch_size=256, buffer_size=1_000_000, target_update_every=0,
                               critic_layer_norm=True, policy_average=0.9)
# The native default since 2026-12-25: the same with twice the gradient steps (128 x 256 a
# cycle, 34 samples per stored transition), the best final policy found within 10M env steps
# and 3 hours of the 2-core CPU: Wall 0.367 and 0.322 over 20,000 native episodes (seeds 0 and
# 1, both cores of the AVX-512 EPYC, 112-131 min), where 64 x 256 gave 0.286 and 0.327 in
# 110-111 min (RESULTS.md, "Twice the gradient steps on the CPU"). 64 x 256 (the default from
# 2026-12-15: 0.25 at 5.4M steps, where the 64 envs x 32 before it had 0.12 at 10M) stays
# `sample_efficient`, ahead per minute before 8M steps.
NATIVE_DEFAULTS = SAMPLE_EFFICIENT.replace(n_batches=128)
# The best measured over both Fetch tasks (PickAndPlace and Slide on the 2-core CPU, seeds 0
# and 1, 2M steps, RESULTS.md): 4 envs a cycle and 50 cycles of 40 x 256 gradient steps (51
# samples per stored transition of a 50-step episode, where the native default's 20 gave
# 0.11-0.42), the layer-normed critic and the policy average. n-step returns stay off: they lifted
# PickAndPlace seed 0 (0.822 against 0.726) but sank Slide seed 1 (0.322 against 0.626).
# Random actions stay at baselines' 30% of exploration steps: 10% (--random-eps 0.1) gave
# seed 0 0.888 on PickAndPlace and 0.640 on Slide (30%: 0.726 and 0.562), but PickAndPlace
# seed 2 learned late with it, and seed 1 kept a dead spot of untouched start states on both
# tasks (RESULTS.md, the two "--preset fetch --random-eps 0.1" sections).
FETCH = AgentConfig(num_envs=4, num_test_envs=50, n_cycles=50, n_batches=40, batch_size=256,
                    buffer_size=1_000_000, target_update_every=0, critic_layer_norm=True,
                    policy_average=0.9)
BACKEND_DEFAULTS = {"mjx": GPU_DEFAULTS, "warp": GPU_DEFAULTS, "native": NATIVE_DEFAULTS}
NAMED_PRESETS = {"paper": PAPER_PRESET, "sample_efficient": SAMPLE_EFFICIENT, "fetch": FETCH}
PRESETS = ("default", *NAMED_PRESETS)


def preset(name: str, backend: str) -> AgentConfig:
  """The settings a run starts from: `paper`, `sample_efficient`, `fetch`, or `default` (the
  backend's)."""
  if name not in PRESETS:
    raise ValueError(f"unknown preset {name!r}; valid: {', '.join(PRESETS)}")
  if name in NAMED_PRESETS:
    return NAMED_PRESETS[name]
  if backend not in BACKEND_DEFAULTS:
    raise ValueError(f"unknown backend {backend!r}; valid: {', '.join(BACKEND_DEFAULTS)}")
  return BACKEND_DEFAULTS[backend]
