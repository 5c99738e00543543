"""Train suite: one training step (B = 32, T = 40) and one epoch of the SATA protocol's size.

jaxglove: forward + backward + Adam (``optax.chain(add_decayed_weights(1e-5), scale_by_adam(),
scale(-1e-3))``, PyTorch's ``Adam(weight_decay=1e-5)``), jitted with donated buffers; the epoch is
one jitted ``lax.scan`` over the steps with the windows gathered inside (`jaxglove.data.gather`) and
the shuffle inside the jit. Peer: the `benchmarks.torch_ref` module of the same architecture,
``torch.optim.Adam(lr=1e-3, weight_decay=1e-5)``, a Python loop over batches gathered on the
device from the concatenated trials.

Rows ``train_step/<model>`` and ``epoch/<model>``. With ``quick`` the epoch rows time a fraction
of the epoch (``QUICK_EPOCH_STEPS`` steps, both sides) and extrapolate to the full epoch; the
row's ``note`` says so.
"""

from __future__ import annotations

import os
import sys
import time
import traceback
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax

from benchmarks.common import paired_median, device_name, jax_sync, median_time, row, torch_device, torch_sync

MODELS = ("lstm", "sata_lstm", "bt_lstm")
BATCH = 32
WINDOW = 40
LR = 1e-3
WEIGHT_DECAY = 1e-5
# The SATA protocol's size when jaxglove.data.protocols.sata is not available: about 700 trials of
# about 500 samples, windows at stride 1, 80 % of the trials for training.
SYNTH_TRIALS = 700
SYNTH_SAMPLES = 500
TRAIN_FRACTION = 0.8
QUICK_EPOCH_STEPS = 64


# ------------------------------------------------------------------------------------------- jaxglove


def optimizer() -> optax.GradientTransformation:
    """PyTorch's ``Adam(lr=1e-3, weight_decay=1e-5)`` (L2 added to the gradient before Adam)."""
    return optax.chain(optax.add_decayed_weights(WEIGHT_DECAY), optax.scale_by_adam(), optax.scale(-LR))


def loss_fn(model: Any) -> Callable:
    """``loss(params, x [B, T, F], y [B, Y]) = mean_b sum_j w_j (pred_j - y_j)^2`` (the Model contract)."""
    w = jnp.asarray(model.loss_weights, jnp.float32)
    predict = jax.vmap(model.predict, (None, 0))

    def loss(params, x, y):
        return jnp.mean(jnp.sum(w * (predict(params, x) - y) ** 2, -1))

    return loss


def jax_train_step(model: Any, opt: optax.GradientTransformation | None = None) -> Callable:
    """Jitted ``step(params, opt_state, x, y) -> (params, opt_state, loss)``, params and state donated."""
    opt = optimizer() if opt is None else opt
    loss = loss_fn(model)

    def step(params, opt_state, x, y):
        value, grads = jax.value_and_grad(loss)(params, x, y)
        updates, opt_state = opt.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), opt_state, value

    return jax.jit(step, donate_argnums=(0, 1))


def jax_epoch(model: Any, steps: int, batch: int = BATCH, opt: optax.GradientTransformation | None = None) -> Callable:
    """Jitted ``epoch(params, opt_state, X [N, F], Y [N, Y], ends [W], key) -> (params, opt_state, loss)``.

    One ``lax.scan`` over ``steps`` minibatches of a shuffle of ``ends`` (drawn inside the jit); each
    step gathers its windows from the concatenated trials, so nothing leaves the device.
    """
    from jaxglove.data.windows import gather

    opt = optimizer() if opt is None else opt
    loss = loss_fn(model)
    window = model.config.window

    def epoch(params, opt_state, X, Y, ends, key):
        perm = jax.random.permutation(key, ends.shape[0])[: steps * batch]
        batches = ends[perm].reshape(steps, batch)

        def body(carry, e):
            p, s = carry
            value, grads = jax.value_and_grad(loss)(p, gather(X, e, window), Y[e])
            updates, s = opt.update(grads, s, p)
            return (optax.apply_updates(p, updates), s), value

        (params, opt_state), losses = jax.lax.scan(body, (params, opt_state), batches)
        return params, opt_state, jnp.mean(losses)

    return jax.jit(epoch, donate_argnums=(0, 1))


# ---------------------------------------------------------------------------------------------- torch


def torch_train_step(module: Any, loss_weights: tuple[float, ...]) -> Callable:
    """``step(x, y) -> loss``: zero_grad, forward, weighted MSE, backward, ``Adam.step``."""
    import torch

    from benchmarks.torch_ref import outputs

    opt = torch.optim.Adam(module.parameters(), lr=LR, weight_decay=WEIGHT_DECAY)
    dev = next(module.parameters()).device
    w = torch.tensor(loss_weights, dtype=torch.float32, device=dev)

    def step(x, y):
        opt.zero_grad(set_to_none=True)
        loss = ((outputs("", module(x)) - y) ** 2 * w).sum(-1).mean()
        loss.backward()
        opt.step()
        return loss

    return step


