"""``jaxglove train``: train (or fit) one estimator on a dataset into a run directory."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from jaxglove.errors import JaxgloveError


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "train",
        help="train an estimator on a dataset into a run directory (orbax checkpoints, --resume)",
        description="Train (or fit, for lr/rf) the estimator of a config (configs/<model>.toml) on the "
        "'train' split of a dataset directory. Writes RUN/config.toml, run.json, metrics.jsonl and orbax "
        "checkpoints (latest and best by validation loss). --resume continues a killed run exactly.",
    )
    p.add_argument(
        "--config",
        metavar="TOML",
        default=None,
        help="training config (configs/<model>.toml); with --resume the run's own config.json is the default",
    )
    p.add_argument("--data", required=True, metavar="DIR", help="dataset directory (jaxglove simulate / data import)")
    p.add_argument("--out", required=True, metavar="RUN", help="run directory (new, or the run to --resume)")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        dest="overrides",
        metavar="KEY=VALUE",
        help="override a config key, dotted (epochs=8, seed=3, model.hidden_size=64); repeatable",
    )
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its latest checkpoint")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    from jaxglove.train.config import load_config

    if args.config is None:
        if not (args.resume and (out / "config.json").exists()):
            raise JaxgloveError("--config is required (except with --resume of an existing run)")
        import json

        try:
            base = json.loads((out / "config.json").read_text())
        except (OSError, ValueError) as err:
            raise JaxgloveError(f"{out / 'config.json'}: unreadable ({err})") from None
        cfg = load_config(base=base, overrides=args.overrides)
    else:
        cfg = load_config(args.config, args.overrides)

    from jaxglove.data import load
    from jaxglove.train import train
    from jaxglove.train.config import to_dict

    dataset = load(args.data)
    bar = None
    if not args.quiet:
        from tqdm import tqdm

        bar = tqdm(total=cfg.epochs, desc=f"train {cfg.model_name}", unit="epoch", file=sys.stderr, dynamic_ncols=True)

    def progress(epoch: int, rec: dict) -> None:
        if bar is not None:
            bar.n = epoch + 1
            post = {"loss": f"{rec['train_loss']:.4g}" if rec.get("train_loss") == rec.get("train_loss") else "fit"}
            if rec.get("val_loss") is not None:
                post["val"] = f"{rec['val_loss']:.4g}"
            bar.set_postfix(post, refresh=False)
            bar.refresh()

    options = {k: v for k, v in to_dict(cfg).items() if k not in ("model", "epochs", "protocol")}
    try:
        res = train(
            dataset,
            model=cfg.model,
            epochs=cfg.epochs,
            protocol=cfg.protocol,
            run_dir=out,
            resume=args.resume,
            progress_fn=progress,
            **options,
        )
    finally:
        if bar is not None:
            bar.close()
    print(
        f"{out}: best epoch {res.best_epoch} (validation loss {res.best_val_loss:.4g}); "
        f"evaluate with: jaxglove evaluate {out} --data {args.data}"
    )
    return 0
