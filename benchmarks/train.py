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
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax

from benchmarks.common import jax_sync, paired_median, row, torch_device, torch_sync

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


def knob_overrides(name: str) -> dict:
    """Speed knobs from the environment for model ``name`` (the train, infer and sweep suites).

    ``JAXGLOVE_BENCH_UNROLL=k``: ``lax.scan`` unroll k for every model; ``JAXGLOVE_BENCH_SCHEDULE=s``:
    stacked-LSTM schedule s for the models whose config has a ``schedule``.
    """
    from jaxglove.nn import model_config_class

    over = {"unroll": int(os.environ["JAXGLOVE_BENCH_UNROLL"])} if os.environ.get("JAXGLOVE_BENCH_UNROLL") else {}
    schedule = os.environ.get("JAXGLOVE_BENCH_SCHEDULE")
    if schedule and "schedule" in model_config_class(name).__dataclass_fields__:
        over["schedule"] = schedule
    return over


def _models(names: tuple[str, ...]) -> list[Any]:
    from jaxglove.nn import get_model

    out = []
    for name in names:
        try:
            out.append(get_model(name, **knob_overrides(name)))
        except Exception as e:  # noqa: BLE001 - a model not written yet is skipped, not a crash
            print(f"[train] skipping {name}: {type(e).__name__}: {e}", file=sys.stderr)
    return out


def knobs(model: Any) -> str:
    """The speed knobs of a row's note: ``unroll=k`` and, for stacked LSTMs, ``schedule=...``."""
    c = model.config
    return f"unroll={getattr(c, 'unroll', 1)}" + (f", schedule={c.schedule}" if hasattr(c, "schedule") else "")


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
        (jfn, jax_sync),
        (lambda: tstep(xt, yt), lambda _: torch_sync(dev)),
        repeats=repeats,
        warmup=3,
        min_time=min_time,
    )
    note = f"B={batch}, T={model.config.window}, {knobs(model)}"
    return row(f"train_step/{model.name}", j_s, "torch eager", t_s, note=note)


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
    epoch.reorder = lambda c: lambda p, s, X, Y, e, k: c(p, s, k, X, Y, e)  # type: ignore[attr-defined]
    return epoch


