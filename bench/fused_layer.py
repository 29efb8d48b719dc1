"""One hidden layer, relu(layer_norm(x @ w + b)), forward and backward: the Pallas kernels of
agents/fused_layer.py against XLA's form, on the device at hand.

  python bench/fused_layer.py                       (batch 8192, widths 256 512 1024)
  python bench/fused_layer.py --rows 32768 --widths 256 --json

For each (rows, inputs -> width, layer norm or not, float32 or bfloat16 products): the largest
difference of the outputs and of the gradients of x, w, b (and the norm's scale and shift)
against XLA's, relative to XLA's largest, and the time of one forward and backward pass each
way (a scan of --steps passes whose output feeds the next, so that none is dropped). On a CPU
the kernels run in Pallas' interpreter: use tiny --rows and --steps there, and read only the
differences.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from agents.fused_layer import NORM_EPS, dense_norm_relu  # noqa: E402
from train_throughput import timed  # noqa: E402


@dataclasses.dataclass
class Args:
  rows: int = 8192
  """Rows of the batch (the gradient step's batch size)."""
  widths: tuple[int, ...] = (256, 512, 1024)
  """Layer widths; each is timed as a square layer and as a first layer of 32 inputs."""
  steps: int = 200
  """Forward and backward passes per timed call."""
  seconds: float = 1.0
  """Approximate measuring time per variant."""
  json: bool = False
  """Print one JSON object per variant instead of a table."""


def xla_layer(x, w, b, scale=None, shift=None, *, matmul_dtype=None):
  dt = jnp.float32 if matmul_dtype is None else matmul_dtype
  h = jnp.dot(x.astype(dt), w.astype(dt), preferred_element_type=jnp.float32) + b
  if scale is not None:
    mean = h.mean(-1, keepdims=True)
    h = (h - mean) * jax.lax.rsqrt(((h - mean) ** 2).mean(-1, keepdims=True) + NORM_EPS)
    h = h * scale + shift
  return jax.nn.relu(h)


def passes_fn(layer, steps, norm, dtype):
  """A scan of forward and backward passes; each pass's input gradient perturbs the next x."""
  def loss(x, w, b, s, t):
    return jnp.sum(layer(x, w, b, *((s, t) if norm else ()), matmul_dtype=dtype) ** 2)

  def run(x, w, b, s, t):
    def step(x, _):
      grads = jax.grad(loss, argnums=(0, 1, 2, 3, 4))(x, w, b, s, t)
      return x + 1e-6 * grads[0], sum(jnp.sum(g) for g in grads[1:])
    return jax.lax.scan(step, x, None, length=steps)
  return run


def compare(rows, k, width, norm, dtype, steps, seconds):
  keys = jax.random.split(jax.random.PRNGKey(0), 5)
  x = jax.random.normal(keys[0], (rows, k))
  w = jax.random.normal(keys[1], (k, width)) / jnp.sqrt(k)
  b, s, t = (0.1 * jax.random.normal(kk, (width,)) for kk in keys[2:])
  s = 1 + s
  args = (x, w, b, s, t) if norm else (x, w, b)
  loss = lambda f: lambda *a: jnp.sum(f(*a, matmul_dtype=dtype) ** 2)
  outs = [jax.jit(lambda *a, f=f: f(*a, matmul_dtype=dtype))(*args)
          for f in (dense_norm_relu, xla_layer)]
  grads = [jax.jit(jax.grad(loss(f), tuple(range(len(args)))))(*args)
           for f in (dense_norm_relu, xla_layer)]
  rel = lambda a, r: float(jnp.abs(a - r).max() / (jnp.abs(r).max() + 1e-30))
  row = {"rows": rows, "inputs": k, "width": width, "layer_norm": norm,
         "matmul_dtype": "float32" if dtype is None else "bfloat16",
         "device": jax.devices()[0].device_kind, "out_rel_diff": rel(*outs),
         "grad_rel_diff": max(rel(a, r) for a, r in zip(*grads))}
  for name, f in (("pallas", dense_norm_relu), ("xla", xla_layer)):
    compile_s, per_call = timed(passes_fn(f, steps, norm, dtype), x, w, b, s, t, seconds=seconds)
    row[f"{name}_us_per_pass"] = 1e6 * per_call / steps
    row[f"{name}_compile_s"] = compile_s
  row["speedup"] = row["xla_us_per_pass"] / row["pallas_us_per_pass"]
  return row


def main(args: Args):
  if args.rows < 1 or args.steps < 1 or not args.widths or min(args.widths) < 16:
    raise SystemExit("fused_layer: --rows and --steps must be >= 1 and every width >= 16")
  if not args.json:
    print(f"{'rows':>6} {'k->width':>10} {'norm':>5} {'dtype':>8} {'out diff':>9} "
          f"{'grad diff':>9} {'pallas us':>10} {'xla us':>8} {'speedup':>7}")
  for width in args.widths:
    for k in sorted({32, width}):
      for norm in (True, False):
        for dtype in (None, jnp.bfloat16):
          try:
            row = compare(args.rows, k, width, norm, dtype, args.steps, args.seconds)
          except Exception as e:  # a kernel that does not lower at this size: say so, go on
            row = {"rows": args.rows, "inputs": k, "width": width, "layer_norm": norm,
                   "matmul_dtype": "float32" if dtype is None else "bfloat16",
                   "error": f"{type(e).__name__}: {str(e)[:300]}"}
          if args.json:
            print(json.dumps(row), flush=True)
          elif "error" in row:
            print(f"{args.rows:>6} {f'{k}->{width}':>10} {str(norm):>5} {row['matmul_dtype']:>8} "
                  f"error: {row['error']}", flush=True)
          else:
            print(f"{args.rows:>6} {f'{k}->{width}':>10} {str(norm):>5} {row['matmul_dtype']:>8} "
                  f"{row['out_rel_diff']:>9.1e} {row['grad_rel_diff']:>9.1e} "
                  f"{row['pallas_us_per_pass']:>10.1f} {row['xla_us_per_pass']:>8.1f} "
                  f"{row['speedup']:>7.2f}", flush=True)


if __name__ == "__main__":
  main(tyro.cli(Args))