def torch_epoch(step: Callable, X: Any, Y: Any, ends: Any, steps: int, window: int, batch: int = BATCH) -> Callable:
    """``epoch() -> loss``: the PyTorch loop over ``steps`` shuffled minibatches gathered on the device."""
    import torch

    offs = torch.arange(-window + 1, 1, device=X.device)

    def epoch():
        perm = torch.randperm(ends.shape[0], device=X.device)
        loss = None
        for k in range(steps):
            e = ends[perm[k * batch : (k + 1) * batch]]
            loss = step(X[e[:, None] + offs], Y[e])
        return loss

    return epoch


# ----------------------------------------------------------------------------------------------- data


def epoch_data(model: Any, seed: int = 0, synthetic: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """Concatenated trials ``X [N, F]``, targets ``Y [N, Y]`` and training window ends of an epoch.

    From the simulated protocol when ``jaxglove.data.protocols`` exists (``sata`` for ``lstm`` and
    ``sata_lstm``, ``bt`` for ``bt_lstm``; the benchmark only needs its size), else synthetic arrays
    of the SATA protocol's size (`SYNTH_TRIALS` x `SYNTH_SAMPLES`).

    Returns:
      ``(X, Y, ends, source)``, ``source`` naming where the size came from.
    """
    from jaxglove.data.windows import window_ends

    f, y_dim, window = model.config.num_features, len(model.targets), model.config.window
    offsets, source = None, None
    if not synthetic and os.environ.get("JAXGLOVE_BENCH_SYNTHETIC") != "1":
        try:
            import importlib

            proto = "bt" if model.name == "bt_lstm" else "sata"
            mod = importlib.import_module(f"jaxglove.data.protocols.{proto}")
            print(f"[train] simulating protocols.{proto} for the epoch size", file=sys.stderr)
            ds = mod.simulate(seed=seed)
            offsets = np.asarray(ds.offsets)
            source = f"size of protocols.{proto}.simulate(): {len(offsets) - 1} trials, {offsets[-1]} samples"
        except Exception as e:  # noqa: BLE001 - any failure falls back to the documented synthetic size
            print(f"[train] protocol data unavailable ({type(e).__name__}: {e}); synthetic arrays", file=sys.stderr)
    if offsets is None:
        offsets = np.arange(SYNTH_TRIALS + 1, dtype=np.int64) * SYNTH_SAMPLES
        source = f"synthetic {SYNTH_TRIALS} trials x {SYNTH_SAMPLES} samples"
    n = int(offsets[-1])
    rng = np.random.default_rng(seed)
    X = rng.standard_normal((n, f), dtype=np.float32)
    Y = rng.standard_normal((n, y_dim), dtype=np.float32)
    n_trials = len(offsets) - 1
    train_ids = rng.permutation(n_trials)[: int(round(TRAIN_FRACTION * n_trials))]
    ends = window_ends(offsets, np.sort(train_ids), window)
    return X, Y, ends, source


# ---------------------------------------------------------------------------------------------- suite


def _models(names: tuple[str, ...]) -> list[Any]:
    from jaxglove.nn import get_model

    out = []
    for name in names:
        try:
            out.append(get_model(name))
        except Exception as e:  # noqa: BLE001 - a model not written yet is skipped, not a crash
            print(f"[train] skipping {name}: {type(e).__name__}: {e}", file=sys.stderr)
    return out


def bench_step(model: Any, quick: bool, batch: int = BATCH, seed: int = 0) -> dict:
    """The ``train_step/<model>`` row."""
    import torch

    from benchmarks import torch_ref

    dev = torch_device()
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((batch, model.config.window, model.config.num_features), dtype=np.float32)
    y = rng.standard_normal((batch, len(model.targets)), dtype=np.float32)
    params = model.init(jax.random.key(seed))
    module = torch_ref.build(model.name, model.config).from_jax(params).to(dev).train()

    opt = optimizer()
    state = {"p": params, "s": opt.init(params)}
    step = jax_train_step(model, opt)
    xj, yj = jnp.asarray(x), jnp.asarray(y)

    def jfn():
        state["p"], state["s"], loss = step(state["p"], state["s"], xj, yj)
        return loss

    tstep = torch_train_step(module, model.loss_weights)
    xt, yt = torch.from_numpy(x).to(dev), torch.from_numpy(y).to(dev)
    repeats, min_time = (5, 0.2) if quick else (11, 0.5)
    j_s, t_s = paired_median(
        (jfn, jax_sync), (lambda: tstep(xt, yt), lambda _: torch_sync(dev)), repeats=repeats, warmup=3, min_time=min_time
    )
    return row(f"train_step/{model.name}", j_s, "torch eager", t_s, note=f"B={batch}, T={model.config.window}")


def _library_epoch(model: Any, opt: optax.GradientTransformation) -> Callable | None:
    """``jaxglove.train.loop.make_epoch_fn`` as ``epoch(params, opt_state, X, Y, ends, key)``, if it exists."""
    try:
        from jaxglove.train.loop import make_epoch_fn
    except ImportError:
        return None
    fn = make_epoch_fn(model, opt, BATCH, model.config.window, 0.0, model.loss_weights)

    def epoch(params, opt_state, X, Y, ends, key):
        return fn(params, opt_state, key, X, Y, ends)

    epoch.lower = lambda p, s, X, Y, e, k: fn.lower(p, s, k, X, Y, e)  # type: ignore[attr-defined]
    epoch.reorder = lambda c: (lambda p, s, X, Y, e, k: c(p, s, k, X, Y, e))  # type: ignore[attr-defined]
    return epoch


def bench_epoch(model: Any, quick: bool, seed: int = 0) -> dict:
    """The ``epoch/<model>`` row (quick: `QUICK_EPOCH_STEPS` steps extrapolated to the full epoch).

    jaxglove: the training engineer's ``jaxglove.train.loop.make_epoch_fn`` when it exists (one
    jitted scan over all windows, the last minibatch padded and masked), else `jax_epoch`. Both
    sides run ``ceil(W / B)`` steps, the last one partial on the PyTorch side.
    """
    import torch

    from benchmarks import torch_ref

    dev = torch_device()
    X, Y, ends, source = epoch_data(model, seed, synthetic=quick)
    full_steps = -(-len(ends) // BATCH)
    steps = min(QUICK_EPOCH_STEPS, full_steps) if quick else full_steps
    if os.environ.get("JAXGLOVE_BENCH_EPOCH_STEPS"):
        steps = min(int(os.environ["JAXGLOVE_BENCH_EPOCH_STEPS"]), full_steps)
    scale = full_steps / steps
    # A partial epoch is a random subset of the windows of the size of `steps` minibatches.
    sub = ends if steps == full_steps else np.random.default_rng(seed).permutation(ends)[: steps * BATCH]

    params = model.init(jax.random.key(seed))
    module = torch_ref.build(model.name, model.config).from_jax(params).to(dev).train()
    opt = optimizer()
    Xj, Yj, ej = jnp.asarray(X), jnp.asarray(Y), jnp.asarray(sub)
    epoch = _library_epoch(model, opt)
    which = "jaxglove.train.loop.make_epoch_fn"
    if epoch is None:
        epoch, which = jax_epoch(model, steps, BATCH, opt), "benchmarks.train.jax_epoch"
    state = {"p": params, "s": opt.init(params), "k": jax.random.key(seed)}
    # Compile ahead of time so that one timed call of a full epoch is all the work there is.
    compiled = epoch.lower(state["p"], state["s"], Xj, Yj, ej, state["k"]).compile()
    if hasattr(epoch, "reorder"):
        compiled = epoch.reorder(compiled)

    def jfn():
        state["k"], k = jax.random.split(state["k"])
        state["p"], state["s"], loss = compiled(state["p"], state["s"], Xj, Yj, ej, k)
        return loss

    tstep = torch_train_step(module, model.loss_weights)
    Xt, Yt, et = (torch.from_numpy(a).to(dev) for a in (X, Y, sub))
    tepoch = torch_epoch(tstep, Xt, Yt, et, steps, model.config.window)
    # Warm-up: a few torch steps (cuDNN plans, allocator); the jax side is compiled already.
    torch_epoch(tstep, Xt, Yt, et, min(3, steps), model.config.window)()
    torch_sync(dev)
    repeats = 3 if quick else 1
    j_s, t_s = paired_median((jfn, jax_sync), (tepoch, lambda _: torch_sync(dev)), repeats=repeats, warmup=0)
    note = f"{full_steps} steps of B={BATCH} ({len(ends)} windows; {source})"
    if steps != full_steps:
        note += f"; timed {steps} steps, extrapolated x{scale:.1f}"
    note += f"; jaxglove: {which} (one jitted lax.scan)"
    return row(f"epoch/{model.name}", j_s * scale, "torch eager loop", t_s * scale, note=note)


def run(quick: bool, models: tuple[str, ...] = MODELS) -> list[dict]:
    """The train suite's rows: ``train_step/<model>`` and ``epoch/<model>`` for each model."""
    rows = []
    for model in _models(models):
        for bench in (bench_step, bench_epoch):
            t0 = time.perf_counter()
            try:
                r = bench(model, quick)
            except Exception:  # noqa: BLE001 - one failing model does not lose the other rows
                print(f"[train] {bench.__name__}({model.name}) failed:\n{traceback.format_exc()}", file=sys.stderr)
                continue
            print(f"[train] {r['name']}: {time.perf_counter() - t0:.0f} s wall", file=sys.stderr)
            rows.append(r)
    return rows
