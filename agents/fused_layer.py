"""One hidden layer of the actor or the critic, relu(norm(x @ w + b)), as one Pallas kernel
forward and one backward.

XLA runs such a layer as a matrix product plus separate elementwise and row-reduction kernels
(bias, layer norm statistics, normalisation, ReLU; their backward), each reading and writing
the batch's whole activation. Here a block of rows keeps its product, its statistics and its
ReLU on the chip: the forward pass writes the output and the pre-activation, the backward pass
reads them once and writes the pre-activation gradient and the input gradient. The weight
gradient x^T dh stays one XLA product, and the column sums of the bias and scale gradients are
summed from one row per block.

On a CPU the kernels run in Pallas' interpreter (slow; for tests only).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jax.experimental import pallas as pl

NORM_EPS = 1e-6  # flax.linen.LayerNorm's epsilon
K_CHUNK = 32  # rows of the weight matrix per product step: bounds the on-chip weight tile


def block_rows(width: int) -> int:
  """Rows per kernel instance: the backward pass's five [rows, width] float32 tiles (dy, h,
  x_hat, dz, dh) fit the registers of four warps with little spilling."""
  return max(16, min(64, 8192 // width))


def compiles_here() -> bool:
  """Whether the kernels compile on the default backend (GPUs); elsewhere Pallas interprets
  them, which serves tests, not training."""
  return jax.default_backend() == "gpu"


def _call_options(name: str) -> dict:
  """pallas_call's keywords: interpreted off GPUs, else Triton with four warps."""
  if not compiles_here():
    return {"interpret": True, "name": name}
  from jax.experimental.pallas import triton as pltriton
  return {"name": name, "compiler_params": pltriton.CompilerParams(num_warps=4, num_stages=2)}


def _normalise(h, scale, shift):
  """(x_hat, 1/std, z = x_hat * scale + shift) of each row of h, in float32."""
  mean = jnp.mean(h, axis=1, keepdims=True)
  centred = h - mean
  rstd = jax.lax.rsqrt(jnp.mean(centred * centred, axis=1, keepdims=True) + NORM_EPS)
  x_hat = centred * rstd
  return x_hat, rstd, x_hat * scale + shift


def _forward_kernel(x_ref, w_ref, b_ref, scale_ref, shift_ref, y_ref, h_ref, *, layer_norm,
                    n_chunks, dtype):
  def chunk(c, acc):
    k0 = pl.multiple_of(c * K_CHUNK, K_CHUNK)
    xa = x_ref[:, pl.ds(k0, K_CHUNK)].astype(dtype)
    wa = w_ref[pl.ds(k0, K_CHUNK), :].astype(dtype)
    return acc + jnp.dot(xa, wa, preferred_element_type=jnp.float32)
  acc = jnp.zeros(y_ref.shape, jnp.float32)
  h = jax.lax.fori_loop(0, n_chunks, chunk, acc) + b_ref[...]
  z = _normalise(h, scale_ref[...], shift_ref[...])[2] if layer_norm else h
  y_ref[...] = jnp.maximum(z, 0.0)
  h_ref[...] = h


def _backward_kernel(dy_ref, h_ref, w_ref, scale_ref, shift_ref, dh_ref, dx_ref, db_ref,
                     dscale_ref, dshift_ref, *, layer_norm, n_chunks, dtype):
  h = h_ref[...]
  dy = dy_ref[...]
  if layer_norm:
    scale = scale_ref[...]
    x_hat, rstd, z = _normalise(h, scale, shift_ref[...])
    dz = jnp.where(z > 0, dy, 0.0)
    dscale_ref[...] = jnp.sum(dz * x_hat, axis=0, keepdims=True)
    dshift_ref[...] = jnp.sum(dz, axis=0, keepdims=True)
    dx_hat = dz * scale
    dh = rstd * (dx_hat - jnp.mean(dx_hat, axis=1, keepdims=True)
                 - x_hat * jnp.mean(dx_hat * x_hat, axis=1, keepdims=True))
  else:
    dh = jnp.where(h > 0, dy, 0.0)
    dscale_ref[...] = jnp.zeros(dscale_ref.shape, jnp.float32)
    dshift_ref[...] = jnp.zeros(dshift_ref.shape, jnp.float32)
  dh_ref[...] = dh
  db_ref[...] = jnp.sum(dh, axis=0, keepdims=True)
  dh_c = dh.astype(dtype)

  def chunk(c, carry):
    k0 = pl.multiple_of(c * K_CHUNK, K_CHUNK)
    wa = w_ref[pl.ds(k0, K_CHUNK), :].astype(dtype)  # [K_CHUNK, width]
    dx_ref[:, pl.ds(k0, K_CHUNK)] = jax.lax.dot_general(
        dh_c, wa, (((1,), (1,)), ((), ())), preferred_element_type=jnp.float32)
    return carry
  jax.lax.fori_loop(0, n_chunks, chunk, 0)