def bench_epoch(model: Any, quick: bool, seed: int = 0) -> dict:
    """The ``epoch/<model>`` row (quick: `QUICK_EPOCH_STEPS` steps extrapolated to the full epoch).

    jaxglove: the training loop's ``jaxglove.train.loop.make_epoch_fn`` when it exists (one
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
    note = f"{full_steps} steps of B={BATCH} ({len(ends)} windows; {source}); {knobs(model)}"
    if steps != full_steps:
        note += f"; timed {steps} steps, extrapolated x{scale:.1f}"
    note += f"; jaxglove: {which} (one jitted lax.scan)"
    return row(f"epoch/{model.name}", j_s * scale, "torch eager loop", t_s * scale, note=note)


# ------------------------------------------------------------------------ variant: batched custom VJP
# Benchmark-local variant of jaxglove.nn's LSTM: the batch handled explicitly in
# time-major layout [T, B, ...] instead of jax.vmap over unbatched windows, and a hand-written VJP of
# the recurrence: the forward scan keeps the activated gates, the reverse scan does one
# [B, 4H] x [4H, H] matmul per step, and dW_hh is one [4H, T*B] x [T*B, H] matmul after the scan.
# Gradients equal autodiff's (tests/test_benchmarks.py); `python -m benchmarks.train --variants`
# times it against the model's vmap path.


def _split4(z):
    return jnp.split(z, 4, axis=-1)


def _fwd_scan(w_hh, zx, unroll):
    B = zx.shape[1]
    H = w_hh.shape[1]

    def step(carry, z):
        h, c = carry
        i, f, g, o = _split4(z + h @ w_hh.T)
        i, f, g, o = jax.nn.sigmoid(i), jax.nn.sigmoid(f), jnp.tanh(g), jax.nn.sigmoid(o)
        c = f * c + i * g
        h = o * jnp.tanh(c)
        return (h, c), (h, c, jnp.concatenate([i, f, g, o], -1))

    z0 = jnp.zeros((B, H), zx.dtype)
    _, (hs, cs, gates) = jax.lax.scan(step, (z0, z0), zx, unroll=unroll)
    return hs, cs, gates


def make_recurrence(unroll: int = 1):
    @jax.custom_vjp
    def recurrence(w_hh, zx):
        """hs [T, B, H] of the LSTM recurrence from pre-activations zx [T, B, 4H] (input part)."""
        return _fwd_scan(w_hh, zx, unroll)[0]

    def fwd(w_hh, zx):
        hs, cs, gates = _fwd_scan(w_hh, zx, unroll)
        return hs, (w_hh, hs, cs, gates)

    def bwd(res, dhs):
        w_hh, hs, cs, gates = res
        zero = jnp.zeros_like(hs[:1])
        h_prev = jnp.concatenate([zero, hs[:-1]])
        c_prev = jnp.concatenate([zero, cs[:-1]])

        def step(carry, inp):
            dh_next, dc_next = carry
            dh_t, c_t, c_p, gt = inp
            i, f, g, o = _split4(gt)
            dh = dh_t + dh_next
            tc = jnp.tanh(c_t)
            dc = dc_next + dh * o * (1 - tc * tc)
            dz = jnp.concatenate(
                [dc * g * i * (1 - i), dc * c_p * f * (1 - f), dc * i * (1 - g * g), dh * tc * o * (1 - o)], -1
            )
            return (dz @ w_hh, dc * f), dz

        z0 = jnp.zeros_like(hs[0])
        _, dZ = jax.lax.scan(step, (z0, z0), (dhs, cs, c_prev, gates), reverse=True, unroll=unroll)
        # The recurrent weights' gradient as one [4H, T*B] x [T*B, H] matmul after the scan.
        dw = jnp.einsum("tbg,tbh->gh", dZ, h_prev)
        return dw, dZ

    recurrence.defvjp(fwd, bwd)
    return recurrence


def lstm_layer_tm(layer, xs, rec):
    """One layer on time-major xs [T, B, F] -> hs [T, B, H]; input projection hoisted."""
    zx = xs @ layer.w_ih.T + (layer.b_ih + layer.b_hh)
    return rec(layer.w_hh, zx)


def lstm_regressor_b(params, x, rec):
    hs = jnp.swapaxes(x, 0, 1)
    for layer in params.lstm:
        hs = lstm_layer_tm(layer, hs, rec)
    return hs[-1] @ params.head.w.T + params.head.b


def sata_b(params, x, rec):
    xt = jnp.swapaxes(x, 0, 1)
    s = lstm_regressor_b(params.stiffness, x, rec)  # [B, 1]
    sT = jnp.broadcast_to(s, (xt.shape[0],) + s.shape)
    hs = xt
    for layer in params.force_lstm:
        hs = lstm_layer_tm(layer, jnp.concatenate([hs, sT], -1), rec)
    Hh = jnp.concatenate([hs, sT], -1)
    a = params.attention
    last = Hh[-1]
    q = jax.nn.relu(Hh.sum(0) @ a.w.T + a.b)
    alpha = jax.nn.sigmoid(last @ a.w_h.T + q @ a.w_q.T + a.b_h + a.b_q)
    force = ((1 + alpha) * last) @ params.head.w.T + params.head.b
    return jnp.concatenate([force, s], -1)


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


def variants(
    models: tuple[str, ...] = ("lstm", "sata_lstm"),
    unrolls: tuple[int, ...] = (1, 4),
    schedules: tuple[str, ...] = ("layers", "wavefront"),
    repeats: int = 5,
    batched_vjp: bool = True,
) -> list[dict]:
    """CPU time (``time.process_time``) of one B = 32 train step for each LSTM variant, in alternation.

    Variants: ``model.predict`` under ``vmap`` for each stacked-LSTM schedule and unroll, and (with
    ``batched_vjp``) the benchmark-local time-major custom VJP below for each unroll.

    Process CPU time, not wall time, so that a CPU shared with other work still gives usable numbers
    (run single-threaded: ``--threads 1``). Also times the same step inside a 16-step ``lax.scan`` to
    separate per-call dispatch from compute, and the PyTorch reference in the same process.
    """
    import statistics

    import torch

    from benchmarks import torch_ref

    batched = {"lstm": lstm_regressor_b, "sata_lstm": sata_b}
    rng = np.random.default_rng(0)
    out = []
    for name in models:
        from jaxglove.nn import get_model

        base = get_model(name)
        x = jnp.asarray(rng.standard_normal((BATCH, base.config.window, base.config.num_features), dtype=np.float32))
        y = jnp.asarray(rng.standard_normal((BATCH, len(base.targets)), dtype=np.float32))
        cands: dict[str, Callable] = {}
        for sch in schedules:
            for u in unrolls:
                m = get_model(name, unroll=u, schedule=sch)
                cands[f"vmap(model.predict) {sch} unroll={u}"] = lambda p, x, m=m: jax.vmap(m.predict, (None, 0))(p, x)
        for u in unrolls if batched_vjp else ():
            cands[f"time-major custom VJP unroll={u}"] = lambda p, x, u=u: batched[name](p, x, make_recurrence(u))
        opt = optimizer()
        fns = {}
        for k, f in cands.items():

            def step(p, s, x, y, f=f):
                v, g = jax.value_and_grad(lambda p: jnp.mean(jnp.sum((f(p, x) - y) ** 2, -1)))(p)
                upd, s = opt.update(g, s, p)
                return optax.apply_updates(p, upd), s, v

            def multi(p, s, x, y, step=step):
                (p, s), v = jax.lax.scan(lambda c, _: (step(*c, x, y)[:2], 0.0), (p, s), None, length=16)
                return p, s, v

            st = {"p": base.init(jax.random.key(0))}
            st["s"] = opt.init(st["p"])
            js, jm = jax.jit(step, donate_argnums=(0, 1)), jax.jit(multi, donate_argnums=(0, 1))
            for fn in (js, jm):
                st["p"], st["s"], v = fn(st["p"], st["s"], x, y)
                jax.block_until_ready(v)
            fns[k] = (js, jm, st)
        tm = torch_ref.build(name, base.config).from_jax(base.init(jax.random.key(0))).train()
        tstep = torch_train_step(tm, base.loss_weights)
        xt, yt = torch.from_numpy(np.array(x)), torch.from_numpy(np.array(y))
        for _ in range(3):
            tstep(xt, yt)
        times: dict[str, list[list[float]]] = {k: [[], []] for k in fns}
        times["torch"] = [[], []]
        for _ in range(repeats):
            for k, (js, jm, st) in fns.items():
                t0 = time.process_time()
                for _ in range(8):
                    st["p"], st["s"], v = js(st["p"], st["s"], x, y)
                jax.block_until_ready(v)
                times[k][0].append((time.process_time() - t0) / 8)
                t0 = time.process_time()
                st["p"], st["s"], v = jm(st["p"], st["s"], x, y)
                jax.block_until_ready(v)
                times[k][1].append((time.process_time() - t0) / 16)
            t0 = time.process_time()
            for _ in range(8):
                tstep(xt, yt)
            times["torch"][0].append((time.process_time() - t0) / 8)
        ref = statistics.median(times["torch"][0])
        for k, (a, b) in times.items():
            r = {"model": name, "variant": k, "step_cpu_s": statistics.median(a), "torch_cpu_s": ref}
            if b:
                r["in_scan_cpu_s"] = statistics.median(b)
            out.append(r)
            print(
                f"{name:9s} {k:34s} step {r['step_cpu_s'] * 1e3:7.2f} ms cpu"
                + (f", in 16-step scan {r['in_scan_cpu_s'] * 1e3:7.2f} ms/step" if b else "")
                + f", torch/this {ref / r['step_cpu_s']:.2f}x",
                flush=True,
            )
    return out


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(prog="python -m benchmarks.train")
    ap.add_argument("--variants", action="store_true", help="CPU time of the LSTM train-step variants")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--models", default="lstm,sata_lstm")
    ap.add_argument("--unrolls", default="1,4", help="--variants: lax.scan unroll factors")
    ap.add_argument("--schedules", default="layers,wavefront", help="--variants: stacked-LSTM schedules")
    ap.add_argument("--repeats", type=int, default=5, help="--variants: alternated rounds (median)")
    ap.add_argument("--no-batched-vjp", action="store_true", help="--variants: leave out the time-major variant")
    a = ap.parse_args()
    from benchmarks.common import set_threads

    set_threads(a.threads)
    if a.variants:
        variants(
            tuple(a.models.split(",")),
            tuple(int(u) for u in a.unrolls.split(",")),
            tuple(a.schedules.split(",")),
            a.repeats,
            not a.no_batched_vjp,
        )
    else:
        from benchmarks.common import markdown_table

        print(markdown_table(run(quick=True, models=tuple(a.models.split(",")))))
