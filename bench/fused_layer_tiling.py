"""The Pallas hidden layer's tiling against its time: rows per kernel instance, weight rows per
product step, warps per instance (agents/fused_layer.py's block_rows, K_CHUNK and Triton's
num_warps), each for one layer of width 256 with its layer norm, float32, at batch 8192, as a
square layer and as a first layer of 32 inputs, timed beside XLA's form (bench/fused_layer.py's
comparison). GPUs only; one JSON line per setting.

  python bench/fused_layer_tiling.py [--seconds 0.5]
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import sys
from pathlib import Path

import jax
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
import agents.fused_layer as fused  # noqa: E402
from fused_layer import compare  # noqa: E402


@dataclasses.dataclass
class Args:
  rows: tuple[int, ...] = (16, 32, 64, 128)
  """Rows per kernel instance to try."""
  k_chunks: tuple[int, ...] = (16, 32, 64)
  """Weight rows per product step to try."""
  warps: tuple[int, ...] = (4, 8)
  """Warps per kernel instance to try."""
  steps: int = 100
  """Forward and backward passes per timed call."""
  seconds: float = 0.5
  """Approximate measuring time per variant."""


def main(args: Args):
  if jax.default_backend() != "gpu":
    raise SystemExit("fused_layer_tiling: needs a GPU (the interpreter's times mean nothing)")
  from jax.experimental.pallas import triton as pltriton
  for rows, k_chunk, warps in itertools.product(args.rows, args.k_chunks, args.warps):
    # the kernels read these when traced: each setting compiles its own
    fused.K_CHUNK = k_chunk
    fused.block_rows = lambda width, r=rows: r
    fused._call_options = lambda name, w=warps: {
        "name": name, "compiler_params": pltriton.CompilerParams(num_warps=w, num_stages=2)}
    for k in (256, 32):
      row = {"rows": rows, "k_chunk": k_chunk, "warps": warps, "inputs": k}
      try:
        r = compare(8192, k, 256, True, None, args.steps, args.seconds)
        row.update(pallas_us=round(r["pallas_us_per_pass"], 1),
                   xla_us=round(r["xla_us_per_pass"], 1), grad_rel_diff=r["grad_rel_diff"])
      except Exception as e:  # a tiling that does not lower: say so, go on
        row["error"] = f"{type(e).__name__}: {str(e)[:200]}"
      print(json.dumps(row), flush=True)


if __name__ == "__main__":
  main(tyro.cli(Args))