def _specs(rows, width):
  """Block specs: row blocks of the activations, the whole of the weights and vectors."""
  row = lambda cols: pl.BlockSpec((rows, cols), lambda i: (i, 0))
  whole = lambda shape: pl.BlockSpec(shape, lambda i: (0, 0))
  part = pl.BlockSpec((1, width), lambda i: (i, 0))
  return row, whole, part


def _forward(x, w, b, scale, shift, layer_norm, dtype):
  n, k = x.shape
  width = w.shape[1]
  rows = block_rows(width)
  row, whole, _ = _specs(rows, width)
  kernel = functools.partial(_forward_kernel, layer_norm=layer_norm, n_chunks=k // K_CHUNK,
                             dtype=dtype)
  out = jax.ShapeDtypeStruct((n, width), jnp.float32)
  return pl.pallas_call(
      kernel, out_shape=(out, out), grid=(n // rows,),
      in_specs=[row(k), whole((k, width)), whole((1, width)), whole((1, width)),
                whole((1, width))],
      out_specs=(row(width), row(width)),
      **_call_options("dense_norm_relu_fwd"))(x, w, b[None], scale[None], shift[None])


def _backward(dy, h, w, scale, shift, layer_norm, dtype):
  n, width = h.shape
  k = w.shape[0]
  rows = block_rows(width)
  blocks = n // rows
  row, whole, part = _specs(rows, width)
  kernel = functools.partial(_backward_kernel, layer_norm=layer_norm, n_chunks=k // K_CHUNK,
                             dtype=dtype)
  sums = jax.ShapeDtypeStruct((blocks, width), jnp.float32)
  return pl.pallas_call(
      kernel,
      out_shape=(jax.ShapeDtypeStruct((n, width), jnp.float32),
                 jax.ShapeDtypeStruct((n, k), jnp.float32), sums, sums, sums),
      grid=(blocks,),
      in_specs=[row(width), row(width), whole((k, width)), whole((1, width)),
                whole((1, width))],
      out_specs=(row(width), row(k), part, part, part),
      **_call_options("dense_norm_relu_bwd"))(dy, h, w, scale[None], shift[None])


@functools.partial(jax.custom_vjp, nondiff_argnums=(5, 6))
def _aligned_layer(x, w, b, scale, shift, layer_norm, dtype):
  return _forward(x, w, b, scale, shift, layer_norm, dtype)[0]


def _aligned_fwd(x, w, b, scale, shift, layer_norm, dtype):
  y, h = _forward(x, w, b, scale, shift, layer_norm, dtype)
  return y, (x, w, h, scale, shift)


def _aligned_bwd(layer_norm, dtype, res, dy):
  x, w, h, scale, shift = res
  dh, dx, db, dscale, dshift = _backward(dy, h, w, scale, shift, layer_norm, dtype)
  dw = jnp.dot(x.T.astype(dtype), dh.astype(dtype), preferred_element_type=jnp.float32)
  return dx, dw, db.sum(0), dscale.sum(0), dshift.sum(0)


_aligned_layer.defvjp(_aligned_fwd, _aligned_bwd)


def dense_norm_relu(x, w, b, scale=None, shift=None, *, matmul_dtype=None):
  """relu(layer_norm(x @ w + b) * scale + shift), or relu(x @ w + b) when scale is None.

  x: [..., k]; w: [k, width]; b, scale, shift: [width]. matmul_dtype: None (float32) or
  bfloat16 for the products' inputs; statistics, sums and outputs are float32.
  """
  if x.shape[-1] != w.shape[0] or b.shape != (w.shape[1],):
    raise ValueError(f"dense_norm_relu: x {x.shape}, w {w.shape} and b {b.shape} do not fit")
  layer_norm = scale is not None
  width = w.shape[1]
  if not layer_norm:
    scale = jnp.ones((width,), jnp.float32)
    shift = jnp.zeros((width,), jnp.float32)
  lead = x.shape[:-1]
  x2 = x.reshape(-1, x.shape[-1]).astype(jnp.float32)
  n, k = x2.shape
  rows = block_rows(width)
  pad_n, pad_k = -n % rows, -k % K_CHUNK  # the kernels work on whole blocks
  x2 = jnp.pad(x2, ((0, pad_n), (0, pad_k)))
  wp = jnp.pad(w.astype(jnp.float32), ((0, pad_k), (0, 0)))
  dtype = jnp.float32 if matmul_dtype is None else matmul_dtype
  y = _aligned_layer(x2, wp, b.astype(jnp.float32), scale.astype(jnp.float32),
                     shift.astype(jnp.float32), layer_norm, dtype)
  return y[:n].reshape(*lead, width)
