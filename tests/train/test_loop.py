import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxglove.nn import get_model
from jaxglove.train import loop
from jaxglove.train.synthetic import synthetic_dataset


def _torch_style_adam(params, grads_seq, lr, wd, b1=0.9, b2=0.999, eps=1e-8):
    """torch.optim.Adam(weight_decay=wd) written out by hand (L2 added to the gradient)."""
    p = params.astype(np.float64).copy()
    m = np.zeros_like(p)
    v = np.zeros_like(p)
    for t, g in enumerate(grads_seq, start=1):
        g = g + wd * p
        m = b1 * m + (1 - b1) * g
        v = b2 * v + (1 - b2) * g * g
        mh = m / (1 - b1**t)
        vh = v / (1 - b2**t)
        p = p - lr * mh / (np.sqrt(vh) + eps)
    return p


def test_adam_l2_chain_matches_pytorch_adam():
    rng = np.random.default_rng(0)
    p0 = rng.normal(size=(5,)).astype(np.float32)
    grads = [rng.normal(size=(5,)).astype(np.float32) for _ in range(4)]
    lr, wd = 1e-2, 0.5  # a large decay so that the L2 term matters
    tx = loop.optimizer(lr, wd)
    p = jnp.asarray(p0)
    state = tx.init(p)
    for g in grads:
        upd, state = tx.update(jnp.asarray(g), state, p)
        p = p + upd
    want = _torch_style_adam(p0, grads, lr, wd)
    np.testing.assert_allclose(np.asarray(p), want, rtol=1e-5, atol=1e-6)
    # AdamW (decoupled decay) would differ: the test can tell the two apart
    import optax

    pw = jnp.asarray(p0)
    sw = optax.adamw(lr, weight_decay=wd).init(pw)
    for g in grads:
        upd, sw = optax.adamw(lr, weight_decay=wd).update(jnp.asarray(g), sw, pw)
        pw = pw + upd
    assert np.max(np.abs(np.asarray(pw) - want)) > 1e-4


def test_epoch_is_one_jitted_scan_and_loss_decreases(tiny_ds):
    model = get_model("lstm", hidden_size=8, window=8, num_features=7)
    tx = loop.optimizer(1e-2, 1e-5)
    fn = loop.make_epoch_fn(model, tx, 16, 8, 0.0, (1.0,))
    x = jnp.asarray(tiny_ds.x)
    y = jnp.asarray(tiny_ds.y[:, :1])
    ends = jnp.asarray(np.arange(7, 200, 3), jnp.int32)  # 65 windows -> 5 steps, last one padded
    params = model.init(jax.random.key(0))
    state = tx.init(params)
    jaxpr = jax.make_jaxpr(fn)(params, state, jax.random.key(1), x, y, ends)
    inner = jaxpr.eqns[0].params["jaxpr"].jaxpr  # the pjit of the jitted epoch
    scans = [e for e in inner.eqns if e.primitive.name == "scan"]
    assert len(scans) == 1 and scans[0].params["length"] == 5
    losses = []
    for epoch in range(4):
        params, state, loss = fn(params, state, loop.epoch_key(0, epoch), x, y, ends)
        losses.append(float(loss))
    if hasattr(fn, "_cache_size"):  # private jax API; present in jax 0.4-0.10
        assert fn._cache_size() == 1  # one compilation for all epochs
    assert losses[-1] < losses[0]
    assert int(state[1].count) == 4 * 5  # every epoch took ceil(65 / 16) optimizer steps


def test_batch_larger_than_the_epoch_is_padded_and_masked(tiny_ds):
    """Three windows, batch 8: one step whose loss is the mean over the three real windows only."""
    model = get_model("lstm", hidden_size=4, window=8, num_features=7)
    tx = loop.optimizer(1e-2, 0.0)
    fn = loop.make_epoch_fn(model, tx, 8, 8, 0.0, (1.0,))
    x, y = jnp.asarray(tiny_ds.x), jnp.asarray(tiny_ds.y[:, :1])
    ends = jnp.asarray([7, 20, 33], jnp.int32)
    params = model.init(jax.random.key(0))
    pred = jax.vmap(model.predict, in_axes=(None, 0))(
        params, jax.vmap(lambda e: jax.lax.dynamic_slice(x, (e - 7, 0), (8, 7)))(ends)
    )
    want = float(jnp.mean((pred - y[ends]) ** 2))
    _, state, loss = fn(params, tx.init(params), jax.random.key(1), x, y, ends)
    assert int(state[1].count) == 1
    np.testing.assert_allclose(float(loss), want, rtol=1e-5)


