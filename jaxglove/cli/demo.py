"""``jaxglove demo``: build every estimator at the papers' sizes and time a jitted, vmapped batch."""

from __future__ import annotations

import argparse

_MODELS = ("lstm", "lstm_stiffness", "sata_lstm", "fc", "lr", "rf", "bt_lstm", "lstm_boa", "sgpn")  # = nn.MODELS

# --quick: small sizes, for tests and a first look.
_QUICK = {
    "lstm": dict(window=4, hidden_size=4, num_layers=1),
    "lstm_stiffness": dict(window=4, hidden_size=4, num_layers=1, stiffness_hidden_size=4, stiffness_num_layers=1),
    "sata_lstm": dict(window=4, hidden_size=4, num_layers=1, stiffness_hidden_size=4, stiffness_num_layers=1),
    "fc": dict(window=4, hidden_sizes=(4, 4)),
    "lr": dict(window=4),
    "rf": dict(window=4, n_estimators=5),
    "bt_lstm": dict(window=4, hidden_size=4, num_layers=1),
    "lstm_boa": dict(window=4, hidden_size=4, num_layers=1),
    "sgpn": dict(hidden_size=4, num_layers=2),
}


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "demo",
        help="build every estimator and time a batch through each",
        description="Build the nine estimators of the SATA, BT and SGPN papers at the papers' sizes (lr and "
        "rf fitted on a small random batch), run a jitted, vmapped batch of random windows through each and "
        "print name, parameter count, output shape, compile time and time per batch.",
    )
    p.add_argument("--quick", action="store_true", help="small models (tests, a first look)")
    p.add_argument("--batch", type=int, default=32, metavar="N", help="windows per batch (default 32)")
    p.add_argument("--repeats", type=int, default=10, metavar="N", help="timed batches per model (default 10)")
    p.add_argument("--models", default=None, metavar="LIST", help="comma-separated subset, e.g. lstm,sata_lstm")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.set_defaults(func=run)


def _size(params) -> str:
    from jaxglove.nn import num_params

    if hasattr(params, "estimators_"):
        return f"{sum(t.tree_.node_count for t in params.estimators_)} nodes"
    return f"{num_params(params):,}"


def run(args: argparse.Namespace) -> int:
    import time

    import jax
    import numpy as np

    from jaxglove.errors import JaxgloveError
    from jaxglove.nn import get_model

    names = _MODELS if not args.models else tuple(n.strip() for n in args.models.split(",") if n.strip())
    for name in names:
        if name not in _MODELS:
            raise JaxgloveError(f"demo: unknown model '{name}' (known: {', '.join(_MODELS)})")
    if args.batch < 1 or args.repeats < 1:
        raise JaxgloveError("demo: --batch and --repeats must be >= 1")

    rng = np.random.default_rng(args.seed)
    key = jax.random.key(args.seed)
    print(
        f"jaxglove demo: {len(names)} estimators, batch {args.batch}, jax {jax.__version__} on "
        f"{jax.devices()[0].platform}{' (quick sizes)' if args.quick else ''}"
    )
    header = f"{'model':<15} {'params':>14} {'window':>8} {'output':>10} {'compile s':>10} {'ms/batch':>10}"
    print(header)
    print("-" * len(header))
    for name in names:
        model = get_model(name, **(_QUICK[name] if args.quick else {}))
        cfg = model.config
        x = rng.normal(size=(args.batch, cfg.window, cfg.num_features)).astype(np.float32)
        if model.fit is not None:
            n_fit = max(64, 2 * args.batch)
            fx = rng.normal(size=(n_fit, cfg.window, cfg.num_features)).astype(np.float32)
            params = model.fit(fx, rng.normal(size=(n_fit, len(model.targets))).astype(np.float32))
        else:
            params = model.init(key)
        if name == "rf":

            def batch(p, xs, _m=model):
                return _m.predict(p, xs)
        else:
            batch = jax.jit(jax.vmap(model.predict, (None, 0)))
        t0 = time.perf_counter()
        out = jax.block_until_ready(batch(params, x))
        compile_s = time.perf_counter() - t0
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            jax.block_until_ready(batch(params, x))
            times.append(time.perf_counter() - t0)
        ms = 1e3 * float(np.median(times))
        window = f"{cfg.window}x{cfg.num_features}"
        shape = "x".join(str(s) for s in np.shape(out))
        print(f"{name:<15} {_size(params):>14} {window:>8} {shape:>10} {compile_s:>10.2f} {ms:>10.3f}")
    print("(lr and rf are fitted, not trained by gradient; rf runs on host numpy, not jitted.)")
    return 0
