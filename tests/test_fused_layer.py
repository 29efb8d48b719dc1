"""The Pallas hidden layer (agents/fused_layer.py) against XLA's form of the same function;
on a CPU its kernels run in Pallas' interpreter, so these check the kernels' arithmetic, not
their speed (bench/update_profile.py --hidden-kernel pallas times them on a GPU)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from agents.config import AgentConfig
from agents.fused_layer import NORM_EPS, dense_norm_relu
from agents.networks import Actor, Critic


def reference(x, w, b, scale=None, shift=None):
  h = x @ w + b
  if scale is not None:
    mean = h.mean(-1, keepdims=True)
    h = (h - mean) / jnp.sqrt(((h - mean) ** 2).mean(-1, keepdims=True) + NORM_EPS) * scale + shift
  return jax.nn.relu(h)


def layer_inputs(n=(3, 13), k=45, width=64):
  keys = jax.random.split(jax.random.PRNGKey(0), 6)
  return (jax.random.normal(keys[0], (*n, k)), jax.random.normal(keys[1], (k, width)) / 6,
          0.3 * jax.random.normal(keys[2], (width,)),
          1 + 0.2 * jax.random.normal(keys[3], (width,)),
          0.2 * jax.random.normal(keys[4], (width,)),
          jax.random.normal(keys[5], (*n, width)))


@pytest.mark.parametrize("layer_norm", [False, True])
def test_layer_matches_xla_values_and_every_gradient(layer_norm):
  # 39 rows and 45 inputs: neither a whole number of row blocks nor of weight chunks
  x, w, b, scale, shift, cot = layer_inputs()
  args = (x, w, b, scale, shift) if layer_norm else (x, w, b)
  out = dense_norm_relu(*args)
  want = reference(*args)
  assert out.shape == want.shape == (3, 13, 64)
  assert 0.2 < float((want > 0).mean()) < 0.8  # the ReLU masks a real share of the units
  np.testing.assert_allclose(out, want, rtol=1e-5, atol=1e-5)
  argnums = tuple(range(len(args)))
  got = jax.grad(lambda *a: jnp.sum(dense_norm_relu(*a) * cot), argnums)(*args)
  ref = jax.grad(lambda *a: jnp.sum(reference(*a) * cot), argnums)(*args)
  for name, g, r in zip(("x", "w", "b", "scale", "shift"), got, ref):
    assert float(jnp.abs(r).max()) > 0, name
    np.testing.assert_allclose(g, r, rtol=1e-4, atol=1e-5, err_msg=name)


def test_layer_refuses_shapes_that_do_not_fit():
  x, w, b, *_ = layer_inputs()
  with pytest.raises(ValueError, match="do not fit"):
    dense_norm_relu(x[..., :40], w, b)
  with pytest.raises(ValueError, match="do not fit"):
    dense_norm_relu(x, w, b[:10])


@pytest.mark.parametrize("net", ["critic", "actor"])
def test_networks_hold_the_same_weights_and_function_in_both_forms(net):
  o, g, u = (jax.random.normal(jax.random.PRNGKey(i), (40, n)) for i, n in enumerate((10, 3, 4)))
  if net == "critic":
    make, args = (lambda kern: Critic((32, 64), 1.0, True, "float32", kern)), (o, g, u)
  else:
    make, args = (lambda kern: Actor(4, (32, 64), 1.0, "float32", kern)), (o, g)
  params = make("xla").init(jax.random.PRNGKey(5), *args)
  fused_params = make("pallas").init(jax.random.PRNGKey(5), *args)
  assert jax.tree.structure(fused_params) == jax.tree.structure(params)
  for a, b in zip(jax.tree.leaves(fused_params), jax.tree.leaves(params)):
    np.testing.assert_array_equal(a, b)  # the same names draw the same initial weights
  np.testing.assert_allclose(make("pallas").apply(params, *args), make("xla").apply(params, *args),
                             rtol=1e-5, atol=1e-5)
  loss = lambda kern: lambda p, *a: jnp.sum(make(kern).apply(p, *a) ** 2)
  for gp, gx in zip(jax.tree.leaves(jax.grad(loss("pallas"), (0, 1))(params, *args)),
                    jax.tree.leaves(jax.grad(loss("xla"), (0, 1))(params, *args))):
    np.testing.assert_allclose(gp, gx, rtol=1e-4, atol=1e-5)


def test_bfloat16_products_stay_near_float32():
  x, w, b, scale, shift, _ = layer_inputs()
  full = dense_norm_relu(x, w, b, scale, shift)
  half = dense_norm_relu(x, w, b, scale, shift, matmul_dtype=jnp.bfloat16)
  assert half.dtype == jnp.float32
  err = float(jnp.abs(half - full).max())
  assert 0 < err < 0.05 * float(jnp.abs(full).max())  # rounded inputs, the same function


def test_config_refuses_an_unknown_kernel_and_the_agent_keeps_xla_off_gpus():
  with pytest.raises(ValueError, match="unknown hidden_kernel 'cuda'"):
    AgentConfig(hidden_kernel="cuda")
  import mjx_envs
  from agents.training import DDPGHER
  agent = DDPGHER(mjx_envs.make("wall", backend="native"),
                  AgentConfig(num_envs=2, hidden=(16,), hidden_kernel="pallas", buffer_size=100,
                              batch_size=8))
  expected = "pallas" if jax.default_backend() == "gpu" else "xla"
  assert agent.actor.hidden_kernel == agent.critic.hidden_kernel == expected


def test_layer_under_vmap_over_stacked_weights():
  # the fused update and twin critics vmap the networks over weights stacked on a leading axis
  x, w, b, scale, shift, cot = layer_inputs(n=(21,), k=20, width=32)
  xs, ws = jnp.stack([x, -x]), jnp.stack([w, 2 * w])
  bs, ss, ts = jnp.stack([b, -b]), jnp.stack([scale, scale[::-1]]), jnp.stack([shift, -shift])
  got = jax.vmap(dense_norm_relu)(xs, ws, bs, ss, ts)
  np.testing.assert_allclose(got, jax.vmap(reference)(xs, ws, bs, ss, ts), rtol=1e-5, atol=1e-5)
  loss = lambda f: lambda *a: jnp.sum(jax.vmap(f)(*a) * cot)
  for g, r in zip(jax.grad(loss(dense_norm_relu), (0, 1, 2, 3, 4))(xs, ws, bs, ss, ts),
                  jax.grad(loss(reference), (0, 1, 2, 3, 4))(xs, ws, bs, ss, ts)):
    np.testing.assert_allclose(g, r, rtol=1e-4, atol=1e-5)


def test_layer_bench_compares_both_forms_and_the_tiling_sweep_wants_a_gpu(monkeypatch):
  from pathlib import Path
  bench_dir = str(Path(__file__).resolve().parents[1] / "bench")
  monkeypatch.syspath_prepend(bench_dir)
  import fused_layer as bench
  row = bench.compare(48, 32, 32, True, None, steps=1, seconds=0.0)
  assert row["out_rel_diff"] < 1e-5 and row["grad_rel_diff"] < 1e-4
  assert row["pallas_us_per_pass"] > 0 and row["xla_us_per_pass"] > 0
  import fused_layer_tiling
  if jax.default_backend() != "gpu":
    with pytest.raises(SystemExit, match="needs a GPU"):
      fused_layer_tiling.main(fused_layer_tiling.Args())