def test_masked_last_batch_uses_every_window_once():
    idx, mask = loop.pad_batches(np.arange(10, 17), 3)
    assert idx.shape == (3, 3) and mask.sum() == 7
    assert sorted(idx.ravel()[mask.ravel() > 0].tolist()) == list(range(10, 17))


def test_train_reports_history_and_best(tiny_run, tiny_cfg):
    run_dir, res = tiny_run
    TINY = tiny_cfg[1]
    hist = [h["train_loss"] for h in res.history]
    assert len(hist) == TINY["epochs"] and hist[-1] < hist[0]
    assert res.best_epoch == int(np.argmin([h["val_loss"] for h in res.history]))
    lines = (run_dir / "metrics.jsonl").read_text().splitlines()
    assert len(lines) == TINY["epochs"]
    assert (run_dir / "config.toml").read_text().startswith('protocol = "sata"')


def test_sata_joint_loss_weights_both_heads():
    pred = jnp.array([[1.0, 2.0], [0.0, 0.0]])
    y = jnp.array([[0.0, 0.0], [1.0, 1.0]])
    per = loop.weighted_sq_error(pred, y, jnp.array([1.0, 1.0]))
    np.testing.assert_allclose(np.asarray(per), [5.0, 2.0])  # eq. (3): force and stiffness terms summed


def test_noise_and_missing_channels_are_checked(tiny_ds, tiny_cfg):
    TINY_LSTM, TINY = tiny_cfg
    with pytest.raises(Exception, match="input channel 'nope'"):
        loop.train(tiny_ds, model=TINY_LSTM, inputs=["nope"], **TINY)
    with pytest.raises(Exception, match="expects 7 input channels"):
        loop.train(tiny_ds, model=TINY_LSTM, inputs=["x0", "x1"], **TINY)
    with pytest.raises(Exception, match="protocol 'bt'"):
        loop.train(tiny_ds, model=TINY_LSTM, protocol="bt", **TINY)


def test_val_weights_pick_the_checkpoint_on_the_force_term(tiny_cfg):
    TINY_LSTM, TINY = tiny_cfg
    ds = synthetic_dataset(n_objects=3, trials_per_object=6, test_per_object=2, length=60, with_stiffness=True)
    model = {**TINY_LSTM, "targets": ["force", "stiffness"]}
    res = loop.train(ds, model=model, val_weights=(1.0, 0.0), **TINY)
    assert res.config.val_weights == (1.0, 0.0)
    # the logged validation loss is the force term alone, recomputed independently from the final params
    p = loop.prepare(res.config, ds)
    vb, vm = (jnp.asarray(a) for a in loop.pad_batches(p.val_ends, 1024))
    xn, yn = jnp.asarray(p.normalizer.x(p.x)), jnp.asarray(p.normalizer.y(p.y))
    force_only, _ = loop.make_eval_fn(res.model, 8, (1.0, 0.0))
    joint, _ = loop.make_eval_fn(res.model, 8, (1.0, 1.0))
    last = res.history[-1]["val_loss"]
    np.testing.assert_allclose(last, float(force_only(res.params, xn, yn, vb, vm)), rtol=1e-5)
    assert abs(last - float(joint(res.params, xn, yn, vb, vm))) > 1e-3
    assert res.best_epoch == int(np.argmin([h["val_loss"] for h in res.history]))
    for bad in ((1.0,), (0.0, 0.0), (1.0, -1.0)):
        with pytest.raises(Exception, match="val_weights"):
            loop.train(ds, model=model, val_weights=bad, **TINY)
