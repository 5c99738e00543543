"""The benchmark harness: row format on a tiny config, and the PyTorch references against jaxglove.

No timings are asserted; the references must compute the same function as the jaxglove models when
given the same weights (ported JAX -> torch), forward and through one training step.
"""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

torch = pytest.importorskip("torch")

from benchmarks import common, infer, run, torch_ref, train  # noqa: E402
from jaxglove.nn import get_model  # noqa: E402

TOL = 1e-4
TINY = {
    "lstm": dict(hidden_size=8, window=6),
    "sata_lstm": dict(hidden_size=8, stiffness_hidden_size=6, window=6),
    "bt_lstm": dict(hidden_size=8, window=6),
}


def _forward(name, model, params, x):
    yj = np.asarray(jax.vmap(model.predict, (None, 0))(params, jnp.asarray(x)))
    module = torch_ref.build(name, model.config).from_jax(params).eval()
    with torch.no_grad():
        yt = torch_ref.outputs(name, module(torch.from_numpy(x))).numpy()
    return yj, yt


@pytest.mark.parametrize("name", ["lstm", "sata_lstm", "bt_lstm"])
def test_reference_matches_jaxglove_paper_size(name):
    model = get_model(name)
    params = model.init(jax.random.key(1))
    if name == "bt_lstm":  # a power other than 1 and bending that moves both ways
        params = params._replace(layers=tuple(l._replace(rho_raw=l.rho_raw + 0.7) for l in params.layers))
    x = np.random.default_rng(0).standard_normal((2, model.config.window, model.config.num_features), dtype=np.float32)
    yj, yt = _forward(name, model, params, x)
    assert yj.shape == yt.shape == (2, len(model.targets))
    np.testing.assert_allclose(yt, yj, atol=TOL, rtol=TOL, err_msg=f"{name}: torch reference != jaxglove")


@pytest.mark.parametrize("name", ["sata_lstm", "bt_lstm"])
def test_reference_train_step_matches(name):
    """One Adam(weight_decay=1e-5) step on both sides gives the same parameters, hence the same outputs."""
    model = get_model(name, **TINY[name])
    params = model.init(jax.random.key(2))
    rng = np.random.default_rng(1)
    x = rng.standard_normal((4, model.config.window, model.config.num_features), dtype=np.float32)
    y = rng.standard_normal((4, len(model.targets)), dtype=np.float32)
    module = torch_ref.build(name, model.config).from_jax(params).train()
    opt = train.optimizer()
    step = train.jax_train_step(model, opt)
    p2, _, loss_j = step(params, opt.init(params), jnp.asarray(x), jnp.asarray(y))
    loss_t = train.torch_train_step(module, model.loss_weights)(torch.from_numpy(x), torch.from_numpy(y))
    np.testing.assert_allclose(float(loss_t.detach()), float(loss_j), rtol=TOL, err_msg=f"{name}: loss")
    module.eval()
    x2 = rng.standard_normal((2, model.config.window, model.config.num_features), dtype=np.float32)
    yj = np.asarray(jax.vmap(model.predict, (None, 0))(p2, jnp.asarray(x2)))
    with torch.no_grad():
        yt = torch_ref.outputs(name, module(torch.from_numpy(x2))).numpy()
    np.testing.assert_allclose(yt, yj, atol=TOL, rtol=TOL, err_msg=f"{name}: outputs after one step")


def _check_row(r):
    assert set(common.ROW_KEYS) <= set(r), r
    assert isinstance(r["name"], str) and "/" in r["name"]
    assert r["jaxglove_s"] > 0 and r["peer_s"] > 0
    assert r["ratio"] == pytest.approx(r["peer_s"] / r["jaxglove_s"])
    assert r["device"].startswith(("cpu:", "gpu:", "cuda:"))
    json.dumps(r)


def test_quick_rows_tiny(monkeypatch):
    def once(a, b, **kw):  # the row format is under test, not the timing: one call each
        return common.paired_median(a, b, repeats=1, warmup=1, min_time=0.0)

    monkeypatch.setattr(train, "paired_median", once)
    monkeypatch.setattr(infer, "paired_median", once)
    monkeypatch.setenv("JAXGLOVE_BENCH_EPOCH_STEPS", "2")
    monkeypatch.setattr(train, "SYNTH_TRIALS", 10)
    monkeypatch.setattr(train, "SYNTH_SAMPLES", 30)
    model = get_model("lstm", **TINY["lstm"])
    rows = [
        train.bench_step(model, quick=True, batch=4),
        train.bench_epoch(model, quick=True),
        infer.bench_infer(model, 2, True),
    ]
    assert [r["name"] for r in rows] == ["train_step/lstm", "epoch/lstm", "infer_b2/lstm"]
    for r in rows:
        _check_row(r)
    assert "extrapolated" in rows[1]["note"]
    assert "| train_step/lstm |" in common.markdown_table(rows)


def test_missing_suite_is_skipped(capsys):
    assert run.run_suites(["sysid_does_not_exist"], quick=True) == []
    assert "skipped" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["sata_lstm"])  # sata_b runs the same recurrence as lstm_regressor_b
def test_custom_vjp_variant_gradients(name):
    """The benchmark-local time-major LSTM with a hand-written VJP has autodiff's gradients."""
    model = get_model(name, **TINY[name])
    params = model.init(jax.random.key(3))
    rng = np.random.default_rng(2)
    x = jnp.asarray(rng.standard_normal((3, model.config.window, model.config.num_features), dtype=np.float32))
    y = jnp.asarray(rng.standard_normal((3, len(model.targets)), dtype=np.float32))
    fast = {"lstm": train.lstm_regressor_b, "sata_lstm": train.sata_b}[name]
    rec = train.make_recurrence(2)
    g_ref = jax.grad(lambda p: jnp.sum((jax.vmap(model.predict, (None, 0))(p, x) - y) ** 2))(params)
    g_new = jax.grad(lambda p: jnp.sum((fast(p, x, rec) - y) ** 2))(params)
    for path, a, b in zip(jax.tree_util.tree_leaves_with_path(g_ref), jax.tree.leaves(g_ref), jax.tree.leaves(g_new)):
        np.testing.assert_allclose(b, a, atol=TOL, rtol=TOL, err_msg=f"{name}: d/d{jax.tree_util.keystr(path[0])}")
