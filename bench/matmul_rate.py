"""The rate of one matrix product on this machine, the yardstick for the gradient step
(whose 3 x 256 networks are chains of 256-row products at batch 256).

  python bench/matmul_rate.py                  # float32 and bfloat16, n = 256, 512, 1024
  taskset -c 0 python bench/matmul_rate.py     # the same on one core
  python bench/matmul_rate.py --sizes 256 --rows 256 512 1024   # batch rows x 256 x 256

Each figure is a jitted loop of 20 dependent m x n times n x n products (m = n unless --rows
says; none is dropped or run in parallel with another), timed after a warm-up call; GFLOP/s
counts 2 m n^2 per product.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time

import jax
import jax.numpy as jnp
import numpy as np
import tyro

DTYPES = {"float32": jnp.float32, "bfloat16": jnp.bfloat16}


@dataclasses.dataclass
class Args:
  sizes: tuple[int, ...] = (256, 512, 1024)
  """Matrix sizes n (m x n times n x n)."""
  rows: tuple[int, ...] = ()
  """Rows m of the left factor, each with every n (a layer's batch rows); empty: m = n."""
  dtypes: tuple[str, ...] = ("float32", "bfloat16")
  """Input dtypes of the products (float32 sums either way)."""
  repeats: int = 7
  """Timed calls per figure; the median is reported."""
  json: bool = False
  """One JSON object per line instead of a table."""


def product_chain(dtype, n_products: int = 20):
  def chain(a, b):
    step = lambda _, c: (jnp.dot(c, b, preferred_element_type=jnp.float32) * 0.01).astype(dtype)
    return jax.lax.fori_loop(0, n_products, step, a)
  return jax.jit(chain), n_products


def rate(n: int, dtype_name: str, repeats: int, m: int | None = None) -> dict:
  dtype = DTYPES[dtype_name]
  m = n if m is None else m
  rng = np.random.default_rng(0)
  a = jnp.asarray(rng.standard_normal((m, n)), dtype)
  b = jnp.asarray(rng.standard_normal((n, n)), dtype)
  fn, k = product_chain(dtype)
  jax.block_until_ready(fn(a, b))
  times = []
  for _ in range(repeats):
    t0 = time.perf_counter()
    jax.block_until_ready(fn(a, b))
    times.append((time.perf_counter() - t0) / k)
  per_product = float(np.median(times))
  return {"m": m, "n": n, "dtype": dtype_name, "us_per_product": round(per_product * 1e6, 3),
          "gflops": round(2 * m * n * n / per_product / 1e9, 3),
          "device": jax.devices()[0].device_kind, "cpus": len(os.sched_getaffinity(0))}


def main(args: Args) -> list[dict]:
  unknown = set(args.dtypes) - set(DTYPES)
  if unknown:
    raise SystemExit(f"matmul_rate: unknown dtype(s) {sorted(unknown)}; choose from {list(DTYPES)}")
  if any(v < 1 for v in (*args.sizes, *args.rows)):
    raise SystemExit(f"matmul_rate: sizes and rows must be >= 1, got {args.sizes} and {args.rows}")
  ms = args.rows or (None,)
  results = [rate(n, d, args.repeats, m) for d in args.dtypes for n in args.sizes for m in ms]
  for r in results:
    print(json.dumps(r) if args.json else
          f"{r['dtype']:<9} m={r['m']:<5} n={r['n']:<5} {r['us_per_product']:>9.1f} us"
          f"  {r['gflops']:>7.1f} GFLOP/s"
          f"  ({r['device']}, {r['cpus']} cpu(s) usable)")
  return results


if __name__ == "__main__":
  main(tyro.cli(Args))
