"""Sweep suite: N models trained in one vmapped program against the same N trained one after another.

Row ``sweep_n<N>/lstm``: one epoch of N = 32 members (2 x 100 LSTMs, T = 40, B = 32, 64 steps; quick:
N = 8, 2 x 32, 16 steps) of a seed x learning-rate sweep. jaxglove: `jaxglove.sweep.models.sweep_fns`
(the member axis vmapped, traced per-member seed, learning rate and weight decay, each member its own
normalisation and shuffle), one call per epoch for all members. Peer ``sequential``: the training
loop's jitted epoch (`jaxglove.train.loop.make_epoch_fn`, compiled once per member config as
`jaxglove.train.train` does), called for each member in turn, on the same device, in the same process.
Both sides donate their buffers; timed in alternation (`benchmarks.common.paired_median`);
``ratio = peer_s / jaxglove_s`` is the throughput gain of the sweep. The sweep uses its default
member-chunk width (`jaxglove.sweep.models.default_width`: all members in one vmap on GPUs; on a
single CPU device one member at a time, unrolled in the one program), reported as ``vmap_width``.
``python -m benchmarks.sweep [--quick] [--width K|all]`` times another width.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from benchmarks.common import jax_sync, paired_median, row
from benchmarks.train import knob_overrides

BATCH = 32
WINDOW = 40


def _setup(n_members: int, hidden: int, steps: int):
    from jaxglove.data import windows
    from jaxglove.nn import get_model
    from jaxglove.sweep.models import Hyper, Norm
    from jaxglove.train.loop import init_key, make_epoch_fn, optimizer
    from jaxglove.train.synthetic import synthetic_dataset

    n_win = steps * BATCH
    length = 200
    per_trial = length - WINDOW + 1
    n_trials = -(-n_win // per_trial)
    ds = synthetic_dataset(
        n_objects=1, trials_per_object=n_trials, test_per_object=0, length=length, seed=0, with_stiffness=False
    )
    ends = windows.window_ends(ds.offsets, np.arange(n_trials), WINDOW)[:n_win]
    nz = windows.Normalizer.fit(ds.x, ds.y)
    # Both sides with the environment's speed knobs (as in the train suite).
    model = get_model(
        "lstm", hidden_size=hidden, num_layers=2, window=WINDOW, num_features=ds.x.shape[1], **knob_overrides("lstm")
    )
    seeds = np.arange(n_members, dtype=np.int32)
    lrs = np.asarray([1e-3, 3e-3][: max(1, min(2, n_members))] * n_members, np.float32)[:n_members]
    return ds, ends, nz, model, seeds, lrs, Hyper, Norm, init_key, make_epoch_fn, optimizer


def sweep_epoch_fn(ds, ends, nz, model, seeds, lrs, Hyper, Norm, width=None):
    """``(epoch() -> loss, fns)``: each call trains one epoch of all members in one vmapped call (`_setup`'s
    outputs; `jaxglove.sweep.models.sweep_fns` with ``width``), the members' state kept inside."""
    from jaxglove.sweep.models import sweep_fns

    m = len(seeds)
    x, y = jnp.asarray(ds.x), jnp.asarray(ds.y)
    fns = sweep_fns(model.name, model.config, BATCH, WINDOW, False, width)
    hyper = Hyper(
        jnp.asarray(seeds),
        jnp.asarray(lrs),
        jnp.full((m,), 1e-5, jnp.float32),
        jnp.zeros((m,), jnp.float32),
        jnp.ones((m, 1), jnp.float32),
    )
    norm = Norm(
        *(
            jnp.broadcast_to(jnp.asarray(getattr(nz, k)), (m,) + getattr(nz, k).shape)
            for k in ("x_mean", "x_std", "y_mean", "y_std")
        )
    )
    ends_m = jnp.broadcast_to(jnp.asarray(ends, jnp.int32), (m, len(ends)))
    state = {"p": fns.init(hyper.seed), "e": 0}

    def epoch():
        p, o = state["p"]
        p, o, loss = fns.epoch(p, o, hyper, norm, jnp.asarray(state["e"], jnp.int32), x, y, ends_m)
        state["p"], state["e"] = (p, o), state["e"] + 1
        return loss

    return epoch, fns


def _bench(n_members: int, hidden: int, steps: int, repeats: int, width=None) -> dict:
    ds, ends, nz, model, seeds, lrs, Hyper, Norm, init_key, make_epoch_fn, optimizer = _setup(n_members, hidden, steps)
    xn, yn = jnp.asarray(nz.x(ds.x)), jnp.asarray(nz.y(ds.y))
    d_ends = jnp.asarray(ends, jnp.int32)
    sweep_epoch, fns = sweep_epoch_fn(ds, ends, nz, model, seeds, lrs, Hyper, Norm, width)

    # peer: the training loop's epoch, one member after another (one compile per distinct lr)
    epoch_fns = {
        float(lr): make_epoch_fn(model, optimizer(float(lr), 1e-5), BATCH, WINDOW, 0.0, (1.0,))
        for lr in set(lrs.tolist())
    }
    from jaxglove.train.loop import epoch_key

    seq = []
    for s, lr in zip(seeds, lrs):
        p = model.init(init_key(int(s)))
        seq.append([p, optimizer(float(lr), 1e-5).init(p), int(s), float(lr), 0])

    def sequential_epochs():
        out = None
        for st in seq:
            p, o, s, lr, e = st
            p, o, out = epoch_fns[lr](p, o, epoch_key(s, e), xn, yn, d_ends)
            st[0], st[1], st[4] = p, o, e + 1
        return out

    t_sweep, t_seq = paired_median((sweep_epoch, jax_sync), (sequential_epochs, jax_sync), repeats=repeats, warmup=1)
    return {
        "jaxglove_s": t_sweep,
        "peer_s": t_seq,
        "vmap_width": fns.width or n_members,
        "unroll": model.config.unroll,
        "schedule": model.config.schedule,
    }


def run(quick: bool) -> list[dict]:
    """Rows ``sweep_n<N>/lstm`` (see the module docstring)."""
    from jaxglove.sweep.models import default_width

    n, hidden, steps, repeats = (8, 32, 16, 5) if quick else (32, 100, 64, 5)
    r = _bench(n, hidden, steps, repeats, default_width())
    return [
        row(
            f"sweep_n{n}/lstm",
            r["jaxglove_s"],
            "sequential",
            r["peer_s"],
            members=n,
            model=f"lstm 2x{hidden}, T={WINDOW}, B={BATCH}, unroll {r['unroll']}, {r['schedule']}",
            steps_per_epoch=steps,
            vmap_width=r["vmap_width"],
            note="seconds per epoch of all members",
        )
    ]


if __name__ == "__main__":
    import argparse
    import json

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--width", default=None, help="members vmapped together: an integer or 'all' (default: automatic)")
    args = ap.parse_args()
    if args.width is None:
        print(json.dumps(run(args.quick), indent=1))
    else:
        n, hidden, steps, repeats = (8, 32, 16, 5) if args.quick else (32, 100, 64, 5)
        print(json.dumps(_bench(n, hidden, steps, repeats, None if args.width == "all" else int(args.width)), indent=1))
